// Shared pieces of the subcommands: choosing a config (--preset / --config).
#pragma once

#include <CLI/CLI.hpp>

#include <string>

#include "crossgait/config/config.h"

namespace crossgait::cli {

struct ConfigChoice {
  std::string preset = "paper";
  std::string config_file;
};

// Adds --preset and --config to a subcommand.
void add_config_options(CLI::App& command, ConfigChoice& choice);

// The config a command runs with: --config FILE if given, else the preset.
Config resolve_config(const ConfigChoice& choice);

// "K/N" (shard K of N, 0 <= K < N) as {K, N}; CLI::ValidationError naming --shard otherwise.
std::pair<int, int> parse_shard(const std::string& text);

void add_info_command(CLI::App& app);
void add_model_command(CLI::App& app);
void add_config_command(CLI::App& app);
void add_data_commands(CLI::App& app);
void add_mae_command(CLI::App& app);
void add_train_commands(CLI::App& app);
void add_plot_command(CLI::App& app);
void add_sim_commands(CLI::App& app);
void add_eval_commands(CLI::App& app);  // eval embeddings (Table I), ...
// `eval scenarios` (Table II) inside the `eval` group.
void add_eval_scenarios_command(CLI::App& eval);
void add_node_command(CLI::App& app);
void add_bench_commands(CLI::App& app);

}  // namespace crossgait::cli
