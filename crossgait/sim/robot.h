// The simulated quadruped: a Ghost Vision 60-sized robot of our own design (about 52 kg, 12
// actuated joints), its joint order, its MJCF and the leg inverse kinematics.
#pragma once

#include <array>
#include <string>
#include <vector>

namespace crossgait::sim {

// Dimensions and masses (m, kg).
struct RobotGeometry {
  double torso_half_length = 0.40, torso_half_width = 0.10, torso_half_height = 0.07;
  double torso_mass = 36.0;
  double hip_x = 0.32, hip_y = 0.13;  // hip abduction axes relative to the torso centre
  double thigh_length = 0.30, shank_length = 0.30;
  double hip_mass = 1.5, thigh_mass = 1.8, shank_mass = 0.5, foot_mass = 0.2;
  double foot_radius = 0.025;
  double camera_x = 0.42, camera_z = 0.03;  // front camera on the torso
  double camera_pitch_deg = 35;             // below the horizon
  double camera_fovy_deg = 70;
  double total_mass() const { return torso_mass + 4 * (hip_mass + thigh_mass + shank_mass + foot_mass); }
};

// Legs in joint order: front left, front right, rear left, rear right.
constexpr int kLegs = 4;
constexpr int kJoints = 12;
const std::array<const char*, kLegs>& leg_names();  // "FL", "FR", "RL", "RR"
// The 12 joint names in the fixed order of JointStateSample and of the time-series channels:
// for each leg in leg_names() order, <leg>_hip_abduction, <leg>_hip_flexion, <leg>_knee.
const std::vector<std::string>& joint_names();
// +1 for left legs, -1 for right legs; +1 front, -1 rear.
double leg_side(int leg);
double leg_front(int leg);

// The robot's MJCF <body> (torso with free joint, legs, IMU site, camera) placed at `z`; meant to
// be pasted into a <worldbody>. Also its <actuator> and <sensor> blocks.
std::string robot_body_mjcf(const RobotGeometry& g, double z);
std::string robot_actuator_mjcf();
std::string robot_sensor_mjcf();

// Leg inverse kinematics in the torso frame. `foot` is the foot centre relative to the hip
// abduction axis origin (x forward, y left, z up). Returns (abduction, flexion, knee) in rad,
// knee bent backwards (knee < 0). Targets out of reach are pulled onto the reachable sphere.
std::array<double, 3> leg_inverse_kinematics(const RobotGeometry& g, const std::array<double, 3>& foot);
// The forward kinematics matching it (for tests and the controller's bookkeeping).
std::array<double, 3> leg_forward_kinematics(const RobotGeometry& g, const std::array<double, 3>& q);

}  // namespace crossgait::sim
