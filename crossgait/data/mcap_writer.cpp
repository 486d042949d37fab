#include "crossgait/data/mcap_writer.h"

#include <fcntl.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <unistd.h>
#include <zstd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <map>
#include <tuple>
#include <vector>

#include "crossgait/data/cdr_writer.h"
#include "crossgait/data/ros1_bag_writer.h"
#include "crossgait/util/atomic_file.h"
#include "crossgait/util/check.h"

namespace crossgait::data {

const char* recording_extension(RecordingFormat format) { return format == RecordingFormat::kMcap ? ".mcap" : ".bag"; }

std::unique_ptr<RecordingWriter> open_recording_writer(const std::filesystem::path& path, RecordingFormat format) {
  if (format == RecordingFormat::kMcap) return std::make_unique<McapRecordingWriter>(path);
  return std::make_unique<Ros1BagWriter>(path);
}

namespace {

// The ROS 2 message definitions (common_interfaces), fields only, as rosbag2 concatenates them:
// the type, then each dependency after a line of '=' and "MSG: pkg/Name".
const char* const kSeparator = "================================================================================\n";
const std::map<std::string, std::string> kMsg = {
    {"builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n"},
    {"std_msgs/Header", "builtin_interfaces/Time stamp\nstring frame_id\n"},
    {"geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"},
    {"geometry_msgs/Quaternion", "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"},
    {"geometry_msgs/Vector3Stamped", "std_msgs/Header header\ngeometry_msgs/Vector3 vector\n"},
    {"sensor_msgs/Image",
     "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n"},
    {"sensor_msgs/CompressedImage", "std_msgs/Header header\nstring format\nuint8[] data\n"},
    {"sensor_msgs/Imu",
     "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n"
     "geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n"
     "geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n"},
    {"sensor_msgs/JointState",
     "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n"},
};
const std::map<std::string, std::vector<std::string>> kDependencies = {
    {"geometry_msgs/Vector3Stamped", {"std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Vector3"}},
    {"sensor_msgs/Image", {"std_msgs/Header", "builtin_interfaces/Time"}},
    {"sensor_msgs/CompressedImage", {"std_msgs/Header", "builtin_interfaces/Time"}},
    {"sensor_msgs/Imu", {"std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Quaternion", "geometry_msgs/Vector3"}},
    {"sensor_msgs/JointState", {"std_msgs/Header", "builtin_interfaces/Time"}},
};

std::string schema_text(const std::string& type) {
  std::string text = kMsg.at(type);
  for (const auto& d : kDependencies.at(type)) text += kSeparator + std::string("MSG: ") + d + "\n" + kMsg.at(d);
  return text;
}

// rosbag2's record of the publisher's QoS: reliable, volatile, keep last.
const char* const kQos =
    "- history: 1\n  depth: 10\n  reliability: 1\n  durability: 2\n  deadline:\n    sec: 2147483647\n    nsec: "
    "4294967295\n  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n"
    "    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions: false\n";

// Little-endian record building.
struct Bytes {
  std::vector<uint8_t> b;
  template <class T>
  void put(T v) {
    const auto* p = reinterpret_cast<const uint8_t*>(&v);
    b.insert(b.end(), p, p + sizeof(T));
  }
  void str(const std::string& s) {
    put(static_cast<uint32_t>(s.size()));
    b.insert(b.end(), s.begin(), s.end());
  }
  void raw(const std::vector<uint8_t>& v) { b.insert(b.end(), v.begin(), v.end()); }
};

std::vector<uint8_t> record(uint8_t opcode, const Bytes& content) {
  Bytes r;
  r.put(opcode);
  r.put(static_cast<uint64_t>(content.b.size()));
  r.raw(content.b);
  return r.b;
}

constexpr uint8_t kHeader = 0x01, kFooter = 0x02, kSchema = 0x03, kChannel = 0x04, kMessage = 0x05, kChunk = 0x06,
                  kMessageIndex = 0x07, kChunkIndex = 0x08, kStatistics = 0x0B, kSummaryOffset = 0x0E, kDataEnd = 0x0F;
const uint8_t kMagic[8] = {0x89, 'M', 'C', 'A', 'P', '0', '\r', '\n'};

uint64_t nanoseconds(double stamp) {
  if (!std::isfinite(stamp) || stamp < 0 || stamp >= 18e9) {
    throw std::invalid_argument("MCAP writer: stamp " + std::to_string(stamp) + " s is not a time in [0, 1.8e10) s");
  }
  return static_cast<uint64_t>(std::llround(stamp * 1e9));
}

void header(CdrWriter& w, double stamp, const std::string& frame) {
  const uint64_t ns = nanoseconds(stamp);
  w.put(static_cast<int32_t>(ns / 1000000000));
  w.put(static_cast<uint32_t>(ns % 1000000000));
  w.put_string(frame);
}

}  // namespace

struct McapRecordingWriter::Impl {
  std::filesystem::path path, tmp;
  std::FILE* file = nullptr;
  uint64_t offset = 0;
  size_t chunk_bytes;
  bool closed = false;

  struct Channel {
    uint16_t id, schema;
    std::string topic;
    uint32_t sequence = 0;
    uint64_t count = 0;
  };
  std::map<std::string, uint16_t> schemas;  // type -> id
  std::vector<std::pair<std::string, std::string>> schema_records;  // (type, text) by id - 1
  std::map<std::string, Channel> channels;  // topic -> channel
  std::vector<std::string> channel_order;

  // The open chunk.
  Bytes chunk;
  uint64_t chunk_start = UINT64_MAX, chunk_end = 0;
  std::map<uint16_t, std::vector<std::pair<uint64_t, uint64_t>>> chunk_index;  // channel -> (log time, offset)
  std::vector<std::vector<uint8_t>> chunk_index_records;
  uint64_t message_start = UINT64_MAX, message_end = 0, messages = 0;
  uint32_t chunks = 0;

  void write(const void* data, size_t n) {
    if (n && std::fwrite(data, 1, n, file) != n) {
      throw RecordingError(tmp.string() + ": cannot write the MCAP file (disk full?)");
    }
    offset += n;
  }
  void write(const std::vector<uint8_t>& v) { write(v.data(), v.size()); }

  uint16_t channel_for(const std::string& topic, const std::string& type) {
    if (auto it = channels.find(topic); it != channels.end()) return it->second.id;
    auto s = schemas.find(type);
    if (s == schemas.end()) {
      const auto id = static_cast<uint16_t>(schemas.size() + 1);  // 0 is "no schema"
      s = schemas.emplace(type, id).first;
      const std::string name = type.substr(0, type.find('/')) + "/msg/" + type.substr(type.find('/') + 1);
      schema_records.emplace_back(name, schema_text(type));
      write(schema_record(id));
    }
    const auto id = static_cast<uint16_t>(channels.size());
    channels[topic] = {id, s->second, topic};
    channel_order.push_back(topic);
    write(channel_record(channels[topic]));
    return id;
  }
  std::vector<uint8_t> schema_record(uint16_t id) const {
    Bytes c;
    c.put(id);
    c.str(schema_records[id - 1].first);
    c.str("ros2msg");
    c.str(schema_records[id - 1].second);
    return record(kSchema, c);
  }
  std::vector<uint8_t> channel_record(const Channel& ch) const {
    Bytes metadata;
    metadata.str("offered_qos_profiles");
    metadata.str(kQos);
    Bytes c;
    c.put(ch.id);
    c.put(ch.schema);
    c.str(ch.topic);
    c.str("cdr");
    c.put(static_cast<uint32_t>(metadata.b.size()));
    c.raw(metadata.b);
    return record(kChannel, c);
  }

  // A message on a channel registered by channel_for(), into the open chunk.
  void message(const std::string& topic, double stamp, const CdrWriter& data) {
    CROSSGAIT_DEMAND(!closed, "McapRecordingWriter: write after close()");
    const uint64_t t = nanoseconds(stamp);
    Channel& ch = channels.at(topic);
    Bytes m;
    m.put(ch.id);
    m.put(ch.sequence++);
    m.put(t);  // log time
    m.put(t);  // publish time
    m.raw(data.bytes());
    chunk_index[ch.id].push_back({t, static_cast<uint64_t>(chunk.b.size())});
    chunk.raw(record(kMessage, m));
    ++ch.count;
    ++messages;
    chunk_start = std::min(chunk_start, t), chunk_end = std::max(chunk_end, t);
    message_start = std::min(message_start, t), message_end = std::max(message_end, t);
    if (chunk.b.size() >= chunk_bytes) flush_chunk();
  }

  void flush_chunk() {
    if (chunk.b.empty()) return;
    std::vector<uint8_t> compressed(ZSTD_compressBound(chunk.b.size()));
    const size_t n = ZSTD_compress(compressed.data(), compressed.size(), chunk.b.data(), chunk.b.size(), 3);
    CROSSGAIT_DEMAND(!ZSTD_isError(n), "zstd compression of an MCAP chunk failed");
    compressed.resize(n);
    Bytes c;
    c.put(chunk_start);
    c.put(chunk_end);
    c.put(static_cast<uint64_t>(chunk.b.size()));
    c.put(uint32_t{0});  // uncompressed CRC: not computed (allowed)
    c.str("zstd");
    c.put(static_cast<uint64_t>(compressed.size()));
    c.raw(compressed);
    const uint64_t start = offset;
    write(record(kChunk, c));
    const uint64_t length = offset - start;
    // Its message indexes, one per channel, right after it.
    Bytes offsets;
    const uint64_t index_start = offset;
    for (const auto& [id, entries] : chunk_index) {
      offsets.put(id);
      offsets.put(offset);
      Bytes idx;
      idx.put(id);
      idx.put(static_cast<uint32_t>(entries.size() * 16));
      for (const auto& [t, at] : entries) idx.put(t), idx.put(at);
      write(record(kMessageIndex, idx));
    }
    Bytes ci;
    ci.put(chunk_start);
    ci.put(chunk_end);
    ci.put(start);
    ci.put(length);
    ci.put(static_cast<uint32_t>(offsets.b.size()));
    ci.raw(offsets.b);
    ci.put(offset - index_start);
    ci.str("zstd");
    ci.put(static_cast<uint64_t>(compressed.size()));
    ci.put(static_cast<uint64_t>(chunk.b.size()));
    chunk_index_records.push_back(record(kChunkIndex, ci));
    ++chunks;
    chunk.b.clear();
    chunk_index.clear();
    chunk_start = UINT64_MAX, chunk_end = 0;
  }

  void finish() {
    flush_chunk();
    Bytes data_end;
    data_end.put(uint32_t{0});  // data section CRC: not computed (allowed)
    write(record(kDataEnd, data_end));
    // The summary: schemas, channels, statistics, chunk indexes; then where each group starts.
    const uint64_t summary_start = offset;
    std::vector<std::tuple<uint8_t, uint64_t, uint64_t>> groups;
    const auto group = [&](uint8_t opcode, const std::function<void()>& body) {
      const uint64_t start = offset;
      body();
      if (offset > start) groups.emplace_back(opcode, start, offset - start);
    };
    group(kSchema, [&] {
      for (uint16_t id = 1; id <= schema_records.size(); ++id) write(schema_record(id));
    });
    group(kChannel, [&] {
      for (const auto& topic : channel_order) write(channel_record(channels.at(topic)));
    });
    group(kStatistics, [&] {
      Bytes s;
      s.put(messages);
      s.put(static_cast<uint16_t>(schema_records.size()));
      s.put(static_cast<uint32_t>(channels.size()));
      s.put(uint32_t{0});  // attachments
      s.put(uint32_t{0});  // metadata
      s.put(chunks);
      s.put(messages ? message_start : uint64_t{0});
      s.put(message_end);
      Bytes counts;
      for (const auto& topic : channel_order) counts.put(channels.at(topic).id), counts.put(channels.at(topic).count);
      s.put(static_cast<uint32_t>(counts.b.size()));
      s.raw(counts.b);
      write(record(kStatistics, s));
    });
    group(kChunkIndex, [&] {
      for (const auto& r : chunk_index_records) write(r);
    });
    const uint64_t summary_offset_start = offset;
    for (const auto& [opcode, start, length] : groups) {
      Bytes so;
      so.put(opcode);
      so.put(start);
      so.put(length);
      write(record(kSummaryOffset, so));
    }
    Bytes footer;
    footer.put(summary_start);
    footer.put(summary_offset_start);
    footer.put(uint32_t{0});  // summary CRC: not computed (allowed)
    write(record(kFooter, footer));
    write(kMagic, sizeof kMagic);
  }
};

McapRecordingWriter::McapRecordingWriter(const std::filesystem::path& path, size_t chunk_bytes)
    : impl_(std::make_unique<Impl>()) {
  impl_->path = path;
  impl_->tmp = path;
  impl_->tmp += ".tmp-" + std::to_string(::getpid());
  impl_->chunk_bytes = chunk_bytes;
  impl_->file = std::fopen(impl_->tmp.c_str(), "wb");
  if (!impl_->file) throw RecordingError(impl_->tmp.string() + ": cannot create the MCAP file (is the folder writable?)");
  impl_->write(kMagic, sizeof kMagic);
  Bytes h;
  h.str("ros2");
  h.str("crossgait");
  impl_->write(record(kHeader, h));
}

McapRecordingWriter::~McapRecordingWriter() {
  if (impl_->file) std::fclose(impl_->file);
  if (!impl_->closed) {
    std::error_code ec;
    std::filesystem::remove(impl_->tmp, ec);
  }
}

void McapRecordingWriter::write_camera(const std::string& topic, const CameraFrame& frame, bool compressed_png) {
  CROSSGAIT_DEMAND(frame.rgb.type() == CV_8UC3, "write_camera: frames are 8-bit RGB");
  const std::string type = compressed_png ? "sensor_msgs/CompressedImage" : "sensor_msgs/Image";
  impl_->channel_for(topic, type);
  CdrWriter w;
  header(w, frame.stamp, "camera");
  if (compressed_png) {
    cv::Mat bgr;
    cv::cvtColor(frame.rgb, bgr, cv::COLOR_RGB2BGR);
    std::vector<uint8_t> png;
    cv::imencode(".png", bgr, png);
    w.put_string("rgb8; png compressed bgr8");
    w.put_bytes(png.data(), png.size());
  } else {
    const cv::Mat rgb = frame.rgb.isContinuous() ? frame.rgb : frame.rgb.clone();
    w.put(static_cast<uint32_t>(rgb.rows));
    w.put(static_cast<uint32_t>(rgb.cols));
    w.put_string("rgb8");
    w.put(uint8_t{0});
    w.put(static_cast<uint32_t>(rgb.cols * 3));
    w.put_bytes(rgb.data, rgb.total() * 3);
  }
  impl_->message(topic, frame.stamp, w);
}

void McapRecordingWriter::write_imu(const std::string& topic, const ImuSample& s) {
  impl_->channel_for(topic, "sensor_msgs/Imu");
  CdrWriter w;
  header(w, s.stamp, "imu");
  for (double v : {0.0, 0.0, 0.0, 1.0}) w.put(v);  // orientation unknown:
  for (int i = 0; i < 9; ++i) w.put(i == 0 ? -1.0 : 0.0);  // covariance[0] = -1, as the message documents
  for (double v : s.angular_velocity) w.put(v);
  for (int i = 0; i < 9; ++i) w.put(0.0);
  for (double v : s.linear_acceleration) w.put(v);
  for (int i = 0; i < 9; ++i) w.put(0.0);
  impl_->message(topic, s.stamp, w);
}

void McapRecordingWriter::write_joints(const std::string& topic, const JointStateSample& s) {
  impl_->channel_for(topic, "sensor_msgs/JointState");
  CdrWriter w;
  header(w, s.stamp, "");
  w.put_strings(s.names);
  w.put_sequence(std::vector<double>{});
  w.put_sequence(std::vector<double>{});
  w.put_sequence(s.effort);
  impl_->message(topic, s.stamp, w);
}

void McapRecordingWriter::write_gait(const std::string& topic, double stamp, double step_height, double hip_splay) {
  impl_->channel_for(topic, "geometry_msgs/Vector3Stamped");
  CdrWriter w;
  header(w, stamp, "");
  w.put(step_height);
  w.put(hip_splay);
  w.put(0.0);
  impl_->message(topic, stamp, w);
}

void McapRecordingWriter::close() {
  if (impl_->closed) return;
  impl_->finish();
  const bool flushed = std::fflush(impl_->file) == 0 && ::fsync(::fileno(impl_->file)) == 0;
  std::fclose(impl_->file);
  impl_->file = nullptr;
  if (!flushed) throw RecordingError(impl_->tmp.string() + ": cannot complete the MCAP file (disk full?)");
  try {
    util::commit_file(impl_->tmp, impl_->path);
  } catch (const util::FileWriteError& e) {
    throw RecordingError(e.what());
  }
  impl_->closed = true;
}

}  // namespace crossgait::data
