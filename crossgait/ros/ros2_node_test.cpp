// The ROS 2 node end to end against an independent ROS 2 participant: the `crossgait node --ros2`
// CLI as a subprocess on Cyclone DDS, and this process on eProsima Fast DDS (the default
// middleware of ROS 2 Humble and Jazzy), with the ROS 2 message layouts written here by hand
// (fastcdr; testing/ros2_peer.h), not generated from the node's IDL. Discovery on the loopback interface only, by
// unicast peers (this machine's loopback has no multicast), on a domain of its own.
//
// The test replays a drive (IMU 200 Hz, joints 100 Hz, rgb8 camera 20 Hz) with /clock at 200 Hz
// in real time, the node on use_sim_time, and records /gait_parameters, the health and
// /diagnostics. As in the ROS 1 node's test, every tick is replayed offline on exactly the
// inputs the node's tick log says it had, and must match. The interop pitfalls ROS 2
// implementations meet are part of the drive: the IMU is written in XCDR2 (its frame_id makes
// XCDR1 and XCDR2 lay the doubles out differently), the joint states by a transient-local
// writer, the camera by a best-effort one and the rest by reliable ones; the last 1.5 s of camera
// frames arrive as PNG CompressedImage on the same topic, from a second participant.
#include "crossgait/ros/ros2_node.h"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstring>
#include <fstream>
#include <functional>
#include <iostream>
#include <mutex>
#include <thread>

#include "crossgait/bundle/model_bundle.h"
#include "crossgait/ros/node.h"
#include "crossgait/testing/child_process.h"
#include "crossgait/testing/ros2_peer.h"
#include "crossgait/testing/test_bundle.h"
#include "crossgait/testing/test_support.h"
#include "crossgait/testing/tick_replay.h"

namespace crossgait::ros2node {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using namespace testing::ros2;  // the Fast DDS peer and the hand-laid messages

constexpr double kRateHz = 30;
const char* kOverrides = "runtime: {control_rate_hz: 30}\nros: {diagnostics_rate_hz: 4}\n";
constexpr double kT0 = 100.0, kSeconds = 8.0, kNaNImuAt = 105.5;

std::vector<std::string> joint_names() {
  std::vector<std::string> names;
  for (int j = 0; j < 12; ++j) names.push_back("joint" + std::to_string(j));
  return names;
}

TEST(Ros2NodeNames, RosNamesMapToDdsTopicsAndBadNamesAreRefused) {
  EXPECT_EQ(dds_topic_name("/imu"), "rt/imu");
  EXPECT_EQ(dds_topic_name("/camera/image_raw/compressed"), "rt/camera/image_raw/compressed");
  EXPECT_EQ(dds_topic_name("joint_states"), "rt/joint_states");
  for (const char* bad : {"", "/imu/", "//imu", "/imu-raw", "/cam era"}) {
    EXPECT_THROW(dds_topic_name(bad), Ros2NodeError) << bad;
  }
  ::setenv("ROS_DOMAIN_ID", "42", 1);
  EXPECT_EQ(domain_id_from_environment(), 42);
  ::setenv("ROS_DOMAIN_ID", "300", 1);
  EXPECT_THROW(domain_id_from_environment(), Ros2NodeError);
  ::setenv("ROS_DOMAIN_ID", "x", 1);
  EXPECT_THROW(domain_id_from_environment(), Ros2NodeError);
  ::unsetenv("ROS_DOMAIN_ID");
  EXPECT_EQ(domain_id_from_environment(), 0);
}

TEST(Ros2Node, AFastDdsPeerGetsTheOfflineEnginesOutputAtTheConfiguredRate) {
  const auto dir = testing::make_temp_dir("ros2_node");
  const auto model = testing::save_tiny_engine_bundle(dir, joint_names());
  { std::ofstream(dir / "node.yaml") << kOverrides; }
  const int domain = 100 + static_cast<int>(::getpid() % 100);  // a domain of its own
  ::setenv("ROS_DOMAIN_ID", std::to_string(domain).c_str(), 1);
  ::setenv("CYCLONEDDS_URI", kCycloneLoopback, 1);
  const RosConfig names;  // the defaults: the override file changes only rates

  Peer peer(domain);
  auto* imu_writer = peer.writer(peer.topic<ImuMsg>(dds_topic_name(names.imu_topic), true), true, false, true);
  auto* joints_writer = peer.writer(peer.topic<JointStateMsg>(dds_topic_name(names.joint_states_topic)), true, true);
  auto* camera_writer = peer.writer(peer.topic<ImageMsg>(dds_topic_name(names.camera_topic)), false);
  auto* clock_writer = peer.writer(peer.topic<ClockMsg>("rt/clock"), false);
  auto* gait_reader = peer.reader(peer.topic<GaitMsg>(dds_topic_name(names.gait_topic)));
  auto* health_reader = peer.reader(peer.topic<StringMsg>(dds_topic_name(names.health_topic)));
  auto* diagnostics_reader = peer.reader(peer.topic<DiagnosticsMsg>(dds_topic_name(names.diagnostics_topic)));
  // Fast DDS has one type per topic name in a participant: the compressed frames come from a second.
  Peer second(domain);
  auto* compressed_writer = second.writer(second.topic<CompressedImageMsg>(dds_topic_name(names.camera_topic)), true);

  const auto tick_log = dir / "ticks.csv";
  testing::ChildProcess node({testing::cli_path().string(), "node", "--ros2", "--use-sim-time", "--model", model.string(),
                              "--config", (dir / "node.yaml").string(), "--tick-log", tick_log.string()},
                             dir / "node.log");
  // Both sides of every match: the peer's statuses, and the node's log of its own (discovery is
  // asymmetric, and a volatile writer's samples before its match reach no one).
  const auto node_matched = [&](const std::string& line) { return node.log().find(line) != std::string::npos; };
  const std::vector<std::string> node_lines = {
      names.imu_topic + ": a publisher matched", names.joint_states_topic + ": a publisher matched",
      names.camera_topic + " (Image): a publisher matched", names.camera_topic + " (CompressedImage): a publisher matched",
      "/clock: a publisher matched", names.gait_topic + ": a subscriber matched",
      names.health_topic + ": a subscriber matched", names.diagnostics_topic + ": a subscriber matched"};
  const bool ready = testing::wait_until(30, [&] {
    return matched(imu_writer) && matched(joints_writer) && matched(camera_writer) && matched(clock_writer) &&
           matched(compressed_writer) && matched(gait_reader) && matched(health_reader) && matched(diagnostics_reader) &&
           std::all_of(node_lines.begin(), node_lines.end(), node_matched);
  });
  ASSERT_TRUE(ready) << "the node and the Fast DDS peer did not match: imu " << matched(imu_writer) << ", joints "
                     << matched(joints_writer) << ", camera " << matched(camera_writer) << ", clock " << matched(clock_writer)
                     << ", compressed " << matched(compressed_writer) << ", gait " << matched(gait_reader) << ", health "
                     << matched(health_reader) << ", diagnostics " << matched(diagnostics_reader) << "\n"
                     << node.log();

  // The drive at 200 Hz of /clock in real time: each step's samples, then the clock. From
  // kPngFrom on, the camera's frames go as PNG CompressedImage on the same topic.
  constexpr double kPngFrom = kT0 + 6.5;
  const auto drive = testing::make_drive(kT0, kSeconds, kNaNImuAt, joint_names());
  size_t raw_sent = 0, png_sent = 0;
  const auto start = Clock::now();
  size_t joint = 0, frame = 0;
  for (size_t i = 0; i < drive.imu.size(); ++i) {
    const double t = drive.imu[i].stamp;
    std::this_thread::sleep_until(start + std::chrono::duration<double>(t - kT0));
    if (frame < drive.frames.size() && drive.frames[frame].stamp <= t) {
      const auto& f = drive.frames[frame++];
      if (f.stamp < kPngFrom) {
        ImageMsg m{f.stamp, f.rgb, {}};
        camera_writer->write(&m);
        ++raw_sent;
      } else {
        cv::Mat bgr;
        cv::cvtColor(f.rgb, bgr, cv::COLOR_RGB2BGR);
        CompressedImageMsg c{f.stamp, {}};
        cv::imencode(".png", bgr, c.png);
        compressed_writer->write(&c);
        ++png_sent;
      }
    }
    ImuMsg imu{drive.imu[i]};
    imu_writer->write(&imu);
    if (joint < drive.joints.size() && drive.joints[joint].stamp <= t) {
      JointStateMsg j{drive.joints[joint]};
      joints_writer->write(&j);
      ++joint;
    }
    ClockMsg clock{t};
    clock_writer->write(&clock);
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(800));  // the last messages in flight
  const auto stopped = node.stop(SIGINT, 10.0);
  ASSERT_TRUE(stopped.has_value()) << "the node ignored SIGINT:\n" << node.log();
  EXPECT_EQ(*stopped, 0) << node.log();
  ASSERT_TRUE(fs::exists(tick_log)) << "no tick log (renamed at a clean stop):\n" << node.log();
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  const auto gaits = take_all<GaitMsg>(gait_reader);
  const auto healths = take_all<StringMsg>(health_reader);
  const auto diagnostics = take_all<DiagnosticsMsg>(diagnostics_reader);
  const auto rows = testing::read_tick_log(tick_log);
  ASSERT_GT(rows.size(), 100u) << node.log();

  // (a) The rate on the simulated clock, and what the topic carries: the tick log's values.
  ASSERT_EQ(gaits.size(), rows.size()) << "every tick's gait reaches the Fast DDS reader: ticks from " << rows.front().stamp
                                       << " to " << rows.back().stamp << " s, gaits received from "
                                       << (gaits.empty() ? NAN : seconds_of(gaits.front().stamp)) << " to "
                                       << (gaits.empty() ? NAN : seconds_of(gaits.back().stamp)) << " s\n"
                                       << node.log();
  double max_gap = 0, min_gap = 1;
  for (size_t i = 1; i < gaits.size(); ++i) {
    const double gap = seconds_of(gaits[i].stamp) - seconds_of(gaits[i - 1].stamp);
    max_gap = std::max(max_gap, gap);
    min_gap = std::min(min_gap, gap);
  }
  const double span = seconds_of(gaits.back().stamp) - seconds_of(gaits.front().stamp);
  const double rate = static_cast<double>(gaits.size() - 1) / span;
  std::cout << "[ node     ] ROS 2: " << gaits.size() << " gait messages over " << span << " s of /clock time: " << rate
            << " Hz (configured " << kRateHz << " Hz), gaps between ticks " << min_gap << " to " << max_gap << " s\n";
  EXPECT_NEAR(rate, kRateHz, 0.03 * kRateHz);
  EXPECT_LT(max_gap, 4.0 / kRateHz);
  EXPECT_GT(min_gap, 0);
  const auto w = bundle::load_model_bundle(model).config.window;
  for (size_t i = 0; i < gaits.size(); ++i) {
    ASSERT_TRUE(std::isfinite(gaits[i].x) && std::isfinite(gaits[i].y)) << i;
    EXPECT_GE(gaits[i].x, w.step_height_min - 1e-12);
    EXPECT_LE(gaits[i].x, w.step_height_max + 1e-12);
    EXPECT_GE(gaits[i].y, w.hip_splay_min - 1e-12);
    EXPECT_LE(gaits[i].y, w.hip_splay_max + 1e-12);
    EXPECT_NEAR(seconds_of(gaits[i].stamp), rows[i].stamp, 1e-9);
    EXPECT_EQ(gaits[i].x, rows[i].step_height);
    EXPECT_EQ(gaits[i].y, rows[i].hip_splay);
    EXPECT_EQ(gaits[i].z, 0.0);
  }

  // (b) Each tick replayed offline on exactly the inputs the node had (the XCDR2 IMU included).
  size_t on_png = 0;
  for (const auto& r : rows) on_png += std::isfinite(r.image_age_s) && r.stamp - r.image_age_s >= kPngFrom - 1e-9;
  const auto runtime = rosnode::with_runtime_overrides(bundle::load_model_bundle(model).config, dir / "node.yaml").runtime;
  const auto replay = testing::replay_offline(rows, drive, {}, model, runtime);
  for (const auto& f : replay.failures) ADD_FAILURE() << f;
  std::cout << "[ node     ] ROS 2 offline replay: " << replay.matched << " of " << replay.ticks << " ticks match ("
            << replay.nominal << " nominal), max |difference| " << replay.max_difference << "; "
            << on_png << " ticks on the PNG frames\n";
  EXPECT_EQ(replay.matched, rows.size());
  EXPECT_GT(on_png, 10u);  // the CompressedImage path fed the model
  EXPECT_GT(replay.nominal, 60u);

  // (c) Health every tick, diagnostics at their rate with the ROS 1 node's keys.
  ASSERT_EQ(healths.size(), rows.size());
  for (size_t i = 0; i < rows.size(); ++i) EXPECT_EQ(healths[i].data, rows[i].health) << i;
  EXPECT_EQ(healths.front().data, "starting");
  EXPECT_EQ(healths.back().data, "nominal");
  ASSERT_GE(diagnostics.size(), 15u) << "4 Hz over ~8 s of /clock";
  const auto& d = diagnostics.back();
  ASSERT_EQ(d.status.size(), 1u);
  EXPECT_EQ(d.status[0].level, 0) << d.status[0].message;
  EXPECT_EQ(d.value("health"), "nominal");
  EXPECT_EQ(d.value("dropped_non_finite"), "1");
  EXPECT_EQ(d.value("frames_unusable"), "0");
  // The last diagnostics came up to 0.25 s of /clock before the drive's end: not every frame.
  EXPECT_GE(std::stoul(d.value("camera_compressed_images")), png_sent / 2);
  EXPECT_LE(std::stoul(d.value("camera_compressed_images")), png_sent);
  // Best effort, keep last 2: a busy machine drops frames (the engine wants only the newest);
  // 110 of 130 arrived once beside a full test run and a long evaluation.
  EXPECT_GE(std::stoul(d.value("camera_raw_images")), raw_sent / 2);
  EXPECT_LE(std::stoul(d.value("camera_raw_images")), raw_sent);
  // Diagnostics go out right after a tick, on its thread: their counts are that tick's row's
  // (less the IMU sample with the NaN, once it has arrived).
  const auto row = std::find_if(rows.begin(), rows.end(), [&](const testing::TickRow& r) {
    return std::abs(r.stamp - seconds_of(d.stamp)) < 1e-9;
  });
  ASSERT_NE(row, rows.end()) << "no tick at the diagnostics' stamp " << seconds_of(d.stamp);
  EXPECT_EQ(std::stoul(d.value("imu_accepted")), row->imu_messages - (row->imu_last >= kNaNImuAt ? 1 : 0));
  EXPECT_EQ(std::stoul(d.value("joints_accepted")), row->joint_messages);
  bool warned_while_starting = false;
  for (const auto& a : diagnostics) warned_while_starting |= a.value("health") == "starting" && a.status[0].level == 1;
  EXPECT_TRUE(warned_while_starting);
  ::unsetenv("ROS_DOMAIN_ID");
}

// A peer DDS will not match for its QoS is said on stderr (which topic, which policy, this node's
// side and the fix), not left to a missing "matched" line, and again at stop: a Fast DDS writer of
// /imu with exclusive ownership, and a /gait_parameters reader asking for transient-local data.
TEST(Ros2Node, AnIncompatibleQosIsSaidNamingThePolicyAndTheFix) {
  const auto dir = testing::make_temp_dir("ros2_node_qos");
  const auto model = testing::save_tiny_engine_bundle(dir, joint_names());
  const int domain = 100 + static_cast<int>((::getpid() + 37) % 100);
  ::setenv("ROS_DOMAIN_ID", std::to_string(domain).c_str(), 1);
  ::setenv("CYCLONEDDS_URI", kCycloneLoopback, 1);
  const RosConfig names;
  Peer peer(domain);
  auto* imu_writer = peer.writer(peer.topic<ImuMsg>(dds_topic_name(names.imu_topic)), false, false, false, true);
  auto* gait_reader = peer.reader(peer.topic<GaitMsg>(dds_topic_name(names.gait_topic)), true);
  testing::ChildProcess node({testing::cli_path().string(), "node", "--ros2", "--model", model.string()}, dir / "node.log");
  const std::string imu_error = names.imu_topic + ": a publisher was found but cannot match, incompatible QoS: ownership: "
                                "the publisher uses exclusive ownership";
  const std::string gait_error = names.gait_topic + ": a subscriber was found but cannot match, incompatible QoS: "
                                 "durability: the subscriber asks for transient-local";
  const bool said = testing::wait_until(30, [&] {
    const auto log = node.log();
    return log.find(imu_error) != std::string::npos && log.find(gait_error) != std::string::npos;
  });
  EXPECT_TRUE(said) << node.log();
  EXPECT_EQ(matched(imu_writer), 0);
  EXPECT_EQ(matched(gait_reader), 0);
  const auto log = node.log();
  EXPECT_NE(log.find("this node's reader: best-effort, volatile, keep-last 1000, shared ownership"), std::string::npos) << log;
  EXPECT_NE(log.find("subscribe with durability volatile"), std::string::npos) << log;
  // Once per peer endpoint, not once per discovery message.
  size_t times = 0;
  for (size_t at = log.find(imu_error); at != std::string::npos; at = log.find(imu_error, at + 1)) ++times;
  EXPECT_EQ(times, 1u) << log;
  node.stop(SIGINT, 10);
  const auto last = node.log();
  EXPECT_NE(last.find("at stop, peers that never matched for incompatible QoS"), std::string::npos) << last;
  EXPECT_NE(last.find(names.imu_topic + ": 1 peer endpoint(s) never matched"), std::string::npos) << last;
  ::unsetenv("ROS_DOMAIN_ID");
}

TEST(Ros2Node, ACliErrorNamesWhatToFix) {
  const auto dir = testing::make_temp_dir("ros2_node_errors");
  const auto model = testing::save_tiny_engine_bundle(dir, joint_names());
  auto r = testing::run_command("ROS_DOMAIN_ID=999 " + testing::cli_path().string() + " node --ros2 --model " + model.string());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("ROS_DOMAIN_ID='999' is not a ROS 2 domain"), std::string::npos) << r.output;
  // A Cyclone configuration naming an interface that does not exist: no participant.
  r = testing::run_command("CYCLONEDDS_URI='<CycloneDDS><Domain id=\"any\"><General><Interfaces><NetworkInterface "
                           "name=\"no_such_interface\"/></Interfaces></General></Domain></CycloneDDS>' " +
                           testing::cli_path().string() + " node --ros2 --model " + model.string());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("cannot create the DDS participant"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("CYCLONEDDS_URI"), std::string::npos) << r.output;
  std::ofstream(dir / "bad.yaml") << "ros: {imu_topic: /imu-raw}\n";
  r = testing::run_command(testing::cli_path().string() + " node --ros2 --model " + model.string() + " --config " +
                           (dir / "bad.yaml").string());
  EXPECT_NE(r.output.find("'/imu-raw' is not a ROS 2 topic name"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace crossgait::ros2node
