// ROS 2 bags in the MCAP format (rosbag2's default storage since Iron): a streaming reader of
// CDR-encoded sensor_msgs/msg/{Image,CompressedImage,Imu,JointState}, written from the MCAP
// specification (no MCAP library is packaged for Debian).
//
// The data section is read front to back, so files without a summary (a rosbag2 bag written
// with no summary, or with summary_start 0) and files without chunks read the same as indexed
// ones; the summary is used only for topics() and the up-front topic check when it is there.
// Chunk compression: none, "zstd" and "lz4" (LZ4 frame format). Chunk and data-section CRCs are
// checked where the writer stored them (0 means none). Unknown record opcodes are skipped.
//
// Every problem with the file (truncated anywhere, bad CRC, malformed record or message,
// unsupported encoding, missing topic) is a RecordingError naming the file and the byte offset
// or topic. Messages are streamed to the visitor as they are read, so a data-section CRC
// mismatch (checked at the DataEnd record) is reported after the messages before it.
#pragma once

#include <filesystem>
#include <memory>
#include <vector>

#include "crossgait/data/recording.h"

namespace crossgait::data {

class McapRecordingReader : public RecordingReader {
 public:
  // Checks the magic at both ends and the footer, and loads the summary if there is one;
  // RecordingError if the file cannot be opened or is not a complete MCAP file.
  explicit McapRecordingReader(const std::filesystem::path& file);
  ~McapRecordingReader() override;
  McapRecordingReader(const McapRecordingReader&) = delete;
  McapRecordingReader& operator=(const McapRecordingReader&) = delete;

  // One entry per topic, in channel-id order. Counts come from the summary's Statistics
  // record when present, else from a pass over the data section (cached for read()).
  std::vector<TopicInfo> topics() override;

  // Checks the wanted topics first (from the summary's channels, else from a pass over the
  // data section), then streams their messages in file order. An empty topic name is not
  // wanted; a wanted topic whose callback is empty is checked but not decoded.
  void read(const TopicNames& topics, const RecordingVisitor& visitor) override;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace crossgait::data
