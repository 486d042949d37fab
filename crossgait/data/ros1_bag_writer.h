// Writes ROS 1 bags (V2.0) through the rosbag_storage C++ library, for the simulator and the
// tests: camera frames, IMU samples, joint states and the gait parameters used.
//
// Every message's log time is its header stamp (ROS time has no 0, so stamp 0 is logged at
// 1 ns), so readers see them in stamp order. Stamps must be finite and in [0, 2^32) s, else
// std::invalid_argument; they are stored rounded to the nearest nanosecond. The bag is
// written to `<path>.tmp-<pid>` and renamed to `path` by close(): a file at `path` is always a
// complete, indexed bag.
#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include "crossgait/data/recording_writer.h"

namespace crossgait::data {

enum class BagCompression { kNone, kBz2, kLz4 };

class Ros1BagWriter : public RecordingWriter {
 public:
  // Creates `<path>.tmp-<pid>`; RecordingError if it cannot.
  explicit Ros1BagWriter(const std::filesystem::path& path,
                         BagCompression compression = BagCompression::kNone);
  // Closes (publishes) the bag, except while unwinding from an exception thrown after
  // construction: then the temporary file is removed, so an aborted run leaves no bag behind.
  // Errors are logged, as a destructor cannot throw.
  ~Ros1BagWriter() override;
  Ros1BagWriter(const Ros1BagWriter&) = delete;
  Ros1BagWriter& operator=(const Ros1BagWriter&) = delete;

  // frame.rgb must be 8-bit, 3 channels, RGB. Written as sensor_msgs/Image "rgb8", or with
  // compressed_png as sensor_msgs/CompressedImage, format "rgb8; png compressed bgr8" (what
  // ROS's compressed image transport writes; lossless).
  void write_camera(const std::string& topic, const CameraFrame& frame,
                    bool compressed_png = false) override;
  // sensor_msgs/Imu: accelerations and rates; orientation unknown (covariance[0] = -1, as the
  // message documents), other covariances zero.
  void write_imu(const std::string& topic, const ImuSample& sample) override;
  // sensor_msgs/JointState with name and effort (position and velocity left empty).
  void write_joints(const std::string& topic, const JointStateSample& sample) override;
  // geometry_msgs/Vector3Stamped: x = step height (m), y = hip splay (m), z = 0.
  void write_gait(const std::string& topic, double stamp, double step_height, double hip_splay) override;

  // Writes the index and renames the file to `path`; RecordingError if that fails. Further
  // writes are a bug (CROSSGAIT_DEMAND aborts); a second close() does nothing.
  void close() override;

  const std::filesystem::path& path() const;
  // Where the bag is while being written.
  const std::filesystem::path& temporary_path() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace crossgait::data
