#include "crossgait/data/ros2_messages.h"

#include <array>
#include <sstream>
#include <stdexcept>
#include <string>

namespace crossgait::data::ros2 {

namespace {

// std_msgs/msg/Header: builtin_interfaces/Time (int32 sec, uint32 nanosec), then frame_id.
double read_header_stamp(CdrReader& cdr) {
  const auto sec = cdr.read<int32_t>("header.stamp.sec");
  const auto nanosec = cdr.read<uint32_t>("header.stamp.nanosec");
  cdr.string("header.frame_id");
  return static_cast<double>(sec) + static_cast<double>(nanosec) * 1e-9;
}

template <class... Args>
std::string cat(const Args&... args) {
  std::ostringstream out;
  (out << ... << args);
  return out.str();
}

}  // namespace

ImuSample decode_imu(Bytes data) {
  CdrReader cdr(data);
  ImuSample sample;
  sample.stamp = read_header_stamp(cdr);
  std::array<double, 9> unused{};
  cdr.doubles(unused.data(), 4, "orientation");
  cdr.doubles(unused.data(), 9, "orientation_covariance");
  cdr.doubles(sample.angular_velocity.data(), 3, "angular_velocity");
  cdr.doubles(unused.data(), 9, "angular_velocity_covariance");
  cdr.doubles(sample.linear_acceleration.data(), 3, "linear_acceleration");
  cdr.doubles(unused.data(), 9, "linear_acceleration_covariance");
  return sample;
}

JointStateSample decode_joint_state(Bytes data) {
  CdrReader cdr(data);
  JointStateSample sample;
  sample.stamp = read_header_stamp(cdr);
  const uint32_t names = cdr.count("name", sizeof(uint32_t));
  sample.names.reserve(names);
  for (uint32_t i = 0; i < names; ++i) sample.names.push_back(cdr.string("name"));
  cdr.double_sequence("position");
  cdr.double_sequence("velocity");
  sample.effort = cdr.double_sequence("effort");
  if (!sample.effort.empty() && sample.effort.size() != sample.names.size()) {
    throw CdrError(cat(sample.effort.size(), " efforts for ", sample.names.size(),
                        " joint names (effort must match name, or be empty)"));
  }
  return sample;
}

GaitSample decode_gait(Bytes data) {
  CdrReader cdr(data);
  GaitSample sample;
  sample.stamp = read_header_stamp(cdr);
  std::array<double, 3> v{};
  cdr.doubles(v.data(), 3, "vector");
  sample.step_height = v[0];
  sample.hip_splay = v[1];
  return sample;
}

CameraFrame decode_image(Bytes data) {
  CdrReader cdr(data);
  CameraFrame frame;
  frame.stamp = read_header_stamp(cdr);
  const auto height = cdr.read<uint32_t>("height");
  const auto width = cdr.read<uint32_t>("width");
  const std::string encoding = cdr.string("encoding");
  cdr.read<uint8_t>("is_bigendian");  // only 8-bit encodings are read: byte order is moot
  const auto step = cdr.read<uint32_t>("step");
  const Bytes pixels = cdr.octet_sequence("data");
  try {
    frame.rgb = raw_image_to_rgb(encoding, width, height, step, pixels.data(), pixels.size());
  } catch (const std::invalid_argument& e) {
    throw CdrError(e.what());
  }
  return frame;
}

CameraFrame decode_compressed_image(Bytes data) {
  CdrReader cdr(data);
  CameraFrame frame;
  frame.stamp = read_header_stamp(cdr);
  const std::string format = cdr.string("format");
  const Bytes bytes = cdr.octet_sequence("data");
  try {
    frame.rgb = compressed_image_to_rgb(format, bytes.data(), bytes.size());
  } catch (const std::invalid_argument& e) {
    throw CdrError(e.what());
  }
  return frame;
}

}  // namespace crossgait::data::ros2
