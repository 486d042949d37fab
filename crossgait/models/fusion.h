// The interface every fusion variant implements: (Z_ts, Z_img) -> Z_comb.
#pragma once

#include <torch/torch.h>

#include <memory>

#include "crossgait/config/config.h"

namespace crossgait::models {

class FusionModule : public torch::nn::Module {
 public:
  // z_ts [B, d_m], z_img [B, N, d_e] -> z_comb [B, output_dim()].
  virtual torch::Tensor forward(const torch::Tensor& z_ts, const torch::Tensor& z_img) = 0;
  // Width of z_comb: d_m, except STERLING's two concatenated 64-d codes.
  virtual int output_dim() const = 0;
  // Which inputs the variant reads: an ablation that ignores one lets the caller skip its encoder.
  virtual bool uses_image() const { return true; }
  virtual bool uses_time_series() const { return true; }
};

// The fusion named by config.fusion.variant (cross_attention, mlp, ts_only, image_only,
// sterling), sized by the config.
std::shared_ptr<FusionModule> make_fusion(const Config& config);

}  // namespace crossgait::models
