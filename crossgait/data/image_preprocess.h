// Camera image to vision-encoder input (SPEC section 2): RGB, bottom-centre square crop,
// resized to the encoder size if the crop is larger, ImageNet mean/std.
#pragma once

#include <opencv2/core.hpp>
#include <torch/torch.h>

#include "crossgait/config/config.h"
#include "crossgait/data/image_crop.h"

namespace crossgait::data {

// An RGB uint8 square -> float [3, image_size, image_size], ImageNet-normalised.
torch::Tensor to_encoder_input(const cv::Mat& rgb_square, int image_size);

// All three steps for one camera frame.
torch::Tensor preprocess_camera_frame(const cv::Mat& rgb, const VisionConfig& config,
                                      const std::string& source);

}  // namespace crossgait::data
