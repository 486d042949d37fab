// Cross-attention fusion (paper section IV-C): Q from Z_ts, K and V from the image tokens,
// add & norm and a feed-forward network, then N_sa chained self-attention blocks.
#pragma once

#include <torch/torch.h>

#include "crossgait/config/config.h"
#include "crossgait/models/fusion.h"

namespace crossgait::models {

// Keys and values projected from a token set, [B, heads, N, head_dim] each. The runtime caches
// the image's K/V once per camera frame and reuses them every control tick.
struct KeyValue {
  torch::Tensor keys;
  torch::Tensor values;
};

// Multi-head attention whose inner width (heads * head_dim) is independent of the model width,
// as in the paper: W_Q [d_m, n_h d_k], W_K, W_V [d_kv, n_h d_k], W_O [n_h d_v, d_m].
class MultiHeadAttentionImpl : public torch::nn::Module {
 public:
  MultiHeadAttentionImpl(int query_dim, int kv_dim, int num_heads, int head_dim);
  KeyValue project_kv(const torch::Tensor& tokens);  // [B, N, kv_dim]
  torch::Tensor forward(const torch::Tensor& query, const KeyValue& kv);  // [B, Nq, query_dim]
  // Self-attention of a single token: the softmax over one key is exactly 1, so the output is
  // out_proj(v_proj(x)) and the query/key projections can be skipped (same result).
  torch::Tensor forward_single_token(const torch::Tensor& x);  // [B, 1, query_dim]

 private:
  int num_heads_, head_dim_;
  torch::nn::Linear q_proj_{nullptr}, k_proj_{nullptr}, v_proj_{nullptr}, out_proj_{nullptr};
};
TORCH_MODULE(MultiHeadAttention);

// A post-norm transformer block (Vaswani et al.): x = LN(x + attn(x, kv)); x = LN(x + FFN(x)).
class AttentionBlockImpl : public torch::nn::Module {
 public:
  AttentionBlockImpl(int dim, int kv_dim, const FusionConfig& config);
  torch::Tensor forward(const torch::Tensor& x, const KeyValue& kv);
  // Self-attention block on one token [B, 1, dim] (MultiHeadAttentionImpl::forward_single_token).
  torch::Tensor forward_single_token(const torch::Tensor& x);
  MultiHeadAttention& attention() { return attn_; }

 private:
  MultiHeadAttention attn_{nullptr};
  torch::nn::LayerNorm norm1_{nullptr}, norm2_{nullptr};
  torch::nn::Linear ffn1_{nullptr}, ffn2_{nullptr};
  torch::nn::Dropout dropout_{nullptr};
};
TORCH_MODULE(AttentionBlock);

class CrossAttentionFusionImpl : public FusionModule {
 public:
  // dim: d_m (the time-series latent width); image_dim: d_e.
  CrossAttentionFusionImpl(int dim, int image_dim, const FusionConfig& config);
  torch::Tensor forward(const torch::Tensor& z_ts, const torch::Tensor& z_img) override;
  int output_dim() const override { return dim_; }
  // The image tokens' keys/values for the cross-attention (cacheable per frame).
  KeyValue image_kv(const torch::Tensor& z_img);
  torch::Tensor forward_cached(const torch::Tensor& z_ts, const KeyValue& image_kv);

 private:
  int dim_;
  AttentionBlock cross_{nullptr};
  torch::nn::ModuleList self_blocks_;
};
TORCH_MODULE(CrossAttentionFusion);

}  // namespace crossgait::models
