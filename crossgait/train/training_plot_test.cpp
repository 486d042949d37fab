#include "crossgait/train/training_plot.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <opencv2/imgcodecs.hpp>

#include "crossgait/testing/test_support.h"

namespace crossgait::train {
namespace {

const double kNaN = std::numeric_limits<double>::quiet_NaN();

int count_colour(const cv::Mat& img, const cv::Scalar& colour) {
  int n = 0;
  for (int y = 0; y < img.rows; ++y) {
    for (int x = 0; x < img.cols; ++x) {
      const auto& p = img.at<cv::Vec3b>(y, x);
      n += std::abs(p[0] - colour[0]) + std::abs(p[1] - colour[1]) + std::abs(p[2] - colour[2]) <=
           30;
    }
  }
  return n;
}

// `epochs` epochs of `steps` train rows with a falling loss (+ `floor`), then a val row each.
void write_stage(const std::filesystem::path& run, const std::string& stage, int epochs, int steps,
                 double floor) {
  MetricsLog log(run / stage / "metrics.csv", -1);
  int64_t step = 0;
  for (int e = 0; e < epochs; ++e) {
    for (int i = 0; i < steps; ++i, ++step) {
      const double loss = floor + 2 * std::exp(-step / 100.0) + 0.05 * ((step % 7) / 7.0);
      log.append({e, step, "train", loss, 1e-3, 100, 0.1 * step});
    }
    log.append(
        {e, step - 1, "val", floor + 2 * std::exp(-step / 100.0) + 0.03, 1e-3, 0, 0.1 * step});
  }
}

TEST(TrainingPlot, CentredMovingAverageSkipsNonFinite) {
  const std::vector<double> v = {1, 2, 3, 4, kNaN, 6};
  // Window 3 = the value and its neighbours; the NaN is left out of the means.
  const auto m = moving_average(v, 3);
  ASSERT_EQ(m.size(), 6u);
  EXPECT_DOUBLE_EQ(m[0], 1.5);
  EXPECT_DOUBLE_EQ(m[1], 2);
  EXPECT_DOUBLE_EQ(m[2], 3);
  EXPECT_DOUBLE_EQ(m[3], 3.5);
  EXPECT_DOUBLE_EQ(m[4], 5);
  EXPECT_DOUBLE_EQ(m[5], 6);
  // Window 4: one before, two after.
  const auto m4 = moving_average({1, 2, 3, 4, 5}, 4);
  EXPECT_EQ(m4, (std::vector<double>{2, 2.5, 3.5, 4, 4.5}));
  EXPECT_EQ(moving_average({7, 8}, 1), (std::vector<double>{7, 8}));
  EXPECT_TRUE(std::isnan(moving_average({kNaN, kNaN, 1}, 1)[0]));
}

TEST(TrainingPlot, StagePlotHasTrainMeanAndValidationSeries) {
  std::vector<MetricsRow> rows;
  for (int i = 0; i < 100; ++i) rows.push_back({i / 50, i, "train", 1.0 + i, 0.1, 10, i * 1.0});
  rows.push_back({0, 49, "val", 0.7, 0.1, 0, 50});
  rows.push_back({1, 99, "val", 0.6, 0.1, 0, 100});
  auto plot = stage_loss_plot("fusion", rows);
  EXPECT_EQ(plot.title, "fusion loss");
  EXPECT_TRUE(plot.log_y);
  // 100 train steps / 50 = a mean over 2.
  ASSERT_EQ(plot.series.size(), 3u);
  EXPECT_EQ(plot.series[0].y.size(), 100u);
  EXPECT_EQ(plot.series[1].label, "train, mean of 2");
  EXPECT_DOUBLE_EQ(plot.series[1].y[10], 11.5);  // (loss at 10 + loss at 11) / 2
  EXPECT_EQ(plot.series[2].x, (std::vector<double>{49, 99}));
  EXPECT_EQ(plot.series[2].y, (std::vector<double>{0.7, 0.6}));
  EXPECT_TRUE(plot.series[2].markers);
  // The mean in the first palette colour over the per-step curve in a lighter shade of it.
  EXPECT_EQ(plot.series[1].colour, util::series_colour(0));
  ASSERT_TRUE(plot.series[0].colour.has_value());
  const cv::Scalar light(180 + 0.6 * 75, 119 + 0.6 * 136,
                         31 + 0.6 * 224);  // 60% to white: 225, 200.6, 165.4
  for (int c = 0; c < 3; ++c) EXPECT_NEAR((*plot.series[0].colour)[c], light[c], 1e-9) << c;
  EXPECT_EQ(plot.series[2].colour, util::series_colour(1));
  // 99 steps: a mean over 1 would repeat the curve, so there is none.
  rows.erase(rows.begin());
  plot = stage_loss_plot("fusion", rows);
  ASSERT_EQ(plot.series.size(), 2u);
  EXPECT_EQ(plot.series[0].colour, util::series_colour(0));
}

TEST(TrainingPlot, RunFolderGivesAPngPerStageAndTheTiledCurves) {
  auto run = testing::make_temp_dir("training_plot");
  write_stage(run, "ts", 3, 100, 0.0);  // losses reach ~0.0x: still positive, log scale
  write_stage(run, "mae", 2, 150, 0.2);
  write_stage(run, "custom", 1, 40, 0.1);              // any other sub-folder with metrics.csv
  std::filesystem::create_directories(run / "notes");  // no metrics: not a stage
  std::ofstream(run / "readme.txt") << "not a stage\n";
  EXPECT_EQ(find_metric_stages(run), (std::vector<std::string>{"mae", "ts", "custom"}));

  const auto out = run / "plots";
  const auto written = plot_training_run(run, out);
  EXPECT_EQ(written, (std::vector<std::filesystem::path>{out / "mae_loss.png", out / "ts_loss.png",
                                                         out / "custom_loss.png",
                                                         out / "training_curves.png"}));
  std::vector<cv::Mat> stages;
  for (size_t i = 0; i < 3; ++i) {
    SCOPED_TRACE(written[i].string());
    auto img = cv::imread(written[i].string());
    ASSERT_FALSE(img.empty());
    EXPECT_EQ(img.size(), cv::Size(800, 500));
    EXPECT_GT(count_colour(img, util::series_colour(1)), 100);  // validation markers
    stages.push_back(img);
  }
  // The train curve: mae and ts with their 6-step mean (300 steps), custom's thin line (40 steps).
  EXPECT_GT(count_colour(stages[0], util::series_colour(0)), 300);
  EXPECT_GT(count_colour(stages[1], util::series_colour(0)), 300);
  EXPECT_GT(count_colour(stages[2], util::series_colour(0)), 100);
  // Three 800x500 panels, two per row.
  auto grid = cv::imread(written[3].string());
  ASSERT_EQ(grid.size(), cv::Size(1600, 1000));
  EXPECT_EQ(cv::norm(grid(cv::Rect(0, 0, 800, 500)), stages[0], cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(grid(cv::Rect(800, 0, 800, 500)), stages[1], cv::NORM_INF), 0);
  EXPECT_EQ(cv::norm(grid(cv::Rect(0, 500, 800, 500)), stages[2], cv::NORM_INF), 0);
  const cv::Mat white(500, 800, CV_8UC3, cv::Scalar(255, 255, 255));
  EXPECT_EQ(cv::norm(grid(cv::Rect(800, 500, 800, 500)), white, cv::NORM_INF), 0);  // no 4th stage
  if (std::getenv("KEEP_PLOTS") == nullptr) std::filesystem::remove_all(run);
}

TEST(TrainingPlot, EmptyOrBrokenRunIsAClearError) {
  auto run = testing::make_temp_dir("training_plot");
  std::filesystem::create_directories(run / "mae");  // started, nothing logged yet
  try {
    plot_training_run(run, run / "plots");
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("no <stage>/metrics.csv under " + run.string()),
              std::string::npos)
        << e.what();
    EXPECT_NE(std::string(e.what()).find("train first with crossgait train"), std::string::npos);
  }
  EXPECT_FALSE(std::filesystem::exists(run / "plots"));
  EXPECT_THROW(plot_training_run(run / "absent", run / "plots"), std::runtime_error);
  std::ofstream(run / "mae" / "metrics.csv") << kMetricsHeader << "\n0,1,train,oops,0.1,1,1\n";
  try {
    plot_training_run(run, run / "plots");
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("mae/metrics.csv:2: field 4 (loss)"), std::string::npos)
        << e.what();
  }
  std::filesystem::remove_all(run);
}

TEST(TrainingPlot, AStageWithOnlyAHeaderStillPlots) {
  auto run = testing::make_temp_dir("training_plot");
  MetricsLog(run / "regressor" / "metrics.csv", -1);
  const auto written = plot_training_run(run, run / "plots");
  ASSERT_EQ(written.size(), 2u);
  auto img = cv::imread(written[0].string());
  EXPECT_EQ(img.size(), cv::Size(800, 500));
  EXPECT_EQ(cv::imread(written[1].string()).size(), cv::Size(800, 500));  // one panel, one column
  std::filesystem::remove_all(run);
}

}  // namespace
}  // namespace crossgait::train
