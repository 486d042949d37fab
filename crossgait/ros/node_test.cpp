// The ROS 1 node end to end: a real roscore on a free loopback port, the `crossgait node` CLI
// as a subprocess, a bag (written with our Ros1BagWriter) replayed by `rosbag play --clock`
// under /use_sim_time, and this process subscribing to what the node publishes.
//
// Equality with the offline engine: the node's output depends on timing (which IMU/joint
// messages had arrived by a tick, which camera frame the vision thread had encoded), so the
// test does not assume a schedule; it reconstructs each tick's exact inputs instead. The node's
// --tick-log records per tick the count and newest stamp of the IMU and joint messages it had
// handed the engine (all on the tick's thread, so exact) and the image age (the frame behind
// the cached tokens). An offline Engine (vision_thread = false) is then fed the same bag
// messages -- the same prefix of each stream, the frame with that stamp -- and ticked at the
// same stamps; every tick's health, proposal and gait must match (1e-6).
#include "crossgait/ros/node.h"

#include <gtest/gtest.h>
#include <opencv2/imgproc.hpp>
#include <ros/ros.h>
#include <signal.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <iostream>
#include <mutex>
#include <optional>
#include <sstream>
#include <thread>

#include "crossgait/data/ros1_bag_writer.h"
#include "crossgait/data/ros1_messages.h"
#include "crossgait/ros/ros_messages.h"
#include "crossgait/testing/test_support.h"
#include "crossgait/runtime/engine.h"
#include "crossgait/testing/test_bundle.h"
#include "crossgait/testing/child_process.h"
#include "crossgait/testing/tick_replay.h"

namespace crossgait::rosnode {
namespace {

namespace fs = std::filesystem;
namespace ros1 = data::ros1;
using Clock = std::chrono::steady_clock;


// The node's settings under test: a non-default control rate, given by --config.
constexpr double kRateHz = 30;
const char* kOverrides = "runtime: {control_rate_hz: 30}\nros: {diagnostics_rate_hz: 4}\n";

constexpr double kT0 = 100.0;      // bag start (ROS time has no 0)
constexpr double kSeconds = 8.0;   // 4 s to fill the window, then nominal ticks
constexpr double kNaNImuAt = 105.5;  // one IMU sample with a NaN: dropped by the engine

std::vector<std::string> joint_names() {
  std::vector<std::string> names;
  for (int j = 0; j < 12; ++j) names.push_back("joint" + std::to_string(j));
  return names;
}

fs::path make_bundle(const fs::path& dir) { return testing::save_tiny_engine_bundle(dir, joint_names()); }


// IMU 200 Hz, joints 100 Hz, camera 20 Hz (rgb8 Image, or PNG CompressedImage) over
// [kT0, kT0 + seconds): testing::make_drive's.
fs::path write_bag(const fs::path& file, double seconds, const std::string& camera_topic, bool compressed) {
  data::Ros1BagWriter bag(file);
  const data::TopicNames topics;
  const auto drive = testing::make_drive(kT0, seconds, kNaNImuAt, joint_names());
  size_t frame = 0, joint = 0;
  for (const auto& imu : drive.imu) {
    if (frame < drive.frames.size() && drive.frames[frame].stamp <= imu.stamp) {
      bag.write_camera(camera_topic, drive.frames[frame++], compressed);
    }
    bag.write_imu(topics.imu, imu);
    if (joint < drive.joints.size() && drive.joints[joint].stamp <= imu.stamp) bag.write_joints(topics.joints, drive.joints[joint++]);
  }
  bag.close();
  return file;
}

// Whether the master lists `node` among `topic`'s subscribers.
bool subscribes(const std::string& node, const std::string& topic) {
  XmlRpc::XmlRpcValue args, result, payload;
  args[0] = ros::this_node::getName();
  if (!ros::master::execute("getSystemState", args, result, payload, false)) return false;
  XmlRpc::XmlRpcValue& subscribers = payload[1];
  for (int i = 0; i < subscribers.size(); ++i) {
    if (static_cast<std::string>(subscribers[i][0]) != topic) continue;
    for (int j = 0; j < subscribers[i][1].size(); ++j) {
      if (static_cast<std::string>(subscribers[i][1][j]) == node) return true;
    }
  }
  return false;
}

std::string value_of(const DiagnosticArray& d, const std::string& key) {
  return diagnostic_value(d, key).value_or("(missing)");
}

TEST(RosNode, PublishesTheOfflineEnginesOutputAtTheConfiguredRate) {
  const auto dir = testing::make_temp_dir("ros_node");
  const auto model = make_bundle(dir);
  const auto bag = write_bag(dir / "drive.bag", kSeconds, RosConfig{}.camera_topic, false);
  { std::ofstream(dir / "node.yaml") << kOverrides; }

  // The ROS environment of this process and its children: loopback only, logs in the temp dir.
  const int port = testing::free_loopback_port();
  const std::string master = testing::use_loopback_ros_master(port, dir);

  testing::ChildProcess roscore({testing::find_program("roscore", "ros-core").string(), "-p", std::to_string(port)}, dir / "roscore.log");
  ros::init(ros::M_string{{"__master", master}}, "crossgait_node_test",
            ros::init_options::NoSigintHandler | ros::init_options::AnonymousName);
  ASSERT_TRUE(testing::wait_until(20, [] { return ros::master::check(); })) << "roscore did not start:\n" << roscore.log();
  ros::param::set("/use_sim_time", true);

  // What the node publishes, as it arrives.
  std::mutex mutex;
  std::vector<std::pair<double, gait::GaitParameters>> gaits;
  std::vector<std::string> healths;
  std::vector<DiagnosticArray> diagnostics;
  const RosConfig topics;  // the defaults: the override file changes only rates
  ros::NodeHandle nh;
  auto gait_sub = nh.subscribe<ros1::Vector3Stamped>(
      topics.gait_topic, 10000, boost::function<void(const boost::shared_ptr<const ros1::Vector3Stamped>&)>(
                                    [&](const boost::shared_ptr<const ros1::Vector3Stamped>& m) {
                                      std::lock_guard<std::mutex> lock(mutex);
                                      gaits.push_back({m->header.stamp.toSec(), {m->vector.x, m->vector.y}});
                                    }));
  auto health_sub = nh.subscribe<StringMsg>(
      topics.health_topic, 10000,
      boost::function<void(const boost::shared_ptr<const StringMsg>&)>([&](const boost::shared_ptr<const StringMsg>& m) {
        std::lock_guard<std::mutex> lock(mutex);
        healths.push_back(ros1::from_ros(m->data));
      }));
  auto diagnostics_sub = nh.subscribe<DiagnosticArray>(
      topics.diagnostics_topic, 1000,
      boost::function<void(const boost::shared_ptr<const DiagnosticArray>&)>(
          [&](const boost::shared_ptr<const DiagnosticArray>& m) {
            std::lock_guard<std::mutex> lock(mutex);
            diagnostics.push_back(*m);
          }));
  // More camera messages: three in an encoding the node does not read (counted, not fatal) and
  // one good bgr8 frame.
  auto bad_camera = nh.advertise<ros1::Image>(topics.camera_topic, 10);
  ros::AsyncSpinner spinner(1);
  spinner.start();

  const auto tick_log = dir / "ticks.csv";
  testing::ChildProcess node({testing::cli_path().string(), "node", "--model", model.string(), "--config", (dir / "node.yaml").string(),
              "--tick-log", tick_log.string()},
             dir / "node.log");
  const bool ready = testing::wait_until(30, [&] {
    return subscribes("/" + topics.node_name, topics.imu_topic) && subscribes("/" + topics.node_name, topics.joint_states_topic) &&
           subscribes("/" + topics.node_name, topics.camera_topic) && gait_sub.getNumPublishers() > 0 &&
           health_sub.getNumPublishers() > 0 && diagnostics_sub.getNumPublishers() > 0 && bad_camera.getNumSubscribers() > 0;
  });
  ASSERT_TRUE(ready) << "the node did not come up:\n" << node.log();

  const double cpu_before = node.cpu_seconds();
  const auto wall_before = Clock::now();
  testing::ChildProcess play({testing::find_program("rosbag", "ros-core").string(), "play", "--clock", "--hz=200", "-d", "1", "-q", bag.string()}, dir / "play.log");
  for (int k = 0; k < 3; ++k) {
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    ros1::Image bad;
    bad.header.stamp = ros::Time(kT0 + 1 + k);
    bad.encoding = ros1::to_ros("yuv422");
    bad.width = 96;
    bad.height = 80;
    bad.step = 192;
    bad.data.assign(192 * 80, 7);
    bad_camera.publish(bad);
  }
  // Good bgr8 frames in the nominal phase, stamped now (this process is on the bag's clock too):
  // they compete with the bag's frames like any frame, and the replay below includes them.
  std::vector<data::CameraFrame> raw_frames;
  for (int k = 0; k < 5 && testing::wait_until(kSeconds + 10, [&] { return ros::Time::now().toSec() > kT0 + 4.5 + 0.4 * k; }); ++k) {
    data::CameraFrame frame{ros::Time::now().toSec() - 0.0012, testing::test_picture(500 + k)};
    ros1::Image good;
    good.header.stamp = ros::Time(frame.stamp);
    frame.stamp = ros1::to_seconds(good.header.stamp);  // as the node will read it
    cv::Mat bgr;
    cv::cvtColor(frame.rgb, bgr, cv::COLOR_RGB2BGR);
    good.encoding = ros1::to_ros("bgr8");
    good.width = bgr.cols;
    good.height = bgr.rows;
    good.step = bgr.cols * 3;
    good.data.assign(bgr.data, bgr.data + bgr.total() * 3);
    bad_camera.publish(good);
    raw_frames.push_back(std::move(frame));
  }
  ASSERT_EQ(raw_frames.size(), 5u) << "the bag's clock did not reach " << kT0 + 6.1 << " s:\n" << play.log();
  const auto played = play.wait_for(kSeconds + 25);
  ASSERT_TRUE(played.has_value()) << "rosbag play did not finish:\n" << play.log();
  ASSERT_EQ(*played, 0) << play.log();
  std::this_thread::sleep_for(std::chrono::milliseconds(500));  // the last messages in flight
  const double cpu_s = node.cpu_seconds() - cpu_before;
  const double wall_s = std::chrono::duration<double>(Clock::now() - wall_before).count();
  const auto stopped = node.stop(SIGINT, 10.0);
  ASSERT_TRUE(stopped.has_value()) << "the node ignored SIGINT:\n" << node.log();
  EXPECT_EQ(*stopped, 0) << node.log();
  ASSERT_TRUE(fs::exists(tick_log)) << "no tick log (renamed at a clean stop):\n" << node.log();

  // The CompressedImage path: a second node on image_transport's compressed topic, a short bag.
  std::vector<std::pair<double, gait::GaitParameters>> main_gaits;
  std::vector<std::string> main_healths;
  std::vector<DiagnosticArray> main_diagnostics, compressed_diagnostics;
  {
    std::lock_guard<std::mutex> lock(mutex);
    main_gaits.swap(gaits);
    main_healths.swap(healths);
    main_diagnostics.swap(diagnostics);
  }
  {
    const std::string topic = topics.camera_topic + "/compressed";
    {
      std::ofstream(dir / "compressed.yaml") << "runtime: {control_rate_hz: 30}\nros: {diagnostics_rate_hz: 4, camera_topic: "
                                             << topic << "}\n";
    }
    const auto short_bag = write_bag(dir / "compressed.bag", 1.5, topic, true);
    testing::ChildProcess second({testing::cli_path().string(), "node", "--model", model.string(), "--config",
                  (dir / "compressed.yaml").string()},
                 dir / "node_compressed.log");
    ASSERT_TRUE(testing::wait_until(30, [&] {
      return subscribes("/" + topics.node_name, topic) && subscribes("/" + topics.node_name, topics.imu_topic) &&
             diagnostics_sub.getNumPublishers() > 0 && gait_sub.getNumPublishers() > 0;
    })) << second.log();
    testing::ChildProcess replay({testing::find_program("rosbag", "ros-core").string(), "play", "--clock", "--hz=200", "-d", "1", "-q", short_bag.string()},
                 dir / "play_compressed.log");
    ASSERT_TRUE(replay.wait_for(25).has_value()) << replay.log();
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    EXPECT_EQ(second.stop(SIGINT, 10.0), std::optional<int>(0)) << second.log();
    std::lock_guard<std::mutex> lock(mutex);
    compressed_diagnostics.swap(diagnostics);
    EXPECT_GT(gaits.size(), 30u);
    std::cout << "[ node     ] CompressedImage run: " << gaits.size() << " ticks, "
              << (compressed_diagnostics.empty() ? "(no diagnostics)" : value_of(compressed_diagnostics.back(), "camera_compressed_images"))
              << " PNG frames converted\n";
    gaits.swap(main_gaits);
    healths.swap(main_healths);
    diagnostics.swap(main_diagnostics);
  }
  spinner.stop();
  ASSERT_FALSE(compressed_diagnostics.empty());
  EXPECT_GE(std::stoi(value_of(compressed_diagnostics.back(), "camera_compressed_images")), 20);
  EXPECT_EQ(value_of(compressed_diagnostics.back(), "frames_unusable"), "0");
  EXPECT_EQ(value_of(compressed_diagnostics.back(), "camera_raw_images"), "0");

  std::lock_guard<std::mutex> lock(mutex);
  const auto rows = testing::read_tick_log(tick_log);
  ASSERT_GT(rows.size(), 100u) << node.log();

  // (a) The rate, on ROS time: ticks are a ros::Timer on the bag's /clock.
  ASSERT_EQ(gaits.size(), rows.size()) << "every tick's gait reaches a subscriber";
  const double span = gaits.back().first - gaits.front().first;
  const double rate = static_cast<double>(gaits.size() - 1) / span;
  double max_interval = 0;
  double min_interval = 1;
  for (size_t i = 1; i < gaits.size(); ++i) {
    max_interval = std::max(max_interval, gaits[i].first - gaits[i - 1].first);
    min_interval = std::min(min_interval, gaits[i].first - gaits[i - 1].first);
  }
  std::cout << "[ node     ] " << gaits.size() << " gait messages over " << span << " s of ROS time: " << rate
            << " Hz (configured " << kRateHz << " Hz), intervals " << min_interval << " to " << max_interval << " s\n";
  EXPECT_NEAR(rate, kRateHz, 0.03 * kRateHz);
  EXPECT_LT(max_interval, 4.0 / kRateHz);
  EXPECT_GT(min_interval, 0);  // one output per instant
  EXPECT_GT(span, kSeconds - 1.5);

  // (b) Finite, inside the dynamic window's bounds and rate limits; the topic carries the log's values.
  const auto bundle_config = with_runtime_overrides(bundle::load_model_bundle(model).config, dir / "node.yaml");
  const auto& w = bundle_config.window;
  for (size_t i = 0; i < gaits.size(); ++i) {
    const auto& g = gaits[i].second;
    ASSERT_TRUE(std::isfinite(g.step_height) && std::isfinite(g.hip_splay)) << i;
    EXPECT_GE(g.step_height, w.step_height_min - 1e-12);
    EXPECT_LE(g.step_height, w.step_height_max + 1e-12);
    EXPECT_GE(g.hip_splay, w.hip_splay_min - 1e-12);
    EXPECT_LE(g.hip_splay, w.hip_splay_max + 1e-12);
    if (i > 0) {
      EXPECT_LE(std::abs(g.step_height - gaits[i - 1].second.step_height), w.max_step_height_change + 1e-12);
      EXPECT_LE(std::abs(g.hip_splay - gaits[i - 1].second.hip_splay), w.max_hip_splay_change + 1e-12);
    }
    EXPECT_EQ(gaits[i].first, rows[i].stamp);
    EXPECT_EQ(g.step_height, rows[i].step_height);
    EXPECT_EQ(g.hip_splay, rows[i].hip_splay);
  }

  // (c) Each tick replayed offline on exactly the inputs the node had (the bag is make_drive's).
  const auto replay = testing::replay_offline(rows, testing::make_drive(kT0, kSeconds, kNaNImuAt, joint_names()),
                                              raw_frames, model, bundle_config.runtime);
  for (const auto& f : replay.failures) ADD_FAILURE() << f;
  std::cout << "[ node     ] offline replay: " << replay.matched << " of " << rows.size() << " ticks match ("
            << replay.nominal << " nominal), max |difference| " << replay.max_difference
            << "; first IMU/joint message received: #" << replay.imu_first.value_or(0) << "/#"
            << replay.joints_first.value_or(0) << "; " << replay.on_extra_frames << " ticks on the test's bgr8 frames\n";
  EXPECT_EQ(replay.matched, rows.size());
  EXPECT_GT(replay.nominal, 60u);  // >= 3 s of nominal ticks: the model really ran online

  // (d) Health every tick, diagnostics at their rate, and the counters they report.
  ASSERT_EQ(healths.size(), rows.size());
  for (size_t i = 0; i < rows.size(); ++i) EXPECT_EQ(healths[i], rows[i].health) << i;
  EXPECT_EQ(healths.front(), "starting");
  EXPECT_EQ(healths.back(), "nominal");
  std::cout << "[ node     ] " << diagnostics.size() << " diagnostics messages; node CPU " << cpu_s << " s over "
            << wall_s << " s wall (" << 100 * cpu_s / wall_s << "% of a core)\n";
  ASSERT_GE(diagnostics.size(), 15u);  // 4 Hz over ~7 s of ticking
  const auto& d = diagnostics.back();
  ASSERT_EQ(d.status.size(), 1u);
  EXPECT_EQ(d.status[0].level, 0) << ros1::from_ros(d.status[0].message);  // OK: nominal
  EXPECT_EQ(value_of(d, "health"), "nominal");
  EXPECT_EQ(value_of(d, "frames_unusable"), "3");
  EXPECT_GE(std::stoi(value_of(d, "camera_raw_images")), 140);  // the bag's and the test's bgr8 one
  EXPECT_EQ(value_of(d, "camera_compressed_images"), "0");
  EXPECT_EQ(value_of(d, "dropped_non_finite"), "1");
  EXPECT_EQ(std::stoi(value_of(d, "frames_received")), std::stoi(value_of(d, "camera_raw_images")) +
                                                          std::stoi(value_of(d, "camera_compressed_images")));
  EXPECT_GE(std::stoi(value_of(d, "frames_encoded")), 1);
  EXPECT_GE(std::stoi(value_of(d, "ticks_nominal")), 60);
  bool warned_while_starting = false;
  for (const auto& a : diagnostics) {
    warned_while_starting |= value_of(a, "health") == "starting" && a.status[0].level == 1;
  }
  EXPECT_TRUE(warned_while_starting);
  ros::shutdown();
}

TEST(RosNode, RuntimeOverridesReplaceOnlyTheKeysGiven) {
  const auto dir = testing::make_temp_dir("ros_overrides");
  auto base = parse_config(testing::kTinyEngineConfig, "node_test");
  base.ros.imu_topic = "/robot/imu";
  { std::ofstream(dir / "ok.yaml") << "runtime: {control_rate_hz: 30}\nros: {gait_topic: /gait}\n"; }
  const auto merged = with_runtime_overrides(base, dir / "ok.yaml");
  EXPECT_EQ(merged.runtime.control_rate_hz, 30);
  EXPECT_EQ(merged.runtime.safe_step_height, 0.12);  // the bundle's, not the default
  EXPECT_EQ(merged.runtime.fallback_time_constant_s, 0.5);
  EXPECT_EQ(merged.ros.gait_topic, "/gait");
  EXPECT_EQ(merged.ros.imu_topic, "/robot/imu");
  EXPECT_EQ(merged.vision.embed_dim, 32);  // the architecture stays the bundle's

  { std::ofstream(dir / "arch.yaml") << "runtime: {control_rate_hz: 30}\nvision: {depth: 4}\n"; }
  try {
    with_runtime_overrides(base, dir / "arch.yaml");
    FAIL() << "a vision: section was accepted";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("arch.yaml"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("'vision'"), std::string::npos) << e.what();
  }
  { std::ofstream(dir / "typo.yaml") << "runtime: {control_rate: 30}\n"; }
  EXPECT_THROW(with_runtime_overrides(base, dir / "typo.yaml"), ConfigError);
}

TEST(RosNode, CliSaysToStartRoscoreWhenNoMasterAnswers) {
  const auto dir = testing::make_temp_dir("ros_no_master");
  const auto model = make_bundle(dir);
  const std::string env = "ROS_HOME=" + (dir / "h").string() + " ROS_LOG_DIR=" + (dir / "l").string() +
                          " ROS_IP=127.0.0.1 ROS_MASTER_URI=http://127.0.0.1:" + std::to_string(testing::free_loopback_port()) + " ";
  const auto r = testing::run_command("timeout 60 env " + env + testing::cli_path().string() + " node --model " + model.string());
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_NE(r.output.find("roscore"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("ROS_MASTER_URI"), std::string::npos) << r.output;

  const auto missing = testing::run_command("timeout 60 env " + env + testing::cli_path().string() + " node --model " +
                                            (dir / "no_such_model").string());
  EXPECT_EQ(missing.exit_code, 1) << missing.output;
  EXPECT_NE(missing.output.find("no_such_model"), std::string::npos) << missing.output;
}

}  // namespace
}  // namespace crossgait::rosnode
