// The "w MLP" ablation (Table I): concatenation of Z_ts with the mean image token, then an MLP
// to the same output width as the cross-attention fusion (as STERLING fuses its encodings).
#pragma once

#include <torch/torch.h>

#include "crossgait/config/config.h"
#include "crossgait/models/fusion.h"

namespace crossgait::models {

class MlpFusionImpl : public FusionModule {
 public:
  MlpFusionImpl(int dim, int image_dim, const FusionConfig& config);
  torch::Tensor forward(const torch::Tensor& z_ts, const torch::Tensor& z_img) override;

 private:
  torch::nn::Linear fc1_{nullptr}, fc2_{nullptr};
  torch::nn::Dropout dropout_{nullptr};
};
TORCH_MODULE(MlpFusion);

}  // namespace crossgait::models
