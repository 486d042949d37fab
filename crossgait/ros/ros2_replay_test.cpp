// `crossgait replay` against an independent ROS 2 subscriber (Fast DDS, testing/ros2_peer.h): a
// recording's every message arrives with its values, /clock steps through its time, at the
// asked rate; a recording without the topics to replay is a clear error.
#include "crossgait/ros/ros2_replay.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <iostream>
#include <thread>

#include "crossgait/data/ros1_bag_writer.h"
#include "crossgait/testing/child_process.h"
#include "crossgait/testing/ros2_peer.h"
#include "crossgait/testing/test_support.h"
#include "crossgait/testing/tick_replay.h"

namespace crossgait::ros2node {
namespace {

namespace fs = std::filesystem;
using namespace testing::ros2;

constexpr double kT0 = 200.0, kSeconds = 2.0;

std::vector<std::string> joint_names() { return {"hip", "knee", "ankle"}; }

// The drive (IMU 200 Hz, joints 100 Hz, camera 20 Hz) as a ROS 1 bag: replay reads what import reads.
testing::Drive write_bag(const fs::path& file, bool with_joints = true) {
  const auto drive = testing::make_drive(kT0, kSeconds, -1.0, joint_names());
  data::Ros1BagWriter bag(file);
  size_t frame = 0, joint = 0;
  for (const auto& imu : drive.imu) {
    if (frame < drive.frames.size() && drive.frames[frame].stamp <= imu.stamp) bag.write_camera("/front/image", drive.frames[frame++]);
    bag.write_imu("/base/imu", imu);
    if (with_joints && joint < drive.joints.size() && drive.joints[joint].stamp <= imu.stamp) {
      bag.write_joints("/joint_states", drive.joints[joint++]);
    }
  }
  bag.close();
  return drive;
}

TEST(Ros2Replay, ASubscriberOnFastDdsGetsEveryMessageAndTheClockAtTheRate) {
  const auto dir = testing::make_temp_dir("ros2_replay");
  const auto drive = write_bag(dir / "drive.bag");
  const int domain = 100 + static_cast<int>((::getpid() + 37) % 100);
  ::setenv("ROS_DOMAIN_ID", std::to_string(domain).c_str(), 1);
  ::setenv("CYCLONEDDS_URI", kCycloneLoopback, 1);

  Peer peer(domain);
  auto* imu = peer.reader(peer.topic<ImuMsg>("rt/base/imu"));
  auto* joints = peer.reader(peer.topic<JointStateMsg>("rt/joint_states"));
  auto* camera = peer.reader(peer.topic<ImageMsg>("rt/front/image"));
  auto* clock = peer.reader(peer.topic<ClockMsg>("rt/clock"));

  // The delay outlasts Fast DDS's 3 s heartbeat period: a discovery message lost to load is
  // resent within it, so each of the replay's writers has matched before the first message.
  constexpr double kDelay = 4.0;
  const auto start = std::chrono::steady_clock::now();
  const auto r = testing::run_command(testing::cli_path().string() + " replay " + (dir / "drive.bag").string() +
                                      " --rate 2 --delay " + std::to_string(kDelay));
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("40 camera frames (/front/image), 400 IMU (/base/imu), 200 joint states (/joint_states)"),
            std::string::npos) << r.output;
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  const auto imus = take_all<ImuMsg>(imu);
  const auto states = take_all<JointStateMsg>(joints);
  const auto frames = take_all<ImageMsg>(camera);
  const auto clocks = take_all<ClockMsg>(clock);
  std::cout << "[ replay   ] " << imus.size() << " IMU, " << states.size() << " joint states, " << frames.size()
            << " frames, " << clocks.size() << " /clock received; the command took " << wall
            << " s (" << kDelay << " s delay + 2 s of recording at rate 2)\n";

  ASSERT_EQ(imus.size(), drive.imu.size());
  for (size_t i = 0; i < imus.size(); ++i) {
    EXPECT_NEAR(imus[i].s.stamp, drive.imu[i].stamp, 1e-9) << i;
    for (int k = 0; k < 3; ++k) {
      EXPECT_EQ(imus[i].s.linear_acceleration[k], drive.imu[i].linear_acceleration[k]) << i;
      EXPECT_EQ(imus[i].s.angular_velocity[k], drive.imu[i].angular_velocity[k]) << i;
    }
  }
  ASSERT_EQ(states.size(), drive.joints.size());
  for (size_t i = 0; i < states.size(); ++i) {
    EXPECT_EQ(states[i].s.names, joint_names());
    EXPECT_EQ(states[i].s.effort, drive.joints[i].effort) << i;
  }
  ASSERT_EQ(frames.size(), drive.frames.size());
  for (size_t i = 0; i < frames.size(); ++i) {
    EXPECT_EQ(frames[i].encoding, "rgb8");
    EXPECT_NEAR(frames[i].stamp, drive.frames[i].stamp, 1e-9);
    EXPECT_EQ(cv::norm(frames[i].rgb, drive.frames[i].rgb, cv::NORM_INF), 0) << i;
  }
  // /clock: from the first stamp to the last, 200 per recording second, never going back.
  ASSERT_GE(clocks.size(), 399u);
  EXPECT_NEAR(clocks.front().t, drive.imu.front().stamp, 1e-9);
  EXPECT_NEAR(clocks.back().t, drive.imu.back().stamp, 1e-9);
  for (size_t i = 1; i < clocks.size(); ++i) EXPECT_GE(clocks[i].t, clocks[i - 1].t) << i;
  // Rate 2: the replay is paced, 2 s of recording in no less than 1 s after the delay (a floor a
  // busy machine cannot break; how close it comes is the benchmark's business); every match logged.
  EXPECT_GT(wall, kDelay + 0.9);
  for (const char* topic : {"/base/imu", "/joint_states", "/front/image", "/clock"}) {
    EXPECT_NE(r.output.find(std::string(topic) + ": a subscriber matched"), std::string::npos) << topic << "\n" << r.output;
  }
  ::unsetenv("ROS_DOMAIN_ID");
}

TEST(Ros2Replay, ARecordingWithoutTheTopicsIsAClearError) {
  const auto dir = testing::make_temp_dir("ros2_replay_errors");
  write_bag(dir / "imu_only.bag", false);
  const auto r = testing::run_command(testing::cli_path().string() + " replay " + (dir / "imu_only.bag").string() +
                                      " --delay 0");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("no sensor_msgs JointState topic to replay"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("/base/imu (sensor_msgs/Imu)"), std::string::npos) << r.output;
}

}  // namespace
}  // namespace crossgait::ros2node
