#include "crossgait/models/causal_cnn.h"

#include <cmath>

namespace crossgait::models {

namespace nn = torch::nn;
namespace F = torch::nn::functional;

CausalConv1dImpl::CausalConv1dImpl(int in_channels, int out_channels, int kernel_size, int dilation)
    : kernel_size_(kernel_size), dilation_(dilation) {
  // Initialise like torch.nn.Conv1d, then split into direction v and magnitude g (weight_norm).
  nn::Conv1d conv(nn::Conv1dOptions(in_channels, out_channels, kernel_size));
  weight_v_ = register_parameter("weight_v", conv->weight.detach().clone());
  weight_g_ = register_parameter(
      "weight_g", weight_v_.detach().flatten(1).norm(2, 1).reshape({out_channels, 1, 1}).clone());
  bias_ = register_parameter("bias", conv->bias.detach().clone());
}

torch::Tensor CausalConv1dImpl::forward(const torch::Tensor& x) {
  const auto weight = weight_g_ * weight_v_ / weight_v_.flatten(1).norm(2, 1).reshape({-1, 1, 1});
  auto padded = F::pad(x, F::PadFuncOptions({(kernel_size_ - 1) * dilation_, 0}));
  return F::conv1d(padded, weight, F::Conv1dFuncOptions().bias(bias_).dilation(dilation_));
}

CausalBlockImpl::CausalBlockImpl(int in_channels, int out_channels, int kernel_size, int dilation,
                                 double slope)
    : slope_(slope) {
  conv1_ = register_module("conv1", CausalConv1d(in_channels, out_channels, kernel_size, dilation));
  conv2_ = register_module("conv2", CausalConv1d(out_channels, out_channels, kernel_size, dilation));
  if (in_channels != out_channels) {
    residual_ = register_module("residual", nn::Conv1d(in_channels, out_channels, 1));
  }
}

torch::Tensor CausalBlockImpl::forward(const torch::Tensor& x) {
  auto leaky = F::LeakyReLUFuncOptions().negative_slope(slope_);
  auto y = F::leaky_relu(conv2_(F::leaky_relu(conv1_(x), leaky)), leaky);
  return y + (residual_ ? residual_(x) : x);
}

CausalCnnEncoderImpl::CausalCnnEncoderImpl(const TimeSeriesConfig& config) : config_(config) {
  blocks_ = register_module("blocks", nn::ModuleList());
  int dilation = 1;
  for (int i = 0; i < config.depth; ++i) {
    const int in = i == 0 ? config.input_channels : config.channels;
    blocks_->push_back(
        CausalBlock(in, config.channels, config.kernel_size, dilation, config.leaky_relu_slope));
    dilation *= config.dilation_base;
  }
  blocks_->push_back(CausalBlock(config.channels, config.reduced_size, config.kernel_size, dilation,
                                 config.leaky_relu_slope));
  linear_ = register_module("linear", nn::Linear(config.reduced_size, config.out_dim));
}

torch::Tensor CausalCnnEncoderImpl::features(const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 3 && x.size(1) == config_.input_channels,
              "time-series encoder expects [B, ", config_.input_channels, ", T], got ", x.sizes());
  auto y = x;
  for (const auto& block : *blocks_) y = block->as<CausalBlock>()->forward(y);
  return y;
}

torch::Tensor CausalCnnEncoderImpl::forward(const torch::Tensor& x) {
  auto pooled = std::get<0>(features(x).max(2));  // adaptive max-pool to 1, squeezed
  return linear_(pooled);
}

}  // namespace crossgait::models
