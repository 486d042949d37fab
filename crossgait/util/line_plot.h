// Line charts drawn with OpenCV (training curves and the like): nice round ticks, a legend,
// optional log-y, non-finite points skipped. No plotting library needed.
#pragma once

#include <filesystem>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

namespace crossgait::util {

struct Series {
  std::string label;         // shown in the legend; an empty label has no legend entry
  std::vector<double> x, y;  // same length; NaN/Inf points are skipped and break the line
  bool markers = false;      // a filled circle at every point
  bool line = true;          // join consecutive finite points (an isolated point gets a dot)
  int thickness = 1;
  // BGR; default: series_colour(index of the series in LinePlot::series).
  std::optional<cv::Scalar> colour = std::nullopt;
};

struct LinePlot {
  std::string title, x_label, y_label;
  bool log_y = false;  // falls back to linear when a finite y <= 0 exists
  std::vector<Series> series = {};
};

// The i-th colour of the default palette (matplotlib's tab10, BGR), cycling after 10.
cv::Scalar series_colour(size_t index);

// Where a plot's data lands: the pixel rectangle of the plot area and the data range it shows.
struct PlotAxes {
  cv::Rect area = {};                              // plot area in image pixels (y grows downwards)
  double x_min = 0, x_max = 1;                     // data units at area's left and right edge
  double y_min = 0, y_max = 1;                     // data units at area's bottom and top edge
  bool log_y = false;                              // the scale actually used (see LinePlot::log_y)
  std::vector<double> x_ticks = {}, y_ticks = {};  // data units, increasing, inside the ranges
  cv::Point2d to_pixel(double x, double y) const;
};

// The axes render_line_plot draws for `plot` on a width x height image: the range of the finite
// points plus a 4% margin (a single value is widened so it sits mid-axis).
PlotAxes layout_axes(const LinePlot& plot, int width, int height);

// About `target` round ticks (1, 2 or 5 times a power of ten apart) covering [lo, hi]: the
// multiples of the step inside the interval. [0, 0.93] -> 0, 0.2, 0.4, 0.6, 0.8.
std::vector<double> nice_ticks(double lo, double hi, int target = 5);

// Ticks for a log axis over [lo, hi] (both > 0): powers of ten when at least three fall inside
// (thinned to at most ~8), else 1-2-5 multiples when two of them do, else nice_ticks.
std::vector<double> log_ticks(double lo, double hi);

// A tick label: as many decimals as `step` needs ("0.6" for step 0.2), exponent notation for
// very large or small magnitudes; step <= 0 formats the value on its own (%g), as log ticks do.
std::string format_tick(double value, double step);

// The chart on a white width x height BGR image (width >= 200, height >= 150).
cv::Mat render_line_plot(const LinePlot& plot, int width = 800, int height = 500);

// render_line_plot written to `png` atomically (temporary file, then rename).
void save_line_plot(const LinePlot& plot, const std::filesystem::path& png, int width = 800,
                    int height = 500);

// Tiles BGR panels row by row, `columns` per row, each in a cell the size of the largest panel
// (white padding). Throws std::invalid_argument for no panels or columns < 1.
cv::Mat render_grid(const std::vector<cv::Mat>& panels, int columns);

// Encodes `image` as PNG and writes it atomically; std::runtime_error naming the file on failure.
void write_png_atomic(const cv::Mat& image, const std::filesystem::path& png);

}  // namespace crossgait::util
