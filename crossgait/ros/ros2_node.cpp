#include "crossgait/ros/ros2_node.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <mutex>
#include <thread>

#include "crossgait/ros/ros2_dds.h"
#include "crossgait/runtime/engine.h"

namespace crossgait::ros2node {

using rosnode::NodeCounters;

std::string dds_topic_name(const std::string& ros_name) {
  const auto bad = [&](const std::string& why) {
    return Ros2NodeError("topic '" + ros_name + "' is not a ROS 2 topic name (" + why +
                         "): use names like /imu or /camera/image_raw");
  };
  if (ros_name.empty()) throw bad("empty");
  if (ros_name.back() == '/') throw bad("it ends in '/'");
  if (ros_name.find("//") != std::string::npos) throw bad("'//'");
  for (char c : ros_name) {
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '/')) {
      throw bad(std::string("the character '") + c + "'");
    }
  }
  return "rt" + std::string(ros_name.front() == '/' ? "" : "/") + ros_name;
}

int domain_id_from_environment() {
  const char* text = std::getenv("ROS_DOMAIN_ID");
  if (!text || !*text) return 0;
  char* end = nullptr;
  const long id = std::strtol(text, &end, 10);
  if (*end != '\0' || id < 0 || id > 232) {
    throw Ros2NodeError(std::string("ROS_DOMAIN_ID='") + text + "' is not a ROS 2 domain: an integer in [0, 232]");
  }
  return static_cast<int>(id);
}

namespace {

using detail::check;
using detail::seconds_of;
using detail::time_of;
using detail::wall_now;

// A warning at most every `period` seconds, with the count so far.
class Throttle {
 public:
  explicit Throttle(double period) : period_(period) {}
  bool ready() {
    const double now = wall_now();
    if (now - last_ < period_) return false;
    last_ = now;
    return true;
  }

 private:
  double period_, last_ = -1e300;
};

// Takes every sample available on `reader` and hands the valid ones to `handle` (loaned, no copy).
template <class T, class F>
void take_all(dds_entity_t reader, F&& handle) {
  constexpr int kBatch = 64;
  while (true) {
    void* samples[kBatch] = {};
    dds_sample_info_t infos[kBatch];
    const int n = dds_take(reader, samples, infos, kBatch, kBatch);
    if (n <= 0) return;
    for (int i = 0; i < n; ++i) {
      if (infos[i].valid_data) handle(*static_cast<const T*>(samples[i]));
    }
    dds_return_loan(reader, samples, n);
    if (n < kBatch) return;
  }
}

}  // namespace

struct Ros2Node::Impl {
  Config config;
  Ros2NodeOptions options;
  std::unique_ptr<runtime::Engine> engine;
  dds_entity_t participant = 0;
  dds_entity_t imu_reader = 0, joints_reader = 0, clock_reader = 0, raw_reader = 0, compressed_reader = 0;
  dds_entity_t gait_writer = 0, health_writer = 0, diagnostics_writer = 0;
  dds_entity_t camera_stop = 0;  // guard condition that ends the camera thread
  std::thread camera_thread;
  detail::MatchLog match_log;  // the listeners' labels: a member, so it outlives ~Impl's dds_delete

  // Tick-thread state.
  double sim_now = std::numeric_limits<double>::quiet_NaN();  // the last /clock time
  double imu_last = std::numeric_limits<double>::quiet_NaN(), joints_last = imu_last;
  bool channels_match = false;
  runtime::TickOutput last;
  std::unique_ptr<rosnode::TickLog> log;

  mutable std::mutex counters_mutex;  // the camera thread counts too
  NodeCounters counters;
  Throttle camera_warning{5.0}, joints_warning{5.0}, channels_warning{10.0};

  ~Impl() {
    if (camera_stop > 0) dds_set_guardcondition(camera_stop, true);
    if (camera_thread.joinable()) camera_thread.join();
    if (participant > 0) dds_delete(participant);  // and every entity it holds
  }

  double now() const { return options.use_sim_time ? sim_now : wall_now(); }

  void on_imu(const sensor_msgs_msg_dds__Imu_& m) {
    const data::ImuSample s{seconds_of(m.header.stamp),
                            {m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z},
                            {m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z}};
    engine->on_imu(s);
    imu_last = s.stamp;
    std::lock_guard<std::mutex> lock(counters_mutex);
    ++counters.imu_messages;
  }

  void on_joints(const sensor_msgs_msg_dds__JointState_& m) {
    data::JointStateSample s;
    s.stamp = seconds_of(m.header.stamp);
    for (uint32_t i = 0; i < m.name._length; ++i) s.names.emplace_back(m.name._buffer[i] ? m.name._buffer[i] : "");
    s.effort.assign(m.effort._buffer, m.effort._buffer + m.effort._length);
    if (!channels_match) {  // checked until one message carries the model's channels
      const auto why = engine->missing_channels(s.names);
      if (!why.empty() && channels_warning.ready()) spdlog::error("joint states topic {}: {}", config.ros.joint_states_topic, why);
      channels_match = why.empty();
    }
    try {
      engine->on_joints(s);
    } catch (const std::invalid_argument& e) {
      uint64_t malformed;
      {
        std::lock_guard<std::mutex> lock(counters_mutex);
        malformed = ++counters.joints_malformed;
      }
      if (joints_warning.ready()) {
        spdlog::warn("joint states topic {}: message dropped ({}); {} so far", config.ros.joint_states_topic, e.what(), malformed);
      }
      return;
    }
    joints_last = s.stamp;
    std::lock_guard<std::mutex> lock(counters_mutex);
    ++counters.joint_messages;
  }

  // Hands a decoded frame to the engine, or counts and warns (throttled) about one it cannot use.
  template <class Decode>
  void on_camera(bool raw, const char* what, Decode&& decode) {
    {
      std::lock_guard<std::mutex> lock(counters_mutex);
      ++counters.camera_messages;
    }
    try {
      const data::CameraFrame frame = decode();
      engine->on_camera(frame);
      std::lock_guard<std::mutex> lock(counters_mutex);
      ++(raw ? counters.raw_images : counters.compressed_images);
    } catch (const std::invalid_argument& e) {
      uint64_t unusable;
      {
        std::lock_guard<std::mutex> lock(counters_mutex);
        unusable = ++counters.frames_unusable;
      }
      if (camera_warning.ready()) {
        spdlog::warn("camera topic {} ({}): message not usable ({}); {} unusable so far", config.ros.camera_topic, what,
                     e.what(), unusable);
      }
    }
  }

  // The camera's own thread: decoding a JPEG never delays a tick.
  void camera_loop() {
    const dds_entity_t waitset = dds_create_waitset(participant);
    const dds_entity_t raw_ready = dds_create_readcondition(raw_reader, DDS_ANY_STATE);
    const dds_entity_t compressed_ready = dds_create_readcondition(compressed_reader, DDS_ANY_STATE);
    dds_waitset_attach(waitset, raw_ready, 0);
    dds_waitset_attach(waitset, compressed_ready, 0);
    dds_waitset_attach(waitset, camera_stop, 0);
    while (true) {
      dds_waitset_wait(waitset, nullptr, 0, DDS_MSECS(100));
      bool stop = false;
      dds_read_guardcondition(camera_stop, &stop);
      if (stop) break;
      take_all<sensor_msgs_msg_dds__Image_>(raw_reader, [&](const sensor_msgs_msg_dds__Image_& m) {
        on_camera(true, "sensor_msgs/msg/Image", [&] {
          return data::CameraFrame{seconds_of(m.header.stamp),
                                   data::raw_image_to_rgb(m.encoding ? m.encoding : "", m.width, m.height, m.step,
                                                          m.data._buffer, m.data._length)};
        });
      });
      take_all<sensor_msgs_msg_dds__CompressedImage_>(compressed_reader, [&](const sensor_msgs_msg_dds__CompressedImage_& m) {
        on_camera(false, "sensor_msgs/msg/CompressedImage", [&] {
          return data::CameraFrame{seconds_of(m.header.stamp),
                                   data::compressed_image_to_rgb(m.format ? m.format : "", m.data._buffer, m.data._length)};
        });
      });
    }
    dds_delete(waitset);
  }

  void tick(double t) {
    last = engine->tick(t);
    geometry_msgs_msg_dds__Vector3Stamped_ gait{};
    gait.header.stamp = time_of(t);
    gait.header.frame_id = const_cast<char*>("");
    gait.vector = {last.gait.step_height, last.gait.hip_splay, 0.0};
    dds_write(gait_writer, &gait);
    std_msgs_msg_dds__String_ health{const_cast<char*>(runtime::health_name(last.health))};
    dds_write(health_writer, &health);
    log->write(last, snapshot(), imu_last, joints_last);
  }

  NodeCounters snapshot() const {
    std::lock_guard<std::mutex> lock(counters_mutex);
    return counters;
  }

  // Called right after tick(t): the diagnostics report what that tick saw.
  void publish_diagnostics(double t) {
    const auto values = rosnode::diagnostic_values(engine->stats(), snapshot(), &last, config.runtime.control_rate_hz);
    std::vector<diagnostic_msgs_msg_dds__KeyValue_> kv;
    for (const auto& [key, value] : values) kv.push_back({const_cast<char*>(key.c_str()), const_cast<char*>(value.c_str())});
    const std::string name = config.ros.node_name + ": gait adaptation";
    diagnostic_msgs_msg_dds__DiagnosticStatus_ status{};
    status.level = static_cast<uint8_t>(rosnode::diagnostic_level(last.health));
    status.name = const_cast<char*>(name.c_str());
    status.message = const_cast<char*>(rosnode::health_sentence(last.health));
    status.hardware_id = const_cast<char*>(config.ros.node_name.c_str());
    status.values = {static_cast<uint32_t>(kv.size()), static_cast<uint32_t>(kv.size()), kv.data(), false};
    diagnostic_msgs_msg_dds__DiagnosticArray_ array{};
    array.header.stamp = time_of(t);
    array.header.frame_id = const_cast<char*>("");
    array.status = {1, 1, &status, false};
    dds_write(diagnostics_writer, &array);
  }
};

Ros2Node::Ros2Node(bundle::ModelBundle bundle, Ros2NodeOptions options) : impl_(std::make_unique<Impl>()) {
  Impl& d = *impl_;
  d.config = bundle.config;
  d.options = std::move(options);
  const auto& r = d.config.ros;
  const int domain = d.options.domain_id >= 0 ? d.options.domain_id : domain_id_from_environment();
  // Names first: a bad name is an error before anything is created.
  const auto camera = dds_topic_name(r.camera_topic), imu = dds_topic_name(r.imu_topic),
             joints = dds_topic_name(r.joint_states_topic), gait = dds_topic_name(r.gait_topic),
             health = dds_topic_name(r.health_topic), diagnostics = dds_topic_name(r.diagnostics_topic);

  d.engine = std::make_unique<runtime::Engine>(std::move(bundle));
  try {
    d.log = std::make_unique<rosnode::TickLog>(d.options.tick_log);
  } catch (const std::runtime_error& e) {
    throw Ros2NodeError(e.what());
  }
  d.participant = detail::create_participant(domain);
  spdlog::info("crossgait ROS 2 node on DDS domain {} (Cyclone DDS): {}, {}, {} in; {} at {} Hz, {}, {} out{}", domain,
               r.camera_topic, r.imu_topic, r.joint_states_topic, r.gait_topic, d.config.runtime.control_rate_hz,
               r.health_topic, r.diagnostics_topic, d.options.use_sim_time ? "; use_sim_time: ticks follow /clock" : "");
  const auto topic = [&](const dds_topic_descriptor_t* type, const std::string& name) {
    return check(dds_create_topic(d.participant, type, name.c_str(), nullptr, nullptr), "DDS topic " + name);
  };
  const auto deep = detail::make_qos(false, 1000, false), shallow = detail::make_qos(false, 2, false),
             clock_qos = detail::make_qos(false, 10, false), out = detail::make_qos(true, 10, true);
  // What an incompatible peer is told this node's side is (make_qos's profiles).
  const auto described = [](int depth, bool writer) {
    return std::string(writer ? "reliable" : "best-effort") + ", volatile, keep-last " + std::to_string(depth) +
           ", shared ownership, " + (writer ? "XCDR1" : "XCDR1 or XCDR2");
  };
  const auto reader = [&](const dds_topic_descriptor_t* type, const std::string& name, const detail::Qos& qos, int depth,
                          const std::string& label) {
    return check(dds_create_reader(d.participant, topic(type, name), qos.get(),
                                   d.match_log.listener(label, described(depth, false)).get()),
                 name);
  };
  const auto writer = [&](const dds_topic_descriptor_t* type, const std::string& name, const std::string& label) {
    return check(dds_create_writer(d.participant, topic(type, name), out.get(),
                                   d.match_log.listener(label, described(10, true)).get()),
                 name);
  };
  d.imu_reader = reader(&sensor_msgs_msg_dds__Imu__desc, imu, deep, 1000, r.imu_topic);
  d.joints_reader = reader(&sensor_msgs_msg_dds__JointState__desc, joints, deep, 1000, r.joint_states_topic);
  // The camera topic in both types: a reader matches only the publisher of its own type.
  d.raw_reader = reader(&sensor_msgs_msg_dds__Image__desc, camera, shallow, 2, r.camera_topic + " (Image)");
  d.compressed_reader =
      reader(&sensor_msgs_msg_dds__CompressedImage__desc, camera, shallow, 2, r.camera_topic + " (CompressedImage)");
  if (d.options.use_sim_time) d.clock_reader = reader(&rosgraph_msgs_msg_dds__Clock__desc, "rt/clock", clock_qos, 10, "/clock");
  d.gait_writer = writer(&geometry_msgs_msg_dds__Vector3Stamped__desc, gait, r.gait_topic);
  d.health_writer = writer(&std_msgs_msg_dds__String__desc, health, r.health_topic);
  d.diagnostics_writer = writer(&diagnostic_msgs_msg_dds__DiagnosticArray__desc, diagnostics, r.diagnostics_topic);
  d.camera_stop = check(dds_create_guardcondition(d.participant), "DDS guard condition");
  d.camera_thread = std::thread([&d] { d.camera_loop(); });
}

Ros2Node::~Ros2Node() = default;

void Ros2Node::spin(const std::atomic<bool>& stop) {
  Impl& d = *impl_;
  const dds_entity_t waitset = check(dds_create_waitset(d.participant), "DDS waitset");
  for (dds_entity_t reader : {d.imu_reader, d.joints_reader, d.clock_reader}) {
    if (reader > 0) dds_waitset_attach(waitset, dds_create_readcondition(reader, DDS_ANY_STATE), 0);
  }
  const double period = 1.0 / d.config.runtime.control_rate_hz;
  const double diagnostics_period = 1.0 / d.config.ros.diagnostics_rate_hz;
  double next_tick = std::numeric_limits<double>::quiet_NaN(), next_diagnostics = next_tick, last_tick = next_tick;
  while (!stop.load()) {
    // Wake for data, for the next tick on the system clock, and at least every 20 ms for `stop`.
    double wait_s = 0.02;
    if (!d.options.use_sim_time && std::isfinite(next_tick)) wait_s = std::clamp(next_tick - wall_now(), 0.0, 0.02);
    dds_waitset_wait(waitset, nullptr, 0, static_cast<dds_duration_t>(wait_s * 1e9));
    // Proprioception first: a tick sees every sample that arrived before it.
    take_all<sensor_msgs_msg_dds__Imu_>(d.imu_reader, [&](const auto& m) { d.on_imu(m); });
    take_all<sensor_msgs_msg_dds__JointState_>(d.joints_reader, [&](const auto& m) { d.on_joints(m); });
    if (d.clock_reader > 0) {
      take_all<rosgraph_msgs_msg_dds__Clock_>(d.clock_reader, [&](const auto& m) { d.sim_now = seconds_of(m.clock); });
    }
    const double now = d.now();
    if (!std::isfinite(now)) continue;  // simulated time before the first /clock message
    if (!std::isfinite(next_tick) || now < last_tick) {  // the first tick, or time went back (a bag replayed again)
      next_tick = now;
      next_diagnostics = now;
    }
    // One output per instant: several periods passed at once (a /clock jump) give one tick.
    if (now < next_tick || now == last_tick) continue;
    d.tick(now);
    last_tick = now;
    next_tick += period;
    if (next_tick <= now) next_tick = now + period;
    // Diagnostics right after a tick, so they report what that tick saw.
    if (now >= next_diagnostics) {
      d.publish_diagnostics(now);
      next_diagnostics += diagnostics_period;
      if (next_diagnostics <= now) next_diagnostics = now + diagnostics_period;
    }
  }
  dds_delete(waitset);
  // A clean stop delivers what was published: reliable subscribers get the last ticks too.
  for (dds_entity_t w : {d.gait_writer, d.health_writer, d.diagnostics_writer}) dds_wait_for_acks(w, DDS_MSECS(500));
  if (const auto error = d.log->close(); !error.empty()) spdlog::error("{}", error);
  if (const auto qos = d.match_log.incompatible_summary(); !qos.empty()) {
    spdlog::error("at stop, peers that never matched for incompatible QoS (see the first error of each above): {}", qos);
  }
}

NodeCounters Ros2Node::counters() const { return impl_->snapshot(); }

}  // namespace crossgait::ros2node
