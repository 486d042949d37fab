// `crossgait replay`: a recording's sensor topics and /clock published on DDS with ROS 2's
// conventions, as `ros2 bag play --clock` would, so that the ROS 2 node (ros2_node.h) can be tried
// on a robot's bag without ROS 2. Reads what `import` reads (MCAP, ROS 1 bags) through the same
// readers; camera frames go out as rgb8 sensor_msgs/msg/Image (a CompressedImage recording is
// republished decoded).
//
// Pacing follows the messages' header stamps (the clock the node sees): a message goes out when
// (stamp - first stamp) / rate of wall time has passed, and /clock steps through the stamps at
// clock_hz before it. QoS: reliable, keep last 100, volatile (ROS 2 publishers' default with a
// deeper queue): best-effort and reliable subscribers both match.
#pragma once

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <functional>

#include "crossgait/data/recording.h"

namespace crossgait::ros2node {

struct ReplayOptions {
  double rate = 1;        // recording seconds per wall second; 0: as fast as possible
  double clock_hz = 200;  // /clock messages per recording second
  double delay_s = 1;     // wall seconds to let subscribers discover the writers first
  int domain_id = -1;     // -1: ROS_DOMAIN_ID, else 0
  // Empty: the recording's (first) topic of that type (sensor_msgs Image, else CompressedImage;
  // Imu; JointState).
  std::string camera_topic, imu_topic, joints_topic;
};

struct ReplayReport {
  data::TopicNames topics;  // what was replayed
  uint64_t camera = 0, imu = 0, joints = 0, clock = 0;
  double first_stamp = 0, last_stamp = 0;  // s
  double wall_s = 0;
};

// Replays `file` until its end or until `stop` is set. data::RecordingError for a bad file or a
// missing topic (listing the topics there are), Ros2NodeError (ros2_node.h) for DDS problems.
// `on_progress` is called about once per recording second.
ReplayReport replay_recording(const std::filesystem::path& file, const ReplayOptions& options,
                              const std::atomic<bool>& stop,
                              const std::function<void(const ReplayReport&)>& on_progress = nullptr);

}  // namespace crossgait::ros2node
