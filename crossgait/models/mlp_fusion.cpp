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

namespace {
torch::nn::Sequential code_head(int in, int hidden) {
  return torch::nn::Sequential(torch::nn::Linear(in, hidden), torch::nn::ReLU(),
                               torch::nn::Linear(hidden, SterlingFusionImpl::kCodeDim));
}
}  // namespace

SterlingFusionImpl::SterlingFusionImpl(int dim, int image_dim, const FusionConfig& config) {
  visual_ = register_module("visual", code_head(image_dim, config.mlp_hidden));
  proprio_ = register_module("proprio", code_head(dim, config.mlp_hidden));
}

std::pair<torch::Tensor, torch::Tensor> SterlingFusionImpl::codes(const torch::Tensor& z_ts,
                                                                  const torch::Tensor& z_img) {
  return {visual_->forward(z_img.mean(1)), proprio_->forward(z_ts)};
}

torch::Tensor SterlingFusionImpl::forward(const torch::Tensor& z_ts, const torch::Tensor& z_img) {
  auto [v, p] = codes(z_ts, z_img);
  namespace F = torch::nn::functional;
  const auto unit = F::NormalizeFuncOptions().dim(1);
  return torch::cat({F::normalize(v, unit), F::normalize(p, unit)}, 1);
}

}  // namespace crossgait::models
