// Franceschi et al.'s triplet loss with time-based negative sampling, for the causal CNN.
#pragma once

#include <torch/torch.h>

#include <random>
#include <vector>

#include "crossgait/models/causal_cnn.h"

namespace crossgait::models {

// Where the anchor, positive and negatives of one batch are cut from (time indices in samples).
struct TripletSample {
  int64_t positive_length = 0;  // length of positives and negatives, in [1, T]
  int64_t anchor_length = 0;    // in [positive_length, T]
  std::vector<int64_t> anchor_begin;                  // [B]
  std::vector<int64_t> positive_begin;                // [B], inside the anchor
  std::vector<std::vector<int64_t>> negative_series;  // [K][B], index into the candidate series
  std::vector<std::vector<int64_t>> negative_begin;   // [K][B]
};

// Draws a sample as Franceschi et al. do: positive/negative length uniform in [1, T], anchor
// length uniform in [that, T], the positive a sub-window of the anchor, K negatives of the
// positive's length from random candidate series at random offsets.
TripletSample draw_triplet_sample(int64_t batch_size, int64_t num_candidates, int64_t length,
                                  int num_negatives, std::mt19937_64& rng);

// -log s(za.zp) - (1/K) sum_k log s(-za.zn_k), averaged over the batch.
// batch: [B, C, T] windows; candidates: [M, C, T] series the negatives are drawn from.
torch::Tensor triplet_loss(CausalCnnEncoder& encoder, const torch::Tensor& batch,
                           const torch::Tensor& candidates, const TripletSample& sample);

}  // namespace crossgait::models
