#include "crossgait/ros/ros2_replay.h"

#include <chrono>
#include <cmath>
#include <thread>
#include <vector>

#include "crossgait/ros/ros2_dds.h"

namespace crossgait::ros2node {

namespace {

using detail::check;
using detail::time_of;

struct Stopped {};  // thrown from the reader's callbacks to end the replay early

bool has_type(const std::string& type, const std::string& name) {
  // ROS 2 types are pkg/msg/Name, ROS 1 types pkg/Name.
  const auto slash = type.find('/');
  return slash != std::string::npos && type.substr(0, slash) == "sensor_msgs" &&
         type.substr(type.rfind('/') + 1) == name;
}

// The recording's topic of that type (the first one), or "" if it has none.
std::string topic_of_type(const std::vector<data::TopicInfo>& topics, const std::string& name) {
  for (const auto& t : topics) {
    if (has_type(t.type, name)) return t.name;
  }
  return "";
}

}  // namespace

ReplayReport replay_recording(const std::filesystem::path& file, const ReplayOptions& options,
                              const std::atomic<bool>& stop, const std::function<void(const ReplayReport&)>& on_progress) {
  if (options.rate < 0 || !std::isfinite(options.rate)) throw Ros2NodeError("--rate must be >= 0 (0: as fast as possible)");
  if (!(options.clock_hz > 0)) throw Ros2NodeError("--clock-hz must be > 0");
  auto reader = data::open_recording(file);
  const auto topics = reader->topics();
  ReplayReport report;
  auto& names = report.topics;
  names.camera = options.camera_topic;
  names.imu = options.imu_topic;
  names.joints = options.joints_topic;
  if (names.camera.empty()) names.camera = topic_of_type(topics, "Image");
  if (names.camera.empty()) names.camera = topic_of_type(topics, "CompressedImage");
  if (names.imu.empty()) names.imu = topic_of_type(topics, "Imu");
  if (names.joints.empty()) names.joints = topic_of_type(topics, "JointState");
  names.gait.clear();
  if (names.imu.empty() || names.joints.empty()) {
    std::string list;
    for (const auto& t : topics) list += (list.empty() ? "" : ", ") + t.name + " (" + t.type + ")";
    throw data::RecordingError(file.string() + ": no " + (names.imu.empty() ? "sensor_msgs Imu" : "sensor_msgs JointState") +
                               " topic to replay (it has: " + list + ")");
  }

  const int domain = options.domain_id >= 0 ? options.domain_id : domain_id_from_environment();
  detail::MatchLog match_log;  // outlives the participant
  const dds_entity_t participant = detail::create_participant(domain);
  struct Delete {
    dds_entity_t p;
    ~Delete() { dds_delete(p); }
  } delete_participant{participant};
  const auto qos = detail::make_qos(true, 100, true);
  const auto writer = [&](const dds_topic_descriptor_t* type, const std::string& ros_name) {
    const auto name = ros_name == "/clock" ? std::string("rt/clock") : dds_topic_name(ros_name);
    const auto t = check(dds_create_topic(participant, type, name.c_str(), nullptr, nullptr), "DDS topic " + name);
    return check(dds_create_writer(participant, t, qos.get(), match_log.listener(ros_name).get()), "DDS writer " + name);
  };
  const dds_entity_t camera_writer = names.camera.empty() ? 0 : writer(&sensor_msgs_msg_dds__Image__desc, names.camera);
  const dds_entity_t imu_writer = writer(&sensor_msgs_msg_dds__Imu__desc, names.imu);
  const dds_entity_t joints_writer = writer(&sensor_msgs_msg_dds__JointState__desc, names.joints);
  const dds_entity_t clock_writer = writer(&rosgraph_msgs_msg_dds__Clock__desc, "/clock");
  std::this_thread::sleep_for(std::chrono::duration<double>(options.delay_s));

  using Clock = std::chrono::steady_clock;
  const auto wall_start = Clock::now();
  bool started = false;
  double next_clock = 0, last_progress = 0;
  // Before the message stamped `t`: wait until its wall time, step /clock up to it.
  const auto advance = [&](double t) {
    if (stop.load()) throw Stopped{};
    if (started && t <= report.last_stamp) return;  // no step back in time
    if (!started) {
      started = true;
      report.first_stamp = t;
      next_clock = t;
      last_progress = t;
    }
    if (options.rate > 0) {
      std::this_thread::sleep_until(wall_start + std::chrono::duration<double>((t - report.first_stamp) / options.rate));
    }
    for (; next_clock <= t; next_clock += 1.0 / options.clock_hz) {
      rosgraph_msgs_msg_dds__Clock_ clock{time_of(next_clock)};
      dds_write(clock_writer, &clock);
      ++report.clock;
    }
    report.last_stamp = t;  // later than any before (see above)
    if (on_progress && t - last_progress >= 1.0) {
      last_progress = t;
      report.wall_s = std::chrono::duration<double>(Clock::now() - wall_start).count();
      on_progress(report);
    }
  };
  data::RecordingVisitor visitor;
  if (camera_writer) {
    visitor.on_camera = [&](data::CameraFrame&& frame) {
      advance(frame.stamp);
      sensor_msgs_msg_dds__Image_ m{};
      m.header.stamp = time_of(frame.stamp);
      m.header.frame_id = const_cast<char*>("camera");
      m.height = static_cast<uint32_t>(frame.rgb.rows);
      m.width = static_cast<uint32_t>(frame.rgb.cols);
      m.encoding = const_cast<char*>("rgb8");
      m.step = static_cast<uint32_t>(frame.rgb.cols * 3);
      const cv::Mat rgb = frame.rgb.isContinuous() ? frame.rgb : frame.rgb.clone();
      m.data = {static_cast<uint32_t>(rgb.total() * 3), static_cast<uint32_t>(rgb.total() * 3), rgb.data, false};
      dds_write(camera_writer, &m);
      ++report.camera;
    };
  }
  visitor.on_imu = [&](const data::ImuSample& s) {
    advance(s.stamp);
    sensor_msgs_msg_dds__Imu_ m{};
    m.header.stamp = time_of(s.stamp);
    m.header.frame_id = const_cast<char*>("imu");
    m.orientation.w = 1;
    m.orientation_covariance[0] = -1;  // ROS: orientation not estimated
    m.angular_velocity = {s.angular_velocity[0], s.angular_velocity[1], s.angular_velocity[2]};
    m.linear_acceleration = {s.linear_acceleration[0], s.linear_acceleration[1], s.linear_acceleration[2]};
    dds_write(imu_writer, &m);
    ++report.imu;
  };
  visitor.on_joints = [&](const data::JointStateSample& s) {
    advance(s.stamp);
    std::vector<char*> joint_names;
    for (const auto& n : s.names) joint_names.push_back(const_cast<char*>(n.c_str()));
    sensor_msgs_msg_dds__JointState_ m{};
    m.header.stamp = time_of(s.stamp);
    m.header.frame_id = const_cast<char*>("");
    m.name = {static_cast<uint32_t>(joint_names.size()), static_cast<uint32_t>(joint_names.size()), joint_names.data(), false};
    auto* effort = const_cast<double*>(s.effort.data());
    m.effort = {static_cast<uint32_t>(s.effort.size()), static_cast<uint32_t>(s.effort.size()), effort, false};
    dds_write(joints_writer, &m);
    ++report.joints;
  };
  try {
    reader->read(names, visitor);
    // The last clock step: the recording's end.
    if (started) {
      rosgraph_msgs_msg_dds__Clock_ clock{time_of(report.last_stamp)};
      dds_write(clock_writer, &clock);
      ++report.clock;
    }
  } catch (const Stopped&) {
  }
  report.wall_s = std::chrono::duration<double>(Clock::now() - wall_start).count();
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // reliable writers: let the last samples go out
  return report;
}

}  // namespace crossgait::ros2node
