// The "w MLP" ablation (Table I): concatenation of Z_ts with the mean image token, then an MLP
// to the same output width as the cross-attention fusion (as STERLING fuses its encodings).
// Also the single-modality ablations and the STERLING baseline's heads.
#pragma once

#include <torch/torch.h>

#include "crossgait/config/config.h"
#include "crossgait/models/fusion.h"

namespace crossgait::models {

enum class FusionInputs { kBoth, kTimeSeriesOnly, kImageOnly };

// With one input only, the same MLP is the w/o-vision or w/o-proprioception ablation.
class MlpFusionImpl : public FusionModule {
 public:
  MlpFusionImpl(int dim, int image_dim, const FusionConfig& config,
                FusionInputs inputs = FusionInputs::kBoth);
  torch::Tensor forward(const torch::Tensor& z_ts, const torch::Tensor& z_img) override;
  int output_dim() const override { return dim_; }
  bool uses_image() const override { return inputs_ != FusionInputs::kTimeSeriesOnly; }
  bool uses_time_series() const override { return inputs_ != FusionInputs::kImageOnly; }

 private:
  int dim_;
  FusionInputs inputs_;
  torch::nn::Linear fc1_{nullptr}, fc2_{nullptr};
  torch::nn::Dropout dropout_{nullptr};
};
TORCH_MODULE(MlpFusion);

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
