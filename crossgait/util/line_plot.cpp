#include "crossgait/util/line_plot.h"

#include "crossgait/util/atomic_file.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

namespace crossgait::util {

namespace {

const auto kFont = cv::FONT_HERSHEY_SIMPLEX;
constexpr double kTickFontScale = 0.42;
constexpr double kLabelFontScale = 0.5;
constexpr double kTitleFontScale = 0.6;
const cv::Scalar kBlack(0, 0, 0);
const cv::Scalar kFrame(60, 60, 60);
const cv::Scalar kGrid(228, 228, 228);
const cv::Scalar kWhite(255, 255, 255);
// Data beyond this is clamped so spans and paddings stay finite.
constexpr double kHuge = 1e300;

// 10^e exactly for the exponents ticks use (powers of ten up to 1e22 are exact doubles).
double pow10(int e) {
  double p = 1;
  for (int i = 0; i < std::abs(e); ++i) p *= 10;
  return e < 0 ? 1 / p : p;
}

// n * 10^e as the double nearest the decimal value: 3 * 0.2 would give 0.6000000000000001.
double decimal(long long n, int e) {
  return e < 0 ? static_cast<double>(n) / pow10(-e) : static_cast<double>(n) * pow10(e);
}

cv::Size text_size(const std::string& text, double scale) {
  int baseline = 0;
  return cv::getTextSize(text, kFont, scale, 1, &baseline);
}

void put_text(cv::Mat& img, const std::string& text, cv::Point at, double scale,
              const cv::Scalar& colour = kBlack) {
  cv::putText(img, text, at, kFont, scale, colour, 1, cv::LINE_AA);
}

bool finite_point(double x, double y) { return std::isfinite(x) && std::isfinite(y); }

void check_series(const Series& s) {
  if (s.x.size() != s.y.size()) {
    throw std::invalid_argument("line plot series '" + s.label +
                                "': " + std::to_string(s.x.size()) + " x values but " +
                                std::to_string(s.y.size()) + " y values");
  }
}

// [lo, hi] of the finite values (in plotted units) with a 4% margin; a single value is widened
// by `single` on each side so it sits mid-axis; no values gives [0, 1].
std::pair<double, double> padded_range(const std::vector<double>& v, double single) {
  if (v.empty()) return {0.0, 1.0};
  auto [lo_it, hi_it] = std::minmax_element(v.begin(), v.end());
  const double lo = std::clamp(*lo_it, -kHuge, kHuge), hi = std::clamp(*hi_it, -kHuge, kHuge);
  if (hi - lo <= 0) return {lo - single, hi + single};
  const double pad = 0.04 * (hi - lo);
  return {lo - pad, hi + pad};
}

// Pixel coordinates fixed-point with this many fractional bits (smooth anti-aliased lines).
constexpr int kShift = 3;

cv::Point fixed_point(const cv::Point2d& p) {
  // Clamping keeps far-off points (and the int conversion) defined.
  auto fix = [](double v) {
    return static_cast<int>(std::lround(std::clamp(v, -1e5, 1e5) * (1 << kShift)));
  };
  return {fix(p.x), fix(p.y)};
}

int tick_target(int pixels, int per_tick) { return std::max(2, pixels / per_tick); }

}  // namespace

cv::Scalar series_colour(size_t index) {
  static const cv::Scalar palette[] = {
      {180, 119, 31}, {14, 127, 255},  {44, 160, 44},   {40, 39, 214},  {189, 103, 148},
      {75, 86, 140},  {194, 119, 227}, {127, 127, 127}, {34, 189, 188}, {207, 190, 23}};
  return palette[index % std::size(palette)];
}

cv::Point2d PlotAxes::to_pixel(double x, double y) const {
  const double ty = log_y ? std::log10(y) : y;
  const double t_min = log_y ? std::log10(y_min) : y_min;
  const double t_max = log_y ? std::log10(y_max) : y_max;
  const double u = (x - x_min) / (x_max - x_min), v = (ty - t_min) / (t_max - t_min);
  return {area.x + u * (area.width - 1), area.y + (1 - v) * (area.height - 1)};
}

std::vector<double> nice_ticks(double lo, double hi, int target) {
  if (!std::isfinite(lo) || !std::isfinite(hi)) return {};
  if (lo > hi) std::swap(lo, hi);
  if (lo == hi) return {lo};
  const double raw = (hi / std::max(target, 1)) - (lo / std::max(target, 1));  // no overflow
  int e = static_cast<int>(std::floor(std::log10(raw)));
  const double f = raw / std::pow(10.0, e);
  long long m = f < 1.5 ? 1 : f < 3.5 ? 2 : f < 7.5 ? 5 : 10;
  if (m == 10) m = 1, ++e;
  const double step = decimal(m, e);
  // A hair of slack so an end that is a multiple up to rounding (0.8 of 0.8) is kept.
  const double k0 = std::ceil(lo / step - 1e-9), k1 = std::floor(hi / step + 1e-9);
  if (k1 - k0 > 1000) return {};  // cannot happen for sane targets; keeps the loop bounded
  std::vector<double> ticks;
  for (double k = k0; k <= k1; ++k) ticks.push_back(decimal(static_cast<long long>(k) * m, e));
  return ticks;
}

std::vector<double> log_ticks(double lo, double hi) {
  if (!(lo > 0) || !(hi > 0) || !std::isfinite(lo) || !std::isfinite(hi)) return {};
  if (lo > hi) std::swap(lo, hi);
  const int a = static_cast<int>(std::ceil(std::log10(lo) - 1e-9));
  const int b = static_cast<int>(std::floor(std::log10(hi) + 1e-9));
  std::vector<double> ticks;
  if (b - a + 1 >= 3) {
    const int stride = (b - a + 1 + 7) / 8;  // at most ~8 labelled decades
    int first = a;
    while (((first % stride) + stride) % stride != 0) ++first;  // multiples of the stride
    for (int k = first; k <= b; k += stride) ticks.push_back(pow10(k));
    return ticks;
  }
  const int d0 = static_cast<int>(std::floor(std::log10(lo))) - 1;
  const int d1 = static_cast<int>(std::floor(std::log10(hi))) + 1;
  for (int d = d0; d <= d1; ++d) {
    for (long long m : {1, 2, 5}) {
      const double v = decimal(m, d);
      if (v >= lo && v <= hi) ticks.push_back(v);
    }
  }
  if (ticks.size() >= 2) return ticks;
  return nice_ticks(lo, hi);
}

std::string format_tick(double value, double step) {
  char buf[64];
  if (step <= 0 || !std::isfinite(step)) {
    std::snprintf(buf, sizeof buf, "%g", value);
    return buf;
  }
  if (std::abs(value) < step * 1e-6) return "0";  // also avoids "-0"
  const int e = static_cast<int>(std::floor(std::log10(step) + 1e-9));
  const double mag = std::abs(value);
  if (mag >= 1e6 || mag < 1e-4) {
    const int digits = std::clamp(static_cast<int>(std::floor(std::log10(mag))) - e + 1, 1, 15);
    std::snprintf(buf, sizeof buf, "%.*e", digits - 1, value);
  } else {
    std::snprintf(buf, sizeof buf, "%.*f", std::max(0, -e), value);
  }
  return buf;
}

PlotAxes layout_axes(const LinePlot& plot, int width, int height) {
  if (width < 200 || height < 150) {
    throw std::invalid_argument("line plot: " + std::to_string(width) + "x" +
                                std::to_string(height) + " is too small (at least 200x150)");
  }
  std::vector<double> xs, ys;
  bool all_positive = true;
  for (const auto& s : plot.series) {
    check_series(s);
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!finite_point(s.x[i], s.y[i])) continue;
      xs.push_back(s.x[i]);
      ys.push_back(s.y[i]);
      all_positive = all_positive && s.y[i] > 0;
    }
  }
  PlotAxes axes;
  axes.log_y = plot.log_y && all_positive && !ys.empty();
  if (axes.log_y) {
    for (double& y : ys) y = std::log10(y);
  }
  auto widen = [](const std::vector<double>& v) {
    return v.empty() || v.front() == 0 ? 1.0 : 0.1 * std::abs(v.front());
  };
  std::tie(axes.x_min, axes.x_max) = padded_range(xs, widen(xs));
  double y_lo, y_hi;
  std::tie(y_lo, y_hi) = padded_range(ys, axes.log_y ? 0.5 : widen(ys));  // half a decade on log
  axes.y_min = axes.log_y ? std::pow(10.0, y_lo) : y_lo;
  axes.y_max = axes.log_y ? std::pow(10.0, y_hi) : y_hi;

  const int top = plot.title.empty() ? 14 : 38;
  const int bottom = 26 + (plot.x_label.empty() ? 4 : 24);
  const int area_height = height - top - bottom;
  axes.y_ticks = axes.log_y ? log_ticks(axes.y_min, axes.y_max)
                            : nice_ticks(axes.y_min, axes.y_max, tick_target(area_height, 60));
  const double y_step =
      axes.log_y || axes.y_ticks.size() < 2 ? 0 : axes.y_ticks[1] - axes.y_ticks[0];
  int label_width = 0;
  for (double t : axes.y_ticks) {
    label_width = std::max(label_width, text_size(format_tick(t, y_step), kTickFontScale).width);
  }
  const int left = 10 + (plot.y_label.empty() ? 0 : 22) + label_width + 8;
  const int right = 24;
  axes.area = cv::Rect(left, top, std::max(1, width - left - right), std::max(1, area_height));
  axes.x_ticks = nice_ticks(axes.x_min, axes.x_max, tick_target(axes.area.width, 110));
  return axes;
}

cv::Mat render_line_plot(const LinePlot& plot, int width, int height) {
  const PlotAxes axes = layout_axes(plot, width, height);
  const cv::Rect& a = axes.area;
  cv::Mat img(height, width, CV_8UC3, kWhite);

  // Grid and tick labels.
  const double x_step = axes.x_ticks.size() < 2 ? 0 : axes.x_ticks[1] - axes.x_ticks[0];
  const double y_step =
      axes.log_y || axes.y_ticks.size() < 2 ? 0 : axes.y_ticks[1] - axes.y_ticks[0];
  for (double t : axes.x_ticks) {
    const int px = static_cast<int>(std::lround(axes.to_pixel(t, axes.y_min).x));
    cv::line(img, {px, a.y}, {px, a.y + a.height - 1}, kGrid, 1);
    cv::line(img, {px, a.y + a.height}, {px, a.y + a.height + 4}, kFrame, 1);
    const auto label = format_tick(t, x_step);
    const auto size = text_size(label, kTickFontScale);
    const int x = std::clamp(px - size.width / 2, 0, width - size.width);
    put_text(img, label, {x, a.y + a.height + 8 + size.height}, kTickFontScale);
  }
  for (double t : axes.y_ticks) {
    const int py = static_cast<int>(std::lround(axes.to_pixel(axes.x_min, t).y));
    cv::line(img, {a.x, py}, {a.x + a.width - 1, py}, kGrid, 1);
    cv::line(img, {a.x - 5, py}, {a.x - 1, py}, kFrame, 1);
    const auto label = format_tick(t, y_step);
    const auto size = text_size(label, kTickFontScale);
    put_text(img, label, {a.x - 8 - size.width, py + size.height / 2}, kTickFontScale);
  }
  cv::rectangle(img, a, kFrame, 1);

  // Series: runs of finite points are polylines; a NaN/Inf point ends a run.
  bool any_point = false;
  for (size_t si = 0; si < plot.series.size(); ++si) {
    const Series& s = plot.series[si];
    const cv::Scalar colour = s.colour.value_or(series_colour(si));
    const int thickness = std::max(1, s.thickness);
    std::vector<cv::Point> run;
    auto flush = [&] {
      if (s.line && run.size() >= 2) {
        cv::polylines(img, run, false, colour, thickness, cv::LINE_AA, kShift);
      } else if (run.size() == 1 && !s.markers) {
        cv::circle(img, run[0], (thickness + 1) << kShift, colour, cv::FILLED, cv::LINE_AA, kShift);
      }
      run.clear();
    };
    for (size_t i = 0; i < s.x.size(); ++i) {
      if (!finite_point(s.x[i], s.y[i])) {
        flush();
        continue;
      }
      any_point = true;
      run.push_back(fixed_point(axes.to_pixel(s.x[i], s.y[i])));
      if (s.markers) {
        cv::circle(img, run.back(), (thickness + 3) << kShift, colour, cv::FILLED, cv::LINE_AA,
                   kShift);
      }
    }
    flush();
  }
  if (!any_point) {
    const auto size = text_size("no data", kLabelFontScale);
    put_text(img, "no data", {a.x + (a.width - size.width) / 2, a.y + a.height / 2},
             kLabelFontScale, cv::Scalar(130, 130, 130));
  }

  // Legend, top right inside the area (where falling loss curves leave room).
  std::vector<size_t> entries;
  int text_width = 0;
  for (size_t si = 0; si < plot.series.size(); ++si) {
    if (plot.series[si].label.empty()) continue;
    entries.push_back(si);
    text_width = std::max(text_width, text_size(plot.series[si].label, kTickFontScale).width);
  }
  if (!entries.empty()) {
    const int row = 18, swatch = 24;
    const cv::Rect box(a.x + a.width - (text_width + swatch + 22) - 8, a.y + 8,
                       text_width + swatch + 22, static_cast<int>(entries.size()) * row + 8);
    cv::rectangle(img, box, kWhite, cv::FILLED);
    cv::rectangle(img, box, cv::Scalar(180, 180, 180), 1);
    for (size_t k = 0; k < entries.size(); ++k) {
      const Series& s = plot.series[entries[k]];
      const cv::Scalar colour = s.colour.value_or(series_colour(entries[k]));
      const int cy = box.y + 4 + static_cast<int>(k) * row + row / 2;
      const cv::Point p0(box.x + 8, cy), p1(box.x + 8 + swatch, cy);
      if (s.line || !s.markers)
        cv::line(img, p0, p1, colour, std::max(2, s.thickness), cv::LINE_AA);
      if (s.markers)
        cv::circle(img, (p0 + p1) / 2, std::max(1, s.thickness) + 3, colour, cv::FILLED,
                   cv::LINE_AA);
      put_text(img, s.label, {p1.x + 8, cy + 5}, kTickFontScale);
    }
  }

  // Title and axis labels.
  if (!plot.title.empty()) {
    const auto size = text_size(plot.title, kTitleFontScale);
    put_text(img, plot.title, {std::max(0, a.x + (a.width - size.width) / 2), 24}, kTitleFontScale);
  }
  if (!plot.x_label.empty()) {
    const auto size = text_size(plot.x_label, kLabelFontScale);
    put_text(img, plot.x_label, {std::max(0, a.x + (a.width - size.width) / 2), height - 10},
             kLabelFontScale);
  }
  std::string y_label = plot.y_label;
  if (plot.log_y && !axes.log_y && any_point) y_label += " (linear: values <= 0)";
  if (!y_label.empty()) {
    // Drawn horizontally on a strip, then turned to read bottom-to-top (as in gait_cost.cpp).
    cv::Mat strip(22, a.height, CV_8UC3, kWhite);
    const auto size = text_size(y_label, kLabelFontScale);
    put_text(strip, y_label, {std::max(0, (a.height - size.width) / 2), 16}, kLabelFontScale);
    cv::rotate(strip, strip, cv::ROTATE_90_COUNTERCLOCKWISE);
    strip.copyTo(img(cv::Rect(4, a.y, strip.cols, strip.rows)));
  }
  return img;
}

void save_line_plot(const LinePlot& plot, const std::filesystem::path& png, int width, int height) {
  write_png_atomic(render_line_plot(plot, width, height), png);
}

cv::Mat render_grid(const std::vector<cv::Mat>& panels, int columns) {
  if (panels.empty()) throw std::invalid_argument("render_grid: no panels");
  if (columns < 1) throw std::invalid_argument("render_grid: columns must be >= 1");
  int cell_w = 0, cell_h = 0;
  for (const auto& p : panels) {
    if (!p.empty() && p.type() != CV_8UC3) {
      throw std::invalid_argument("render_grid: panels must be 8-bit BGR images");
    }
    cell_w = std::max(cell_w, p.cols);
    cell_h = std::max(cell_h, p.rows);
  }
  if (cell_w == 0 || cell_h == 0) throw std::invalid_argument("render_grid: all panels are empty");
  const int n = static_cast<int>(panels.size());
  const int cols = std::min(columns, n), rows = (n + cols - 1) / cols;
  cv::Mat grid(rows * cell_h, cols * cell_w, CV_8UC3, kWhite);
  for (int i = 0; i < n; ++i) {
    const cv::Mat& p = panels[static_cast<size_t>(i)];
    if (p.empty()) continue;
    p.copyTo(grid(cv::Rect((i % cols) * cell_w, (i / cols) * cell_h, p.cols, p.rows)));
  }
  return grid;
}

void write_png_atomic(const cv::Mat& image, const std::filesystem::path& png) {
  std::vector<uchar> bytes;
  if (image.empty() || !cv::imencode(".png", image, bytes)) {
    throw std::runtime_error(png.string() + ": cannot encode the image as PNG");
  }
  write_file_atomically(png, std::string_view(reinterpret_cast<const char*>(bytes.data()), bytes.size()));
}

}  // namespace crossgait::util
