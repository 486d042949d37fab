#include "crossgait/data/image_preprocess.h"

#include <opencv2/imgproc.hpp>

namespace crossgait::data {

cv::Mat to_encoder_size(const cv::Mat& rgb_square, int image_size) {
  TORCH_CHECK(rgb_square.type() == CV_8UC3 && rgb_square.rows == rgb_square.cols,
              "the encoder's input must be a square 8-bit RGB image");
  if (rgb_square.rows == image_size) return rgb_square;
  cv::Mat sized;
  cv::resize(rgb_square, sized, cv::Size(image_size, image_size), 0, 0, cv::INTER_AREA);
  return sized;
}

torch::Tensor to_encoder_input(const cv::Mat& rgb_square, int image_size) {
  cv::Mat sized = to_encoder_size(rgb_square, image_size);
  if (!sized.isContinuous()) sized = sized.clone();
  auto hwc = torch::from_blob(sized.data, {image_size, image_size, 3}, torch::kUInt8);
  auto chw = hwc.permute({2, 0, 1}).to(torch::kFloat) / 255.0;
  const auto mean = torch::from_blob(const_cast<float*>(kImageNetMean), {3, 1, 1});
  const auto std = torch::from_blob(const_cast<float*>(kImageNetStd), {3, 1, 1});
  return ((chw - mean) / std).contiguous();
}

torch::Tensor preprocess_camera_frame(const cv::Mat& rgb, const VisionConfig& config,
                                      const std::string& source) {
  return to_encoder_input(bottom_centre_crop(rgb, config.crop, source), config.image_size);
}

}  // namespace crossgait::data
