// The MCAP writer against an independent reader: @mcap/core (npm) reads the file through its
// summary, chunk and message indexes and front to back, and decodes the CDR with @foxglove/cdr
// (testdata/mcap_writer/read_mcap.mjs); every message must carry what was written. Our own
// reader and `import` read it too, as they read a robot's rosbag2 files.
#include "crossgait/data/mcap_writer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <map>
#include <sstream>

#include "crossgait/data/importer.h"
#include "crossgait/data/manifest.h"
#include "crossgait/data/mcap_reader.h"
#include "crossgait/testing/test_support.h"
#include "crossgait/testing/tick_replay.h"

namespace crossgait::data {
namespace {

namespace fs = std::filesystem;

constexpr double kT0 = 50.0, kSeconds = 5.0;

std::vector<std::string> split(const std::string& line) {
  std::istringstream s(line);
  std::vector<std::string> out;
  for (std::string w; s >> w;) out.push_back(w);
  return out;
}

double stamp_of(const std::string& text) { return std::stod(text); }  // "sec.nanosec", 9 digits

TEST(McapWriter, McapCoreReadsEveryMessageAsWrittenThroughItsIndexesAndFrontToBack) {
  const auto dir = testing::make_temp_dir("mcap_writer");
  const auto drive = testing::make_drive(kT0, kSeconds, -1.0, {"hip", "knee"});
  {
    McapRecordingWriter w(dir / "drive.mcap", 64 * 1024);  // small chunks: several of them
    size_t frame = 0, joint = 0;
    for (const auto& imu : drive.imu) {
      if (frame < drive.frames.size() && drive.frames[frame].stamp <= imu.stamp) {
        w.write_camera("/camera/image_raw", drive.frames[frame], false);
        if (frame % 30 == 0) w.write_camera("/camera/compressed", drive.frames[frame], true);
        if (frame % 10 == 0) w.write_gait("/gait_parameters", drive.frames[frame].stamp, 0.12, 0.17);
        ++frame;
      }
      w.write_imu("/imu", imu);
      if (joint < drive.joints.size() && drive.joints[joint].stamp <= imu.stamp) w.write_joints("/joint_states", drive.joints[joint++]);
    }
    w.close();
  }
  const fs::path script = testing::source_dir() / "crossgait/data/testdata/mcap_writer/read_mcap.mjs";
  const auto r = testing::run_command("node " + script.string() + " " + (dir / "drive.mcap").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;

  std::map<std::string, std::vector<std::vector<std::string>>> by_kind;
  std::istringstream lines(r.output);
  for (std::string line; std::getline(lines, line);) {
    const auto w = split(line);
    if (!w.empty()) by_kind[w[0]].push_back(w);
  }
  ASSERT_EQ(by_kind["header"].size(), 1u) << r.output;
  EXPECT_EQ(by_kind["header"][0], (std::vector<std::string>{"header", "ros2", "crossgait"}));
  std::map<std::string, std::string> schema_of;
  for (const auto& c : by_kind["channel"]) {
    schema_of[c[1]] = c[2];
    EXPECT_EQ(c[3], "cdr");
    EXPECT_GT(std::stoi(c[4]), 3) << "rosbag2's offered_qos_profiles";
  }
  EXPECT_EQ(schema_of, (std::map<std::string, std::string>{{"/camera/image_raw", "sensor_msgs/msg/Image"},
                                                          {"/camera/compressed", "sensor_msgs/msg/CompressedImage"},
                                                          {"/gait_parameters", "geometry_msgs/msg/Vector3Stamped"},
                                                          {"/imu", "sensor_msgs/msg/Imu"},
                                                          {"/joint_states", "sensor_msgs/msg/JointState"}}));
  for (const auto& s : by_kind["schema"]) EXPECT_EQ(s[2], "ros2msg");
  const size_t png_frames = (drive.frames.size() + 29) / 30, gaits = (drive.frames.size() + 9) / 10;
  const size_t total = drive.imu.size() + drive.joints.size() + drive.frames.size() + png_frames + gaits;
  ASSERT_EQ(by_kind["statistics"].size(), 1u);
  EXPECT_EQ(by_kind["statistics"][0][1], std::to_string(total));
  EXPECT_GT(std::stoi(by_kind["statistics"][0][2]), 3) << "chunks";
  EXPECT_EQ(by_kind["chunk"].size(), std::stoul(by_kind["statistics"][0][2]));
  for (const auto& c : by_kind["chunk"]) EXPECT_EQ(c[1], "zstd");
  ASSERT_EQ(by_kind["message"].size(), total);
  // Stream reader: magic, header, 5 schemas and 5 channels, the chunks with their message indexes
  // (one per channel in the chunk), data end, the summary, the footer.
  ASSERT_EQ(by_kind["stream"].size(), 1u);
  EXPECT_GT(std::stoi(by_kind["stream"][0][1]), static_cast<int>(12 + by_kind["chunk"].size()));

  size_t imu = 0, joint = 0, frame = 0;
  for (const auto& m : by_kind["message"]) {
    const std::string& topic = m[1];
    const uint64_t log_ns = std::stoull(m[2]);
    const double stamp = stamp_of(m[3]);
    EXPECT_NEAR(static_cast<double>(log_ns) * 1e-9, stamp, 1e-9) << "log time = header stamp";
    if (topic == "/imu") {
      const auto& s = drive.imu.at(imu++);
      EXPECT_NEAR(stamp, s.stamp, 1e-9);
      for (int k = 0; k < 3; ++k) {
        EXPECT_EQ(std::stod(m[4 + k]), s.angular_velocity[k]);
        EXPECT_EQ(std::stod(m[7 + k]), s.linear_acceleration[k]);
      }
    } else if (topic == "/joint_states") {
      const auto& s = drive.joints.at(joint++);
      EXPECT_EQ(m[4], "hip|knee");
      EXPECT_EQ(std::stod(m[5]), s.effort[0]);
      EXPECT_EQ(std::stod(m[6]), s.effort[1]);
    } else if (topic == "/camera/image_raw") {
      const auto& f = drive.frames.at(frame++);
      EXPECT_EQ(m[4], std::to_string(f.rgb.rows));
      EXPECT_EQ(m[5], std::to_string(f.rgb.cols));
      EXPECT_EQ(m[6], "rgb8");
      EXPECT_EQ(m[8], std::to_string(f.rgb.total() * 3));
      EXPECT_EQ(std::stod(m[9]), cv::sum(f.rgb)[0] + cv::sum(f.rgb)[1] + cv::sum(f.rgb)[2]);
    } else if (topic == "/camera/compressed") {
      EXPECT_EQ(m[4], "\"rgb8;");  // "rgb8; png compressed bgr8", split at spaces
      EXPECT_EQ(m.back(), "png");
    } else if (topic == "/gait_parameters") {
      EXPECT_EQ(std::stod(m[4]), 0.12);
      EXPECT_EQ(std::stod(m[5]), 0.17);
    }
  }
  EXPECT_EQ(imu, drive.imu.size());
  EXPECT_EQ(frame, drive.frames.size());

  // Our reader and `import` take it as they take rosbag2's files.
  std::vector<ImuSample> read_back;
  McapRecordingReader(dir / "drive.mcap").read(TopicNames{"", "/imu", "", ""},
                                               {nullptr, [&](const ImuSample& s) { read_back.push_back(s); }, nullptr});
  ASSERT_EQ(read_back.size(), drive.imu.size());
  EXPECT_EQ(read_back.back().linear_acceleration, drive.imu.back().linear_acceleration);
  // (The test pictures are smaller than the dataset's crop: import it without its camera.)
  std::ofstream(dir / "m.yaml") << "defaults:\n  topics: {camera: none, gait: /gait_parameters}\nrecordings:\n"
                                   "  - {file: drive.mcap, terrain: sand, split: train, window_every: 0.2}\n";
  Config config;
  const auto report = import_dataset(load_manifest(dir / "m.yaml"), dir / "data.h5", {config, nullptr});
  // Windows end every 0.2 s from 3.96 s (a full 4 s window) to the last sample at 4.995 s: 6.
  EXPECT_EQ(report.recordings.at(0).windows, 6u) << report.recordings.at(0).summary();
  EXPECT_DOUBLE_EQ(report.labels.best.at("sand").hip_splay, 0.17);
}

TEST(McapWriter, AnAbandonedWriterLeavesNoFile) {
  const auto dir = testing::make_temp_dir("mcap_writer_abandoned");
  {
    McapRecordingWriter w(dir / "x.mcap");
    w.write_imu("/imu", {1.0, {0, 0, 9.8}, {0, 0, 0}});
    EXPECT_THROW(w.write_imu("/imu", {-1.0, {0, 0, 9.8}, {0, 0, 0}}), std::invalid_argument);
  }
  EXPECT_TRUE(fs::is_empty(dir)) << "no x.mcap and no temporary file";
}

}  // namespace
}  // namespace crossgait::data
