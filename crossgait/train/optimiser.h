// A stage's optimiser and learning-rate schedule (the paper's stages follow MAE's recipe).
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <memory>

#include "crossgait/config/config.h"

namespace crossgait::train {

// Adam or AdamW from the stage's hyper-parameters (mae_betas: MAE's (0.9, 0.95)), with MAE's
// optim_factory split: no weight decay on biases and norms (ndim <= 1).
std::unique_ptr<torch::optim::Optimizer> make_optimizer(torch::nn::Module& model, const StageConfig& hp,
                                                        bool mae_betas);

// The learning rate at optimiser step `step`: warm-up then half-cosine to 0 over the stage
// (MAE); constant without warm-up.
double learning_rate(const StageConfig& hp, int64_t step, int64_t steps_per_epoch);

}  // namespace crossgait::train
