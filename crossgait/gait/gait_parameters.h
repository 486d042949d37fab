// The two gait parameters the model proposes and the controller applies. Its own header so
// that data, simulator and bundle code use the type without the dynamic window.
#pragma once

namespace crossgait::gait {

struct GaitParameters {
  double step_height = 0;  // m
  double hip_splay = 0;    // m
};

}  // namespace crossgait::gait
