#include "crossgait/runtime/vision_inference.h"

#include <dnnl.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <limits>
#include <map>
#include <mutex>
#include <stdexcept>
#include <unordered_map>

#include "crossgait/data/image_preprocess.h"
#include "crossgait/runtime/dnnl_support.h"
#include "crossgait/runtime/vision_kernels.h"
#include "crossgait/util/check.h"

namespace crossgait::runtime {

// y = x W^T + b through oneDNN's inner product (the same brgemm kernels as its matmul, and
// 4-5 % faster at the encoder's 50 rows at int8: 7.25-7.44 against 7.65-7.77 ms for its 48
// Linears on two threads, a standalone run). The weights are reordered once into the layout the
// kernel asks for (format_tag::any); a primitive is made per row count M (batch x tokens) and
// kept. int8: y = s_x * s_w[n] * (q(x) . q(w)) + b, s_w per output channel fixed here (the
// primitive's output scales), s_x per call (vision_kernels.h quantises x). s_x enters as a
// binary-multiply post-op, so that the primitive stays the same across calls and oneDNN keeps
// its fast brgemm kernel: runtime output scales would drop it to the reference one.
class DnnlLinear {
 public:
  enum class Epilogue { kNone, kGelu, kAccumulate };

  // pack_rows > 0: packed at once for x of that many rows, keeping the packed weights alone.
  DnnlLinear(const torch::Tensor& weight, const torch::Tensor& bias, VisionPrecision precision, Epilogue epilogue,
             int64_t pack_rows = 0)
      : int8_(precision == VisionPrecision::kInt8),
        fp32_(precision == VisionPrecision::kFp32),
        epilogue_(epilogue),
        n_(weight.size(0)),
        k_(weight.size(1)),
        bias_(bias.detach().to(torch::kFloat).contiguous().view({1, weight.size(0)})) {
    const auto fp32 = weight.detach().to(torch::kFloat).contiguous();
    if (int8_) {
      // Row by row, with no fp32 temporaries (the runtime packs the paper's 48 matrices while the
      // rest of the process waits): s = max(max |w|, 1e-12) / 127, q = clamp(round(w / s)),
      // rounding half to even as torch.round.
      weight_scales_.resize(static_cast<size_t>(n_));
      plain_ = torch::empty({n_, k_}, torch::TensorOptions().dtype(torch::kChar));
      const float* w = fp32.data_ptr<float>();
      auto* q = plain_.data_ptr<int8_t>();
      for (int64_t row = 0; row < n_; ++row, w += k_, q += k_) {
        float largest = 0;
        for (int64_t c = 0; c < k_; ++c) largest = std::max(largest, std::abs(w[c]));
        const float scale = std::max(largest, 1e-12f) / 127.0f;
        weight_scales_[static_cast<size_t>(row)] = scale;
        for (int64_t c = 0; c < k_; ++c) {
          q[c] = static_cast<int8_t>(std::clamp(std::nearbyint(w[c] / scale), -127.0f, 127.0f));
        }
      }
    } else {
      plain_ = fp32_ ? fp32 : fp32.to(torch::kBFloat16).contiguous();
    }
    if (pack_rows > 0) {
      primitive(pack_rows);
      plain_ = torch::Tensor();
    }
  }

  // x [M, K] fp32. kNone / kGelu: returns [M, N] fp32; kAccumulate: out += x W^T + b (out
  // [M, N] fp32, contiguous) and returns out. input_max: max |x| when the caller knows it
  // (negative: unknown), which int8 would otherwise compute.
  torch::Tensor run(const torch::Tensor& x, torch::Tensor out = {}, float input_max = -1) const {
    TORCH_CHECK(x.dim() == 2 && x.size(1) == k_, "linear expects [M, ", k_, "], got ", x.sizes());
    const int64_t m = x.size(0);
    const auto& prim = primitive(m);
    if (epilogue_ == Epilogue::kAccumulate) {
      TORCH_CHECK(out.defined() && out.is_contiguous() && out.size(0) == m && out.size(1) == n_, "bad accumulator");
    } else {
      out = torch::empty({m, n_});
    }
    float scale = 1;
    const auto& engine = cpu_engine();
    using dt = dnnl::memory::data_type;
    using tag = dnnl::memory::format_tag;
    torch::Tensor source;  // fp32 / bf16: the inner product's input
    void* source_data = nullptr;
    if (int8_) {
      source = x.contiguous();
      const auto* values = source.data_ptr<float>();
      const int64_t count = m * k_;
      const float largest = input_max >= 0 || std::isnan(input_max) ? input_max : max_abs(values, static_cast<size_t>(count));
      if (!std::isfinite(largest)) {
        // NaN / Inf in, NaN out, as the fp32 path gives (the engine's tick rejects it).
        return out.fill_(std::numeric_limits<float>::quiet_NaN());
      }
      scale = std::max(largest, 1e-30f) / 127.0f;
      auto* quantized = static_cast<int8_t*>(thread_scratch().quantized.get(static_cast<size_t>(count)));
      quantize_int8(values, static_cast<size_t>(count), 1.0f / scale, quantized);
      source_data = quantized;
    } else {
      source = x.to(fp32_ ? torch::kFloat : torch::kBFloat16).contiguous();
      source_data = source.data_ptr();
    }
    std::unordered_map<int, dnnl::memory> args{
        {DNNL_ARG_SRC, dnnl::memory({{m, k_}, weight_type(), tag::ab}, engine, source_data)},
        {DNNL_ARG_WEIGHTS, *prim.weights},
        {DNNL_ARG_DST, dnnl::memory({{m, n_}, dt::f32, tag::ab}, engine, out.data_ptr())}};
    int post = 0;
    if (int8_) {
      args.emplace(DNNL_ARG_ATTR_MULTIPLE_POST_OP(post++) | DNNL_ARG_SRC_1,
                   dnnl::memory({{1, 1}, dt::f32, tag::ab}, engine, &scale));
    }
    args.emplace(DNNL_ARG_ATTR_MULTIPLE_POST_OP(post) | DNNL_ARG_SRC_1,
                 dnnl::memory({{1, n_}, dt::f32, tag::ab}, engine, bias_.data_ptr()));
    execute(prim.inner_product, prim.scratchpad, std::move(args));
    return out;
  }

 private:
  struct Primitive {
    dnnl::inner_product_forward inner_product;
    dnnl::memory::desc scratchpad;
    std::shared_ptr<dnnl::memory> weights;  // in the primitive's layout
  };

  const Primitive& primitive(int64_t m) const {
    std::lock_guard<std::mutex> lock(mutex_);
    if (auto it = primitives_.find(m); it != primitives_.end()) return it->second;
    using dt = dnnl::memory::data_type;
    using tag = dnnl::memory::format_tag;
    const auto& engine = cpu_engine();
    const dt wdt = weight_type();
    dnnl::post_ops ops;
    if (int8_) ops.append_binary(dnnl::algorithm::binary_mul, {{1, 1}, dt::f32, tag::ab});
    ops.append_binary(dnnl::algorithm::binary_add, {{1, n_}, dt::f32, tag::ab});
    if (epilogue_ == Epilogue::kGelu) ops.append_eltwise(1.0f, dnnl::algorithm::eltwise_gelu_erf, 0.f, 0.f);
    if (epilogue_ == Epilogue::kAccumulate) ops.append_sum(1.0f);
    auto attr = user_scratchpad();
    attr.set_post_ops(ops);
    if (int8_) attr.set_output_scales(/*mask: per N*/ 2, weight_scales_);
    const dnnl::inner_product_forward::primitive_desc pd(
        dnnl::inner_product_forward::desc(dnnl::prop_kind::forward_inference, {{m, k_}, wdt, tag::ab},
                                          {{n_, k_}, wdt, tag::any}, {{m, n_}, dt::f32, tag::ab}),
        attr, engine);
    Primitive prim{dnnl::inner_product_forward(pd), pd.scratchpad_desc(), nullptr};
    for (const auto& [other_m, other] : primitives_) {
      if (other.weights->get_desc() == pd.weights_desc()) prim.weights = other.weights;  // the usual case
    }
    if (!prim.weights) {
      CROSSGAIT_DEMAND(plain_.defined(), "a Linear packed for frames met a token count whose weight layout differs, "
                                         "and its plain weights are gone (VisionEncoder's frame_mask_ratio)");
      // The plain weights are [N, K] row-major, the inner product's "oi".
      dnnl::memory plain({{n_, k_}, wdt, tag::ab}, engine, plain_.data_ptr());
      prim.weights = std::make_shared<dnnl::memory>(pd.weights_desc(), engine);
      dnnl::stream stream(engine);
      dnnl::reorder(plain, *prim.weights).execute(stream, plain, *prim.weights);
      stream.wait();
    }
    return primitives_.emplace(m, std::move(prim)).first->second;
  }

  dnnl::memory::data_type weight_type() const {
    return int8_ ? dnnl::memory::data_type::s8 : fp32_ ? dnnl::memory::data_type::f32 : dnnl::memory::data_type::bf16;
  }

  bool int8_, fp32_;
  Epilogue epilogue_;
  int64_t n_, k_;
  // [N, K] in the weight type, for the reorder into a new token count's layout: at fp32 the
  // model's own tensor, else the converted copy alone (the fp32 model can then be released).
  torch::Tensor plain_;
  torch::Tensor bias_;                // [1, N] fp32
  std::vector<float> weight_scales_;  // int8: per output channel
  mutable std::mutex mutex_;
  mutable std::map<int64_t, Primitive> primitives_;
};

// LayerNorm over the last dimension of [M, D] fp32 (vision_kernels.h), with max |y| for the
// int8 Linear that reads it.
class VectorLayerNorm {
 public:
  VectorLayerNorm(const torch::Tensor& weight, const torch::Tensor& bias, double eps)
      : weight_(weight.detach().to(torch::kFloat).contiguous()),
        bias_(bias.detach().to(torch::kFloat).contiguous()),
        eps_(static_cast<float>(eps)) {}

  struct Normalised {
    torch::Tensor y;
    float max_abs;
  };

  Normalised run(const torch::Tensor& x) const {
    const int64_t m = x.size(0), d = x.size(1);
    TORCH_CHECK(x.dim() == 2 && d == weight_.size(0), "layer norm expects [M, ", weight_.size(0), "], got ", x.sizes());
    const auto input = x.contiguous();
    auto out = torch::empty({m, d});
    const float largest = layer_norm(input.data_ptr<float>(), static_cast<size_t>(m), static_cast<size_t>(d),
                                     weight_.data_ptr<float>(), bias_.data_ptr<float>(), eps_, out.data_ptr<float>());
    return {out, largest};
  }

 private:
  torch::Tensor weight_, bias_;
  float eps_;
};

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
      // Without AVX-512 BF16 oneDNN emulates bf16 and it is slower than fp32.
      if (!__builtin_cpu_supports("avx512bf16")) return "bf16 needs a CPU with AVX-512 BF16, and this one has none";
      return "";
    case VisionPrecision::kInt8:
      return "";  // oneDNN has int8 kernels for every x86-64 CPU (VNNI ones where the CPU has it)
  }
  return "unknown precision";
}

namespace {

VisionEncoder::WeightSource parameters_of(const models::MaskedAutoencoderViT& model) {
  return [params = model->named_parameters()](const std::string& name) {
    const auto* t = params.find(name);
    TORCH_CHECK(t, "vision encoder has no parameter ", name);
    return t->detach();
  };
}

}  // namespace

VisionEncoder::VisionEncoder(const models::MaskedAutoencoderViT& model, VisionPrecision precision,
                             std::optional<double> frame_mask_ratio)
    : VisionEncoder(model->config(), parameters_of(model), precision, frame_mask_ratio) {}

VisionEncoder::VisionEncoder(const VisionConfig& config, const WeightSource& weights, VisionPrecision precision,
                             std::optional<double> frame_mask_ratio)
    : config_(config), precision_(precision) {
  if (const auto why = vision_precision_unavailable(precision); !why.empty()) {
    throw std::invalid_argument(std::string("runtime.vision_precision: ") + vision_precision_name(precision) +
                                " cannot run here: " + why + ". Set runtime.vision_precision to fp32" +
                                (precision == VisionPrecision::kBf16 ? " or int8." : "."));
  }
  torch::NoGradGuard no_grad;
  std::unordered_map<std::string, std::vector<int64_t>> shapes;
  for (auto& [name, shape] : models::encoder_tensor_shapes(config_)) shapes.emplace(name, std::move(shape));
  auto get = [&](const std::string& name) {
    const auto shape = shapes.find(name);
    TORCH_CHECK(shape != shapes.end(), "vision encoder: no tensor ", name, " in encoder_tensor_shapes");
    auto t = weights(name);
    TORCH_CHECK(t.sizes() == torch::IntArrayRef(shape->second), "vision encoder: ", name, " is ", t.sizes(),
                ", the config's is ", torch::IntArrayRef(shape->second));
    return t.to(torch::kFloat);
  };
  using Epilogue = DnnlLinear::Epilogue;
  // Rows of a camera frame's matmuls: its kept patches, and those plus the cls token.
  const int64_t kept = frame_mask_ratio ? models::kept_count(config_.num_patches(), *frame_mask_ratio) : 0;
  const int64_t block_rows = kept > 0 ? kept + 1 : 0;
  auto linear_of = [&](const std::string& prefix, Epilogue epilogue) {
    return std::make_shared<DnnlLinear>(get(prefix + ".weight"), get(prefix + ".bias"), precision, epilogue,
                                        block_rows);
  };
  auto norm_of = [&](const std::string& prefix) {
    return std::make_shared<VectorLayerNorm>(get(prefix + ".weight"), get(prefix + ".bias"), config_.layer_norm_eps);
  };
  // Conv2d with stride = kernel over a patch flattened as (channel, row, column).
  patch_ = std::make_shared<DnnlLinear>(get("patch_embed.proj.weight").flatten(1), get("patch_embed.proj.bias"),
                                        precision, Epilogue::kNone, kept);
  cls_token_ = get("cls_token");
  pos_embed_ = get("pos_embed");
  for (int i = 0; i < config_.depth; ++i) {
    const auto b = "blocks." + std::to_string(i) + ".";
    blocks_.push_back({norm_of(b + "norm1"), norm_of(b + "norm2"), linear_of(b + "attn.qkv", Epilogue::kNone),
                       linear_of(b + "attn.proj", Epilogue::kAccumulate), linear_of(b + "mlp.fc1", Epilogue::kGelu),
                       linear_of(b + "mlp.fc2", Epilogue::kAccumulate)});
  }
  norm_ = norm_of("norm");
}

VisionEncoder::~VisionEncoder() = default;

PreparedLinear::PreparedLinear(const torch::Tensor& weight, const torch::Tensor& bias, VisionPrecision precision)
    : dnnl_(std::make_shared<DnnlLinear>(weight, bias, precision, DnnlLinear::Epilogue::kNone)) {}

torch::Tensor PreparedLinear::operator()(const torch::Tensor& x) const { return dnnl_->run(x); }

torch::Tensor VisionEncoder::encode(const torch::Tensor& images, double mask_ratio, const torch::Tensor& noise) const {
  TORCH_CHECK(images.dim() == 4 && images.size(1) == 3 && images.size(2) == config_.image_size &&
                  images.size(3) == config_.image_size,
              "vision encoder expects images [N, 3, ", config_.image_size, ", ", config_.image_size, "], got ",
              images.sizes());
  c10::InferenceMode inference;
  const int64_t p = config_.patch_size, side = config_.image_size / p, n = images.size(0);
  // [N, L, 3 p p], each patch flattened as the convolution's weight is.
  auto patches = images.to(torch::kFloat)
                     .reshape({n, 3, side, p, side, p})
                     .permute({0, 2, 4, 1, 3, 5})
                     .reshape({n, side * side, 3 * p * p});
  auto pos = pos_embed_.slice(1, 1).expand({n, -1, -1});
  if (mask_ratio > 0) {
    // Embedding is per patch, so masking first and embedding the kept ones is the same maths.
    TORCH_CHECK(noise.size(0) == n, "masking noise must be [N = ", n, ", L], got ", noise.sizes());
    const auto ids = models::kept_patch_ids(noise, side * side, mask_ratio);
    patches = patches.gather(1, ids.unsqueeze(-1).expand({-1, -1, patches.size(2)}));
    pos = pos.gather(1, ids.unsqueeze(-1).expand({-1, -1, pos.size(2)}));
  }
  return encode_patches(patches, pos);
}

torch::Tensor VisionEncoder::encode_rgb(const uint8_t* rgb, int64_t row_stride, double mask_ratio,
                                        const torch::Tensor& noise) const {
  const int64_t p = config_.patch_size, side = config_.image_size / p, length = side * side;
  TORCH_CHECK(rgb && row_stride >= 3 * config_.image_size, "encode_rgb: no image or a row stride below 3 x ",
              config_.image_size, " bytes");
  c10::InferenceMode inference;
  TORCH_CHECK(noise.size(0) == 1, "encode_rgb: masking noise must be [1, L], got ", noise.sizes());
  const auto ids = mask_ratio > 0 ? models::kept_patch_ids(noise, length, mask_ratio)[0]
                                  : torch::arange(length, torch::kLong);
  const int64_t kept = ids.size(0), pixels = p * p;
  auto patches = torch::empty({1, kept, 3 * pixels});
  float scale[3], shift[3];  // (x / 255 - mean) / std = x * scale + shift
  for (int c = 0; c < 3; ++c) {
    scale[c] = 1.0f / (255.0f * data::kImageNetStd[c]);
    shift[c] = -data::kImageNetMean[c] / data::kImageNetStd[c];
  }
  const auto* id = ids.data_ptr<int64_t>();
  auto* out = patches.data_ptr<float>();
  for (int64_t k = 0; k < kept; ++k, out += 3 * pixels) {
    const int64_t row0 = id[k] / side * p, col0 = id[k] % side * p;
    for (int64_t y = 0; y < p; ++y) {
      const uint8_t* pixel = rgb + (row0 + y) * row_stride + col0 * 3;
      for (int64_t x = 0; x < p; ++x, pixel += 3) {
        for (int c = 0; c < 3; ++c) out[c * pixels + y * p + x] = static_cast<float>(pixel[c]) * scale[c] + shift[c];
      }
    }
  }
  const auto pos = pos_embed_.slice(1, 1).index_select(1, ids);
  return encode_patches(patches, pos);
}

torch::Tensor VisionEncoder::encode_patches(const torch::Tensor& patches, const torch::Tensor& pos) const {
  EncoderStageTimes* times = stage_times_;
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  // f(), its wall time added to the stage when timing.
  auto timed = [times](double EncoderStageTimes::*stage, const auto& f) {
    if (!times) return f();
    const auto begin = Clock::now();
    auto result = f();
    times->*stage += std::chrono::duration<double, std::milli>(Clock::now() - begin).count();
    return result;
  };
  constexpr auto kLinear = &EncoderStageTimes::linear_ms;
  constexpr auto kNorm = &EncoderStageTimes::layer_norm_ms;
  const int64_t n = patches.size(0), kept = patches.size(1), dim = config_.embed_dim;
  auto embedded = timed(kLinear, [&] { return patch_->run(patches.reshape({n * kept, -1})); }).view({n, kept, dim}) + pos;
  const int64_t tokens = kept + 1;
  // The residual stream, [N * tokens, dim] fp32, updated in place by the fused residual adds.
  auto x = torch::cat({(cls_token_ + pos_embed_.slice(1, 0, 1)).expand({n, -1, -1}), embedded}, 1)
               .reshape({n * tokens, dim})
               .contiguous();
  const int64_t heads = config_.num_heads;
  auto attended = torch::empty({n * tokens, dim});
  for (const auto& b : blocks_) {
    const auto a = timed(kNorm, [&] { return b.norm1->run(x); });
    const auto qkv = timed(kLinear, [&] { return b.qkv->run(a.y, {}, a.max_abs); });
    const float attended_max = timed(&EncoderStageTimes::attention_ms, [&] {
      return self_attention(qkv.data_ptr<float>(), static_cast<size_t>(n), static_cast<size_t>(tokens),
                            static_cast<size_t>(heads), static_cast<size_t>(dim / heads), attended.data_ptr<float>());
    });
    timed(kLinear, [&] { return b.proj->run(attended, x, attended_max); });
    const auto c = timed(kNorm, [&] { return b.norm2->run(x); });
    timed(kLinear, [&] { return b.fc2->run(b.fc1->run(c.y, {}, c.max_abs), x); });
  }
  auto out = timed(kNorm, [&] { return norm_->run(x).y; }).view({n, tokens, dim});
  if (times) {
    times->total_ms += std::chrono::duration<double, std::milli>(Clock::now() - start).count();
    ++times->frames;
  }
  return out;
}

}  // namespace crossgait::runtime
