// The vision encoder at inference, in the arithmetic runtime.vision_precision names:
//   fp32  the weights as trained, fp32 arithmetic;
//   bf16  every Linear (patch embedding included) with bfloat16 weights and inputs, fp32
//         accumulation and outputs;
//   int8  every Linear with int8 weights (symmetric, per output channel) and int8 inputs
//         quantised per call (symmetric, per tensor: max |x| / 127), int32 accumulation.
// Every precision calls oneDNN's inner product directly (Debian's libdnnl, the library LibTorch
// itself links) with the weights reordered once into the kernel's blocked layout and the bias,
// GELU and residual add fused into it: LibTorch's own bf16 / dynamic-int8 Linear re-packs the
// weights on every call, which cost 3-4x here. The self-attention (fp32, fused per head), the
// LayerNorms and the int8 inputs' quantisation are vision_kernels.h's. Only the tokens that
// survive the masking are embedded (the same maths).
// The forward is the MAE encoder's (models/vit_mae.h, encode) written once over prepared
// weights; tokens come back in fp32 whatever the precision. The evaluation uses the same class
// to measure a precision's accuracy.
#pragma once

#include <torch/torch.h>

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "crossgait/models/vit_mae.h"

namespace crossgait::runtime {

enum class VisionPrecision { kFp32, kBf16, kInt8 };

// "fp32" | "bf16" | "int8"; std::invalid_argument otherwise.
VisionPrecision parse_vision_precision(const std::string& name);
const char* vision_precision_name(VisionPrecision precision);
// Empty when the precision runs on this LibTorch and CPU, else why not (and the fix).
std::string vision_precision_unavailable(VisionPrecision precision);

class DnnlLinear;     // vision_inference.cpp: a oneDNN inner product with prepacked weights
class VectorLayerNorm;  // vision_inference.cpp: LayerNorm (vision_kernels.h)

// y = x W^T + b at a vision precision, as the encoder's layers (oneDNN, weights prepared once).
// x [M, K] fp32 -> [M, N] fp32. Thread-safe.
class PreparedLinear {
 public:
  PreparedLinear(const torch::Tensor& weight, const torch::Tensor& bias, VisionPrecision precision);
  torch::Tensor operator()(const torch::Tensor& x) const;

 private:
  std::shared_ptr<DnnlLinear> dnnl_;
};

// Wall time per stage of the encoder, summed over frames (the runtime benchmark's profile).
struct EncoderStageTimes {
  double linear_ms = 0;      // the matmuls with their fused epilogues and int8 input quantisation
  double attention_ms = 0;   // self_attention (vision_kernels.h)
  double layer_norm_ms = 0;  // the LayerNorms
  double total_ms = 0;       // the whole forward from the patches; the rest is glue
  int64_t frames = 0;        // forwards timed
};

class VisionEncoder {
 public:
  // Packs the encoder's weights once for oneDNN (converted to bf16 or quantised to int8 first).
  // Throws std::invalid_argument naming runtime.vision_precision when the precision cannot run
  // here. frame_mask_ratio set (the runtime engine): every layer is packed at once for one
  // camera frame at that masking (on the calling thread's team size) and keeps the packed
  // weights alone, so the model can be released: about 86 MiB less at int8, 343 MiB at fp32 for
  // the paper preset. Another token count then runs only where oneDNN packs its weights the
  // same way (it does for every count tried: vision_inference_test); else it is a broken
  // invariant. Unset: a plain copy in the precision is kept for any batch (the evaluation).
  VisionEncoder(const models::MaskedAutoencoderViT& model, VisionPrecision precision,
                std::optional<double> frame_mask_ratio = std::nullopt);
  // The same from the weights by name (models::encoder_tensor_shapes's names, in its shapes:
  // another shape is a broken invariant), each asked for once and dropped once packed: the
  // engine reads a bundle's file one tensor at a time, never holding the fp32 encoder whole.
  using WeightSource = std::function<torch::Tensor(const std::string& name)>;
  VisionEncoder(const VisionConfig& config, const WeightSource& weights, VisionPrecision precision,
                std::optional<double> frame_mask_ratio = std::nullopt);
  ~VisionEncoder();
  VisionEncoder(const VisionEncoder&) = delete;
  VisionEncoder& operator=(const VisionEncoder&) = delete;

  // As MaskedAutoencoderViTImpl::encode(images, mask_ratio, noise).tokens: [N, 1 + L_keep, d_e]
  // fp32; images fp32 [N, 3, S, S].
  torch::Tensor encode(const torch::Tensor& images, double mask_ratio, const torch::Tensor& noise) const;
  // The same for one camera image at the encoder's size: rgb [S, S, 3] uint8, rows row_stride
  // bytes apart (data::to_encoder_size gives it), noise [1, L]. Normalised as
  // data::to_encoder_input does, but only the patches that the masking keeps (the runtime's
  // path: a frame's preprocessing in one pass over a quarter of its pixels).
  torch::Tensor encode_rgb(const uint8_t* rgb, int64_t row_stride, double mask_ratio, const torch::Tensor& noise) const;

  VisionPrecision precision() const { return precision_; }
  // From now on every forward adds its stage times to *times (nullptr: stop). A profiling hook
  // for one thread's calls: the caller owns *times and keeps it alive while it is set.
  void time_stages(EncoderStageTimes* times) const { stage_times_ = times; }

 private:
  using Linear = std::shared_ptr<DnnlLinear>;
  using Norm = std::shared_ptr<VectorLayerNorm>;
  struct Block {
    Norm norm1, norm2;
    Linear qkv, proj, fc1, fc2;
  };
  // patches [N, L_keep, 3 p p] (flattened as the patch convolution's weight), pos [N, L_keep, d_e]
  // their position embeddings -> the tokens.
  torch::Tensor encode_patches(const torch::Tensor& patches, const torch::Tensor& pos) const;

  VisionConfig config_;
  VisionPrecision precision_;
  torch::Tensor cls_token_, pos_embed_;
  Linear patch_;  // the patch embedding as a Linear over flattened patches
  std::vector<Block> blocks_;
  Norm norm_;
  mutable EncoderStageTimes* stage_times_ = nullptr;
};

}  // namespace crossgait::runtime
