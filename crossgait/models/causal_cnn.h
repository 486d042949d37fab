// Dilated causal CNN encoder for the proprioceptive window (Franceschi et al. 2019).
#pragma once

#include <torch/torch.h>

#include "crossgait/config/config.h"

namespace crossgait::models {

// A weight-normalised Conv1d (weight = g * v / ||v||, norm over all but the output channel)
// with left padding (kernel - 1) * dilation, so output t only sees inputs <= t.
class CausalConv1dImpl : public torch::nn::Module {
 public:
  CausalConv1dImpl(int in_channels, int out_channels, int kernel_size, int dilation);
  torch::Tensor forward(const torch::Tensor& x);  // [B, C_in, T] -> [B, C_out, T]

 private:
  int kernel_size_, dilation_;
  torch::Tensor weight_g_, weight_v_, bias_;
};
TORCH_MODULE(CausalConv1d);

// Two causal convolutions with LeakyReLU, plus a residual (1x1 conv when channels change).
class CausalBlockImpl : public torch::nn::Module {
 public:
  CausalBlockImpl(int in_channels, int out_channels, int kernel_size, int dilation, double slope);
  torch::Tensor forward(const torch::Tensor& x);

 private:
  double slope_;
  CausalConv1d conv1_{nullptr}, conv2_{nullptr};
  torch::nn::Conv1d residual_{nullptr};
};
TORCH_MODULE(CausalBlock);

// Blocks with dilations 1, b, b^2, ... b^(depth-1), a last block to reduced_size channels,
// max-pool over time, linear to out_dim: [B, 18, T] -> [B, out_dim] (Z_ts).
class CausalCnnEncoderImpl : public torch::nn::Module {
 public:
  explicit CausalCnnEncoderImpl(const TimeSeriesConfig& config);
  torch::Tensor forward(const torch::Tensor& x);
  // Per-time-step features before the max-pool: [B, reduced_size, T] (for the causality test).
  torch::Tensor features(const torch::Tensor& x);

 private:
  TimeSeriesConfig config_;
  torch::nn::ModuleList blocks_;
  torch::nn::Linear linear_{nullptr};
};
TORCH_MODULE(CausalCnnEncoder);

}  // namespace crossgait::models
