// The "w MLP" ablation (Table I): concatenation of Z_ts with the mean image token, then an MLP
// to the same output width as the cross-attention fusion (as STERLING fuses its encodings).
// Also the single-modality ablations.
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

}  // namespace crossgait::models
