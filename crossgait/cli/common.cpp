#include "crossgait/cli/common.h"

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

}  // namespace crossgait::cli
