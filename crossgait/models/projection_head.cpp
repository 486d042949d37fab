#include "crossgait/models/projection_head.h"

namespace crossgait::models {

ProjectionHeadImpl::ProjectionHeadImpl(int dim, const FusionConfig& config) {
  fc1_ = register_module("fc1", torch::nn::Linear(dim, config.projection_hidden));
  fc2_ = register_module("fc2", torch::nn::Linear(config.projection_hidden, config.projection_dim));
}

torch::Tensor ProjectionHeadImpl::forward(const torch::Tensor& z) {
  return fc2_(torch::relu(fc1_(z)));
}

}  // namespace crossgait::models
