#include "crossgait/gait/dynamic_window.h"

#include <algorithm>
#include <cmath>

namespace crossgait::gait {

DynamicWindow::DynamicWindow(const WindowConfig& c)
    : step_height_{c.step_height_min, c.step_height_max, c.max_step_height_change,
                   c.start_step_height},
      hip_splay_{c.hip_splay_min, c.hip_splay_max, c.max_hip_splay_change, c.start_hip_splay} {
  reset();
}

void DynamicWindow::reset() {
  for (Axis* axis : {&step_height_, &hip_splay_}) {
    axis->started = axis->start >= 0;
    axis->value = axis->started ? std::clamp(axis->start, axis->min, axis->max)
                                : 0.5 * (axis->min + axis->max);
  }
  current_.reset();
}

double DynamicWindow::Axis::step(double proposal) {
  if (std::isnan(proposal)) {
    started = true;  // hold; before any value, the middle becomes the start
    return value;
  }
  const double target = std::clamp(proposal, min, max);
  if (!started) {
    started = true;
    value = target;
    return value;
  }
  value = std::clamp(target, value - max_change, value + max_change);
  value = std::clamp(value, min, max);
  return value;
}

GaitParameters DynamicWindow::update(const GaitParameters& proposal) {
  GaitParameters out{step_height_.step(proposal.step_height), hip_splay_.step(proposal.hip_splay)};
  current_ = out;
  return out;
}

}  // namespace crossgait::gait
