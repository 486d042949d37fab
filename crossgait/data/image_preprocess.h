// Camera image to vision-encoder input (docs/design-decisions.md): RGB, bottom-centre square crop,
// resized to the encoder size if the crop is larger, ImageNet mean/std.
#pragma once

#include <opencv2/core.hpp>
#include <torch/torch.h>

#include "crossgait/config/config.h"
#include "crossgait/data/image_crop.h"

namespace crossgait::data {

// ImageNet's per-channel mean and standard deviation (R, G, B) of pixel / 255.
inline constexpr float kImageNetMean[3] = {0.485f, 0.456f, 0.406f};
inline constexpr float kImageNetStd[3] = {0.229f, 0.224f, 0.225f};

// An RGB uint8 square at the encoder's size: resized (INTER_AREA) when it is another size, else
// the same image (a view).
cv::Mat to_encoder_size(const cv::Mat& rgb_square, int image_size);

// An RGB uint8 square -> float [3, image_size, image_size], ImageNet-normalised.
torch::Tensor to_encoder_input(const cv::Mat& rgb_square, int image_size);

// All three steps for one camera frame.
torch::Tensor preprocess_camera_frame(const cv::Mat& rgb, const VisionConfig& config,
                                      const std::string& source);

}  // namespace crossgait::data
