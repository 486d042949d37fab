// ROS 1 bags (format V2.0, uncompressed or with bz2 / lz4 chunks) through the rosbag_storage
// C++ library: sensor_msgs/{Image,CompressedImage,Imu,JointState}.
//
// Images: Image with encoding rgb8, bgr8, rgba8, bgra8 or mono8 (any `step` row padding), and
// CompressedImage whose format names jpeg/jpg or png. Frames come out as 8-bit RGB; alpha is
// dropped and mono is expanded. Stamps are header.stamp in seconds.
//
// The file's structure (header record, and the index at its end) is checked before rosbag sees
// it, so a truncated copy or a bag whose recording never finished is a RecordingError saying
// how to recover it rather than a rosbag exception. Every error names the file, and the topic
// where one applies.
#pragma once

#include <filesystem>
#include <memory>
#include <vector>

#include "crossgait/data/recording.h"

namespace crossgait::data {

class Ros1BagReader : public RecordingReader {
 public:
  // Opens the bag and loads its index; RecordingError if it cannot be opened, is not a V2.0
  // bag, is truncated or unindexed.
  explicit Ros1BagReader(const std::filesystem::path& file);
  ~Ros1BagReader() override;
  Ros1BagReader(const Ros1BagReader&) = delete;
  Ros1BagReader& operator=(const Ros1BagReader&) = delete;

  // One entry per topic, sorted by name. A topic recorded with several connections of
  // different types lists the types joined by " | ".
  std::vector<TopicInfo> topics() override;

  // Checks the wanted topics first (present, and of a supported type), then streams their
  // messages in log-time order. An empty topic name is not wanted; a wanted topic whose
  // callback is empty is checked but not decoded.
  void read(const TopicNames& topics, const RecordingVisitor& visitor) override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace crossgait::data
