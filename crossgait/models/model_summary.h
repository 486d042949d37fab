// Parameter counts of every network a config builds (`crossgait model summary`).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "crossgait/config/config.h"

namespace crossgait::models {

struct ModuleSize {
  std::string name;
  std::string shape;       // a short description of the architecture
  int64_t parameters = 0;  // trainable and fixed (e.g. position embeddings)
  int64_t trainable = 0;
};

std::vector<ModuleSize> model_summary(const Config& config);

// A printable table of model_summary.
std::string format_model_summary(const std::vector<ModuleSize>& rows);

}  // namespace crossgait::models
