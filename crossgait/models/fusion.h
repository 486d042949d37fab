// The interface every fusion variant implements: (Z_ts, Z_img) -> Z_comb.
#pragma once

#include <torch/torch.h>

#include <memory>

#include "crossgait/config/config.h"

namespace crossgait::models {

class FusionModule : public torch::nn::Module {
 public:
  // z_ts [B, d_m], z_img [B, N, d_e] -> z_comb [B, d_m].
  virtual torch::Tensor forward(const torch::Tensor& z_ts, const torch::Tensor& z_img) = 0;
};

// The fusion named by config.fusion.variant ("cross_attention" or "mlp"), sized by the config.
std::shared_ptr<FusionModule> make_fusion(const Config& config);

}  // namespace crossgait::models
