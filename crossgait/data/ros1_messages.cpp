#include "crossgait/data/ros1_messages.h"

#include <cmath>
#include <stdexcept>
#include <string>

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

ros::Time to_ros_time(double stamp) {
  if (!std::isfinite(stamp) || stamp < 0 || stamp >= 4294967296.0) {
    throw std::invalid_argument("stamp " + std::to_string(stamp) +
                                " s is outside ROS time's range [0, 2^32) s");
  }
  const double whole = std::floor(stamp);
  auto sec = static_cast<uint64_t>(whole);
  auto nsec = static_cast<uint64_t>(std::llround((stamp - whole) * 1e9));
  if (nsec >= 1'000'000'000) {  // rounded up to the next second
    ++sec;
    nsec -= 1'000'000'000;
  }
  if (sec > UINT32_MAX) {
    throw std::invalid_argument("stamp " + std::to_string(stamp) +
                                " s rounds past ROS time's range");
  }
  return ros::Time(static_cast<uint32_t>(sec), static_cast<uint32_t>(nsec));
}

Imu to_ros(const ImuSample& sample) {
  Imu msg;
  msg.header.stamp = to_ros_time(sample.stamp);
  msg.orientation_covariance[0] = -1;  // "orientation not estimated", per sensor_msgs/Imu
  const auto& a = sample.linear_acceleration;
  const auto& w = sample.angular_velocity;
  msg.linear_acceleration.x = a[0];
  msg.linear_acceleration.y = a[1];
  msg.linear_acceleration.z = a[2];
  msg.angular_velocity.x = w[0];
  msg.angular_velocity.y = w[1];
  msg.angular_velocity.z = w[2];
  return msg;
}

JointState to_ros(const JointStateSample& sample) {
  JointState msg;
  msg.header.stamp = to_ros_time(sample.stamp);
  msg.name.reserve(sample.names.size());
  for (const auto& n : sample.names) msg.name.push_back(to_ros(n));
  msg.effort.assign(sample.effort.begin(), sample.effort.end());
  return msg;
}

}  // namespace crossgait::data::ros1
