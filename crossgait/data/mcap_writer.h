// Writes ROS 2 bags in MCAP, rosbag2's MCAP profile: profile "ros2", one "ros2msg" schema per
// message type (the .msg definitions with their dependencies), "cdr" channels (XCDR1 little
// endian) carrying rosbag2's offered_qos_profiles, zstd-compressed chunks each followed by its
// message indexes, and a summary (schemas, channels, statistics, chunk indexes, summary
// offsets). Written from the MCAP specification (no MCAP library is packaged for Debian) for the
// simulator; data/mcap_reader.h and the npm @mcap/core reader read it.
//
// A message's log time is its header stamp (as Ros1BagWriter logs). The file is written to
// `<path>.tmp-<pid>` and renamed to `path` by close() after an fsync: a file at `path` is
// always complete.
#pragma once

#include <filesystem>
#include <memory>
#include <string>

#include "crossgait/data/recording_writer.h"

namespace crossgait::data {

class McapRecordingWriter : public RecordingWriter {
 public:
  // RecordingError if the temporary file cannot be created.
  explicit McapRecordingWriter(const std::filesystem::path& path, size_t chunk_bytes = 1 << 20);
  // Without close(): the temporary file is removed, nothing is left behind.
  ~McapRecordingWriter() override;
  McapRecordingWriter(const McapRecordingWriter&) = delete;
  McapRecordingWriter& operator=(const McapRecordingWriter&) = delete;

  void write_camera(const std::string& topic, const CameraFrame& frame, bool compressed_png = false) override;
  void write_imu(const std::string& topic, const ImuSample& sample) override;
  void write_joints(const std::string& topic, const JointStateSample& sample) override;
  void write_gait(const std::string& topic, double stamp, double step_height, double hip_splay) override;
  void close() override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace crossgait::data
