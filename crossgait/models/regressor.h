// The gait regressor: MLP d_m -> hidden... -> 2 (step height, hip splay in metres), ReLU
// between layers, no output activation (the dynamic window bounds the output).
#pragma once

#include <torch/torch.h>

#include "crossgait/config/config.h"

namespace crossgait::models {

class GaitRegressorImpl : public torch::nn::Module {
 public:
  GaitRegressorImpl(int dim, const RegressorConfig& config);
  torch::Tensor forward(const torch::Tensor& z);  // [B, d_m] -> [B, 2]

 private:
  torch::nn::ModuleList layers_;
};
TORCH_MODULE(GaitRegressor);

}  // namespace crossgait::models
