#include "crossgait/ros/node.h"

#include <ros/callback_queue.h>
#include <ros/ros.h>
#include <topic_tools/shape_shifter.h>
#include <yaml-cpp/yaml.h>

#include <cmath>
#include <cstdio>
#include <limits>
#include <mutex>
#include <sstream>
#include <system_error>

#include "crossgait/data/ros1_messages.h"
#include "crossgait/ros/node_status.h"
#include "crossgait/ros/ros_messages.h"
#include "crossgait/runtime/engine.h"
#include "crossgait/util/atomic_file.h"
#include "crossgait/util/check.h"

namespace crossgait::rosnode {
namespace {

namespace fs = std::filesystem;
namespace ros1 = data::ros1;
using runtime::Health;

KeyValue key_value(const std::string& key, const std::string& value) {
  KeyValue kv;
  kv.key = ros1::to_ros(key);
  kv.value = ros1::to_ros(value);
  return kv;
}

}  // namespace

void init_ros(const std::string& node_name, const std::vector<std::string>& ros_args) {
  std::vector<std::string> storage{"crossgait"};
  storage.insert(storage.end(), ros_args.begin(), ros_args.end());
  std::vector<char*> argv;
  for (auto& s : storage) argv.push_back(s.data());
  int argc = static_cast<int>(argv.size());
  ros::init(argc, argv.data(), node_name, ros::init_options::NoSigintHandler);
  if (argc > 1) {  // ros::init removes what it understood (name:=value)
    throw RosNodeError(std::string("unknown argument '") + argv[1] +
                       "': ROS arguments are remappings such as /imu:=/robot/imu or __ns:=robot");
  }
}

std::string master_uri() { return ros::master::getURI(); }

Config with_runtime_overrides(const Config& base, const fs::path& overrides) {
  // Parsed alone first, so unknown keys and bad values are reported at their line in the file.
  (void)load_config(overrides);
  const YAML::Node file = YAML::LoadFile(overrides.string());
  YAML::Node merged = YAML::Load(to_yaml(base));
  if (file.IsMap()) {
    for (const auto& section : file) {
      const auto name = section.first.as<std::string>();
      if (name != "runtime" && name != "ros") {
        throw ConfigError(overrides.string() + ": section '" + name +
                          "' cannot be set here: the model's architecture and training come from its "
                          "bundle; this file may hold only runtime: and ros:");
      }
      if (!section.second.IsMap()) continue;
      for (const auto& item : section.second) merged[name][item.first.as<std::string>()] = item.second;
    }
  }
  return parse_config(YAML::Dump(merged), overrides.string() + " over the bundle's config");
}

struct RosNode::Impl {
  Config config;
  NodeOptions options;
  std::unique_ptr<runtime::Engine> engine;
  std::unique_ptr<ros::NodeHandle> nh;
  ros::CallbackQueue camera_queue;
  std::unique_ptr<ros::AsyncSpinner> camera_spinner;
  ros::Subscriber camera_sub, imu_sub, joints_sub;
  ros::Publisher gait_pub, health_pub, diagnostics_pub;
  ros::Timer tick_timer, diagnostics_timer;
  bool running = false;

  // The tick thread's view of what reached the engine (for the tick log).
  double imu_last = std::numeric_limits<double>::quiet_NaN();
  double joints_last = std::numeric_limits<double>::quiet_NaN();
  bool channels_match = false;  // a joint-state message carried every channel the model reads
  runtime::TickOutput last;
  ros::Time last_now;
  bool ticked = false;

  mutable std::mutex counters_mutex;  // the camera thread counts too
  NodeCounters counters;

  std::unique_ptr<TickLog> log;

  void on_camera(const boost::shared_ptr<const topic_tools::ShapeShifter>& msg) {
    {
      std::lock_guard<std::mutex> lock(counters_mutex);
      ++counters.camera_messages;
    }
    const std::string& type = msg->getDataType();
    try {
      data::CameraFrame frame;
      const bool raw = type == "sensor_msgs/Image";
      if (raw) {
        frame = ros1::from_ros(*msg->instantiate<ros1::Image>());
      } else if (type == "sensor_msgs/CompressedImage") {
        frame = ros1::from_ros(*msg->instantiate<ros1::CompressedImage>());
      } else {
        throw std::invalid_argument("it is a " + type +
                                    "; the camera topic must carry sensor_msgs/Image or sensor_msgs/CompressedImage");
      }
      engine->on_camera(frame);
      std::lock_guard<std::mutex> lock(counters_mutex);
      ++(raw ? counters.raw_images : counters.compressed_images);
    } catch (const std::exception& e) {  // conversion, ShapeShifter and deserialisation errors
      uint64_t unusable;
      {
        std::lock_guard<std::mutex> lock(counters_mutex);
        unusable = ++counters.frames_unusable;
      }
      ROS_WARN_THROTTLE(5.0, "camera topic %s: message not usable (%s); %llu unusable so far",
                        config.ros.camera_topic.c_str(), e.what(), static_cast<unsigned long long>(unusable));
    }
  }

  void on_imu(const boost::shared_ptr<const ros1::Imu>& msg) {
    const auto sample = ros1::from_ros(*msg);
    engine->on_imu(sample);
    imu_last = sample.stamp;
    std::lock_guard<std::mutex> lock(counters_mutex);
    ++counters.imu_messages;
  }

  void on_joints(const boost::shared_ptr<const ros1::JointState>& msg) {
    try {
      const auto sample = ros1::from_ros(*msg);
      if (!channels_match) {  // checked until one message carries the model's channels
        const auto why = engine->missing_channels(sample.names);
        if (!why.empty()) {
          ROS_ERROR_THROTTLE(10.0, "joint states topic %s: %s", config.ros.joint_states_topic.c_str(), why.c_str());
        }
        channels_match = why.empty();
      }
      engine->on_joints(sample);
      joints_last = sample.stamp;
      std::lock_guard<std::mutex> lock(counters_mutex);
      ++counters.joint_messages;
    } catch (const std::invalid_argument& e) {
      uint64_t malformed;
      {
        std::lock_guard<std::mutex> lock(counters_mutex);
        malformed = ++counters.joints_malformed;
      }
      ROS_WARN_THROTTLE(5.0, "joint states topic %s: message dropped (%s); %llu so far",
                        config.ros.joint_states_topic.c_str(), e.what(), static_cast<unsigned long long>(malformed));
    }
  }

  void on_tick(const ros::TimerEvent& /*event*/) {
    const ros::Time now = ros::Time::now();
    if (now.isZero()) return;  // simulated time before the first /clock message
    // The timer can fire twice on one /clock value (at the first one, after a jump): one output
    // per instant. Time going backwards (a bag replayed again) does tick: the engine restarts.
    if (ticked && now == last_now) return;
    last_now = now;
    last = engine->tick(now.toSec());
    ticked = true;

    ros1::Vector3Stamped gait;
    gait.header.stamp = now;
    gait.vector.x = last.gait.step_height;
    gait.vector.y = last.gait.hip_splay;
    gait.vector.z = 0;
    gait_pub.publish(gait);
    StringMsg health;
    health.data = ros1::to_ros(runtime::health_name(last.health));
    health_pub.publish(health);

    NodeCounters c;
    {
      std::lock_guard<std::mutex> lock(counters_mutex);
      c = counters;
    }
    log->write(last, c, imu_last, joints_last);
  }

  void on_diagnostics(const ros::TimerEvent& /*event*/) {
    const auto stats = engine->stats();
    NodeCounters c;
    {
      std::lock_guard<std::mutex> lock(counters_mutex);
      c = counters;
    }
    DiagnosticStatus status;
    status.name = ros1::to_ros(ros::this_node::getName() + ": gait adaptation");
    status.hardware_id = ros1::to_ros(ros::this_node::getName());
    status.level = static_cast<int8_t>(ticked ? diagnostic_level(last.health) : DiagnosticLevel::kStale);
    status.message = ros1::to_ros(ticked ? health_sentence(last.health) : "no control tick yet (waiting for ROS time?)");
    for (const auto& [key, value] : diagnostic_values(stats, c, ticked ? &last : nullptr, config.runtime.control_rate_hz)) {
      status.values.push_back(key_value(key, value));
    }
    DiagnosticArray array;
    array.header.stamp = ros::Time::now();
    array.status.push_back(std::move(status));
    diagnostics_pub.publish(array);
  }

  void close_log() {
    if (!log) return;
    if (const auto error = log->close(); !error.empty()) ROS_ERROR("%s", error.c_str());
  }

  void shutdown() {
    if (!running) return;
    running = false;
    tick_timer.stop();
    diagnostics_timer.stop();
    if (camera_spinner) camera_spinner->stop();  // the camera callback uses the engine
    camera_sub.shutdown();
    imu_sub.shutdown();
    joints_sub.shutdown();
    gait_pub.shutdown();
    health_pub.shutdown();
    diagnostics_pub.shutdown();
    nh.reset();
    ros::shutdown();
    close_log();
  }
};

RosNode::RosNode(bundle::ModelBundle bundle, NodeOptions options) : impl_(std::make_unique<Impl>()) {
  Impl& d = *impl_;
  CROSSGAIT_DEMAND(ros::isInitialized(), "RosNode needs init_ros first");
  d.config = bundle.config;
  d.options = std::move(options);
  const auto& r = d.config.ros;
  if (!ros::master::check()) {
    throw RosNodeError("no ROS master answers at " + master_uri() +
                       " (ROS_MASTER_URI): start one with `roscore`, or set ROS_MASTER_URI to the robot's "
                       "master (e.g. export ROS_MASTER_URI=http://robot:11311)");
  }
  d.engine = std::make_unique<runtime::Engine>(std::move(bundle));
  try {
    d.log = std::make_unique<TickLog>(d.options.tick_log);
  } catch (const std::runtime_error& e) {
    throw RosNodeError(e.what());
  }
  d.running = true;
  d.nh = std::make_unique<ros::NodeHandle>();
  const auto hints = ros::TransportHints().tcpNoDelay();
  // Proprioception: deep queues, so a slow tick never loses samples (they are small).
  d.imu_sub = d.nh->subscribe(r.imu_topic, 1000, &Impl::on_imu, &d, hints);
  d.joints_sub = d.nh->subscribe(r.joint_states_topic, 1000, &Impl::on_joints, &d, hints);
  ros::SubscribeOptions camera;
  camera.init<topic_tools::ShapeShifter>(
      r.camera_topic, 2,
      boost::function<void(const boost::shared_ptr<const topic_tools::ShapeShifter>&)>(
          [&d](const boost::shared_ptr<const topic_tools::ShapeShifter>& m) { d.on_camera(m); }));
  camera.callback_queue = &d.camera_queue;
  camera.transport_hints = hints;
  d.camera_sub = d.nh->subscribe(camera);
  d.gait_pub = d.nh->advertise<ros1::Vector3Stamped>(r.gait_topic, 10);
  d.health_pub = d.nh->advertise<StringMsg>(r.health_topic, 10);
  d.diagnostics_pub = d.nh->advertise<DiagnosticArray>(r.diagnostics_topic, 10);
  d.camera_spinner = std::make_unique<ros::AsyncSpinner>(1, &d.camera_queue);
  d.camera_spinner->start();
  d.tick_timer = d.nh->createTimer(ros::Duration(1.0 / d.config.runtime.control_rate_hz), &Impl::on_tick, &d);
  d.diagnostics_timer = d.nh->createTimer(ros::Duration(1.0 / r.diagnostics_rate_hz), &Impl::on_diagnostics, &d);
  ROS_INFO("crossgait node: %s, %s, %s in; %s at %g Hz, %s, %s out%s", r.camera_topic.c_str(), r.imu_topic.c_str(),
           r.joint_states_topic.c_str(), r.gait_topic.c_str(), d.config.runtime.control_rate_hz,
           r.health_topic.c_str(), r.diagnostics_topic.c_str(),
           ros::Time::isSimTime() ? "; simulated time (/use_sim_time): ticks follow /clock" : "");
}

RosNode::~RosNode() {
  impl_->shutdown();
  impl_->close_log();
}

void RosNode::spin(const std::atomic<bool>& stop) {
  while (!stop.load() && ros::ok()) ros::getGlobalCallbackQueue()->callAvailable(ros::WallDuration(0.02));
  impl_->shutdown();
}

NodeCounters RosNode::counters() const {
  std::lock_guard<std::mutex> lock(impl_->counters_mutex);
  return impl_->counters;
}

}  // namespace crossgait::rosnode
