// The ROS 2 node (`crossgait node --ros2`): the same engine, config, health and fallbacks as the
// ROS 1 node (node.h), on Eclipse Cyclone DDS with ROS 2's wire conventions, so that ROS 2
// robots (rmw_fastrtps, rmw_cyclonedds) talk to it without a ROS 2 installation here:
//
//   - a ROS name /imu is the DDS topic rt/imu; a type sensor_msgs/msg/Imu is the DDS type
//     sensor_msgs::msg::dds_::Imu_ (ros2/design, "Topic and Service name mapping to DDS"); the
//     layouts are ROS 2's (ros2_msgs.idl), encoded XCDR1 little-endian;
//   - the DDS domain is ROS_DOMAIN_ID (default 0);
//   - in (ros.camera_topic, ros.imu_topic, ros.joint_states_topic): best effort, keep last,
//     volatile, as ROS 2's sensor-data profile, which also matches reliable publishers; the
//     camera topic is read as sensor_msgs/msg/Image and as CompressedImage at once, whichever
//     the publisher offers;
//   - out (ros.gait_topic: geometry_msgs/msg/Vector3Stamped; ros.health_topic: std_msgs/msg/
//     String; ros.diagnostics_topic: diagnostic_msgs/msg/DiagnosticArray): reliable, keep last
//     10, volatile, ROS 2's default profile;
//   - use_sim_time: ticks follow /clock (rosgraph_msgs/msg/Clock), as `ros2 bag play --clock`
//     publishes it; else the system clock (ROS 2's ROS time without a clock source).
//
// Discovery follows Cyclone's configuration (CYCLONEDDS_URI): on a network without multicast,
// unicast peers (docs/ros.md). Cyclone stays private to this file's implementation.
#pragma once

#include <atomic>
#include <filesystem>
#include <memory>
#include <stdexcept>
#include <string>

#include "crossgait/bundle/model_bundle.h"
#include "crossgait/ros/node_status.h"

namespace crossgait::ros2node {

// The participant could not be created, a topic name is not a ROS 2 name, ROS_DOMAIN_ID is not
// a domain: the message says what to fix.
class Ros2NodeError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// "/imu" -> "rt/imu", "camera/image_raw" -> "rt/camera/image_raw"; Ros2NodeError for names ROS
// 2 refuses (empty, "//", a trailing "/", characters other than [A-Za-z0-9_/]).
std::string dds_topic_name(const std::string& ros_name);

// ROS_DOMAIN_ID, 0 when unset; Ros2NodeError unless an integer in [0, 232].
int domain_id_from_environment();

struct Ros2NodeOptions {
  std::filesystem::path tick_log;  // as the ROS 1 node's (node_status.h); "": none
  bool use_sim_time = false;       // ticks follow /clock
  int domain_id = -1;              // -1: domain_id_from_environment()
};

class Ros2Node {
 public:
  Ros2Node(bundle::ModelBundle bundle, Ros2NodeOptions options = {});
  ~Ros2Node();
  Ros2Node(const Ros2Node&) = delete;
  Ros2Node& operator=(const Ros2Node&) = delete;

  // Runs the ticks, the sensor readers and the diagnostics until `stop` is set, then closes
  // the tick log.
  void spin(const std::atomic<bool>& stop);
  rosnode::NodeCounters counters() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace crossgait::ros2node
