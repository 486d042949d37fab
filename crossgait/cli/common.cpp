#include "crossgait/cli/common.h"

#include <stdexcept>
#include <utility>

namespace crossgait::cli {

void add_config_options(CLI::App& command, ConfigChoice& choice) {
  command.add_option("--preset", choice.preset, "Built-in config: paper or small")
      ->check(CLI::IsMember(preset_names()));
  command.add_option("--config", choice.config_file, "YAML config file (overrides --preset)")
      ->check(CLI::ExistingFile);
}

Config resolve_config(const ConfigChoice& choice) {
  return choice.config_file.empty() ? load_preset(choice.preset) : load_config(choice.config_file);
}

std::pair<int, int> parse_shard(const std::string& text) {
  const auto slash = text.find('/');
  try {
    if (slash == std::string::npos) throw std::invalid_argument(text);
    size_t used_k = 0, used_n = 0;
    const int k = std::stoi(text.substr(0, slash), &used_k), n = std::stoi(text.substr(slash + 1), &used_n);
    if (used_k != slash || used_n != text.size() - slash - 1 || n < 1 || k < 0 || k >= n) throw std::invalid_argument(text);
    return {k, n};
  } catch (const std::exception&) {
    throw CLI::ValidationError("--shard", "'" + text + "': expected K/N with 0 <= K < N, e.g. 0/4 ... 3/4");
  }
}

}  // namespace crossgait::cli
