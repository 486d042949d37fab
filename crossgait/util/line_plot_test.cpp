#include "crossgait/util/line_plot.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <limits>
#include <opencv2/imgcodecs.hpp>

#include "crossgait/testing/test_support.h"

namespace crossgait::util {
namespace {

const double kNaN = std::numeric_limits<double>::quiet_NaN();
const double kInf = std::numeric_limits<double>::infinity();

// Pixels within a small L1 distance of `colour` (the core of anti-aliased strokes) in `roi`.
int count_colour(const cv::Mat& img, const cv::Scalar& colour, cv::Rect roi) {
  roi &= cv::Rect(0, 0, img.cols, img.rows);
  int n = 0;
  for (int y = roi.y; y < roi.y + roi.height; ++y) {
    for (int x = roi.x; x < roi.x + roi.width; ++x) {
      const auto& p = img.at<cv::Vec3b>(y, x);
      const double d =
          std::abs(p[0] - colour[0]) + std::abs(p[1] - colour[1]) + std::abs(p[2] - colour[2]);
      n += d <= 30;
    }
  }
  return n;
}

int count_colour(const cv::Mat& img, const cv::Scalar& colour) {
  return count_colour(img, colour, cv::Rect(0, 0, img.cols, img.rows));
}

// A 7x7 box around a data point's pixel.
cv::Rect around(const cv::Point2d& p) {
  return {static_cast<int>(std::lround(p.x)) - 3, static_cast<int>(std::lround(p.y)) - 3, 7, 7};
}

// The quarter-width, quarter-height corners of the plot area.
cv::Rect corner(const cv::Rect& a, bool right, bool top) {
  const int w = a.width / 4, h = a.height / 4;
  return {right ? a.x + a.width - w : a.x, top ? a.y : a.y + a.height - h, w, h};
}

LinePlot one_series(std::vector<double> x, std::vector<double> y, std::string label = "") {
  LinePlot plot;
  plot.series.push_back({std::move(label), std::move(x), std::move(y)});
  plot.series.back().thickness = 2;
  return plot;
}

TEST(LinePlot, NiceTicksAreRoundMultiplesOfOneTwoOrFive) {
  EXPECT_EQ(nice_ticks(0, 0.93), (std::vector<double>{0, 0.2, 0.4, 0.6, 0.8}));
  // Range 100 / 5 = 20 -> step 20.
  EXPECT_EQ(nice_ticks(0, 100), (std::vector<double>{0, 20, 40, 60, 80, 100}));
  // 4 / 5 = 0.8 rounds up to step 1; the ends (-1.3, 2.7) are not multiples.
  EXPECT_EQ(nice_ticks(-1.3, 2.7), (std::vector<double>{-1, 0, 1, 2}));
  EXPECT_EQ(nice_ticks(0.001, 0.005, 4), (std::vector<double>{0.001, 0.002, 0.003, 0.004, 0.005}));
  EXPECT_EQ(nice_ticks(3, 3), (std::vector<double>{3}));
  EXPECT_EQ(nice_ticks(0.93, 0), nice_ticks(0, 0.93));
  EXPECT_TRUE(nice_ticks(0, kNaN).empty());
}

TEST(LinePlot, LogTicksArePowersOfTenElseOneTwoFive) {
  EXPECT_EQ(log_ticks(0.03, 20), (std::vector<double>{0.1, 1, 10}));
  // Fewer than three powers inside: 1-2-5 multiples.
  EXPECT_EQ(log_ticks(0.3, 4), (std::vector<double>{0.5, 1, 2}));
  EXPECT_EQ(log_ticks(0.07, 2.2), (std::vector<double>{0.1, 0.2, 0.5, 1, 2}));
  // 13 decades: every second one, on even exponents.
  EXPECT_EQ(log_ticks(1e-6, 1e6), (std::vector<double>{1e-6, 1e-4, 0.01, 1, 100, 1e4, 1e6}));
  // Only 2 of 1-2-5 inside [2, 3]: linear ticks, step 0.2.
  EXPECT_EQ(log_ticks(2, 3), (std::vector<double>{2, 2.2, 2.4, 2.6, 2.8, 3}));
  EXPECT_TRUE(log_ticks(0, 10).empty());
}

TEST(LinePlot, TickLabelsHaveTheDecimalsTheStepNeeds) {
  EXPECT_EQ(format_tick(0.6, 0.2), "0.6");
  EXPECT_EQ(format_tick(0.05, 0.05), "0.05");
  EXPECT_EQ(format_tick(120000, 20000), "120000");
  EXPECT_EQ(format_tick(-1, 1), "-1");
  EXPECT_EQ(format_tick(1e-17, 0.2), "0");  // rounding residue of a zero tick
  EXPECT_EQ(format_tick(2.5e-5, 5e-6), "2.5e-05");
  EXPECT_EQ(format_tick(1e6, 2e5), "1.0e+06");
  EXPECT_EQ(format_tick(0.001, 0), "0.001");  // log ticks: the value alone
}

TEST(LinePlot, DataMapsOntoThePaddedAxes) {
  auto plot = one_series({0, 10}, {0, 10});
  auto axes = layout_axes(plot, 800, 500);
  EXPECT_FALSE(axes.log_y);
  // 4% of the span 10 on either side.
  EXPECT_DOUBLE_EQ(axes.x_min, -0.4);
  EXPECT_DOUBLE_EQ(axes.x_max, 10.4);
  EXPECT_DOUBLE_EQ(axes.y_min, -0.4);
  EXPECT_DOUBLE_EQ(axes.y_max, 10.4);
  const cv::Rect& a = axes.area;
  EXPECT_GT(a.x, 0);
  EXPECT_LT(a.x + a.width, 800);
  EXPECT_LT(a.y + a.height, 500);
  auto bottom_left = axes.to_pixel(-0.4, -0.4);
  EXPECT_NEAR(bottom_left.x, a.x, 1e-9);
  EXPECT_NEAR(bottom_left.y, a.y + a.height - 1, 1e-9);
  auto top_right = axes.to_pixel(10.4, 10.4);
  EXPECT_NEAR(top_right.x, a.x + a.width - 1, 1e-9);
  EXPECT_NEAR(top_right.y, a.y, 1e-9);
  auto middle = axes.to_pixel(5, 5);
  EXPECT_NEAR(middle.x, a.x + (a.width - 1) / 2.0, 1e-9);
  EXPECT_NEAR(middle.y, a.y + (a.height - 1) / 2.0, 1e-9);
  // ~740 px wide: 6 tick targets, 10.8 / 6 = 1.8 rounds to a step of 2.
  EXPECT_EQ(axes.x_ticks, (std::vector<double>{0, 2, 4, 6, 8, 10}));
}

TEST(LinePlot, IncreasingLineColoursLowerLeftAndUpperRightOnly) {
  auto plot = one_series({0, 10}, {0, 10});
  const auto axes = layout_axes(plot, 800, 500);
  const auto img = render_line_plot(plot);
  ASSERT_EQ(img.size(), cv::Size(800, 500));
  const auto colour = series_colour(0);
  const auto& a = axes.area;
  EXPECT_GT(count_colour(img, colour, corner(a, false, false)), 100);  // lower left
  EXPECT_GT(count_colour(img, colour, corner(a, true, true)), 100);    // upper right
  EXPECT_EQ(count_colour(img, colour, corner(a, false, true)), 0);     // upper left
  EXPECT_EQ(count_colour(img, colour, corner(a, true, false)), 0);     // lower right
  EXPECT_GT(count_colour(img, colour, around(axes.to_pixel(5, 5))), 5);
  EXPECT_EQ(count_colour(img, colour, around(axes.to_pixel(2, 8))), 0);
}

TEST(LinePlot, LegendOnlyForLabelledSeries) {
  // A falling line leaves the upper-right corner empty, except for the legend.
  auto unlabelled = one_series({0, 10}, {10, 0});
  auto labelled = one_series({0, 10}, {10, 0}, "train loss");
  const auto a = layout_axes(labelled, 800, 500).area;
  const auto colour = series_colour(0);
  EXPECT_EQ(count_colour(render_line_plot(unlabelled), colour, corner(a, true, true)), 0);
  EXPECT_GT(count_colour(render_line_plot(labelled), colour, corner(a, true, true)), 10);
}

TEST(LinePlot, SeriesGetDistinctColours) {
  for (size_t i = 0; i < 10; ++i) {
    for (size_t j = i + 1; j < 10; ++j)
      EXPECT_NE(series_colour(i), series_colour(j)) << i << " " << j;
  }
  EXPECT_EQ(series_colour(10), series_colour(0));
  LinePlot plot = one_series({0, 10}, {0, 10});
  plot.series.push_back({"", {0, 10}, {10, 0}});
  const auto img = render_line_plot(plot);
  EXPECT_GT(count_colour(img, series_colour(0)), 100);
  EXPECT_GT(count_colour(img, series_colour(1)), 100);
  plot.series[1].colour = cv::Scalar(0, 0, 255);
  const auto red = render_line_plot(plot);
  EXPECT_EQ(count_colour(red, series_colour(1)), 0);
  EXPECT_GT(count_colour(red, cv::Scalar(0, 0, 255)), 100);
}

TEST(LinePlot, NonFinitePointsAreSkippedAndBreakTheLine) {
  auto plot = one_series({0, 1, 2, 3, 4}, {1, kNaN, kInf, 3, -kInf});
  const auto axes = layout_axes(plot, 800, 500);
  // Only (0, 1) and (3, 3) count: span 3 and 2, 4% margins.
  EXPECT_DOUBLE_EQ(axes.x_min, -0.12);
  EXPECT_DOUBLE_EQ(axes.x_max, 3.12);
  EXPECT_DOUBLE_EQ(axes.y_min, 0.92);
  EXPECT_DOUBLE_EQ(axes.y_max, 3.08);
  cv::Mat img;
  ASSERT_NO_THROW(img = render_line_plot(plot));
  const auto colour = series_colour(0);
  // Each isolated point gets a dot; nothing joins them across the NaN.
  EXPECT_GT(count_colour(img, colour, around(axes.to_pixel(0, 1))), 5);
  EXPECT_GT(count_colour(img, colour, around(axes.to_pixel(3, 3))), 5);
  EXPECT_EQ(count_colour(img, colour, around(axes.to_pixel(1.5, 2))), 0);
  // NaN x counts as non-finite too; all points non-finite is an empty plot.
  auto nothing = one_series({kNaN, 1}, {1, kNaN});
  ASSERT_NO_THROW(img = render_line_plot(nothing));
  EXPECT_EQ(count_colour(img, colour), 0);
}

TEST(LinePlot, LogYUsesPowersOfTenAndFallsBackForNonPositiveValues) {
  auto plot = one_series({0, 1, 2}, {0.03, kNaN, 20});
  plot.log_y = true;
  auto axes = layout_axes(plot, 800, 500);
  ASSERT_TRUE(axes.log_y);
  EXPECT_EQ(axes.y_ticks, (std::vector<double>{0.1, 1, 10}));
  // The geometric mean sits halfway up.
  EXPECT_NEAR(axes.to_pixel(1, std::sqrt(0.03 * 20)).y, axes.area.y + (axes.area.height - 1) / 2.0,
              1e-6);
  // The NaN leaves two dots, at the log positions of 0.03 and 20.
  const auto img = render_line_plot(plot);
  EXPECT_GT(count_colour(img, series_colour(0), around(axes.to_pixel(0, 0.03))), 5);
  EXPECT_GT(count_colour(img, series_colour(0), around(axes.to_pixel(2, 20))), 5);
  EXPECT_EQ(count_colour(img, series_colour(0), around(axes.to_pixel(1, std::sqrt(0.03 * 20)))), 0);

  auto with_zero = one_series({0, 1, 2}, {0.03, 0, 20});
  with_zero.log_y = true;
  axes = layout_axes(with_zero, 800, 500);
  EXPECT_FALSE(axes.log_y);
  EXPECT_DOUBLE_EQ(axes.y_min, -0.8);  // linear: 0 - 4% of 20
  EXPECT_NO_THROW(render_line_plot(with_zero));
}

TEST(LinePlot, SinglePointAndEmptySeries) {
  auto single = one_series({2}, {5});
  auto axes = layout_axes(single, 800, 500);
  // Widened by 10% of the value on each side, so the point is mid-plot.
  EXPECT_DOUBLE_EQ(axes.x_min, 1.8);
  EXPECT_DOUBLE_EQ(axes.x_max, 2.2);
  EXPECT_DOUBLE_EQ(axes.y_min, 4.5);
  EXPECT_DOUBLE_EQ(axes.y_max, 5.5);
  auto img = render_line_plot(single);
  EXPECT_GT(count_colour(img, series_colour(0), around(axes.to_pixel(2, 5))), 5);

  auto zero = one_series({0}, {0});
  axes = layout_axes(zero, 800, 500);
  EXPECT_DOUBLE_EQ(axes.x_min, -1);
  EXPECT_DOUBLE_EQ(axes.x_max, 1);

  for (const auto& empty : {LinePlot{}, one_series({}, {}, "nothing")}) {
    axes = layout_axes(empty, 800, 500);
    EXPECT_DOUBLE_EQ(axes.x_min, 0);
    EXPECT_DOUBLE_EQ(axes.x_max, 1);
    ASSERT_NO_THROW(img = render_line_plot(empty));
    // The frame is drawn, but no series pixels in the plot area (the legend sits top right).
    EXPECT_LT(cv::mean(img)[0], 255);
    EXPECT_EQ(count_colour(img, series_colour(0), corner(axes.area, false, false)), 0);
  }
}

TEST(LinePlot, BadInputIsAnErrorNotACrash) {
  auto bad = one_series({0, 1, 2}, {0, 1}, "loss");
  try {
    render_line_plot(bad);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("'loss': 3 x values but 2 y values"), std::string::npos)
        << e.what();
  }
  EXPECT_THROW(render_line_plot(one_series({0}, {0}), 100, 100), std::invalid_argument);
  // Huge but finite values stay drawable.
  EXPECT_NO_THROW(render_line_plot(one_series({-1e308, 1e308}, {1.7e308, -1.7e308})));
}

TEST(LinePlot, SavedPngIsTheRenderedImage) {
  auto dir = testing::make_temp_dir("line_plot");
  auto plot = one_series({0, 1, 2, 3}, {3, 1, 2, 0.5}, "loss");
  plot.title = "a title";
  plot.x_label = "step";
  plot.y_label = "loss";
  save_line_plot(plot, dir / "a.png", 640, 400);
  auto back = cv::imread((dir / "a.png").string());
  ASSERT_FALSE(back.empty());
  EXPECT_EQ(back.size(), cv::Size(640, 400));
  EXPECT_EQ(cv::norm(back, render_line_plot(plot, 640, 400), cv::NORM_INF), 0);
  // Only the PNG: the temporary file was renamed.
  int files = 0;
  for ([[maybe_unused]] const auto& f : std::filesystem::directory_iterator(dir)) ++files;
  EXPECT_EQ(files, 1);
  try {
    save_line_plot(plot, dir / "missing" / "b.png");
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("missing/b.png: cannot"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("is the folder there"), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(dir);
}

TEST(LinePlot, GridTilesPanelsRowByRow) {
  auto panel = [](int w, int h, cv::Scalar c) { return cv::Mat(h, w, CV_8UC3, c); };
  const cv::Scalar blue(255, 0, 0), green(0, 255, 0), red(0, 0, 255);
  auto grid = render_grid({panel(100, 50, blue), panel(80, 40, green), panel(100, 50, red)}, 2);
  ASSERT_EQ(grid.size(), cv::Size(200, 100));  // 2 columns x 2 rows of 100x50 cells
  EXPECT_EQ(grid.at<cv::Vec3b>(10, 10), cv::Vec3b(255, 0, 0));
  EXPECT_EQ(grid.at<cv::Vec3b>(10, 110), cv::Vec3b(0, 255, 0));
  EXPECT_EQ(grid.at<cv::Vec3b>(45, 190), cv::Vec3b(255, 255, 255));  // padding of the 80x40 panel
  EXPECT_EQ(grid.at<cv::Vec3b>(60, 10), cv::Vec3b(0, 0, 255));
  EXPECT_EQ(grid.at<cv::Vec3b>(60, 110), cv::Vec3b(255, 255, 255));  // no fourth panel
  EXPECT_EQ(render_grid({panel(10, 10, red)}, 3).size(), cv::Size(10, 10));
  EXPECT_THROW(render_grid({}, 2), std::invalid_argument);
  EXPECT_THROW(render_grid({panel(10, 10, red)}, 0), std::invalid_argument);
}

}  // namespace
}  // namespace crossgait::util
