#include "crossgait/models/supcon_loss.h"

namespace crossgait::models {

torch::Tensor supcon_loss(const torch::Tensor& features, const torch::Tensor& labels,
                          double temperature, double base_temperature) {
  TORCH_CHECK(features.dim() == 2 && labels.dim() == 1 && labels.size(0) == features.size(0),
              "supcon_loss expects features [N, D] and labels [N]");
  const auto n = features.size(0);
  auto z = torch::nn::functional::normalize(
      features, torch::nn::functional::NormalizeFuncOptions().p(2).dim(1));
  auto logits = torch::matmul(z, z.t()) / temperature;
  // Subtracting the row max changes nothing mathematically and keeps exp() finite.
  logits = logits - std::get<0>(logits.max(1, true)).detach();
  auto not_self = 1 - torch::eye(n, features.options());
  auto positives = labels.unsqueeze(0).eq(labels.unsqueeze(1)).to(features.dtype()) * not_self;
  auto log_prob = logits - (logits.exp() * not_self).sum(1, true).log();
  auto positive_count = positives.sum(1);
  auto has_positive = positive_count > 0;
  if (!has_positive.any().item<bool>()) return (features * 0).sum();
  auto mean_log_prob = (positives * log_prob).sum(1).index({has_positive}) /
                       positive_count.index({has_positive});
  return -(temperature / base_temperature) * mean_log_prob.mean();
}

}  // namespace crossgait::models
