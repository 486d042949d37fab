// crossgait node: the ROS 1 node around the runtime engine (crossgait/ros/node.h), or with --ros2
// the ROS 2 node on DDS (crossgait/ros/ros2_node.h).
#include <spdlog/spdlog.h>

#include <atomic>
#include <csignal>
#include <iostream>
#include <memory>

#include "crossgait/bundle/model_bundle.h"
#include "crossgait/cli/common.h"
#include "crossgait/ros/node.h"
#include "crossgait/ros/ros2_node.h"
#include "crossgait/ros/ros2_replay.h"

namespace crossgait::cli {
namespace {

std::atomic<bool> g_stop{false};
static_assert(std::atomic<bool>::is_always_lock_free, "set from a signal handler");

extern "C" void request_stop(int /*signal*/) { g_stop.store(true); }

// Ctrl-C (SIGINT) and SIGTERM set g_stop, so the node or the replay ends cleanly.
void stop_on_sigint_and_sigterm() {
  struct sigaction action {};
  action.sa_handler = request_stop;
  sigemptyset(&action.sa_mask);
  sigaction(SIGINT, &action, nullptr);
  sigaction(SIGTERM, &action, nullptr);
}

void log_stopped(const rosnode::NodeCounters& c) {
  spdlog::info("crossgait node stopped: {} camera messages ({} unusable), {} IMU, {} joint states received",
               c.camera_messages, c.frames_unusable, c.imu_messages, c.joint_messages);
}

}  // namespace

void add_node_command(CLI::App& app) {
  struct Args {
    std::string model, config, tick_log;
    bool ros2 = false, use_sim_time = false;
  };
  auto a = std::make_shared<Args>();
  auto* node = app.add_subcommand(
      "node", "Run the ROS 1 node (or with --ros2 the ROS 2 node): camera, IMU and joint states in; gait parameters, "
              "health and diagnostics out");
  node->add_option("--model", a->model, "A trained model bundle (RUN/model)")->required();
  node->add_option("--config", a->config,
                   "YAML with runtime: and/or ros: sections, overriding the bundle's (the model itself "
                   "always comes from the bundle)")
      ->check(CLI::ExistingFile);
  node->add_option("--tick-log", a->tick_log, "Write a CSV line per control tick (inputs and outputs) to FILE");
  node->add_flag("--ros2", a->ros2,
                 "Run as a ROS 2 node on DDS (Cyclone DDS; domain ROS_DOMAIN_ID; discovery per CYCLONEDDS_URI)");
  node->add_flag("--use-sim-time", a->use_sim_time, "ROS 2: ticks follow /clock (ros2 bag play --clock)");
  node->allow_extras();  // ROS remappings (/imu:=/robot/imu, __ns:=robot) go to ros::init
  node->footer("Stop with Ctrl-C. ROS 1 needs a ROS master (roscore; ROS_MASTER_URI); ROS 2 needs none.");
  node->callback([a, node] {
    auto bundle = bundle::load_model_bundle(a->model, bundle::BundleParts::kRuntime);
    if (!a->config.empty()) {
      const auto merged = rosnode::with_runtime_overrides(bundle.config, a->config);
      bundle.config.runtime = merged.runtime;
      bundle.config.ros = merged.ros;
    }
    torch::set_num_threads(bundle.config.runtime.threads);
    if (a->ros2) {
      if (!node->remaining().empty()) {
        throw CLI::ValidationError("--ros2", "unknown argument '" + node->remaining().front() +
                                                 "': the ROS 2 node takes its topics from the config's ros: section");
      }
      stop_on_sigint_and_sigterm();
      ros2node::Ros2Node ros2_node(std::move(bundle), {.tick_log = a->tick_log, .use_sim_time = a->use_sim_time});
      spdlog::info("crossgait ROS 2 node running (model {}); Ctrl-C stops it", a->model);
      ros2_node.spin(g_stop);
      log_stopped(ros2_node.counters());
      return;
    }
    if (a->use_sim_time) {
      throw CLI::ValidationError("--use-sim-time", "is for --ros2; the ROS 1 node follows the /use_sim_time parameter");
    }
    rosnode::init_ros(bundle.config.ros.node_name, node->remaining());
    stop_on_sigint_and_sigterm();
    rosnode::RosNode ros_node(std::move(bundle), {.tick_log = a->tick_log});
    spdlog::info("crossgait node running ({}; model {}); Ctrl-C stops it", rosnode::master_uri(), a->model);
    ros_node.spin(g_stop);
    log_stopped(ros_node.counters());
  });

  // replay: a recording onto DDS for the ROS 2 node.
  struct ReplayArgs {
    std::string file;
    ros2node::ReplayOptions options;
  };
  auto r = std::make_shared<ReplayArgs>();
  auto* replay = app.add_subcommand(
      "replay", "Publish a recording's camera, IMU and joint states and /clock on ROS 2 (DDS), as ros2 bag play --clock");
  replay->add_option("recording", r->file, "MCAP (ROS 2) or ROS 1 bag")->required()->check(CLI::ExistingFile);
  replay->add_option("--rate", r->options.rate, "Recording seconds per wall second (0: as fast as possible)")
      ->check(CLI::Range(0.0, 1000.0));
  replay->add_option("--clock-hz", r->options.clock_hz, "/clock messages per recording second")->check(CLI::Range(1.0, 10000.0));
  replay->add_option("--delay", r->options.delay_s, "Seconds to let subscribers discover the publishers first")
      ->check(CLI::Range(0.0, 60.0));
  replay->add_option("--camera-topic", r->options.camera_topic, "Camera topic (default: the recording's Image topic)");
  replay->add_option("--imu-topic", r->options.imu_topic, "IMU topic (default: the recording's Imu topic)");
  replay->add_option("--joints-topic", r->options.joints_topic, "Joint states topic (default: the recording's JointState topic)");
  replay->footer("Discovery and domain as for `crossgait node --ros2` (CYCLONEDDS_URI, ROS_DOMAIN_ID). Ctrl-C stops it.");
  replay->callback([r] {
    stop_on_sigint_and_sigterm();
    const auto report = ros2node::replay_recording(r->file, r->options, g_stop, [](const ros2node::ReplayReport& p) {
      spdlog::info("replay: {:.1f} s of the recording in {:.1f} s", p.last_stamp - p.first_stamp, p.wall_s);
    });
    std::cout << "replayed " << r->file << ": " << report.camera << " camera frames (" << report.topics.camera << "), "
              << report.imu << " IMU (" << report.topics.imu << "), " << report.joints << " joint states ("
              << report.topics.joints << "), " << report.clock << " /clock; " << report.last_stamp - report.first_stamp
              << " s of recording in " << report.wall_s << " s\n";
  });
}

}  // namespace crossgait::cli
