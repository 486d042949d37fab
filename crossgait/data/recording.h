// What a robot recording yields, whatever its file format: stamped camera frames, IMU samples
// and joint states, streamed to a visitor in file order (recordings can be far larger than
// memory). Readers: ROS 1 bags (ros1_bag_reader.h), ROS 2 MCAP bags (mcap_reader.h).
#pragma once

#include <opencv2/core.hpp>

#include <array>
#include <cstdint>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace crossgait::data {

// Bad recording input (truncated file, bad CRC, unsupported encoding, missing topic): the
// message names the file (and the offset or topic where it applies) and what to do.
class RecordingError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct CameraFrame {
  double stamp = 0;  // s, from the message header
  cv::Mat rgb;       // 8-bit, 3 channels, RGB order (mono is expanded, BGR converted)
};

struct ImuSample {
  double stamp = 0;                                 // s
  std::array<double, 3> linear_acceleration{};      // m/s^2
  std::array<double, 3> angular_velocity{};         // rad/s
};

// The gait parameters the robot's controller was running, as logged on a gait topic.
struct GaitSample {
  double stamp = 0;       // s
  double step_height = 0;  // m
  double hip_splay = 0;    // m
};

struct JointStateSample {
  double stamp = 0;                // s
  std::vector<std::string> names;  // joint names, as published
  std::vector<double> effort;      // Nm, same order as names (empty if not published)
};

// Topic names to read; defaults follow common ROS drivers and the authors' code.
struct TopicNames {
  std::string camera = "/camera/image_raw";  // sensor_msgs/Image or sensor_msgs/CompressedImage
  std::string imu = "/imu";                  // sensor_msgs/Imu
  std::string joints = "/joint_states";      // sensor_msgs/JointState
  // geometry_msgs/Vector3Stamped, x = step height, y = hip splay (m); empty: not read. Only
  // for recordings whose manifest entry names a gait topic instead of fixed values.
  std::string gait;
};

struct RecordingVisitor {
  std::function<void(CameraFrame&&)> on_camera;
  std::function<void(const ImuSample&)> on_imu;
  std::function<void(const JointStateSample&)> on_joints;
  std::function<void(const GaitSample&)> on_gait = nullptr;
};

struct TopicInfo {
  std::string name;
  std::string type;  // ROS message type, e.g. "sensor_msgs/Imu" (ROS 2: "sensor_msgs/msg/Imu")
  uint64_t message_count = 0;
};

class RecordingReader {
 public:
  virtual ~RecordingReader() = default;
  // The topics the file holds.
  virtual std::vector<TopicInfo> topics() = 0;
  // Streams every message of the wanted topics (the non-empty names) to the visitor, in file (log-time) order.
  // A topic absent from the file, or of an unsupported type, is a RecordingError naming the
  // topic and listing the topics that exist.
  virtual void read(const TopicNames& topics, const RecordingVisitor& visitor) = 0;
};

// Raw sensor_msgs/Image pixels (rgb8, bgr8, rgba8, bgra8, mono8; rows `step` bytes apart) as an
// RGB copy. std::invalid_argument saying what is wrong; each reader adds the file and topic.
cv::Mat raw_image_to_rgb(const std::string& encoding, uint32_t width, uint32_t height,
                         uint32_t step, const uint8_t* data, size_t size);

// sensor_msgs/CompressedImage data (format naming jpeg/jpg/png; empty means JPEG, as the
// message documents) as RGB; std::invalid_argument for depth or undecodable data.
cv::Mat compressed_image_to_rgb(const std::string& format, const uint8_t* data, size_t size);

// Opens a recording by content: ROS 1 bag ("#ROSBAG V2.0") or MCAP (magic "\x89MCAP0\r\n").
std::unique_ptr<RecordingReader> open_recording(const std::filesystem::path& file);

}  // namespace crossgait::data
