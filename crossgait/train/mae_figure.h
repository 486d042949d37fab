// The paper's Fig. 4: MAE reconstructions of validation images, as a PNG.
#pragma once

#include <torch/torch.h>

#include <filesystem>

#include "crossgait/config/config.h"

namespace crossgait::train {

// images [N, 3, S, S] ImageNet-normalised, pred [N, L, p*p*3] and mask [N, L] from the MAE.
// One row per image: original | masked (75 % hidden) | reconstruction | reconstruction with
// the visible patches pasted back. With norm_pix_loss the prediction is in per-patch normalised
// units and is mapped back with each target patch's own mean and std (as MAE's visualisations
// of such models do). Written atomically.
void save_mae_reconstructions(const torch::Tensor& images, const torch::Tensor& pred,
                              const torch::Tensor& mask, const VisionConfig& config,
                              const std::filesystem::path& png);

}  // namespace crossgait::train
