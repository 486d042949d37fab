// The vision encoder at inference, in the arithmetic runtime.vision_precision names:
//   fp32  the weights as trained;
//   bf16  weights and activations in bfloat16 (oneDNN kernels; AVX-512 BF16 on this CPU);
//   int8  every Linear dynamically quantised (int8 weights per output channel, activations
//         quantised per call), through LibTorch's quantized::linear_dynamic on the oneDNN
//         (or FBGEMM) engine; patch embedding, attention products and norms stay fp32.
// The forward is the MAE encoder's (models/vit_mae.h, encode) written once over prepared
// weights; tokens come back in fp32 whatever the precision. The evaluation uses the same class
// to measure a precision's accuracy.
#pragma once

#include <torch/torch.h>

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

class VisionEncoder {
 public:
  // Copies (bf16) or quantises (int8) the encoder's weights; fp32 shares them. Throws
  // std::invalid_argument naming runtime.vision_precision when the precision cannot run here.
  // int8 selects LibTorch's quantised engine, which is process-wide.
  VisionEncoder(const models::MaskedAutoencoderViT& model, VisionPrecision precision);

  // As MaskedAutoencoderViTImpl::encode(images, mask_ratio, noise).tokens: [N, 1 + L_keep, d_e]
  // fp32; images fp32 [N, 3, S, S].
  torch::Tensor encode(const torch::Tensor& images, double mask_ratio, const torch::Tensor& noise) const;

  VisionPrecision precision() const { return precision_; }

 private:
  struct Linear {
    torch::Tensor weight, bias;  // fp32 or bf16
    c10::IValue packed;          // int8: the prepacked quantised weight
  };
  struct Norm {
    torch::Tensor weight, bias;
  };
  struct Block {
    Norm norm1, norm2;
    Linear qkv, proj, fc1, fc2;
  };
  torch::Tensor linear(const Linear& layer, const torch::Tensor& x) const;
  torch::Tensor norm(const Norm& n, const torch::Tensor& x) const;
  Linear prepare_linear(const torch::Tensor& weight, const torch::Tensor& bias) const;
  torch::Tensor prepare(const torch::Tensor& t) const;

  VisionConfig config_;
  VisionPrecision precision_;
  torch::ScalarType dtype_;  // of the activations: kFloat or kBFloat16
  torch::Tensor patch_weight_, patch_bias_, cls_token_, pos_embed_;
  std::vector<Block> blocks_;
  Norm norm_;
};

}  // namespace crossgait::runtime
