#include <iostream>

#include "crossgait/cli/common.h"
#include "crossgait/models/model_summary.h"

namespace crossgait::cli {

void add_config_command(CLI::App& app) {
  auto* config = app.add_subcommand("config", "Inspect configs");
  config->require_subcommand(1);
  auto* show = config->add_subcommand("show", "Print the whole config (every key, with units) as YAML");
  auto choice = std::make_shared<ConfigChoice>();
  add_config_options(*show, *choice);
  show->callback([choice] { std::cout << to_yaml(resolve_config(*choice)); });
}

void add_model_command(CLI::App& app) {
  auto* model = app.add_subcommand("model", "Inspect the networks");
  model->require_subcommand(1);
  auto* summary = model->add_subcommand("summary", "Parameter count per module");
  auto choice = std::make_shared<ConfigChoice>();
  add_config_options(*summary, *choice);
  summary->callback([choice] {
    auto config = resolve_config(*choice);
    std::cout << (choice->config_file.empty() ? "preset " + choice->preset : choice->config_file)
              << "\n"
              << models::format_model_summary(models::model_summary(config));
  });
}

}  // namespace crossgait::cli
