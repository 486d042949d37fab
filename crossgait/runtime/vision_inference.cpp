#include "crossgait/runtime/vision_inference.h"

#include <ATen/core/dispatch/Dispatcher.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace crossgait::runtime {

namespace {

bool has_engine(at::QEngine engine) {
  const auto& engines = at::globalContext().supportedQEngines();
  return std::find(engines.begin(), engines.end(), engine) != engines.end();
}

c10::OperatorHandle op(const char* name) {
  return c10::Dispatcher::singleton().findSchemaOrThrow(name, "");
}

}  // namespace

VisionPrecision parse_vision_precision(const std::string& name) {
  if (name == "fp32") return VisionPrecision::kFp32;
  if (name == "bf16") return VisionPrecision::kBf16;
  if (name == "int8") return VisionPrecision::kInt8;
  throw std::invalid_argument("runtime.vision_precision: '" + name + "' is not one of fp32, bf16, int8");
}

const char* vision_precision_name(VisionPrecision precision) {
  switch (precision) {
    case VisionPrecision::kFp32: return "fp32";
    case VisionPrecision::kBf16: return "bf16";
    case VisionPrecision::kInt8: return "int8";
  }
  return "?";
}

std::string vision_precision_unavailable(VisionPrecision precision) {
  switch (precision) {
    case VisionPrecision::kFp32:
      return "";
    case VisionPrecision::kBf16:
      if (!at::hasMKLDNN()) return "bf16 needs LibTorch built with oneDNN (MKLDNN), and this one is not";
      if (!at::globalContext().userEnabledMkldnn()) return "bf16 needs oneDNN, which is disabled in this process";
      // Without AVX-512 BF16 oneDNN emulates bf16 and it is slower than fp32.
      if (!__builtin_cpu_supports("avx512bf16")) return "bf16 needs a CPU with AVX-512 BF16, and this one has none";
      return "";
    case VisionPrecision::kInt8:
      if (!has_engine(at::QEngine::FBGEMM) && !(has_engine(at::QEngine::ONEDNN) && at::hasMKLDNN())) {
        return "int8 needs LibTorch's FBGEMM or oneDNN quantised engine, and this one has neither";
      }
      return "";
  }
  return "unknown precision";
}

VisionEncoder::VisionEncoder(const models::MaskedAutoencoderViT& model, VisionPrecision precision)
    : config_(model->config()),
      precision_(precision),
      dtype_(precision == VisionPrecision::kBf16 ? torch::kBFloat16 : torch::kFloat) {
  if (const auto why = vision_precision_unavailable(precision); !why.empty()) {
    throw std::invalid_argument(std::string("runtime.vision_precision: ") + vision_precision_name(precision) +
                                " cannot run here: " + why + ". Set runtime.vision_precision to fp32" +
                                (precision == VisionPrecision::kInt8 ? " or bf16." : "."));
  }
  if (precision == VisionPrecision::kInt8) {
    // Process-wide: LibTorch has one quantised engine.
    at::globalContext().setQEngine(has_engine(at::QEngine::FBGEMM) ? at::QEngine::FBGEMM : at::QEngine::ONEDNN);
  }
  torch::NoGradGuard no_grad;
  const auto params = model->named_parameters();
  auto get = [&](const std::string& name) {
    const auto* t = params.find(name);
    TORCH_CHECK(t, "vision encoder has no parameter ", name);
    return t->detach();
  };
  auto linear_of = [&](const std::string& prefix) { return prepare_linear(get(prefix + ".weight"), get(prefix + ".bias")); };
  auto norm_of = [&](const std::string& prefix) { return Norm{prepare(get(prefix + ".weight")), prepare(get(prefix + ".bias"))}; };
  patch_weight_ = prepare(get("patch_embed.proj.weight"));
  patch_bias_ = prepare(get("patch_embed.proj.bias"));
  cls_token_ = prepare(get("cls_token"));
  pos_embed_ = prepare(get("pos_embed"));
  for (int i = 0; i < config_.depth; ++i) {
    const auto b = "blocks." + std::to_string(i) + ".";
    blocks_.push_back({norm_of(b + "norm1"), norm_of(b + "norm2"), linear_of(b + "attn.qkv"), linear_of(b + "attn.proj"),
                       linear_of(b + "mlp.fc1"), linear_of(b + "mlp.fc2")});
  }
  norm_ = norm_of("norm");
}

torch::Tensor VisionEncoder::prepare(const torch::Tensor& t) const {
  return dtype_ == torch::kFloat ? t : t.to(dtype_).contiguous();
}

VisionEncoder::Linear VisionEncoder::prepare_linear(const torch::Tensor& weight, const torch::Tensor& bias) const {
  if (precision_ != VisionPrecision::kInt8) return {prepare(weight), prepare(bias), {}};
  // Symmetric per-output-channel int8 weights: scale = max |w| / 127 per row.
  const auto w = weight.contiguous();
  const auto scales = (std::get<0>(w.abs().max(1)).clamp_min(1e-12) / 127.0).to(torch::kDouble);
  const auto zero_points = torch::zeros({w.size(0)}, torch::kLong);
  const auto q = at::quantize_per_channel(w, scales, zero_points, 0, at::kQInt8);
  torch::jit::Stack stack{q, bias.contiguous()};
  op("quantized::linear_prepack").callBoxed(&stack);
  return {{}, {}, stack.at(0)};
}

torch::Tensor VisionEncoder::linear(const Linear& layer, const torch::Tensor& x) const {
  if (precision_ != VisionPrecision::kInt8) return torch::linear(x, layer.weight, layer.bias);
  static const auto dynamic = op("quantized::linear_dynamic");
  torch::jit::Stack stack{x.contiguous(), layer.packed, false};
  dynamic.callBoxed(&stack);
  return stack.at(0).toTensor();
}

torch::Tensor VisionEncoder::norm(const Norm& n, const torch::Tensor& x) const {
  return torch::layer_norm(x, {x.size(-1)}, n.weight, n.bias, config_.layer_norm_eps);
}

torch::Tensor VisionEncoder::encode(const torch::Tensor& images, double mask_ratio, const torch::Tensor& noise) const {
  TORCH_CHECK(images.dim() == 4 && images.size(1) == 3 && images.size(2) == config_.image_size &&
                  images.size(3) == config_.image_size,
              "vision encoder expects images [N, 3, ", config_.image_size, ", ", config_.image_size, "], got ",
              images.sizes());
  c10::InferenceMode inference;
  const int p = config_.patch_size;
  auto x = torch::conv2d(images.to(dtype_), patch_weight_, patch_bias_, {p, p}).flatten(2).transpose(1, 2);
  x = x + pos_embed_.slice(1, 1);
  const auto n = x.size(0);
  if (mask_ratio > 0) x = models::random_masking(x, mask_ratio, noise).kept;
  x = torch::cat({(cls_token_ + pos_embed_.slice(1, 0, 1)).expand({n, -1, -1}), x}, 1);
  const int64_t tokens = x.size(1), dim = x.size(2), heads = config_.num_heads, head_dim = dim / heads;
  const double scale = 1.0 / std::sqrt(static_cast<double>(head_dim));
  for (const auto& b : blocks_) {
    // timm's Attention and Mlp, as models::TransformerBlock computes them.
    auto qkv = linear(b.qkv, norm(b.norm1, x)).reshape({n, tokens, 3, heads, head_dim}).permute({2, 0, 3, 1, 4});
    auto attn = (torch::matmul(qkv[0], qkv[1].transpose(-2, -1)) * scale).softmax(-1);
    x = x + linear(b.proj, torch::matmul(attn, qkv[2]).transpose(1, 2).reshape({n, tokens, dim}));
    x = x + linear(b.fc2, torch::gelu(linear(b.fc1, norm(b.norm2, x))));
  }
  return norm(norm_, x).to(torch::kFloat);
}

}  // namespace crossgait::runtime
