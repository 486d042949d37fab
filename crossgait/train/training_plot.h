// Training curves of a run folder: a loss plot per stage from <run>/<stage>/metrics.csv, and all
// stages tiled into one image.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "crossgait/train/metrics_log.h"
#include "crossgait/util/line_plot.h"

namespace crossgait::train {

// The training stages in pipeline order; plot_training_run draws them first.
inline const std::vector<std::string> kStageNames = {"mae", "ts", "fusion", "regressor"};

// The stages of `run_dir` that have a metrics.csv: the four stage names in pipeline order, then any
// other direct sub-folder holding one, by name.
std::vector<std::string> find_metric_stages(const std::filesystem::path& run_dir);

// Centred moving mean: position i averages the finite values among i - (window - 1) / 2 ..
// i + window / 2 (clipped at the ends), so it lies on the curve rather than lagging behind it.
// NaN/Inf are skipped; a position with no finite value in its window is NaN.
std::vector<double> moving_average(const std::vector<double>& values, size_t window);

// One stage's loss chart: train loss per step (thin), its moving average over ~1/50 of the steps
// (when that is at least 2), validation loss at each epoch's last step (markers); log-y.
util::LinePlot stage_loss_plot(const std::string& stage, const std::vector<MetricsRow>& rows);

// Writes <out_dir>/<stage>_loss.png for each stage found and <out_dir>/training_curves.png (all
// stages, two per row); returns the paths in that order. std::runtime_error when run_dir holds no
// metrics ("train first") and, naming file:line, for a malformed metrics.csv.
std::vector<std::filesystem::path> plot_training_run(const std::filesystem::path& run_dir,
                                                     const std::filesystem::path& out_dir);

}  // namespace crossgait::train
