#include "crossgait/models/cross_attention_fusion.h"

#include <cmath>

namespace crossgait::models {

namespace nn = torch::nn;

MultiHeadAttentionImpl::MultiHeadAttentionImpl(int query_dim, int kv_dim, int num_heads,
                                               int head_dim)
    : num_heads_(num_heads), head_dim_(head_dim) {
  const int inner = num_heads * head_dim;
  q_proj_ = register_module("q_proj", nn::Linear(query_dim, inner));
  k_proj_ = register_module("k_proj", nn::Linear(kv_dim, inner));
  v_proj_ = register_module("v_proj", nn::Linear(kv_dim, inner));
  out_proj_ = register_module("out_proj", nn::Linear(inner, query_dim));
}

KeyValue MultiHeadAttentionImpl::project_kv(const torch::Tensor& tokens) {
  const auto b = tokens.size(0), n = tokens.size(1);
  auto split = [&](const torch::Tensor& t) {
    return t.view({b, n, num_heads_, head_dim_}).transpose(1, 2);
  };
  return {split(k_proj_(tokens)), split(v_proj_(tokens))};
}

torch::Tensor MultiHeadAttentionImpl::forward(const torch::Tensor& query, const KeyValue& kv) {
  const auto b = query.size(0), nq = query.size(1);
  auto q = q_proj_(query).view({b, nq, num_heads_, head_dim_}).transpose(1, 2);
  auto scores = torch::matmul(q, kv.keys.transpose(-2, -1)) / std::sqrt(double(head_dim_));
  auto out = torch::matmul(scores.softmax(-1), kv.values);  // [B, heads, Nq, head_dim]
  return out_proj_(out.transpose(1, 2).reshape({b, nq, num_heads_ * head_dim_}));
}

torch::Tensor MultiHeadAttentionImpl::forward_single_token(const torch::Tensor& x) {
  return out_proj_(v_proj_(x));
}

AttentionBlockImpl::AttentionBlockImpl(int dim, int kv_dim, const FusionConfig& config) {
  const auto ln = nn::LayerNormOptions({dim}).eps(config.layer_norm_eps);
  attn_ = register_module("attn", MultiHeadAttention(dim, kv_dim, config.num_heads, config.head_dim));
  norm1_ = register_module("norm1", nn::LayerNorm(ln));
  ffn1_ = register_module("ffn1", nn::Linear(dim, config.ffn_dim));
  ffn2_ = register_module("ffn2", nn::Linear(config.ffn_dim, dim));
  norm2_ = register_module("norm2", nn::LayerNorm(ln));
  dropout_ = register_module("dropout", nn::Dropout(config.dropout));
}

torch::Tensor AttentionBlockImpl::forward(const torch::Tensor& x, const KeyValue& kv) {
  auto y = norm1_(x + dropout_(attn_(x, kv)));
  auto ffn = ffn2_(dropout_(torch::relu(ffn1_(y))));
  return norm2_(y + dropout_(ffn));
}

torch::Tensor AttentionBlockImpl::forward_single_token(const torch::Tensor& x) {
  auto y = norm1_(x + dropout_(attn_->forward_single_token(x)));
  auto ffn = ffn2_(dropout_(torch::relu(ffn1_(y))));
  return norm2_(y + dropout_(ffn));
}

CrossAttentionFusionImpl::CrossAttentionFusionImpl(int dim, int image_dim,
                                                   const FusionConfig& config)
    : dim_(dim) {
  cross_ = register_module("cross", AttentionBlock(dim, image_dim, config));
  self_blocks_ = register_module("self_blocks", nn::ModuleList());
  for (int i = 0; i < config.num_self_attention; ++i) {
    self_blocks_->push_back(AttentionBlock(dim, dim, config));
  }
}

KeyValue CrossAttentionFusionImpl::image_kv(const torch::Tensor& z_img) {
  return cross_->attention()->project_kv(z_img);
}

torch::Tensor CrossAttentionFusionImpl::forward_cached(const torch::Tensor& z_ts,
                                                       const KeyValue& image_kv) {
  auto x = cross_->forward(z_ts.unsqueeze(1), image_kv);  // [B, 1, d_m]
  // Without gradients (inference) the single-token shortcut; training keeps the full attention
  // so that every projection gets its (zero) gradient as in PyTorch.
  const bool shortcut = !torch::GradMode::is_enabled();
  for (const auto& module : *self_blocks_) {
    auto* block = module->as<AttentionBlock>();
    x = shortcut ? block->forward_single_token(x)
                 : block->forward(x, block->attention()->project_kv(x));  // chained self-attention
  }
  return x.squeeze(1);
}

torch::Tensor CrossAttentionFusionImpl::forward(const torch::Tensor& z_ts,
                                                const torch::Tensor& z_img) {
  TORCH_CHECK(z_ts.dim() == 2 && z_img.dim() == 3 && z_ts.size(0) == z_img.size(0),
              "fusion expects z_ts [B, d_m] and z_img [B, N, d_e], got ", z_ts.sizes(), " and ",
              z_img.sizes());
  return forward_cached(z_ts, image_kv(z_img));
}

}  // namespace crossgait::models
