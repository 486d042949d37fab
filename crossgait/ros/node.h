// The ROS 1 node (`crossgait node`): one runtime Engine (runtime/engine.h) between the robot's
// sensor topics and its gait controller.
//
//   in:  ros.camera_topic        sensor_msgs/Image (rgb8, bgr8, rgba8, bgra8, mono8) or
//                                sensor_msgs/CompressedImage (jpeg, png): the type is taken from
//                                the publisher (topic_tools::ShapeShifter), no setting needed
//        ros.imu_topic           sensor_msgs/Imu
//        ros.joint_states_topic  sensor_msgs/JointState (efforts matched to the model by name)
//   out: ros.gait_topic          geometry_msgs/Vector3Stamped, x = step height, y = hip splay (m),
//                                z = 0, header.stamp = the tick's ROS time; every control tick
//        ros.health_topic        std_msgs/String, the engine's health name; every control tick
//        ros.diagnostics_topic   diagnostic_msgs/DiagnosticArray at ros.diagnostics_rate_hz
//
// Ticks run on a ros::Timer at runtime.control_rate_hz in ROS time, so with /use_sim_time and a
// /clock (rosbag play --clock) the node runs on the bag's clock. IMU, joint-state and timer
// callbacks share one thread (the engine's proprioception buffer is single-threaded, and a tick
// then sees exactly the samples delivered before it); camera messages are converted on a second
// thread, so decoding a JPEG never delays a tick, and encoded by the engine's vision thread.
// A camera message the node cannot use (an encoding it does not read, a broken JPEG, another
// message type) is counted and warned about (throttled), never fatal.
#pragma once

#include <atomic>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "crossgait/bundle/model_bundle.h"
#include "crossgait/config/config.h"
#include "crossgait/ros/node_status.h"

namespace crossgait::rosnode {

class RosNodeError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct NodeOptions {
  // A CSV line per tick (its inputs and outputs: docs/ros.md), written to `<file>.partial` and
  // renamed to `file` when the node stops; "": none.
  std::filesystem::path tick_log;
};

// ros::init with `node_name` and ROS's own command-line arguments (remappings like
// /imu:=/robot/imu, __name:=..., __ns:=...); roscpp's SIGINT handler is not installed (the
// caller handles Ctrl-C).
void init_ros(const std::string& node_name, const std::vector<std::string>& ros_args);

// The master the node talks to (ROS_MASTER_URI or a __master:= remapping); valid after init_ros.
std::string master_uri();

// `base` with its runtime: and ros: sections overlaid by the YAML file `overrides` (keys not in
// the file keep base's values). Any other top-level section is a ConfigError naming the file:
// the model's architecture comes from its bundle.
Config with_runtime_overrides(const Config& base, const std::filesystem::path& overrides);

class RosNode {
 public:
  // Subscribes and advertises per bundle.config.ros, and builds the engine per
  // bundle.config.runtime. init_ros first; RosNodeError naming ROS_MASTER_URI if no master answers.
  RosNode(bundle::ModelBundle bundle, NodeOptions options = {});
  ~RosNode();
  RosNode(const RosNode&) = delete;
  RosNode& operator=(const RosNode&) = delete;

  // Runs the callbacks until `stop` is set or ROS shuts down, then shuts ROS down and closes
  // the tick log.
  void spin(const std::atomic<bool>& stop);

  NodeCounters counters() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace crossgait::rosnode
