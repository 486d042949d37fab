#include "crossgait/runtime/tick_network.h"

#include <dnnl.hpp>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <new>
#include <stdexcept>
#include <string>
#include <unordered_map>

#include "crossgait/runtime/dnnl_support.h"

namespace crossgait::runtime {

namespace {

torch::Tensor parameter(torch::nn::Module& module, const std::string& name) {
  const auto params = module.named_parameters();
  const auto* t = params.find(name);
  if (!t) throw std::invalid_argument("tick network: the model has no parameter " + name);
  return t->detach().to(torch::kFloat).contiguous();
}

}  // namespace

// Each step is a primitive with its arguments bound once: the buffers never move, and only the
// input's handle changes per call.
struct TickCausalCnn::Network {
  struct Step {
    dnnl::primitive primitive;
    std::unordered_map<int, dnnl::memory> args;
  };
  std::vector<Step> steps;
  std::vector<std::shared_ptr<void>> buffers;  // what the memories point at (weights, activations)
  dnnl::memory input;                          // [1, C, T] plain: the caller's window
  dnnl::stream stream{cpu_engine()};           // the tick thread's own
  ScratchBuffer scratchpad;                    // shared by the steps (they run one after another)

  // A memory of `desc` on a buffer the network owns.
  dnnl::memory owned(const dnnl::memory::desc& desc) {
    auto buffer = std::shared_ptr<void>(std::aligned_alloc(64, (desc.get_size() + 63) / 64 * 64), std::free);
    if (!buffer) throw std::bad_alloc();
    buffers.push_back(buffer);
    return dnnl::memory(desc, cpu_engine(), buffer.get());
  }
  // `plain` (contiguous, in `plain_desc`'s layout) copied into a network-owned memory of `desc`.
  dnnl::memory packed(const torch::Tensor& plain, const dnnl::memory::desc& plain_desc,
                      const dnnl::memory::desc& desc) {
    auto to = owned(desc);
    dnnl::memory from(plain_desc, cpu_engine(), plain.data_ptr());
    dnnl::reorder(from, to).execute(stream, from, to);
    stream.wait();
    return to;
  }
  // The step's scratchpad is bound to the shared buffer once every step is made (bind_scratchpad).
  Step step(dnnl::primitive primitive, const dnnl::memory::desc& scratch, std::unordered_map<int, dnnl::memory> args) {
    if (scratch.get_size() > 0) args.emplace(DNNL_ARG_SCRATCHPAD, dnnl::memory(scratch, cpu_engine(), nullptr));
    return {std::move(primitive), std::move(args)};
  }
  Step copy(const dnnl::memory& from, const dnnl::memory& to) {
    const dnnl::reorder::primitive_desc pd(from, to, user_scratchpad());
    return step(dnnl::reorder(pd), pd.scratchpad_desc(), {{DNNL_ARG_FROM, from}, {DNNL_ARG_TO, to}});
  }
  void bind_scratchpad() {
    size_t largest = 64;
    for (const auto& s : steps) {
      if (auto it = s.args.find(DNNL_ARG_SCRATCHPAD); it != s.args.end()) {
        largest = std::max(largest, it->second.get_desc().get_size());
      }
    }
    void* buffer = scratchpad.get(largest);
    for (auto& s : steps) {
      if (auto it = s.args.find(DNNL_ARG_SCRATCHPAD); it != s.args.end()) it->second.set_data_handle(buffer);
    }
  }
};

TickCausalCnn::TickCausalCnn(models::CausalCnnEncoder& cnn, const TimeSeriesConfig& config)
    : channels_in_(config.input_channels), window_(config.window), network_(std::make_unique<Network>()) {
  torch::NoGradGuard no_grad;
  using dt = dnnl::memory::data_type;
  using tag = dnnl::memory::format_tag;
  auto& net = *network_;
  const int64_t k = config.kernel_size, t = config.window;
  const auto params = cnn->named_parameters();
  const auto leaky = [&] {
    dnnl::post_ops ops;
    ops.append_eltwise(1.0f, dnnl::algorithm::eltwise_relu, static_cast<float>(config.leaky_relu_slope), 0.0f);
    return ops;
  };
  // A convolution of x over the taps that read the window, with `ops` fused. Its output goes to
  // `out`, made here in the layout oneDNN picks unless `out_desc` fixes it. x undefined: the
  // window, reordered from the caller's [C, T] into the layout the convolution picks (a plain
  // input would take oneDNN's reference kernel).
  auto convolution = [&](const torch::Tensor& weight, const torch::Tensor& bias, int64_t dilation,
                         dnnl::memory& x, const dnnl::post_ops& ops, const dnnl::memory::desc* out_desc,
                         dnnl::memory& out) {
    const int64_t c_out = weight.size(0), c_in = weight.size(1), taps = weight.size(2);
    auto attr = user_scratchpad();
    attr.set_post_ops(ops);
    const dnnl::convolution_forward::desc desc(
        dnnl::prop_kind::forward_inference, dnnl::algorithm::convolution_direct,
        x ? x.get_desc() : dnnl::memory::desc({1, c_in, t}, dt::f32, tag::any),
        {{c_out, c_in, taps}, dt::f32, tag::any}, {{c_out}, dt::f32, tag::a},
        out_desc ? *out_desc : dnnl::memory::desc({1, c_out, t}, dt::f32, tag::any), /*strides*/ {1},
        /*dilation - 1*/ {dilation - 1}, /*causal padding*/ {(taps - 1) * dilation}, {0});
    const dnnl::convolution_forward::primitive_desc pd(desc, attr, cpu_engine());
    if (!x) {
      x = net.owned(pd.src_desc());
      net.steps.push_back(net.copy(net.input, x));
    }
    if (!out_desc) out = net.owned(pd.dst_desc());
    const auto weights = net.packed(weight, {{c_out, c_in, taps}, dt::f32, tag::oiw}, pd.weights_desc());
    const auto biases = net.packed(bias, {{c_out}, dt::f32, tag::a}, {{c_out}, dt::f32, tag::a});
    return net.step(dnnl::convolution_forward(pd), pd.scratchpad_desc(),
                    {{DNNL_ARG_SRC, x}, {DNNL_ARG_WEIGHTS, weights}, {DNNL_ARG_BIAS, biases}, {DNNL_ARG_DST, out}});
  };
  // The weight-normed convolution `name` with only the taps at offsets 0, d, ..., (kept-1) d < T.
  auto causal_weight = [&](const std::string& name, int64_t dilation) {
    const auto v = parameter(*cnn, name + ".weight_v"), g = parameter(*cnn, name + ".weight_g");
    const auto w = g * v / v.flatten(1).norm(2, 1).reshape({-1, 1, 1});  // [C_out, C_in, k]
    int64_t kept = 0;
    while (kept < k && kept * dilation < t) ++kept;
    taps_kept_ += static_cast<int>(kept);
    return w.narrow(2, k - kept, kept).contiguous();  // tap j reads (k - 1 - j) d back
  };

  net.input = dnnl::memory({{1, channels_in_, t}, dt::f32, tag::ncw}, cpu_engine(), nullptr);
  dnnl::memory x;  // the first convolution makes it
  int64_t dilation = 1;
  for (int i = 0; i <= config.depth; ++i) {
    const std::string b = "blocks." + std::to_string(i) + ".";
    dnnl::memory hidden, out;
    net.steps.push_back(convolution(causal_weight(b + "conv1", dilation), parameter(*cnn, b + "conv1.bias"),
                                    dilation, x, leaky(), nullptr, hidden));
    // out = leaky(conv2(hidden)) + residual(x): the residual is written to out first and conv2
    // adds to it (a sum post-op after the activation).
    auto ops = leaky();
    ops.append_sum(1.0f);
    auto conv2 = convolution(causal_weight(b + "conv2", dilation), parameter(*cnn, b + "conv2.bias"), dilation,
                             hidden, ops, nullptr, out);
    if (params.contains(b + "residual.weight")) {
      const auto w = parameter(*cnn, b + "residual.weight");  // [C_out, C_in, 1]
      const auto out_desc = out.get_desc();
      net.steps.push_back(
          convolution(w.view({w.size(0), w.size(1), 1}), parameter(*cnn, b + "residual.bias"), 1, x, {}, &out_desc, out));
    } else {
      net.steps.push_back(net.copy(x, out));  // a reorder also converts a layout
    }
    net.steps.push_back(std::move(conv2));
    x = out;
    dilation *= config.dilation_base;
  }
  // The last block's output in plain [C_r, T], for the max over time and the linear layer.
  const int64_t reduced = x.get_desc().dims()[1];
  features_ = torch::empty({reduced, t});
  net.steps.push_back(net.copy(x, dnnl::memory({{1, reduced, t}, dt::f32, tag::ncw}, cpu_engine(), features_.data_ptr())));
  net.bind_scratchpad();
  linear_weight_ = parameter(*cnn, "linear.weight");
  linear_bias_ = parameter(*cnn, "linear.bias");
}

TickCausalCnn::~TickCausalCnn() = default;

torch::Tensor TickCausalCnn::forward(const torch::Tensor& window) {
  TORCH_CHECK(window.dim() == 2 && window.size(0) == channels_in_ && window.size(1) == window_ &&
                  window.is_contiguous() && window.scalar_type() == torch::kFloat,
              "tick CNN expects [", channels_in_, ", ", window_, "] fp32 contiguous, got ", window.sizes());
  auto& net = *network_;
  net.input.set_data_handle(window.data_ptr());
  for (const auto& step : net.steps) step.primitive.execute(net.stream, step.args);
  net.stream.wait();
  return at::addmv(linear_bias_, linear_weight_, std::get<0>(features_.max(1)));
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
