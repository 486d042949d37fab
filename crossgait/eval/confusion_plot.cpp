#include "crossgait/eval/confusion_plot.h"

#include <algorithm>
#include <cstdio>
#include <opencv2/imgproc.hpp>
#include <stdexcept>

namespace crossgait::eval {

namespace {

const auto kFont = cv::FONT_HERSHEY_SIMPLEX;
const cv::Scalar kBlack(0, 0, 0), kWhite(255, 255, 255), kGrey(120, 120, 120);

cv::Size text_size(const std::string& text, double scale) {
  int baseline = 0;
  return cv::getTextSize(text, kFont, scale, 1, &baseline);
}

void centred_text(cv::Mat& img, const std::string& text, cv::Point centre, double scale, const cv::Scalar& colour) {
  const auto size = text_size(text, scale);
  cv::putText(img, text, {centre.x - size.width / 2, centre.y + size.height / 2}, kFont, scale, colour, 1,
              cv::LINE_AA);
}

}  // namespace

cv::Scalar confusion_colour(double fraction) {
  const double f = std::clamp(fraction, 0.0, 1.0);
  const cv::Scalar dark(107, 48, 8);  // matplotlib's Blues at 1 (#08306b), BGR
  return kWhite * (1 - f) + dark * f;
}

cv::Mat render_confusion_matrix(const std::vector<std::vector<int64_t>>& confusion,
                                const std::vector<std::string>& classes, const std::string& title) {
  const int k = static_cast<int>(classes.size());
  if (k == 0 || confusion.size() != classes.size()) {
    throw std::invalid_argument("render_confusion_matrix: the matrix must be classes x classes");
  }
  for (const auto& row : confusion) {
    if (row.size() != classes.size()) throw std::invalid_argument("render_confusion_matrix: not square");
  }
  const double label_scale = 0.5, count_scale = k > 8 ? 0.4 : 0.55;
  int label_w = 0, label_h = 0;
  for (const auto& c : classes) {
    const auto s = text_size(c, label_scale);
    label_w = std::max(label_w, s.width), label_h = std::max(label_h, s.height);
  }
  std::vector<std::string> lines;  // the title, one line per '\n'
  for (size_t at = 0;;) {
    const size_t end = title.find('\n', at);
    lines.push_back(title.substr(at, end == std::string::npos ? std::string::npos : end - at));
    if (end == std::string::npos) break;
    at = end + 1;
  }
  int title_w = 0;
  for (const auto& l : lines) title_w = std::max(title_w, text_size(l, 0.55).width);
  const int cell = std::clamp(560 / k, 40, 90);
  const int header = 22 * static_cast<int>(lines.size());
  int left = label_w + 50;
  const int top = header + 28 + label_w + 16;
  const int width = std::max(left + k * cell + 20, title_w + 20);
  left += (width - (left + k * cell + 20)) / 2;  // the matrix centred under a wider title
  const int height = top + k * cell + 20;
  cv::Mat img(height, width, CV_8UC3, kWhite);
  for (size_t i = 0; i < lines.size(); ++i) centred_text(img, lines[i], {width / 2, 18 + 22 * static_cast<int>(i)}, 0.55, kBlack);
  centred_text(img, "predicted", {left + k * cell / 2, header + 18}, 0.5, kGrey);
  // "true", written upwards beside the row labels.
  {
    const auto s = text_size("true", 0.5);
    cv::Mat word(s.height + 6, s.width + 4, CV_8UC3, kWhite);
    cv::putText(word, "true", {2, s.height + 2}, kFont, 0.5, kGrey, 1, cv::LINE_AA);
    cv::rotate(word, word, cv::ROTATE_90_COUNTERCLOCKWISE);
    const int y = std::clamp(top + k * cell / 2 - word.rows / 2, 0, height - word.rows);
    word.copyTo(img(cv::Rect(std::max(4, left - label_w - 40), y, word.cols, word.rows)));
  }
  for (int c = 0; c < k; ++c) {
    const auto& name = classes[static_cast<size_t>(c)];
    const auto s = text_size(name, label_scale);
    // Column labels rotated to read upwards, so long terrain names fit.
    cv::Mat word(label_h + 6, s.width + 4, CV_8UC3, kWhite);
    cv::putText(word, name, {2, label_h + 2}, kFont, label_scale, kBlack, 1, cv::LINE_AA);
    cv::rotate(word, word, cv::ROTATE_90_COUNTERCLOCKWISE);
    const int x = left + c * cell + cell / 2 - word.cols / 2;
    word.copyTo(img(cv::Rect(x, top - 8 - word.rows, word.cols, word.rows)));
    cv::putText(img, name, {left - 10 - s.width, top + c * cell + cell / 2 + s.height / 2}, kFont, label_scale,
                kBlack, 1, cv::LINE_AA);
  }
  for (int t = 0; t < k; ++t) {
    int64_t row_total = 0;
    for (int p = 0; p < k; ++p) row_total += confusion[static_cast<size_t>(t)][static_cast<size_t>(p)];
    for (int p = 0; p < k; ++p) {
      const int64_t n = confusion[static_cast<size_t>(t)][static_cast<size_t>(p)];
      const double f = row_total > 0 ? static_cast<double>(n) / static_cast<double>(row_total) : 0.0;
      const cv::Rect r(left + p * cell, top + t * cell, cell, cell);
      cv::rectangle(img, r, confusion_colour(f), cv::FILLED);
      cv::rectangle(img, r, cv::Scalar(200, 200, 200), 1);
      const cv::Scalar ink = f > 0.5 ? kWhite : kBlack;
      centred_text(img, std::to_string(n), {r.x + cell / 2, r.y + cell / 2 - (cell >= 50 ? 7 : 0)}, count_scale, ink);
      if (cell >= 50) {
        char share[16];
        std::snprintf(share, sizeof share, "%.0f%%", 100 * f);
        centred_text(img, share, {r.x + cell / 2, r.y + cell / 2 + 12}, 0.38, ink);
      }
    }
  }
  return img;
}

}  // namespace crossgait::eval
