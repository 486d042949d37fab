#include "crossgait/data/image_preprocess.h"

#include <opencv2/imgproc.hpp>

namespace crossgait::data {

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
