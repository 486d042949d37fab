#include "crossgait/data/image_preprocess.h"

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

torch::Tensor to_encoder_input(const cv::Mat& rgb_square, int image_size) {
  TORCH_CHECK(rgb_square.type() == CV_8UC3 && rgb_square.rows == rgb_square.cols,
              "to_encoder_input expects a square 8-bit RGB image");
  cv::Mat sized;
  if (rgb_square.rows != image_size) {
    cv::resize(rgb_square, sized, cv::Size(image_size, image_size), 0, 0, cv::INTER_AREA);
  } else {
    sized = rgb_square.isContinuous() ? rgb_square : rgb_square.clone();
  }
  if (!sized.isContinuous()) sized = sized.clone();
  auto hwc = torch::from_blob(sized.data, {image_size, image_size, 3}, torch::kUInt8);
  auto chw = hwc.permute({2, 0, 1}).to(torch::kFloat) / 255.0;
  const auto mean = torch::tensor({0.485f, 0.456f, 0.406f}).view({3, 1, 1});
  const auto std = torch::tensor({0.229f, 0.224f, 0.225f}).view({3, 1, 1});
  return ((chw - mean) / std).contiguous();
}

torch::Tensor preprocess_camera_frame(const cv::Mat& rgb, const VisionConfig& config,
                                      const std::string& source) {
  return to_encoder_input(bottom_centre_crop(rgb, config.crop, source), config.image_size);
}

}  // namespace crossgait::data
