#include "crossgait/models/regressor.h"

namespace crossgait::models {

GaitRegressorImpl::GaitRegressorImpl(int dim, const RegressorConfig& config) {
  layers_ = register_module("layers", torch::nn::ModuleList());
  int in = dim;
  for (int width : config.hidden) {
    layers_->push_back(torch::nn::Linear(in, width));
    in = width;
  }
  layers_->push_back(torch::nn::Linear(in, 2));
}

torch::Tensor GaitRegressorImpl::forward(const torch::Tensor& z) {
  auto x = z;
  const auto last = layers_->size() - 1;
  for (size_t i = 0; i < layers_->size(); ++i) {
    x = layers_[i]->as<torch::nn::Linear>()->forward(x);
    if (i < last) x = torch::relu(x);
  }
  return x;
}

}  // namespace crossgait::models
