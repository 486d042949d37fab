// The trot controller: the gait parameters' visible effect on the feet.
#include "crossgait/sim/gait_controller.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>

#include "crossgait/sim/scenario.h"
#include "crossgait/sim/simulator.h"

namespace crossgait::sim {
namespace {

// Trots on hard ground and reports the feet's peak heights and the stance width.
struct TrotStats {
  double clearance = 0;      // mean over feet of the highest foot bottom above the ground, m
  double stance_width = 0;   // mean lateral distance between left and right feet in stance, m
  double speed = 0;
};
TrotStats trot(double step_height, double hip_splay) {
  SimulatorOptions o;
  o.camera = false;
  Simulator sim(single_terrain_course("hard", -2, 6), o);
  data::RecordingVisitor none;
  std::array<double, kLegs> peak{};
  double width_sum = 0;
  long width_n = 0;
  double x0 = 0;
  while (sim.time() < 4.0) {
    const auto s = sim.state();
    sim.set_command({step_height, hip_splay, 0.4, heading_command(s)});
    sim.step(none);
    if (s.time < 1.5) {
      x0 = s.position[0];
      continue;
    }
    for (int leg = 0; leg < kLegs; ++leg) peak[leg] = std::max(peak[leg], s.feet[leg][2] - sim.geometry().foot_radius);
    // Lateral distance across the torso (its frame), left minus right, front and rear pairs.
    const double yaw = s.roll_pitch_yaw[2];
    auto lateral = [&](int leg) { return -std::sin(yaw) * s.feet[leg][0] + std::cos(yaw) * s.feet[leg][1]; };
    width_sum += (lateral(0) - lateral(1) + lateral(2) - lateral(3)) / 2;
    ++width_n;
  }
  TrotStats t;
  t.clearance = std::accumulate(peak.begin(), peak.end(), 0.0) / kLegs;
  t.stance_width = width_sum / width_n;
  t.speed = (sim.state().position[0] - x0) / (sim.time() - 1.5);
  return t;
}

TEST(SimGait, HigherStepHeightRaisesFootClearance) {
  const auto low = trot(0.05, 0.09), high = trot(0.20, 0.09);
  // Commanded difference 0.15 m; tracking lag and body motion keep most of it.
  EXPECT_GT(high.clearance - low.clearance, 0.10) << "low " << low.clearance << " high " << high.clearance;
  EXPECT_GT(low.clearance, 0.02);
}

TEST(SimGait, WiderHipSplayWidensTheStance) {
  const auto narrow = trot(0.12, 0.05), wide = trot(0.12, 0.17);
  const RobotGeometry g;
  // Feet sit splay outside hips 2 * hip_y apart: widths 2 (hip_y + splay).
  EXPECT_NEAR(narrow.stance_width, 2 * (g.hip_y + 0.05), 0.05);
  EXPECT_NEAR(wide.stance_width - narrow.stance_width, 2 * (0.17 - 0.05), 0.06);
  EXPECT_GT(narrow.speed, 0.25);
}

}  // namespace
}  // namespace crossgait::sim
