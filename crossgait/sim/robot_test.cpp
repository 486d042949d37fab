// Leg kinematics: inverse against forward, and the standing pose against MuJoCo's own forward
// kinematics.
#include "crossgait/sim/robot.h"

#include <gtest/gtest.h>

#include <array>

#include "crossgait/sim/simulator.h"

namespace crossgait::sim {
namespace {

TEST(SimKinematics, InverseKinematicsRoundTripsThroughForwardKinematics) {
  RobotGeometry g;
  for (const std::array<double, 3> p : {std::array<double, 3>{0.1, 0.05, -0.4}, {-0.15, 0.2, -0.3},
                                        {0.0, -0.1, -0.5}, {0.2, 0.0, -0.25}}) {
    const auto f = leg_forward_kinematics(g, leg_inverse_kinematics(g, p));
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(f[k], p[k], 1e-9) << "component " << k;
  }
}

TEST(SimKinematics, StandingPoseFeetAreWhereMuJoCoPutsThem) {
  // The initial pose comes from our IK; MuJoCo's forward kinematics must put each foot under its
  // hip, splayed outwards by the initial hip splay (0.05 m), stand height below the torso.
  SimulatorOptions o;
  o.camera = false;
  Simulator sim(single_terrain_course("hard", -2, 4), o);
  const auto s = sim.state();
  const RobotGeometry& g = sim.geometry();
  const ControllerConfig c;
  for (int leg = 0; leg < kLegs; ++leg) {
    EXPECT_NEAR(s.feet[leg][0] - s.position[0], leg_front(leg) * g.hip_x, 1e-6) << leg_names()[leg];
    EXPECT_NEAR(s.feet[leg][1] - s.position[1], leg_side(leg) * (g.hip_y + 0.05), 1e-6) << leg_names()[leg];
    EXPECT_NEAR(s.position[2] - s.feet[leg][2], c.stand_height - g.foot_radius, 1e-6) << leg_names()[leg];
  }
}

}  // namespace
}  // namespace crossgait::sim
