#include "crossgait/train/training_plot.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace crossgait::train {

namespace {

const std::string kMetricsFile = "metrics.csv";

// Each stage panel's size, in the stage PNG and in the tiled image.
constexpr int kPanelWidth = 800, kPanelHeight = 500;

// A lighter shade of `c` (mixed with white), for the noisy per-step curve under its mean.
cv::Scalar lighter(const cv::Scalar& c, double white) {
  return {c[0] + (255 - c[0]) * white, c[1] + (255 - c[1]) * white, c[2] + (255 - c[2]) * white};
}

}  // namespace

std::vector<std::string> find_metric_stages(const std::filesystem::path& run_dir) {
  if (!std::filesystem::is_directory(run_dir)) {
    throw std::runtime_error(run_dir.string() +
                             ": no such run folder (the --out folder of crossgait train)");
  }
  std::vector<std::string> stages;
  for (const auto& name : kStageNames) {
    if (std::filesystem::is_regular_file(run_dir / name / kMetricsFile)) stages.push_back(name);
  }
  std::vector<std::string> others;
  for (const auto& entry : std::filesystem::directory_iterator(run_dir)) {
    const auto name = entry.path().filename().string();
    if (!entry.is_directory() ||
        std::find(kStageNames.begin(), kStageNames.end(), name) != kStageNames.end()) {
      continue;
    }
    if (std::filesystem::is_regular_file(entry.path() / kMetricsFile)) others.push_back(name);
  }
  std::sort(others.begin(), others.end());  // directory order is arbitrary
  stages.insert(stages.end(), others.begin(), others.end());
  return stages;
}

std::vector<double> moving_average(const std::vector<double>& values, size_t window) {
  window = std::max<size_t>(window, 1);
  // Prefix sums and counts of the finite values.
  const size_t n = values.size();
  std::vector<double> sum(n + 1, 0.0);
  std::vector<size_t> count(n + 1, 0);
  for (size_t i = 0; i < n; ++i) {
    const bool ok = std::isfinite(values[i]);
    sum[i + 1] = sum[i] + (ok ? values[i] : 0.0);
    count[i + 1] = count[i] + (ok ? 1 : 0);
  }
  std::vector<double> mean(n);
  for (size_t i = 0; i < n; ++i) {
    const size_t lo = i >= (window - 1) / 2 ? i - (window - 1) / 2 : 0;
    const size_t hi = std::min(n - 1, i + window / 2);
    const size_t k = count[hi + 1] - count[lo];
    mean[i] = k == 0 ? std::numeric_limits<double>::quiet_NaN()
                     : (sum[hi + 1] - sum[lo]) / static_cast<double>(k);
  }
  return mean;
}

util::LinePlot stage_loss_plot(const std::string& stage, const std::vector<MetricsRow>& rows) {
  util::Series train{"train", {}, {}}, val{"val (epoch end)", {}, {}};
  for (const auto& r : rows) {
    auto& s = r.split == "val" ? val : train;
    s.x.push_back(static_cast<double>(r.step));
    s.y.push_back(r.loss);
  }
  const cv::Scalar train_colour = util::series_colour(0), val_colour = util::series_colour(1);
  util::LinePlot plot;
  plot.title = stage + " loss";
  plot.x_label = "step";
  plot.y_label = "loss";
  plot.log_y = true;  // line_plot falls back to linear if a loss is <= 0
  const size_t window = train.y.size() / 50;
  train.colour = window >= 2 ? lighter(train_colour, 0.6) : train_colour;
  plot.series.push_back(train);
  if (window >= 2) {
    util::Series mean{"train, mean of " + std::to_string(window), train.x,
                      moving_average(train.y, window)};
    mean.thickness = 2;
    mean.colour = train_colour;
    plot.series.push_back(std::move(mean));
  }
  val.markers = true;
  val.colour = val_colour;
  plot.series.push_back(std::move(val));
  return plot;
}

std::vector<std::filesystem::path> plot_training_run(const std::filesystem::path& run_dir,
                                                     const std::filesystem::path& out_dir) {
  const auto stages = find_metric_stages(run_dir);
  if (stages.empty()) {
    throw std::runtime_error(
        "no <stage>/metrics.csv under " + run_dir.string() +
        " (stages mae, ts, fusion, regressor): train first with crossgait train");
  }
  std::filesystem::create_directories(out_dir);
  std::vector<std::filesystem::path> written;
  std::vector<cv::Mat> panels;
  for (const auto& stage : stages) {
    const auto rows = read_metrics(run_dir / stage / kMetricsFile);
    panels.push_back(
        util::render_line_plot(stage_loss_plot(stage, rows), kPanelWidth, kPanelHeight));
    written.push_back(out_dir / (stage + "_loss.png"));
    util::write_png_atomic(panels.back(), written.back());
  }
  written.push_back(out_dir / "training_curves.png");
  util::write_png_atomic(util::render_grid(panels, panels.size() == 1 ? 1 : 2), written.back());
  return written;
}

}  // namespace crossgait::train
