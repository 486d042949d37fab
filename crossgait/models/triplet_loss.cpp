#include "crossgait/models/triplet_loss.h"

namespace crossgait::models {

namespace F = torch::nn::functional;

namespace {
int64_t uniform(std::mt19937_64& rng, int64_t low, int64_t high_inclusive) {
  return std::uniform_int_distribution<int64_t>(low, high_inclusive)(rng);
}
}  // namespace

TripletSample draw_triplet_sample(int64_t batch_size, int64_t num_candidates, int64_t length,
                                  int num_negatives, std::mt19937_64& rng) {
  TORCH_CHECK(length >= 1 && num_candidates >= 1, "triplet sampling needs series and candidates");
  TripletSample s;
  s.positive_length = uniform(rng, 1, length);
  s.anchor_length = uniform(rng, s.positive_length, length);
  for (int64_t j = 0; j < batch_size; ++j) {
    const auto anchor = uniform(rng, 0, length - s.anchor_length);
    s.anchor_begin.push_back(anchor);
    s.positive_begin.push_back(anchor + uniform(rng, 0, s.anchor_length - s.positive_length));
  }
  s.negative_series.resize(num_negatives);
  s.negative_begin.resize(num_negatives);
  for (int k = 0; k < num_negatives; ++k) {
    for (int64_t j = 0; j < batch_size; ++j) {
      s.negative_series[k].push_back(uniform(rng, 0, num_candidates - 1));
      s.negative_begin[k].push_back(uniform(rng, 0, length - s.positive_length));
    }
  }
  return s;
}

torch::Tensor triplet_loss(CausalCnnEncoder& encoder, const torch::Tensor& batch,
                           const torch::Tensor& candidates, const TripletSample& sample) {
  const auto batch_size = batch.size(0);
  TORCH_CHECK(static_cast<int64_t>(sample.anchor_begin.size()) == batch_size,
              "triplet sample drawn for another batch size");
  std::vector<torch::Tensor> anchors, positives, negatives;
  for (int64_t j = 0; j < batch_size; ++j) {
    anchors.push_back(batch[j].narrow(1, sample.anchor_begin[j], sample.anchor_length));
    positives.push_back(batch[j].narrow(1, sample.positive_begin[j], sample.positive_length));
  }
  const auto num_negatives = static_cast<int64_t>(sample.negative_series.size());
  for (int64_t k = 0; k < num_negatives; ++k) {
    for (int64_t j = 0; j < batch_size; ++j) {
      negatives.push_back(candidates[sample.negative_series[k][j]].narrow(
          1, sample.negative_begin[k][j], sample.positive_length));
    }
  }
  auto za = encoder->forward(torch::stack(anchors));    // [B, D]
  auto zp = encoder->forward(torch::stack(positives));  // [B, D]
  // All K * B negatives in one pass: row k * B + j is negative k of anchor j.
  auto zn = encoder->forward(torch::stack(negatives)).view({num_negatives, batch_size, -1});
  auto loss = -F::logsigmoid((za * zp).sum(-1)).mean();
  auto negative_terms = -F::logsigmoid(-(za.unsqueeze(0) * zn).sum(-1)).mean(1);  // [K]
  return loss + negative_terms.sum() / num_negatives;
}

}  // namespace crossgait::models
