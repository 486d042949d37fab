// The parametric trot: diagonal leg pairs, foot trajectories shaped by step height and hip
// splay (both may change at any tick), Raibert foot placement, a levelled swing frame, leg
// inverse kinematics and joint PD with a ramped stance gravity feed-forward. Knows nothing of
// MuJoCo: the simulator fills ControllerInput from its state.
#pragma once

#include <array>

#include "crossgait/sim/robot.h"
#include "crossgait/sim/sim_config.h"

namespace crossgait::sim {

struct GaitCommand {
  double step_height = 0.03;  // m, swing apex above the stance foot height
  double hip_splay = 0.05;    // m, lateral foot offset outwards from the hip
  double forward_speed = 0;   // m/s
  double turn_rate = 0;       // rad/s, counter-clockwise
};

struct ControllerInput {
  double time = 0;                      // s since the start
  std::array<double, 3> position{};     // torso centre, world
  std::array<double, 9> rotation{};     // torso to world, row-major
  std::array<double, 3> velocity{};     // torso linear velocity, world
  std::array<double, 3> angular_velocity{};  // world
  std::array<double, kJoints> q{}, qd{};
  std::array<std::array<double, 9>, kLegs> foot_jacobian{};  // d foot / d leg joints, world, row-major
};

class GaitController {
 public:
  GaitController(const RobotGeometry& geometry, const ControllerConfig& config);

  // Joint torques (Nm, clamped) for this step; advances the gait phase by dt.
  std::array<double, kJoints> update(const ControllerInput& in, const GaitCommand& command, double dt);

  // Standing joint angles for a hip height (for the initial pose).
  std::array<double, kJoints> standing_pose(double hip_splay) const;
  // Whether a leg is in stance (planned, not sensed).
  bool in_stance(int leg) const { return stance_[leg]; }
  double phase() const { return phase_; }

 private:
  RobotGeometry g_;
  ControllerConfig c_;
  double phase_ = 0;
  bool trotting_ = false;
  std::array<bool, kLegs> stance_{true, true, true, true};
  std::array<std::array<double, 3>, kLegs> target_{};    // foot target, levelled hip frame
  std::array<std::array<double, 3>, kLegs> liftoff_{};   // where the swing started
  std::array<double, kLegs> stance_y_{};
  std::array<double, kJoints> previous_q_des_{};
  bool has_previous_ = false;
};

}  // namespace crossgait::sim
