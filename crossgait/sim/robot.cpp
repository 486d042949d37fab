#include "crossgait/sim/robot.h"

#include <algorithm>
#include <cmath>
#include <sstream>

namespace crossgait::sim {

const std::array<const char*, kLegs>& leg_names() {
  static const std::array<const char*, kLegs> names{"FL", "FR", "RL", "RR"};
  return names;
}

const std::vector<std::string>& joint_names() {
  static const std::vector<std::string> names = [] {
    std::vector<std::string> n;
    for (const char* leg : leg_names()) {
      for (const char* joint : {"hip_abduction", "hip_flexion", "knee"}) {
        n.push_back(std::string(leg) + "_" + joint);
      }
    }
    return n;
  }();
  return names;
}

double leg_side(int leg) { return (leg == 0 || leg == 2) ? 1.0 : -1.0; }
double leg_front(int leg) { return leg < 2 ? 1.0 : -1.0; }

std::string robot_body_mjcf(const RobotGeometry& g, double z) {
  std::ostringstream x;
  const double pitch = g.camera_pitch_deg * M_PI / 180;
  x << "<body name=\"torso\" pos=\"0 0 " << z << "\">\n"
    << "  <freejoint name=\"root\"/>\n"
    << "  <geom name=\"torso\" type=\"box\" size=\"" << g.torso_half_length << " " << g.torso_half_width
    << " " << g.torso_half_height << "\" mass=\"" << g.torso_mass << "\" rgba=\"0.15 0.15 0.17 1\"/>\n"
    << "  <site name=\"imu\" pos=\"0 0 0\" size=\"0.01\"/>\n"
    // Camera frame: x right (-y of the torso), y up, looking along -z: forward and down.
    << "  <camera name=\"front\" pos=\"" << g.camera_x << " 0 " << g.camera_z << "\" xyaxes=\"0 -1 0 "
    << std::sin(pitch) << " 0 " << std::cos(pitch) << "\" fovy=\"" << g.camera_fovy_deg << "\"/>\n";
  for (int leg = 0; leg < kLegs; ++leg) {
    const std::string n = leg_names()[leg];
    x << "  <body name=\"" << n << "_hip\" pos=\"" << leg_front(leg) * g.hip_x << " "
      << leg_side(leg) * g.hip_y << " 0\">\n"
      << "    <joint name=\"" << n << "_hip_abduction\" axis=\"1 0 0\" limited=\"true\" range=\"-0.8 0.8\"/>\n"
      << "    <geom type=\"cylinder\" size=\"0.045 0.04\" zaxis=\"1 0 0\" mass=\"" << g.hip_mass
      << "\" rgba=\"0.3 0.3 0.32 1\"/>\n"
      << "    <body name=\"" << n << "_thigh\">\n"
      << "      <joint name=\"" << n << "_hip_flexion\" axis=\"0 1 0\" limited=\"true\" range=\"-2.5 2.5\"/>\n"
      << "      <geom type=\"capsule\" fromto=\"0 0 0 0 0 " << -g.thigh_length << "\" size=\"0.03\" mass=\""
      << g.thigh_mass << "\" rgba=\"0.25 0.25 0.27 1\"/>\n"
      << "      <body name=\"" << n << "_shank\" pos=\"0 0 " << -g.thigh_length << "\">\n"
      << "        <site name=\"" << n << "_knee\" size=\"0.01\"/>\n"
      << "        <joint name=\"" << n << "_knee\" axis=\"0 1 0\" limited=\"true\" range=\"-2.9 -0.05\"/>\n"
      << "        <geom type=\"capsule\" fromto=\"0 0 0 0 0 " << -g.shank_length << "\" size=\"0.018\" mass=\""
      << g.shank_mass << "\" rgba=\"0.35 0.35 0.37 1\"/>\n"
      << "        <geom name=\"" << n << "_foot\" type=\"sphere\" pos=\"0 0 " << -g.shank_length << "\" size=\""
      << g.foot_radius << "\" mass=\"" << g.foot_mass << "\" rgba=\"0.1 0.1 0.1 1\"/>\n"
      << "        <site name=\"" << n << "_foot\" pos=\"0 0 " << -g.shank_length << "\" size=\"0.01\"/>\n"
      << "      </body>\n    </body>\n  </body>\n";
  }
  x << "</body>\n";
  return x.str();
}

std::string robot_actuator_mjcf() {
  std::ostringstream x;
  x << "<actuator>\n";
  for (const auto& j : joint_names()) {
    x << "  <motor name=\"" << j << "\" joint=\"" << j << "\" ctrllimited=\"true\" ctrlrange=\"-200 200\"/>\n";
  }
  x << "</actuator>\n";
  return x.str();
}

std::string robot_sensor_mjcf() {
  return "<sensor>\n  <accelerometer name=\"accelerometer\" site=\"imu\"/>\n"
         "  <gyro name=\"gyro\" site=\"imu\"/>\n</sensor>\n";
}

std::array<double, 3> leg_inverse_kinematics(const RobotGeometry& g, const std::array<double, 3>& foot) {
  const double x = foot[0], y = foot[1], z = foot[2];
  // Abduction turns the leg plane about x; the leg then has length L in that plane.
  const double abduction = std::atan2(y, -z);
  const double in_plane = std::sqrt(y * y + z * z);
  const double l1 = g.thigh_length, l2 = g.shank_length;
  // Planar two-link problem: a (backwards) and b (down) from the hip flexion axis.
  double a = -x, b = in_plane;
  const double reach = std::hypot(a, b), max_reach = 0.995 * (l1 + l2), min_reach = 0.2 * (l1 + l2);
  const double scale = std::clamp(reach, min_reach, max_reach) / std::max(reach, 1e-9);
  a *= scale, b *= scale;
  const double d2 = a * a + b * b;
  const double cos_knee = std::clamp((d2 - l1 * l1 - l2 * l2) / (2 * l1 * l2), -1.0, 1.0);
  const double knee = -std::acos(cos_knee);
  const double flexion = std::atan2(a, b) - std::atan2(l2 * std::sin(knee), l1 + l2 * std::cos(knee));
  return {abduction, flexion, knee};
}

std::array<double, 3> leg_forward_kinematics(const RobotGeometry& g, const std::array<double, 3>& q) {
  const double l1 = g.thigh_length, l2 = g.shank_length;
  const double xp = -l1 * std::sin(q[1]) - l2 * std::sin(q[1] + q[2]);
  const double zp = -l1 * std::cos(q[1]) - l2 * std::cos(q[1] + q[2]);
  return {xp, -zp * std::sin(q[0]), zp * std::cos(q[0])};
}

}  // namespace crossgait::sim
