#include "crossgait/models/mlp_fusion.h"

namespace crossgait::models {

MlpFusionImpl::MlpFusionImpl(int dim, int image_dim, const FusionConfig& config, FusionInputs inputs)
    : dim_(dim), inputs_(inputs) {
  const int in = inputs == FusionInputs::kBoth ? dim + image_dim
                 : inputs == FusionInputs::kTimeSeriesOnly ? dim
                                                           : image_dim;
  fc1_ = register_module("fc1", torch::nn::Linear(in, config.mlp_hidden));
  fc2_ = register_module("fc2", torch::nn::Linear(config.mlp_hidden, dim));
  dropout_ = register_module("dropout", torch::nn::Dropout(config.dropout));
}

torch::Tensor MlpFusionImpl::forward(const torch::Tensor& z_ts, const torch::Tensor& z_img) {
  const auto joint = inputs_ == FusionInputs::kBoth ? torch::cat({z_ts, z_img.mean(1)}, 1)
                     : inputs_ == FusionInputs::kTimeSeriesOnly ? z_ts
                                                                : z_img.mean(1);
  return fc2_(dropout_(torch::relu(fc1_(joint))));
}

}  // namespace crossgait::models
