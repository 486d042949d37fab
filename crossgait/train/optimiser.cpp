#include "crossgait/train/optimiser.h"

#include <algorithm>
#include <cmath>
#include <vector>

namespace crossgait::train {

namespace nn = torch::nn;

// Parameters split as MAE's optim_factory does: no weight decay on biases and norms (ndim <= 1).
namespace {

std::vector<torch::optim::OptimizerParamGroup> parameter_groups(nn::Module& model) {
  std::vector<torch::Tensor> decay, no_decay;
  for (auto& p : model.parameters()) {
    if (!p.requires_grad()) continue;
    (p.dim() <= 1 ? no_decay : decay).push_back(p);
  }
  std::vector<torch::optim::OptimizerParamGroup> groups;
  groups.emplace_back(decay);
  if (!no_decay.empty()) groups.emplace_back(no_decay);
  return groups;
}

}  // namespace

std::unique_ptr<torch::optim::Optimizer> make_optimizer(nn::Module& model, const StageConfig& hp,
                                                        bool mae_betas) {
  auto groups = parameter_groups(model);
  if (hp.optimizer == "adam") {
    auto o = std::make_unique<torch::optim::Adam>(groups, torch::optim::AdamOptions(hp.lr).weight_decay(hp.weight_decay));
    return o;
  }
  torch::optim::AdamWOptions options(hp.lr);
  options.weight_decay(hp.weight_decay);
  if (mae_betas) options.betas({0.9, 0.95});
  auto o = std::make_unique<torch::optim::AdamW>(groups, options);
  if (o->param_groups().size() > 1) {
    auto& no_decay = static_cast<torch::optim::AdamWOptions&>(o->param_groups()[1].options());
    no_decay.weight_decay(0.0);
  }
  return o;
}

double learning_rate(const StageConfig& hp, int64_t step, int64_t steps_per_epoch) {
  if (hp.warmup_epochs <= 0) return hp.lr;
  const double epoch = static_cast<double>(step) / static_cast<double>(std::max<int64_t>(1, steps_per_epoch));
  if (epoch < hp.warmup_epochs) return hp.lr * epoch / hp.warmup_epochs;
  const double span = std::max(1e-9, static_cast<double>(hp.epochs - hp.warmup_epochs));
  return hp.lr * 0.5 * (1.0 + std::cos(M_PI * std::min(1.0, (epoch - hp.warmup_epochs) / span)));
}

}  // namespace crossgait::train
