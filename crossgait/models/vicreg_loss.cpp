#include "crossgait/models/vicreg_loss.h"

namespace crossgait::models {

namespace {
// Variance hinge and off-diagonal covariance penalty of one view.
std::pair<torch::Tensor, torch::Tensor> regularisers(const torch::Tensor& v) {
  const auto n = v.size(0), d = v.size(1);
  auto centred = v - v.mean(0);
  auto std = (centred.var(0, /*unbiased=*/true) + 1e-4).sqrt();
  auto variance = torch::relu(1 - std).mean();
  auto cov = torch::matmul(centred.t(), centred) / (n - 1);
  auto off_diagonal = cov - torch::diag(torch::diagonal(cov));
  return {variance, off_diagonal.pow(2).sum() / d};
}
}  // namespace

torch::Tensor vicreg_loss(const torch::Tensor& x, const torch::Tensor& y,
                          const VicregWeights& weights) {
  TORCH_CHECK(x.dim() == 2 && x.sizes() == y.sizes() && x.size(0) >= 2,
              "vicreg_loss expects two [N, D] views with N >= 2");
  auto invariance = torch::mse_loss(x, y);
  auto [var_x, cov_x] = regularisers(x);
  auto [var_y, cov_y] = regularisers(y);
  return weights.invariance * invariance + weights.variance * (var_x + var_y) / 2 +
         weights.covariance * (cov_x + cov_y);
}

}  // namespace crossgait::models
