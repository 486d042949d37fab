// What the simulator writes recordings through: a ROS 1 bag (ros1_bag_writer.h) or a ROS 2 bag in
// MCAP (mcap_writer.h), with the same messages either way.
#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include "crossgait/data/recording.h"

namespace crossgait::data {

class RecordingWriter {
 public:
  virtual ~RecordingWriter() = default;
  // frame.rgb: 8-bit RGB. sensor_msgs Image "rgb8", or with compressed_png a lossless PNG
  // CompressedImage.
  virtual void write_camera(const std::string& topic, const CameraFrame& frame, bool compressed_png = false) = 0;
  virtual void write_imu(const std::string& topic, const ImuSample& sample) = 0;
  virtual void write_joints(const std::string& topic, const JointStateSample& sample) = 0;
  // geometry_msgs Vector3Stamped: x = step height (m), y = hip splay (m), z = 0.
  virtual void write_gait(const std::string& topic, double stamp, double step_height, double hip_splay) = 0;
  // Completes the file and renames it into place; RecordingError if that fails.
  virtual void close() = 0;
};

enum class RecordingFormat { kRos1Bag, kMcap };
const char* recording_extension(RecordingFormat format);  // ".bag", ".mcap"

// A writer of `format` at `path` (written to a temporary, renamed at close()).
std::unique_ptr<RecordingWriter> open_recording_writer(const std::filesystem::path& path, RecordingFormat format);

}  // namespace crossgait::data
