// plot: a run folder's training curves (loss per stage) as PNGs.
#include <filesystem>
#include <iostream>
#include <memory>
#include <string>

#include "crossgait/cli/common.h"
#include "crossgait/train/training_plot.h"

namespace crossgait::cli {

void add_plot_command(CLI::App& app) {
  auto* plot =
      app.add_subcommand("plot", "Training curves: loss per stage of a run folder as PNGs");
  auto run_dir = std::make_shared<std::string>();
  auto out_dir = std::make_shared<std::string>();
  plot->add_option("run_dir", *run_dir,
                   "Run folder written by crossgait train (holds <stage>/metrics.csv)")
      ->required()
      ->check(CLI::ExistingDirectory);
  plot->add_option("--out", *out_dir, "Folder for the PNGs (default: RUN_DIR/plots)");
  plot->callback([run_dir, out_dir] {
    const std::filesystem::path out = out_dir->empty() ? std::filesystem::path(*run_dir) / "plots"
                                                       : std::filesystem::path(*out_dir);
    for (const auto& png : train::plot_training_run(*run_dir, out))
      std::cout << png.string() << "\n";
  });
}

}  // namespace crossgait::cli
