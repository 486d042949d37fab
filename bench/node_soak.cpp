// The ROS 1 node's soak: the runtime soak's faulty sensors (soak_faults.h), published over
// loopback to a real `crossgait node` under /use_sim_time, with a roscore of its own on a free
// port. Each control tick, in lock-step: the IMU, joint-state and camera messages due by the
// tick, then /clock at the tick's time; the node's timer ticks on that /clock, and the soak waits
// for the tick's gait (matched by its stamp) and health before the next. Every output is checked
// as in the runtime soak (finite, inside the dynamic window's bounds, within its rate limit, the
// health naming the fault), and the node's resident memory, threads and file descriptors are
// read from /proc/<pid> after the warm-up.
//
//   crossgait_soak_node [--ticks N] [--minutes M] [--seed S] [--model DIR] [--report-every N]
//                       [--cli PATH]
//
// Simulated time runs as fast as the loopback round trip allows; --minutes stops earlier (the
// summary says how many ticks ran). Without --model it soaks an untrained bundle of the `small`
// preset. Progress on stderr, the summary on stdout, PASS or FAIL last (exit status 1 on a
// failure). ROS logs and the node's output stay in a temporary folder, named on failure.
#include <ros/callback_queue.h>
#include <ros/ros.h>
#include <rosgraph_msgs/Clock.h>
#include <stdlib.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <deque>
#include <filesystem>
#include <functional>
#include <string>
#include <utility>

#include "bench/soak_faults.h"
#include "crossgait/bundle/model_bundle.h"
#include "crossgait/data/ros1_messages.h"
#include "crossgait/ros/ros_messages.h"
#include "crossgait/testing/child_process.h"

namespace {

using namespace crossgait;
namespace fs = std::filesystem;
namespace ros1 = data::ros1;
using rosnode::DiagnosticArray;
using rosnode::StringMsg;
using ClockMsg = rosgraph_msgs::Clock_<rosnode::RosAlloc>;
using WallClock = std::chrono::steady_clock;

runtime::Health parse_health(const std::string& name) {
  for (auto h : {runtime::Health::kStarting, runtime::Health::kNominal, runtime::Health::kCameraLost,
                 runtime::Health::kProprioceptionLost, runtime::Health::kFault}) {
    if (name == runtime::health_name(h)) return h;
  }
  throw std::runtime_error("the node published an unknown health '" + name + "'");
}

// A camera frame as sensor_msgs/Image: rgb8, or mono8 for a one-channel (garbage) frame; an
// empty frame is a 0 x 0 image.
ros1::Image to_image(const data::CameraFrame& f) {
  ros1::Image msg;
  msg.header.stamp = ros1::to_ros_time(f.stamp);
  const int channels = f.rgb.empty() ? 3 : f.rgb.channels();
  msg.encoding = ros1::to_ros(channels == 1 ? "mono8" : "rgb8");
  msg.height = static_cast<uint32_t>(f.rgb.rows);
  msg.width = static_cast<uint32_t>(f.rgb.cols);
  msg.step = msg.width * static_cast<uint32_t>(channels);
  msg.data.resize(size_t{msg.step} * msg.height);
  for (int y = 0; y < f.rgb.rows; ++y) {
    const uint8_t* row = f.rgb.ptr<uint8_t>(y);
    std::copy(row, row + msg.step, msg.data.begin() + static_cast<ptrdiff_t>(y) * msg.step);
  }
  return msg;
}

bool wait_until(double timeout_s, ros::CallbackQueue& queue, const std::function<bool()>& done) {
  const auto until = WallClock::now() + std::chrono::duration<double>(timeout_s);
  while (!done()) {
    if (WallClock::now() > until) return false;
    queue.callAvailable(ros::WallDuration(0.001));
  }
  return true;
}

std::string value_of(const DiagnosticArray& d, const std::string& key) {
  return rosnode::diagnostic_value(d, key).value_or("?");
}

int fail(const std::string& message, const fs::path& dir) {
  std::fprintf(stderr, "crossgait_soak_node: %s\n(ROS logs and the node's output are in %s)\n", message.c_str(),
               dir.c_str());
  std::printf("FAIL\n");
  return 1;
}

}  // namespace

int main(int argc, char** argv) {
  soak::Options o = soak::parse_options(argc, argv, "crossgait_soak_node", true);
  if (o.cli.empty()) o.cli = CROSSGAIT_CLI;
  char dir_template[] = "/tmp/crossgait_soak_node.XXXXXX";
  if (!::mkdtemp(dir_template)) {
    std::perror("crossgait_soak_node: mkdtemp in /tmp");
    return 1;
  }
  const fs::path dir = dir_template;
  fs::path model_dir = o.model;
  if (model_dir.empty()) {
    model_dir = dir / "model";
    bundle::save_model_bundle(soak::untrained_small_bundle(), model_dir);
  }
  const auto model = bundle::load_model_bundle(model_dir);
  const Config& config = model.config;
  const RosConfig& topics = config.ros;
  soak::TickChecks checks(config.window, config.runtime);
  // The node's timer period, as roscpp rounds it: every /clock value lies on this grid (from the
  // start, or from a restarted clock), so each one is exactly one timer expiry.
  const int64_t period_ns = ros::Duration(1.0 / config.runtime.control_rate_hz).toNSec();
  const double dt = static_cast<double>(period_ns) * 1e-9;
  soak::FaultySensors sensors(o.seed, soak::joint_names(model), 320, 240);

  // This process and its children: loopback only, logs in the temporary folder.
  const int port = testing::free_loopback_port();
  const std::string master = testing::use_loopback_ros_master(port, dir);
  testing::ChildProcess roscore({testing::find_program("roscore", "ros-core").string(), "-p", std::to_string(port)},
                                dir / "roscore.log");
  ros::init(ros::M_string{{"__master", master}}, "crossgait_soak_node",
            ros::init_options::NoSigintHandler | ros::init_options::AnonymousName);
  ros::CallbackQueue queue;
  if (!wait_until(30, queue, [] { return ros::master::check(); })) return fail("roscore did not start", dir);
  // This process stays on wall time (it publishes /clock); the node, started later, reads the
  // parameter and follows /clock.
  ros::NodeHandle nh;
  nh.setCallbackQueue(&queue);
  ros::param::set("/use_sim_time", true);
  const auto hints = ros::TransportHints().tcpNoDelay();
  std::deque<std::pair<ros::Time, gait::GaitParameters>> gaits;
  std::deque<std::string> healths;
  DiagnosticArray last_diagnostics;
  auto gait_sub = nh.subscribe<ros1::Vector3Stamped>(
      topics.gait_topic, 10000,
      boost::function<void(const boost::shared_ptr<const ros1::Vector3Stamped>&)>(
          [&](const boost::shared_ptr<const ros1::Vector3Stamped>& m) {
            gaits.emplace_back(m->header.stamp, gait::GaitParameters{m->vector.x, m->vector.y});
          }),
      ros::VoidConstPtr(), hints);
  auto health_sub = nh.subscribe<StringMsg>(
      topics.health_topic, 10000,
      boost::function<void(const boost::shared_ptr<const StringMsg>&)>(
          [&](const boost::shared_ptr<const StringMsg>& m) { healths.push_back(ros1::from_ros(m->data)); }),
      ros::VoidConstPtr(), hints);
  auto diagnostics_sub = nh.subscribe<DiagnosticArray>(
      topics.diagnostics_topic, 100,
      boost::function<void(const boost::shared_ptr<const DiagnosticArray>&)>(
          [&](const boost::shared_ptr<const DiagnosticArray>& m) { last_diagnostics = *m; }));
  auto clock_pub = nh.advertise<ClockMsg>("/clock", 10);
  auto imu_pub = nh.advertise<ros1::Imu>(topics.imu_topic, 1000);
  auto joints_pub = nh.advertise<ros1::JointState>(topics.joint_states_topic, 1000);
  auto camera_pub = nh.advertise<ros1::Image>(topics.camera_topic, 100);

  testing::ChildProcess node({o.cli, "node", "--model", model_dir.string()}, dir / "node.log");
  const bool ready = wait_until(60, queue, [&] {
    return clock_pub.getNumSubscribers() > 0 && imu_pub.getNumSubscribers() > 0 && joints_pub.getNumSubscribers() > 0 &&
           camera_pub.getNumSubscribers() > 0 && gait_sub.getNumPublishers() > 0 && health_sub.getNumPublishers() > 0 &&
           diagnostics_sub.getNumPublishers() > 0;
  });
  if (!ready) return fail("the node did not come up:\n" + node.log(), dir);

  soak::ResourceWatch watch(std::to_string(node.pid()));
  const uint64_t warmup = std::min<uint64_t>(o.ticks / 10, 20000);
  uint64_t tick = 0, no_output = 0, no_output_at_restart = 0, stale = 0;
  const auto wall_start = WallClock::now();
  const auto deadline = wall_start + std::chrono::duration<double>(o.minutes > 0 ? o.minutes * 60 : 1e12);
  int64_t base_ns = ros1::to_ros_time(sensors.now()).toNSec();  // the clock's start or last restart
  uint64_t since_base = 0;                                        // ticks since then
  ros::Time now;
  for (; tick < o.ticks && WallClock::now() < deadline; ++tick, ++since_base) {
    now.fromNSec(base_ns + static_cast<int64_t>(since_base) * period_ns);
    sensors.advance_to(now.toSec());
    sensors.update_fault();
    const bool restarted = sensors.fault() == soak::Fault::kRestartedClock && sensors.now() == sensors.fault_start();
    if (restarted) {
      base_ns = ros1::to_ros_time(sensors.now()).toNSec();
      since_base = 0;
      now.fromNSec(base_ns);
      sensors.advance_to(now.toSec());
    }
    sensors.imu([&](const data::ImuSample& s) { imu_pub.publish(ros1::to_ros(s)); });
    sensors.joints([&](const data::JointStateSample& s) { joints_pub.publish(ros1::to_ros(s)); });
    sensors.camera([&](const data::CameraFrame& f) { camera_pub.publish(to_image(f)); });
    ClockMsg clock;
    clock.clock = now;
    clock_pub.publish(clock);

    // The tick's output: gait and health are published together, so they pair in order. The
    // first /clock after a restart only resets the node's timer (no tick), as roscpp does.
    bool found = false;
    while (!found && wait_until(restarted ? 0.05 : 5.0, queue, [&] { return !gaits.empty() && !healths.empty(); })) {
      const auto [stamp, gait] = gaits.front();
      const std::string health = healths.front();
      gaits.pop_front();
      healths.pop_front();
      if (stamp != now) {
        ++stale;  // a late output of an earlier tick
        continue;
      }
      found = true;
      checks.check(sensors, gait, parse_health(health));
    }
    if (!found) ++(restarted ? no_output_at_restart : no_output);
    if (node.wait_for(0)) return fail("the node exited:\n" + node.log(), dir);

    if (tick == warmup) watch.at_warmup();
    if (tick > warmup && tick % 1000 == 0) watch.sample();
    if ((tick + 1) % o.report_every == 0) {
      const double wall = std::chrono::duration<double>(WallClock::now() - wall_start).count();
      std::fprintf(stderr,
                   "tick %llu: %.0f s wall (%.0f ticks/s), node RSS %.1f MiB, non-finite %llu, out of bounds %llu, "
                   "over rate %llu, health wrong %llu, no output %llu\n",
                   static_cast<unsigned long long>(tick + 1), wall, static_cast<double>(tick + 1) / wall,
                   soak::resident_mib(watch.pid), static_cast<unsigned long long>(checks.non_finite),
                   static_cast<unsigned long long>(checks.out_of_bounds), static_cast<unsigned long long>(checks.over_rate),
                   static_cast<unsigned long long>(checks.misses()), static_cast<unsigned long long>(no_output));
    }
  }
  const double wall = std::chrono::duration<double>(WallClock::now() - wall_start).count();
  // The node's last diagnostics: two more diagnostics periods of ROS time, in 0.1 s steps.
  const auto step = static_cast<uint64_t>(std::ceil(0.1 / dt));
  for (double waited = 0; waited < 2.0 / config.ros.diagnostics_rate_hz + 0.2; waited += static_cast<double>(step) * dt) {
    since_base += step;
    ClockMsg clock;
    clock.clock.fromNSec(base_ns + static_cast<int64_t>(since_base) * period_ns);
    clock_pub.publish(clock);
    wait_until(0.1, queue, [] { return false; });
  }
  const auto stopped = node.stop(SIGINT, 20.0);

  std::printf("node soak: %llu of %llu ticks (%.0f s of sensor time) in %.0f s wall (%.0f ticks/s), seed %u\n",
              static_cast<unsigned long long>(tick), static_cast<unsigned long long>(o.ticks),
              static_cast<double>(tick) * dt, wall, static_cast<double>(tick) / wall, o.seed);
  checks.print();
  std::printf("ticks without an output: %llu at a clock restart (the first /clock after it resets the timer), %llu "
              "elsewhere; %llu late outputs skipped\n",
              static_cast<unsigned long long>(no_output_at_restart), static_cast<unsigned long long>(no_output),
              static_cast<unsigned long long>(stale));
  const auto& d = last_diagnostics;
  std::printf("node's diagnostics: %s ticks, frames %s received, %s encoded, %s superseded, %s frozen, %s rejected, %s "
              "unusable; samples dropped: %s non-finite, %s backwards, %s missing joints; %s clock jumps\n",
              value_of(d, "ticks").c_str(), value_of(d, "frames_received").c_str(), value_of(d, "frames_encoded").c_str(),
              value_of(d, "frames_superseded").c_str(), value_of(d, "frames_frozen").c_str(),
              value_of(d, "frames_rejected").c_str(), value_of(d, "frames_unusable").c_str(),
              value_of(d, "dropped_non_finite").c_str(), value_of(d, "dropped_backwards").c_str(),
              value_of(d, "dropped_missing_joints").c_str(), value_of(d, "clock_jumps").c_str());
  std::printf("node process: ");
  watch.print(warmup);
  std::printf("node stopped on SIGINT: %s\n", stopped ? (*stopped == 0 ? "exit status 0" : "non-zero exit") : "no");
  const bool ok = checks.outputs_ok() && watch.flat() && no_output == 0 && stopped == std::optional<int>(0) && tick > warmup;
  std::printf("%s\n", ok ? "PASS" : "FAIL");
  if (!ok) std::fprintf(stderr, "crossgait_soak_node: ROS logs and the node's output are in %s\n", dir.c_str());
  ros::shutdown();
  if (ok) fs::remove_all(dir);
  return ok ? 0 : 1;
}
