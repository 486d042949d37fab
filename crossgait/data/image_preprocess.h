// Camera image to vision-encoder input (SPEC section 2): RGB, bottom-centre square crop,
// resized to the encoder size if the crop is larger, ImageNet mean/std.
#pragma once

#include <opencv2/core.hpp>
#include <torch/torch.h>

#include <filesystem>
#include <stdexcept>

#include "crossgait/config/config.h"

namespace crossgait::data {

class ImageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Reads an image file as 8-bit RGB (grey images are expanded); ImageError naming the file if it
// cannot be decoded.
cv::Mat load_rgb_image(const std::filesystem::path& file);

// The bottom-centre crop x crop square; ImageError if the image is smaller than that.
cv::Mat bottom_centre_crop(const cv::Mat& rgb, int crop, const std::string& source);

// An RGB uint8 square -> float [3, image_size, image_size], ImageNet-normalised.
torch::Tensor to_encoder_input(const cv::Mat& rgb_square, int image_size);

// All three steps for one camera frame.
torch::Tensor preprocess_camera_frame(const cv::Mat& rgb, const VisionConfig& config,
                                      const std::string& source);

}  // namespace crossgait::data
