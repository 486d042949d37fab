// The nodes' end-to-end tests (ROS 1 and ROS 2) check every tick against an offline engine fed
// exactly the inputs the node had: the drive they replay, the tick log they read back, and the
// replay itself.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "crossgait/config/config.h"
#include "crossgait/data/recording.h"

namespace crossgait::testing {

// A drive over [t0, t0 + seconds): IMU at 200 Hz (one sample with a NaN gyro at nan_imu_at),
// joint efforts of `joint_names` at 100 Hz, camera frames (test_picture) at 20 Hz.
struct Drive {
  std::vector<data::ImuSample> imu;
  std::vector<data::JointStateSample> joints;
  std::vector<data::CameraFrame> frames;
};
Drive make_drive(double t0, double seconds, double nan_imu_at, const std::vector<std::string>& joint_names);

// A row of the nodes' --tick-log (docs/ros.md).
struct TickRow {
  double stamp;
  std::string health;
  double step_height, hip_splay, proposal_step_height, proposal_hip_splay, image_age_s;
  uint64_t imu_messages;
  double imu_last;
  uint64_t joint_messages;
  double joints_last;
};
std::vector<TickRow> read_tick_log(const std::filesystem::path& file);

struct ReplayResult {
  size_t ticks = 0, matched = 0, nominal = 0;
  size_t on_extra_frames = 0;  // ticks whose image came from `extra_frames`
  double max_difference = 0;
  std::optional<size_t> imu_first, joints_first;  // index of the first message the node received
  std::vector<std::string> failures;             // what did not match, per tick (first few)
};

// Replays `rows` offline: before each tick, the engine gets the same prefix of IMU and joint
// messages the node had (counted from the first one it received: a node that lost messages
// mid-stream is a failure) and the frame behind its image; ticked at the same stamp, health,
// proposal and gait must match within 1e-6. `frames` and `extra_frames` are the camera frames
// the node may have seen. Uses the bundle at `model` with the node's runtime settings.
ReplayResult replay_offline(const std::vector<TickRow>& rows, const Drive& drive,
                            const std::vector<data::CameraFrame>& extra_frames, const std::filesystem::path& model,
                            const RuntimeConfig& runtime);

}  // namespace crossgait::testing
