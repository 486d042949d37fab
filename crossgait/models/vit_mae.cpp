#include "crossgait/models/vit_mae.h"

#include <cmath>

namespace crossgait::models {

namespace nn = torch::nn;

AttentionImpl::AttentionImpl(int dim, int num_heads) : num_heads_(num_heads) {
  qkv_ = register_module("qkv", nn::Linear(nn::LinearOptions(dim, 3 * dim).bias(true)));
  proj_ = register_module("proj", nn::Linear(dim, dim));
}

torch::Tensor AttentionImpl::forward(const torch::Tensor& x) {
  const auto batch = x.size(0), tokens = x.size(1), dim = x.size(2);
  const auto head_dim = dim / num_heads_;
  // [B, N, 3, heads, hd] -> [3, B, heads, N, hd]
  auto qkv = qkv_(x).reshape({batch, tokens, 3, num_heads_, head_dim}).permute({2, 0, 3, 1, 4});
  auto q = qkv[0], k = qkv[1], v = qkv[2];
  auto attn = torch::matmul(q, k.transpose(-2, -1)) * (1.0 / std::sqrt(double(head_dim)));
  auto out = torch::matmul(attn.softmax(-1), v).transpose(1, 2).reshape({batch, tokens, dim});
  return proj_(out);
}

MlpImpl::MlpImpl(int dim, int hidden) {
  fc1_ = register_module("fc1", nn::Linear(dim, hidden));
  fc2_ = register_module("fc2", nn::Linear(hidden, dim));
}

torch::Tensor MlpImpl::forward(const torch::Tensor& x) {
  return fc2_(torch::gelu(fc1_(x)));
}

TransformerBlockImpl::TransformerBlockImpl(int dim, int num_heads, double mlp_ratio, double eps) {
  norm1_ = register_module("norm1", nn::LayerNorm(nn::LayerNormOptions({dim}).eps(eps)));
  attn_ = register_module("attn", Attention(dim, num_heads));
  norm2_ = register_module("norm2", nn::LayerNorm(nn::LayerNormOptions({dim}).eps(eps)));
  mlp_ = register_module("mlp", Mlp(dim, static_cast<int>(dim * mlp_ratio)));
}

torch::Tensor TransformerBlockImpl::forward(const torch::Tensor& x) {
  auto y = x + attn_(norm1_(x));
  return y + mlp_(norm2_(y));
}

PatchEmbedImpl::PatchEmbedImpl(int patch_size, int embed_dim) {
  proj_ = register_module(
      "proj", nn::Conv2d(nn::Conv2dOptions(3, embed_dim, patch_size).stride(patch_size)));
}

torch::Tensor PatchEmbedImpl::forward(const torch::Tensor& images) {
  return proj_(images).flatten(2).transpose(1, 2);  // [N, D, h, w] -> [N, h*w, D]
}

torch::Tensor sincos_pos_embed_2d(int dim, int grid, bool cls_token) {
  // Half the channels encode the column, half the row; each half is [sin | cos] over
  // frequencies 1 / 10000^(i / (dim/4)). Computed in double as MAE does with numpy.
  const int quarter = dim / 4;
  auto omega = torch::arange(quarter, torch::kDouble) / quarter;
  omega = 1.0 / torch::pow(10000.0, omega);
  auto idx = torch::arange(grid * grid, torch::kLong);
  auto col = idx.remainder(grid).to(torch::kDouble);
  auto row = torch::div(idx, grid, "floor").to(torch::kDouble);  // '/' on integers is true division
  auto col_out = torch::outer(col, omega), row_out = torch::outer(row, omega);
  auto embed = torch::cat({col_out.sin(), col_out.cos(), row_out.sin(), row_out.cos()}, 1);
  if (cls_token) embed = torch::cat({torch::zeros({1, dim}, torch::kDouble), embed}, 0);
  return embed.to(torch::kFloat);
}

torch::Tensor patchify(const torch::Tensor& images, int p) {
  TORCH_CHECK(images.dim() == 4 && images.size(2) == images.size(3) && images.size(2) % p == 0,
              "patchify expects square images [N, 3, H, W] with H divisible by ", p);
  const auto n = images.size(0), c = images.size(1), h = images.size(2) / p;
  auto x = images.reshape({n, c, h, p, h, p});
  x = x.permute({0, 2, 4, 3, 5, 1});  // nchpwq -> nhwpqc
  return x.reshape({n, h * h, p * p * c});
}

torch::Tensor unpatchify(const torch::Tensor& patches, int p) {
  const auto n = patches.size(0);
  const auto h = static_cast<int64_t>(std::lround(std::sqrt(double(patches.size(1)))));
  TORCH_CHECK(h * h == patches.size(1), "unpatchify expects a square number of patches");
  const auto c = patches.size(2) / (p * p);
  auto x = patches.reshape({n, h, h, p, p, c});
  x = x.permute({0, 5, 1, 3, 2, 4});  // nhwpqc -> nchpwq
  return x.reshape({n, c, h * p, h * p});
}

int64_t kept_count(int64_t length, double mask_ratio) {
  return static_cast<int64_t>(length * (1.0 - mask_ratio));
}

torch::Tensor kept_patch_ids(const torch::Tensor& noise, int64_t length, double mask_ratio) {
  TORCH_CHECK(noise.dim() == 2 && noise.size(1) == length, "masking noise must be [N, L = ", length, "], got ",
              noise.sizes());
  return torch::argsort(noise, /*dim=*/int64_t{1}, /*descending=*/false).slice(1, 0, kept_count(length, mask_ratio));
}

MaskedTokens random_masking(const torch::Tensor& tokens, double mask_ratio,
                            const torch::Tensor& noise) {
  const auto n = tokens.size(0), length = tokens.size(1), dim = tokens.size(2);
  TORCH_CHECK(noise.sizes() == torch::IntArrayRef({n, length}), "masking noise must be [N, L]");
  const auto keep = kept_count(length, mask_ratio);
  auto ids_shuffle = torch::argsort(noise, /*dim=*/int64_t{1}, /*descending=*/false);  // ascending: small noise is kept
  auto ids_restore = torch::argsort(ids_shuffle, /*dim=*/int64_t{1}, /*descending=*/false);
  auto ids_keep = ids_shuffle.slice(1, 0, keep);
  auto kept = torch::gather(tokens, 1, ids_keep.unsqueeze(-1).expand({n, keep, dim}));
  auto mask = torch::ones({n, length}, tokens.options());
  mask.slice(1, 0, keep).zero_();
  mask = torch::gather(mask, 1, ids_restore);
  return MaskedTokens{kept, mask, ids_restore, ids_keep};
}

torch::Tensor masking_noise(int64_t batch, int64_t num_patches, uint64_t seed) {
  auto generator = at::make_generator<at::CPUGeneratorImpl>(seed);
  return torch::rand({batch, num_patches}, generator);
}

std::vector<std::pair<std::string, std::vector<int64_t>>> encoder_tensor_shapes(const VisionConfig& config) {
  const int64_t d = config.embed_dim, p = config.patch_size;
  const int64_t hidden = static_cast<int>(config.embed_dim * config.mlp_ratio);  // as TransformerBlock
  std::vector<std::pair<std::string, std::vector<int64_t>>> shapes = {
      {"cls_token", {1, 1, d}},
      {"pos_embed", {1, config.num_patches() + 1, d}},
      {"patch_embed.proj.weight", {d, 3, p, p}},
      {"patch_embed.proj.bias", {d}}};
  for (int i = 0; i < config.depth; ++i) {
    const auto b = "blocks." + std::to_string(i) + ".";
    for (const auto& [name, shape] : std::vector<std::pair<std::string, std::vector<int64_t>>>{
             {"norm1.weight", {d}},
             {"norm1.bias", {d}},
             {"attn.qkv.weight", {3 * d, d}},
             {"attn.qkv.bias", {3 * d}},
             {"attn.proj.weight", {d, d}},
             {"attn.proj.bias", {d}},
             {"norm2.weight", {d}},
             {"norm2.bias", {d}},
             {"mlp.fc1.weight", {hidden, d}},
             {"mlp.fc1.bias", {hidden}},
             {"mlp.fc2.weight", {d, hidden}},
             {"mlp.fc2.bias", {d}}}) {
      shapes.emplace_back(b + name, shape);
    }
  }
  shapes.push_back({"norm.weight", {d}});
  shapes.push_back({"norm.bias", {d}});
  return shapes;
}

MaskedAutoencoderViTImpl::MaskedAutoencoderViTImpl(const VisionConfig& config) : config_(config) {
  const int d = config.embed_dim, dd = config.decoder_embed_dim;
  const int length = config.num_patches();
  const int patch_pixels = config.patch_size * config.patch_size * 3;
  const auto eps = config.layer_norm_eps;

  patch_embed_ = register_module("patch_embed", PatchEmbed(config.patch_size, d));
  cls_token_ = register_parameter("cls_token", torch::zeros({1, 1, d}));
  // Fixed, not learned (requires_grad false), but stored in state_dict as in MAE.
  pos_embed_ = register_parameter("pos_embed", torch::zeros({1, length + 1, d}), false);
  blocks_ = register_module("blocks", nn::ModuleList());
  for (int i = 0; i < config.depth; ++i) {
    blocks_->push_back(TransformerBlock(d, config.num_heads, config.mlp_ratio, eps));
  }
  norm_ = register_module("norm", nn::LayerNorm(nn::LayerNormOptions({d}).eps(eps)));

  decoder_embed_ = register_module("decoder_embed", nn::Linear(d, dd));
  mask_token_ = register_parameter("mask_token", torch::zeros({1, 1, dd}));
  decoder_pos_embed_ =
      register_parameter("decoder_pos_embed", torch::zeros({1, length + 1, dd}), false);
  decoder_blocks_ = register_module("decoder_blocks", nn::ModuleList());
  for (int i = 0; i < config.decoder_depth; ++i) {
    decoder_blocks_->push_back(
        TransformerBlock(dd, config.decoder_num_heads, config.mlp_ratio, eps));
  }
  decoder_norm_ = register_module("decoder_norm", nn::LayerNorm(nn::LayerNormOptions({dd}).eps(eps)));
  decoder_pred_ = register_module("decoder_pred", nn::Linear(dd, patch_pixels));
  initialize_weights();
}

void MaskedAutoencoderViTImpl::initialize_weights() {
  torch::NoGradGuard no_grad;
  const int grid = config_.image_size / config_.patch_size;
  pos_embed_.copy_(sincos_pos_embed_2d(config_.embed_dim, grid, true).unsqueeze(0));
  decoder_pos_embed_.copy_(sincos_pos_embed_2d(config_.decoder_embed_dim, grid, true).unsqueeze(0));
  // As MAE: patch projection xavier-uniform as if it were a Linear; tokens N(0, 0.02).
  auto patch_weight = patch_embed_->named_parameters()["proj.weight"];
  auto flat = patch_weight.view({patch_weight.size(0), -1});
  nn::init::xavier_uniform_(flat);
  nn::init::normal_(cls_token_, 0.0, 0.02);
  nn::init::normal_(mask_token_, 0.0, 0.02);
  for (auto& module : modules(/*include_self=*/false)) {
    if (auto* linear = module->as<nn::Linear>()) {
      nn::init::xavier_uniform_(linear->weight);
      nn::init::zeros_(linear->bias);
    } else if (auto* layer_norm = module->as<nn::LayerNorm>()) {
      nn::init::ones_(layer_norm->weight);
      nn::init::zeros_(layer_norm->bias);
    }
  }
}

EncoderOutput MaskedAutoencoderViTImpl::encode(const torch::Tensor& images, double mask_ratio,
                                              const torch::Tensor& noise) {
  TORCH_CHECK(images.dim() == 4 && images.size(1) == 3 && images.size(2) == config_.image_size &&
                  images.size(3) == config_.image_size,
              "vision encoder expects images [N, 3, ", config_.image_size, ", ",
              config_.image_size, "], got ", images.sizes());
  auto x = patch_embed_(images);
  x = x + pos_embed_.slice(1, 1);
  const auto n = x.size(0), length = x.size(1);
  EncoderOutput out;
  if (mask_ratio > 0) {
    auto masked = random_masking(x, mask_ratio, noise);
    x = masked.kept;
    out.mask = masked.mask;
    out.ids_restore = masked.ids_restore;
  } else {
    // No masking: every patch, in patch order.
    out.mask = torch::zeros({n, length}, x.options());
    out.ids_restore = torch::arange(length, torch::kLong).unsqueeze(0).expand({n, length});
  }
  auto cls = (cls_token_ + pos_embed_.slice(1, 0, 1)).expand({n, -1, -1});
  x = torch::cat({cls, x}, 1);
  for (const auto& block : *blocks_) x = block->as<TransformerBlock>()->forward(x);
  out.tokens = norm_(x);
  return out;
}

torch::Tensor MaskedAutoencoderViTImpl::decode(const torch::Tensor& latent,
                                               const torch::Tensor& ids_restore) {
  auto x = decoder_embed_(latent);
  const auto n = x.size(0), dim = x.size(2), length = ids_restore.size(1);
  // Append mask tokens for the removed patches, then put every token back in patch order.
  auto mask_tokens = mask_token_.expand({n, length + 1 - x.size(1), dim});
  auto patches = torch::cat({x.slice(1, 1), mask_tokens}, 1);
  patches = torch::gather(patches, 1, ids_restore.unsqueeze(-1).expand({n, length, dim}));
  x = torch::cat({x.slice(1, 0, 1), patches}, 1) + decoder_pos_embed_;
  for (const auto& block : *decoder_blocks_) x = block->as<TransformerBlock>()->forward(x);
  x = decoder_pred_(decoder_norm_(x));
  return x.slice(1, 1);  // drop the cls token
}

torch::Tensor MaskedAutoencoderViTImpl::loss(const torch::Tensor& images, const torch::Tensor& pred,
                                             const torch::Tensor& mask) const {
  auto target = patchify(images, config_.patch_size);
  if (config_.norm_pix_loss) {
    auto mean = target.mean(-1, true);
    auto var = target.var(-1, /*unbiased=*/true, /*keepdim=*/true);
    target = (target - mean) / (var + 1e-6).sqrt();
  }
  auto per_patch = (pred - target).pow(2).mean(-1);
  return (per_patch * mask).sum() / mask.sum();
}

MaeOutput MaskedAutoencoderViTImpl::forward(const torch::Tensor& images, const torch::Tensor& noise) {
  auto encoded = encode(images, config_.mask_ratio, noise);
  auto pred = decode(encoded.tokens, encoded.ids_restore);
  return {loss(images, pred, encoded.mask), pred, encoded.mask};
}

static int64_t count_parameters(const torch::nn::Module& m, bool decoder) {
  int64_t total = 0;
  for (const auto& item : m.named_parameters()) {
    const auto& name = item.key();
    if ((name.rfind("decoder_", 0) == 0 || name == "mask_token") == decoder) total += item.value().numel();
  }
  return total;
}

int64_t MaskedAutoencoderViTImpl::encoder_parameter_count() const {
  return count_parameters(*this, false);
}

int64_t MaskedAutoencoderViTImpl::decoder_parameter_count() const {
  return count_parameters(*this, true);
}

}  // namespace crossgait::models
