#include "crossgait/data/ros1_messages.h"

#include <stdexcept>

namespace crossgait::data::ros1 {

ImuSample from_ros(const Imu& msg) {
  ImuSample s;
  s.stamp = to_seconds(msg.header.stamp);
  const auto& a = msg.linear_acceleration;
  const auto& w = msg.angular_velocity;
  s.linear_acceleration = {a.x, a.y, a.z};
  s.angular_velocity = {w.x, w.y, w.z};
  return s;
}

JointStateSample from_ros(const JointState& msg) {
  if (!msg.effort.empty() && msg.effort.size() != msg.name.size()) {
    throw std::invalid_argument(std::to_string(msg.effort.size()) + " efforts for " +
                                std::to_string(msg.name.size()) + " joint names");
  }
  JointStateSample s;
  s.stamp = to_seconds(msg.header.stamp);
  s.names.reserve(msg.name.size());
  for (const auto& n : msg.name) s.names.push_back(from_ros(n));
  s.effort.assign(msg.effort.begin(), msg.effort.end());
  return s;
}

CameraFrame from_ros(const Image& msg) {
  return {to_seconds(msg.header.stamp),
          raw_image_to_rgb(from_ros(msg.encoding), msg.width, msg.height, msg.step, msg.data.data(), msg.data.size())};
}

CameraFrame from_ros(const CompressedImage& msg) {
  return {to_seconds(msg.header.stamp), compressed_image_to_rgb(from_ros(msg.format), msg.data.data(), msg.data.size())};
}

GaitSample from_ros(const Vector3Stamped& msg) {
  return {to_seconds(msg.header.stamp), msg.vector.x, msg.vector.y};
}

}  // namespace crossgait::data::ros1
