// Masked autoencoder with a ViT backbone (He et al. 2022), named as facebookresearch/mae and timm
// so that the public checkpoints (mae_pretrain_vit_base.pth) load key for key.
#pragma once

#include <torch/torch.h>

#include "crossgait/config/config.h"

namespace crossgait::models {

// timm's Attention: fused qkv projection, scaled dot product, output projection.
class AttentionImpl : public torch::nn::Module {
 public:
  AttentionImpl(int dim, int num_heads);
  torch::Tensor forward(const torch::Tensor& x);  // [B, N, dim] -> [B, N, dim]

 private:
  int num_heads_;
  torch::nn::Linear qkv_{nullptr}, proj_{nullptr};
};
TORCH_MODULE(Attention);

// timm's Mlp: fc1, exact GELU, fc2.
class MlpImpl : public torch::nn::Module {
 public:
  MlpImpl(int dim, int hidden);
  torch::Tensor forward(const torch::Tensor& x);

 private:
  torch::nn::Linear fc1_{nullptr}, fc2_{nullptr};
};
TORCH_MODULE(Mlp);

// timm's pre-norm transformer Block: x + attn(norm1(x)), then x + mlp(norm2(x)).
class TransformerBlockImpl : public torch::nn::Module {
 public:
  TransformerBlockImpl(int dim, int num_heads, double mlp_ratio, double eps);
  torch::Tensor forward(const torch::Tensor& x);

 private:
  torch::nn::LayerNorm norm1_{nullptr}, norm2_{nullptr};
  Attention attn_{nullptr};
  Mlp mlp_{nullptr};
};
TORCH_MODULE(TransformerBlock);

// timm's PatchEmbed: a patch_size-strided convolution, flattened to tokens.
class PatchEmbedImpl : public torch::nn::Module {
 public:
  PatchEmbedImpl(int patch_size, int embed_dim);
  torch::Tensor forward(const torch::Tensor& images);  // [N, 3, H, W] -> [N, L, embed_dim]

 private:
  torch::nn::Conv2d proj_{nullptr};
};
TORCH_MODULE(PatchEmbed);

// Fixed 2-D sin-cos position embedding of MAE: [grid*grid (+1 zero row if cls), dim].
torch::Tensor sincos_pos_embed_2d(int dim, int grid, bool cls_token);

// Images [N, 3, H, W] -> patches [N, L, p*p*3] with the colour channel innermost (MAE).
torch::Tensor patchify(const torch::Tensor& images, int patch_size);
// Inverse of patchify.
torch::Tensor unpatchify(const torch::Tensor& patches, int patch_size);

// MAE's per-sample random masking, driven by `noise` [N, L] (uniform in [0, 1)).
struct MaskedTokens {
  torch::Tensor kept;         // [N, L_keep, D] the visible tokens, in noise order
  torch::Tensor mask;         // [N, L] 0 kept, 1 removed, in patch order
  torch::Tensor ids_restore;  // [N, L] argsort(argsort(noise))
  torch::Tensor ids_keep;     // [N, L_keep]
};
MaskedTokens random_masking(const torch::Tensor& tokens, double mask_ratio,
                            const torch::Tensor& noise);
// How many of `length` patches random_masking keeps at mask_ratio (L_keep).
int64_t kept_count(int64_t length, double mask_ratio);
// random_masking's ids_keep alone [N, L_keep], for a caller that gathers its own tensors
// (the runtime embeds only the kept patches); noise [N, length].
torch::Tensor kept_patch_ids(const torch::Tensor& noise, int64_t length, double mask_ratio);

// Uniform noise for random_masking from a seeded generator (the same numbers as
// torch.manual_seed(seed); torch.rand(N, L) in Python).
torch::Tensor masking_noise(int64_t batch, int64_t num_patches, uint64_t seed);

// The encoder's tensors (not the decoder's or the mask token) with their shapes, named as in
// the MAE's state_dict: what the runtime reads of a bundle's weights.
std::vector<std::pair<std::string, std::vector<int64_t>>> encoder_tensor_shapes(const VisionConfig& config);

struct EncoderOutput {
  torch::Tensor tokens;       // [N, 1 + L_keep, d_e]: cls + visible tokens after the final norm
  torch::Tensor mask;         // [N, L]
  torch::Tensor ids_restore;  // [N, L]
};

struct MaeOutput {
  torch::Tensor loss;  // mean MSE over masked patches
  torch::Tensor pred;  // [N, L, p*p*3]
  torch::Tensor mask;  // [N, L]
};

class MaskedAutoencoderViTImpl : public torch::nn::Module {
 public:
  explicit MaskedAutoencoderViTImpl(const VisionConfig& config);

  // Encoder with masking; mask_ratio 0 keeps all patches in order (cls + L tokens).
  EncoderOutput encode(const torch::Tensor& images, double mask_ratio, const torch::Tensor& noise);
  // Decoder: latent tokens + ids_restore -> per-patch pixel predictions [N, L, p*p*3].
  torch::Tensor decode(const torch::Tensor& latent, const torch::Tensor& ids_restore);
  // MSE on masked patches (per-patch normalised targets if norm_pix_loss).
  torch::Tensor loss(const torch::Tensor& images, const torch::Tensor& pred,
                     const torch::Tensor& mask) const;
  // The whole MAE: encode with masking, decode, loss.
  MaeOutput forward(const torch::Tensor& images, const torch::Tensor& noise);

  const VisionConfig& config() const { return config_; }
  // Parameter counts for the summary.
  int64_t encoder_parameter_count() const;
  int64_t decoder_parameter_count() const;

 private:
  void initialize_weights();

  VisionConfig config_;
  // Encoder (timm names).
  PatchEmbed patch_embed_{nullptr};
  torch::Tensor cls_token_, pos_embed_;
  torch::nn::ModuleList blocks_;
  torch::nn::LayerNorm norm_{nullptr};
  // Decoder (MAE names).
  torch::nn::Linear decoder_embed_{nullptr};
  torch::Tensor mask_token_, decoder_pos_embed_;
  torch::nn::ModuleList decoder_blocks_;
  torch::nn::LayerNorm decoder_norm_{nullptr};
  torch::nn::Linear decoder_pred_{nullptr};
};
TORCH_MODULE(MaskedAutoencoderViT);

}  // namespace crossgait::models
