// The dynamic window (paper appendix): bounds each gait parameter and limits its change per
// iteration, so the gait controller only ever sees safe, smooth values. Plain C++ (no LibTorch):
// it runs on every control tick.
#pragma once

#include <optional>

#include "crossgait/config/config.h"
#include "crossgait/gait/gait_parameters.h"

namespace crossgait::gait {

class DynamicWindow {
 public:
  explicit DynamicWindow(const WindowConfig& config);

  // One iteration: moves each parameter toward the proposal by at most its rate limit, inside
  // its bounds. A NaN proposal holds that parameter's last value; +-infinity pulls toward the
  // bound. The first output is the configured start, else the first finite proposal clamped;
  // a NaN before either starts that parameter at the middle of its bounds. After the first
  // output no parameter ever moves more than its rate limit.
  GaitParameters update(const GaitParameters& proposal);

  // The last output, if any.
  std::optional<GaitParameters> current() const { return current_; }

  // Forget the state: the next update starts afresh.
  void reset();

 private:
  struct Axis {
    double min, max, max_change, start;
    bool started = false;
    double value = 0;
    double step(double proposal);
  };
  Axis step_height_, hip_splay_;
  std::optional<GaitParameters> current_;
};

}  // namespace crossgait::gait
