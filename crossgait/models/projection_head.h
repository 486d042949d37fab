// The SupCon projection head on Z_comb (Khosla et al.: Linear, ReLU, Linear); used only in
// fusion training, dropped afterwards.
#pragma once

#include <torch/torch.h>

#include "crossgait/config/config.h"

namespace crossgait::models {

class ProjectionHeadImpl : public torch::nn::Module {
 public:
  ProjectionHeadImpl(int dim, const FusionConfig& config);
  torch::Tensor forward(const torch::Tensor& z);  // [B, d_m] -> [B, projection_dim]

 private:
  torch::nn::Linear fc1_{nullptr}, fc2_{nullptr};
};
TORCH_MODULE(ProjectionHead);

}  // namespace crossgait::models
