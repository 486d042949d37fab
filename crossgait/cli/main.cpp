// crossgait: the command-line tool. Each subcommand is a thin layer over libcrossgait.
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>

#include <exception>
#include <memory>

#include "crossgait/cli/common.h"
#include "crossgait/version.h"

int main(int argc, char** argv) {
  // Results go to stdout, everything logged (progress, warnings, errors) to stderr: a script that
  // captures a command's output must never read an error as data. (spdlog's default is stdout.)
  spdlog::set_default_logger(
      std::make_shared<spdlog::logger>("", std::make_shared<spdlog::sinks::stderr_color_sink_mt>()));
  CLI::App app{"crossgait: terrain-aware gait adaptation for quadruped robots (CROSS-GAiT)"};
  app.set_version_flag("--version", std::string(CROSSGAIT_VERSION));
  app.require_subcommand(1);
  crossgait::cli::add_info_command(app);
  crossgait::cli::add_config_command(app);
  crossgait::cli::add_model_command(app);
  crossgait::cli::add_mae_command(app);
  crossgait::cli::add_data_commands(app);
  crossgait::cli::add_train_commands(app);
  crossgait::cli::add_plot_command(app);
  crossgait::cli::add_sim_commands(app);
  crossgait::cli::add_eval_commands(app);
  crossgait::cli::add_node_command(app);
  crossgait::cli::add_bench_commands(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    return 1;
  }
  return 0;
}
