#include "crossgait/models/sterling_fusion.h"

namespace crossgait::models {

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
