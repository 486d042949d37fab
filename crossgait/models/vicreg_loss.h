// VICReg loss (Bardes et al. 2022), used by the STERLING baseline (weights 25 / 25 / 1).
#pragma once

#include <torch/torch.h>

namespace crossgait::models {

struct VicregWeights {
  double invariance = 25.0;  // MSE between the two views
  double variance = 25.0;    // hinge on each dimension's std, target 1
  double covariance = 1.0;   // squared off-diagonal covariance
};

// x, y [N, D], two views of the same N samples (N >= 2).
torch::Tensor vicreg_loss(const torch::Tensor& x, const torch::Tensor& y,
                          const VicregWeights& weights = {});

}  // namespace crossgait::models
