// The control tick's networks at batch 1, prepared once from a trained bundle: the causal CNN,
// the cross-attention fusion on the frame's cached keys/values, and the regressor. The same
// maths as the modules (models/), arranged for one 4 s window per call:
//   - the weight norm is folded once;
//   - a convolution tap that only ever reads the causal padding (its offset (k-1-j) * dilation
//     reaches past the window's start) is dropped: with a 100-sample window, dilations 128 and
//     up keep only their last tap, so the CNN's deep blocks become 1x1 convolutions;
//   - the convolutions are oneDNN primitives made once, on buffers made once, with the bias,
//     the leaky ReLU and the residual add fused in (LibTorch's ops cost about 5 us each in
//     dispatch, and the CNN took some 150 of them), so the tick allocates nothing for the CNN;
//   - a self-attention block on its single token is out_proj(v_proj(x)) (the softmax over one
//     key is 1), and the two projections are multiplied into one matrix once;
//   - every matrix-vector product is a GEMV (at::addmv), not an M = 1 GEMM (which repacks the
//     weights on every call).
// Only the tick thread may call forward (the buffers are the network's own).
#pragma once

#include <torch/torch.h>

#include <memory>
#include <vector>

#include "crossgait/bundle/model_bundle.h"
#include "crossgait/models/cross_attention_fusion.h"
#include "crossgait/runtime/vision_inference.h"

namespace crossgait::runtime {

// The causal CNN on one window [C, T] (T fixed at construction) -> Z_ts [d_m].
class TickCausalCnn {
 public:
  TickCausalCnn(models::CausalCnnEncoder& cnn, const TimeSeriesConfig& config);
  ~TickCausalCnn();
  TickCausalCnn(const TickCausalCnn&) = delete;
  TickCausalCnn& operator=(const TickCausalCnn&) = delete;
  torch::Tensor forward(const torch::Tensor& window);  // [C, T] fp32 contiguous -> [d_m]
  int taps_kept() const { return taps_kept_; }        // over all convolutions (for the tests)

 private:
  struct Network;  // tick_network.cpp: the oneDNN primitives, their memories and buffers

  int64_t channels_in_, window_;
  std::unique_ptr<Network> network_;
  torch::Tensor features_;  // [C_r, T] the last block's output, plain
  torch::Tensor linear_weight_, linear_bias_;
  int taps_kept_ = 0;
};

// Cross-attention on the cached image keys/values, the chained single-token self-attention
// blocks, and the regressor: Z_ts [d_m] -> gait [2]. The image's keys/values (once per frame, on
// the vision thread) are projected in the vision precision, as one [2 n_h d_k, d_e] matrix.
class TickFusionRegressor {
 public:
  TickFusionRegressor(models::CrossAttentionFusionImpl& fusion, models::GaitRegressor& regressor,
                      const FusionConfig& config, VisionPrecision kv_precision);
  // tokens [1, N, d_e] -> keys and values [1, n_h, N, d_k] each. Thread-safe.
  models::KeyValue image_kv(const torch::Tensor& tokens) const;
  torch::Tensor forward(const torch::Tensor& z_ts, const models::KeyValue& image_kv);

 private:
  struct Norm {
    torch::Tensor weight, bias;
  };
  struct Linear {
    torch::Tensor weight, bias;  // [out, in], [out]
  };
  struct SelfBlock {
    Linear value_out;  // out_proj . v_proj
    Norm norm1, norm2;
    Linear ffn1, ffn2;
  };
  torch::Tensor norm(const Norm& n, const torch::Tensor& x) const;

  int heads_, head_dim_;
  double eps_;
  PreparedLinear kv_proj_;
  Linear q_proj_, out_proj_, cross_ffn1_, cross_ffn2_;
  Norm cross_norm1_, cross_norm2_;
  std::vector<SelfBlock> blocks_;
  std::vector<Linear> regressor_;
};

}  // namespace crossgait::runtime
