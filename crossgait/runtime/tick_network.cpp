#include "crossgait/runtime/tick_network.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace crossgait::runtime {

namespace {

torch::Tensor parameter(torch::nn::Module& module, const std::string& name) {
  const auto params = module.named_parameters();
  const auto* t = params.find(name);
  if (!t) throw std::invalid_argument("tick network: the model has no parameter " + name);
  return t->detach().to(torch::kFloat).contiguous();
}

}  // namespace

TickCausalCnn::TickCausalCnn(models::CausalCnnEncoder& cnn, const TimeSeriesConfig& config)
    : window_(config.window), slope_(config.leaky_relu_slope) {
  torch::NoGradGuard no_grad;
  const int64_t k = config.kernel_size, t = config.window;
  int64_t dilation = 1;
  for (int i = 0; i <= config.depth; ++i) {
    const std::string b = "blocks." + std::to_string(i) + ".";
    const int64_t in = i == 0 ? config.input_channels : config.channels;
    const int64_t out = i == config.depth ? config.reduced_size : config.channels;
    Block block;
    auto conv_of = [&](const std::string& name) {
      const auto v = parameter(*cnn, b + name + ".weight_v"), g = parameter(*cnn, b + name + ".weight_g");
      const auto w = g * v / v.flatten(1).norm(2, 1).reshape({-1, 1, 1});  // [C_out, C_in, k]
      Conv conv;
      std::vector<torch::Tensor> taps;
      for (int64_t j = 0; j < k; ++j) {
        const int64_t offset = (k - 1 - j) * dilation;
        if (offset >= t) continue;  // reads only the zero padding
        conv.offsets.push_back(offset);
        taps.push_back(w.select(2, j));
      }
      conv.weight = torch::cat(taps, 1).contiguous();
      conv.bias = parameter(*cnn, b + name + ".bias").view({-1, 1});
      taps_kept_ += static_cast<int>(taps.size());
      return conv;
    };
    block.conv1 = conv_of("conv1");
    block.conv2 = conv_of("conv2");
    if (in != out) {
      block.residual_weight = parameter(*cnn, b + "residual.weight").view({out, in});
      block.residual_bias = parameter(*cnn, b + "residual.bias").view({out, 1});
    }
    block.pad = block.conv1.offsets.front();
    block.padded1 = torch::zeros({in, block.pad + t});
    block.padded2 = torch::zeros({out, block.pad + t});
    block.columns1 = torch::empty({static_cast<int64_t>(block.conv1.offsets.size()) * in, t});
    block.columns2 = torch::empty({static_cast<int64_t>(block.conv2.offsets.size()) * out, t});
    block.hidden = torch::empty({out, t});
    block.out = torch::empty({out, t});
    blocks_.push_back(std::move(block));
    dilation *= config.dilation_base;
  }
  linear_weight_ = parameter(*cnn, "linear.weight");
  linear_bias_ = parameter(*cnn, "linear.bias");
}

void TickCausalCnn::convolve(const Conv& conv, const torch::Tensor& padded, int64_t pad, torch::Tensor& columns,
                             torch::Tensor& out) const {
  const int64_t in = padded.size(0);
  for (size_t j = 0; j < conv.offsets.size(); ++j) {
    const int64_t start = pad - conv.offsets[j];
    columns.narrow(0, static_cast<int64_t>(j) * in, in).copy_(padded.narrow(1, start, window_));
  }
  at::addmm_out(out, conv.bias, conv.weight, columns);
  at::leaky_relu_(out, slope_);
}

torch::Tensor TickCausalCnn::forward(const torch::Tensor& window) {
  TORCH_CHECK(window.dim() == 2 && window.size(1) == window_, "tick CNN expects [C, ", window_, "], got ",
              window.sizes());
  const torch::Tensor* x = &window;
  for (auto& b : blocks_) {
    b.padded1.narrow(1, b.pad, window_).copy_(*x);
    convolve(b.conv1, b.padded1, b.pad, b.columns1, b.hidden);
    b.padded2.narrow(1, b.pad, window_).copy_(b.hidden);
    convolve(b.conv2, b.padded2, b.pad, b.columns2, b.out);
    if (b.residual_weight.defined()) {
      b.out.addmm_(b.residual_weight, *x).add_(b.residual_bias);
    } else {
      b.out.add_(*x);
    }
    x = &b.out;
  }
  return at::addmv(linear_bias_, linear_weight_, std::get<0>(x->max(1)));
}

TickFusionRegressor::TickFusionRegressor(models::CrossAttentionFusionImpl& fusion, models::GaitRegressor& regressor,
                                         const FusionConfig& config, VisionPrecision kv_precision)
    : heads_(config.num_heads),
      head_dim_(config.head_dim),
      eps_(config.layer_norm_eps),
      kv_proj_(torch::cat({parameter(fusion, "cross.attn.k_proj.weight"), parameter(fusion, "cross.attn.v_proj.weight")}),
               torch::cat({parameter(fusion, "cross.attn.k_proj.bias"), parameter(fusion, "cross.attn.v_proj.bias")}),
               kv_precision) {
  torch::NoGradGuard no_grad;
  auto linear = [&](const std::string& name) {
    return Linear{parameter(fusion, name + ".weight"), parameter(fusion, name + ".bias")};
  };
  auto norm_of = [&](const std::string& name) {
    return Norm{parameter(fusion, name + ".weight"), parameter(fusion, name + ".bias")};
  };
  q_proj_ = linear("cross.attn.q_proj");
  out_proj_ = linear("cross.attn.out_proj");
  cross_ffn1_ = linear("cross.ffn1");
  cross_ffn2_ = linear("cross.ffn2");
  cross_norm1_ = norm_of("cross.norm1");
  cross_norm2_ = norm_of("cross.norm2");
  for (int i = 0; i < config.num_self_attention; ++i) {
    const std::string b = "self_blocks." + std::to_string(i) + ".";
    const auto v = linear(b + "attn.v_proj"), o = linear(b + "attn.out_proj");
    // out(v(x)) = W_o (W_v x + b_v) + b_o
    SelfBlock block{{torch::mm(o.weight, v.weight), torch::addmv(o.bias, o.weight, v.bias)},
                    norm_of(b + "norm1"),
                    norm_of(b + "norm2"),
                    linear(b + "ffn1"),
                    linear(b + "ffn2")};
    blocks_.push_back(std::move(block));
  }
  const auto regressor_params = regressor->named_parameters();
  for (int i = 0; regressor_params.contains("layers." + std::to_string(i) + ".weight"); ++i) {
    const std::string name = "layers." + std::to_string(i);
    regressor_.push_back({parameter(*regressor, name + ".weight"), parameter(*regressor, name + ".bias")});
  }
}

models::KeyValue TickFusionRegressor::image_kv(const torch::Tensor& tokens) const {
  TORCH_CHECK(tokens.dim() == 3 && tokens.size(0) == 1, "image tokens [1, N, d_e] expected, got ", tokens.sizes());
  const int64_t n = tokens.size(1), inner = static_cast<int64_t>(heads_) * head_dim_;
  const auto kv = kv_proj_(tokens[0]);  // [N, 2 inner]
  auto split = [&](int64_t part) {
    return kv.narrow(1, part * inner, inner).reshape({1, n, heads_, head_dim_}).transpose(1, 2).contiguous();
  };
  return {split(0), split(1)};
}

torch::Tensor TickFusionRegressor::norm(const Norm& n, const torch::Tensor& x) const {
  return at::layer_norm(x, {x.size(0)}, n.weight, n.bias, eps_);
}

torch::Tensor TickFusionRegressor::forward(const torch::Tensor& z_ts, const models::KeyValue& image_kv) {
  // Cross-attention of the one query on the frame's keys/values [1, heads, N, head_dim].
  const auto q = at::addmv(q_proj_.bias, q_proj_.weight, z_ts).view({heads_, 1, head_dim_});
  const auto keys = image_kv.keys.select(0, 0), values = image_kv.values.select(0, 0);
  const auto scores = at::bmm(q, keys.transpose(1, 2)).mul_(1.0 / std::sqrt(static_cast<double>(head_dim_)));
  const auto attended = at::bmm(scores.softmax(-1), values).view({heads_ * head_dim_});
  auto x = norm(cross_norm1_, at::addmv(out_proj_.bias, out_proj_.weight, attended).add_(z_ts));
  auto ffn = [](const Linear& l1, const Linear& l2, const torch::Tensor& y) {
    return at::addmv(l2.bias, l2.weight, at::addmv(l1.bias, l1.weight, y).relu_());
  };
  x = norm(cross_norm2_, ffn(cross_ffn1_, cross_ffn2_, x).add_(x));
  for (const auto& b : blocks_) {
    x = norm(b.norm1, at::addmv(b.value_out.bias, b.value_out.weight, x).add_(x));
    x = norm(b.norm2, ffn(b.ffn1, b.ffn2, x).add_(x));
  }
  for (size_t i = 0; i < regressor_.size(); ++i) {
    x = at::addmv(regressor_[i].bias, regressor_[i].weight, x);
    if (i + 1 < regressor_.size()) x.relu_();
  }
  return x;
}

}  // namespace crossgait::runtime
