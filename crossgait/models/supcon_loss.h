// Supervised contrastive loss (Khosla et al. 2020) on L2-normalised features.
#pragma once

#include <torch/torch.h>

namespace crossgait::models {

// features [N, D] (normalised inside), labels [N] (int64). For each anchor i with at least one
// positive (another sample of its class): -(tau / base_tau) * mean over positives p of
// log(exp(z_i.z_p / tau) / sum_{a != i} exp(z_i.z_a / tau)); averaged over those anchors.
// Anchors without positives are left out of the mean; a batch with none gives 0.
torch::Tensor supcon_loss(const torch::Tensor& features, const torch::Tensor& labels,
                          double temperature, double base_temperature);

}  // namespace crossgait::models
