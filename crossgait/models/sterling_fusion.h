// STERLING's fusion: Table I's self-supervised baseline, in the fusion stage's place.
#pragma once

#include <torch/torch.h>

#include <utility>

#include "crossgait/config/config.h"
#include "crossgait/models/fusion.h"

namespace crossgait::models {

// The STERLING baseline (Karnan et al. 2023) on our encoders: a visual head (mean image token)
// and a proprioceptive head (Z_ts), each an MLP to a 64-d L2-normalised code, trained with
// VICReg between the two codes of the same sample (no labels); Z_comb is their concatenation.
class SterlingFusionImpl : public FusionModule {
 public:
  static constexpr int kCodeDim = 64;
  SterlingFusionImpl(int dim, int image_dim, const FusionConfig& config);
  torch::Tensor forward(const torch::Tensor& z_ts, const torch::Tensor& z_img) override;
  int output_dim() const override { return 2 * kCodeDim; }
  // The two views, before normalisation, for the VICReg loss: {visual, proprioceptive}.
  std::pair<torch::Tensor, torch::Tensor> codes(const torch::Tensor& z_ts, const torch::Tensor& z_img);

 private:
  torch::nn::Sequential visual_{nullptr}, proprio_{nullptr};
};
TORCH_MODULE(SterlingFusion);

}  // namespace crossgait::models
