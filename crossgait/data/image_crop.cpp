#include "crossgait/data/image_crop.h"

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace crossgait::data {

cv::Mat load_rgb_image(const std::filesystem::path& file) {
  if (!std::filesystem::exists(file)) throw ImageError(file.string() + ": no such image file");
  cv::Mat bgr = cv::imread(file.string(), cv::IMREAD_COLOR);  // grey expands to 3 channels
  if (bgr.empty()) {
    throw ImageError(file.string() +
                     ": cannot decode image (corrupt or unsupported format; PNG and JPEG work)");
  }
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  return rgb;
}

cv::Mat bottom_centre_crop(const cv::Mat& rgb, int crop, const std::string& source) {
  if (rgb.rows < crop || rgb.cols < crop) {
    throw ImageError(source + ": image is " + std::to_string(rgb.cols) + "x" +
                     std::to_string(rgb.rows) + " px, smaller than the " + std::to_string(crop) +
                     " px crop (set vision.crop to at most the image's shorter side)");
  }
  const int x = (rgb.cols - crop) / 2;
  const int y = rgb.rows - crop;
  return rgb(cv::Rect(x, y, crop, crop));
}

}  // namespace crossgait::data
