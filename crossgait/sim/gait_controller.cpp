#include "crossgait/sim/gait_controller.h"

#include <algorithm>
#include <cmath>

namespace crossgait::sim {

namespace {
constexpr double kGravity = 9.81;
// Diagonal pairs: FL with RR, FR with RL, half a cycle apart.
constexpr std::array<double, kLegs> kPhaseOffset{0.0, 0.5, 0.5, 0.0};
}  // namespace

GaitController::GaitController(const RobotGeometry& geometry, const ControllerConfig& config)
    : g_(geometry), c_(config) {
  for (int leg = 0; leg < kLegs; ++leg) {
    target_[leg] = {0, leg_side(leg) * 0.05, -(c_.stand_height - g_.foot_radius)};
    liftoff_[leg] = target_[leg];
    stance_y_[leg] = target_[leg][1];
  }
}

std::array<double, kJoints> GaitController::standing_pose(double hip_splay) const {
  std::array<double, kJoints> q{};
  for (int leg = 0; leg < kLegs; ++leg) {
    auto j = leg_inverse_kinematics(g_, {0, leg_side(leg) * hip_splay, -(c_.stand_height - g_.foot_radius)});
    for (int k = 0; k < 3; ++k) q[3 * leg + k] = j[k];
  }
  return q;
}

std::array<double, kJoints> GaitController::update(const ControllerInput& in, const GaitCommand& cmd,
                                                   double dt) {
  const auto& R = in.rotation;
  const double yaw = std::atan2(R[3], R[0]);
  const double cy = std::cos(yaw), sy = std::sin(yaw);
  // Torso velocity in the levelled (yaw-only) frame.
  const double turn = std::clamp(cmd.turn_rate, -c_.max_turn_rate, c_.max_turn_rate);
  const double foot_z = -(c_.stand_height - g_.foot_radius);
  const double stance_time = c_.duty / c_.frequency_hz;

  const bool was_trotting = trotting_;
  trotting_ = in.time >= c_.stand_seconds;
  if (trotting_ && was_trotting) phase_ = std::fmod(phase_ + c_.frequency_hz * dt, 1.0);

  std::array<double, kLegs> load{};
  std::array<std::array<double, 3>, kLegs> q_des{};
  for (int leg = 0; leg < kLegs; ++leg) {
    const double side = leg_side(leg);
    const double hip_x = leg_front(leg) * g_.hip_x, hip_y = side * g_.hip_y;
    // Hip velocity commanded by forward speed and turn rate, levelled frame.
    const double leg_vx = cmd.forward_speed - turn * hip_y;
    const double leg_vy = turn * hip_x;
    auto& t = target_[leg];
    if (!trotting_) {
      // Standing: feet under the hips at the commanded splay.
      t = {0, side * cmd.hip_splay, foot_z};
      stance_[leg] = true;
      stance_y_[leg] = t[1];
      load[leg] = 1;
    } else {
      const double lp = std::fmod(phase_ + kPhaseOffset[leg], 1.0);
      const bool stance = lp < c_.duty;
      if (stance && !stance_[leg]) stance_y_[leg] = t[1];
      if (!stance && stance_[leg]) liftoff_[leg] = t;
      stance_[leg] = stance;
      if (stance) {
        // The planted foot moves backwards under the hip; its height settles to the nominal one.
        t[0] -= leg_vx * dt;
        t[1] -= leg_vy * dt;
        t[2] += (foot_z - t[2]) * std::min(1.0, dt / 0.05);
        const double ramp = std::max(c_.feedforward_ramp * c_.duty, 1e-6);
        load[leg] = std::clamp(std::min(lp, c_.duty - lp) / ramp, 0.05, 1.0);
      } else {
        const double s = (lp - c_.duty) / (1 - c_.duty);
        // Raibert placement: half the stance travel ahead, corrected by the velocity error.
        // The hip's own velocity (torso velocity plus rotation), levelled frame: a body tipping
        // about the diagonal of the stance pair moves its hips sideways, and the next pair
        // catches it there.
        const double rx = R[0] * hip_x + R[1] * hip_y, ry = R[3] * hip_x + R[4] * hip_y, rz = R[6] * hip_x + R[7] * hip_y;
        const auto& w = in.angular_velocity;
        const double hvx_w = in.velocity[0] + w[1] * rz - w[2] * ry;
        const double hvy_w = in.velocity[1] + w[2] * rx - w[0] * rz;
        const double hvx = cy * hvx_w + sy * hvy_w, hvy = -sy * hvx_w + cy * hvy_w;
        double x_td = leg_vx * stance_time / 2 + c_.raibert_gain * (hvx - leg_vx);
        double y_td = side * cmd.hip_splay + leg_vy * stance_time / 2 + c_.raibert_gain * (hvy - leg_vy);
        x_td = std::clamp(x_td, -0.22, 0.22);
        y_td = side > 0 ? std::clamp(y_td, 0.0, 0.3) : std::clamp(y_td, -0.3, 0.0);
        const double blend = (1 - std::cos(M_PI * s)) / 2;
        const double lift = std::sin(M_PI * s);
        const auto& l = liftoff_[leg];
        t[0] = l[0] + (x_td - l[0]) * blend;
        t[1] = l[1] + (y_td - l[1]) * blend;
        // sin^2 lift: zero vertical speed at lift-off and touchdown.
        t[2] = l[2] + (foot_z - l[2]) * blend + cmd.step_height * lift * lift;
      }
    }
    // Posture: the target is placed below where this hip would be with the torso level, so a
    // leg under a raised hip shortens and one under a lowered hip extends, and the stance legs
    // hold the torso level on uneven ground (as legged controllers regulate body attitude).
    // Their restoring roll moment grows with the square of the feet's lateral distance: this
    // is how a wider stance steadies the torso where the feet land at uneven heights.
    const double hip_rise = R[6] * hip_x + R[7] * hip_y;  // world z of the hip above the torso centre
    // Levelled hip frame -> torso frame: p_body = R^T R_yaw t.
    const double wx = cy * t[0] - sy * t[1], wy = sy * t[0] + cy * t[1], wz = t[2] + c_.posture_gain * hip_rise;
    const std::array<double, 3> p{R[0] * wx + R[3] * wy + R[6] * wz, R[1] * wx + R[4] * wy + R[7] * wz,
                                  R[2] * wx + R[5] * wy + R[8] * wz};
    q_des[leg] = leg_inverse_kinematics(g_, p);
  }

  double total_load = 0;
  for (int leg = 0; leg < kLegs; ++leg) total_load += stance_[leg] ? load[leg] : 0;
  const double weight = g_.total_mass() * kGravity;
  std::array<double, kJoints> tau{};
  for (int leg = 0; leg < kLegs; ++leg) {
    // Stance legs push the ground down with their share of the weight: tau = J^T F.
    const double push_z = (stance_[leg] && total_load > 0) ? -weight * load[leg] / total_load : 0;
    for (int k = 0; k < 3; ++k) {
      const int j = 3 * leg + k;
      const double ff = in.foot_jacobian[leg][6 + k] * push_z;
      // Desired joint velocity from the target's motion, so the damping does not brake the sweep.
      const double qd_des = has_previous_ ? std::remainder(q_des[leg][k] - previous_q_des_[j], 2 * M_PI) / dt : 0;
      previous_q_des_[j] = q_des[leg][k];
      const double u = c_.kp * (q_des[leg][k] - in.q[j]) + c_.kd * (qd_des - in.qd[j]) + ff;
      tau[j] = std::clamp(u, -c_.torque_limit, c_.torque_limit);
    }
  }
  has_previous_ = true;
  return tau;
}

}  // namespace crossgait::sim
