#include "crossgait/data/ros1_bag_reader.h"

#include <bzlib.h>
#include <roslz4/lz4s.h>
#include <rosbag/bag.h>
#include <rosbag/exceptions.h>
#include <rosbag/view.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <climits>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <map>
#include <new>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <optional>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>

#include "crossgait/data/ros1_messages.h"

namespace crossgait::data {
namespace {

namespace fs = std::filesystem;

constexpr std::string_view kVersionLine = "#ROSBAG V2.0\n";
// Record opcodes of the V2.0 format.
constexpr uint8_t kOpMessageData = 0x02;
constexpr uint8_t kOpFileHeader = 0x03;
constexpr uint8_t kOpIndexData = 0x04;
constexpr uint8_t kOpChunk = 0x05;
constexpr uint8_t kOpChunkInfo = 0x06;
constexpr uint8_t kOpConnection = 0x07;
// Record headers are a few hundred bytes; a larger length means corruption, and capping it
// keeps a corrupt length from turning into a multi-gigabyte allocation.
constexpr uint32_t kMaxRecordHeader = 1 << 20;
constexpr uint32_t kMaxConnectionData = 16 << 20;  // message definitions, some kB
// rosbag's chunks are 768 kB by default; a chunk claiming more than this is refused before its
// uncompressed size is allocated.
constexpr uint32_t kMaxChunkSize = 1u << 30;

constexpr std::string_view kImageType = "sensor_msgs/Image";
constexpr std::string_view kCompressedImageType = "sensor_msgs/CompressedImage";
constexpr std::string_view kImuType = "sensor_msgs/Imu";
constexpr std::string_view kJointStateType = "sensor_msgs/JointState";
constexpr std::string_view kGaitType = "geometry_msgs/Vector3Stamped";

[[noreturn]] void fail(const fs::path& file, const std::string& what) {
  throw RecordingError(file.string() + ": " + what);
}

std::string reindex_hint(const fs::path& file) {
  return "`rosbag reindex " + file.string() +
         "` rebuilds the index from the complete chunks "
         "(it keeps the original as *.orig.bag)";
}

// `in_data`: the cut is past the bag header, so whole chunks may be there to recover.
std::string truncated(const fs::path& file, uint64_t size, const std::string& where,
                      bool in_data = true) {
  return "truncated: the file ends at byte " + std::to_string(size) + ", " + where +
         " (an incomplete copy or download?). Copy it again" +
         (in_data ? ", or " + reindex_hint(file) : std::string()) + ".";
}

// Checks everything rosbag reads when opening the file -- the header record; the index of
// connection and chunk-info records from index_pos to the end; each chunk's header and the
// index records after it -- so that a truncated or unindexed bag gets an error saying how to
// recover it. rosbag's own exceptions say less, its open() leaks what it had read when it
// throws, and it trusts field lengths (a damaged one makes it read past its buffers).
class StructureCheck {
 public:
  explicit StructureCheck(const fs::path& file) : file_(file) {
    std::error_code ec;
    size_ = fs::file_size(file, ec);
    if (ec) fail(file, "cannot open: " + ec.message());
    in_.open(file, std::ios::binary);
    if (!in_) fail(file, "cannot open for reading");
  }

  void run() {
    std::string version(kVersionLine.size(), '\0');
    const auto got = read_bytes(0, version.data(), version.size());
    if (got < version.size() || version != kVersionLine) {
      const std::string start = version.substr(0, got);
      if (start.rfind("#ROSBAG V", 0) == 0 && start.find('\n') != std::string::npos) {
        fail(file_, "ROS bag format " + start.substr(8, start.find('\n') - 8) +
                        " is not supported (only V2.0); convert it with `rosbag filter " +
                        file_.string() + " new.bag True`");
      }
      if (size_ == 0) fail(file_, "empty file, not a ROS 1 bag");
      if (std::string(kVersionLine).rfind(start, 0) == 0) {
        fail(file_, "truncated: the file is " + std::to_string(size_) +
                        " bytes, shorter than a bag's version line. Copy it again.");
      }
      fail(file_, "not a ROS 1 bag (it does not start with \"#ROSBAG V2.0\")");
    }

    const Record header = read_record(kVersionLine.size(), "in the bag header record", false);
    const auto index_pos = header.number<uint64_t>("index_pos");
    const auto conn_count = header.number<uint32_t>("conn_count");
    const auto chunk_count = header.number<uint32_t>("chunk_count");
    if (header.op() != kOpFileHeader || !index_pos || !conn_count || !chunk_count) {
      corrupt("the record after the version line is not a valid bag header record");
    }
    if (*index_pos == 0) {
      fail(file_,
           "the bag has no index: its recording was not closed cleanly (rosbag record "
           "killed, or a *.bag.active file). " +
               reindex_hint(file_) + ".");
    }
    if (*index_pos > size_) {
      fail(file_,
           truncated(file_, size_, "before its index at byte " + std::to_string(*index_pos)));
    }
    if (*index_pos < header.end) {
      corrupt("the bag header puts the index at byte " + std::to_string(*index_pos) +
              ", inside the header record");
    }

    // The index, read the way rosbag does: conn_count connection records, then chunk_count
    // chunk-info records.
    const uint64_t index_count = uint64_t{*conn_count} + *chunk_count;
    std::vector<std::pair<uint64_t, uint32_t>> chunks;  // position, connections in it
    uint64_t pos = *index_pos;
    for (uint64_t i = 0; i < index_count; ++i) {
      if (pos >= size_) {
        fail(file_, truncated(file_, size_,
                              "inside its index (" + std::to_string(i) + " of " +
                                  std::to_string(index_count) + " records present)"));
      }
      const bool connection = i < *conn_count;
      const Record r =
          read_record(pos, "in the index record at byte " + std::to_string(pos), true, connection);
      if (r.op() != (connection ? kOpConnection : kOpChunkInfo)) {
        corrupt(std::string("expected a ") + (connection ? "connection" : "chunk-info") +
                " record at byte " + std::to_string(pos));
      }
      if (!connection) {
        const auto chunk_pos = r.number<uint64_t>("chunk_pos");
        const auto count = r.number<uint32_t>("count");
        if (!chunk_pos || !count || *chunk_pos < header.end || *chunk_pos >= *index_pos ||
            r.data_len != uint64_t{*count} * 8) {
          corrupt("malformed chunk-info record at byte " + std::to_string(pos));
        }
        chunks.emplace_back(*chunk_pos, *count);
      }
      pos = r.end;
    }

    // Each chunk's header and records, and the per-connection index records that follow its
    // data: rosbag seeks to every offset they hold and trusts the lengths it finds there.
    for (const auto& [chunk_pos, count] : chunks) {
      const auto where = "in the chunk at byte " + std::to_string(chunk_pos);
      Record r = read_record(chunk_pos, where);
      if (r.op() != kOpChunk || r.end > *index_pos) corrupt("no valid chunk " + where);
      const auto records = chunk_records(chunk_pos, r);
      for (uint32_t i = 0; i < count; ++i) {
        const uint64_t at = r.end;
        r = read_record(at, where);
        if (r.op() != kOpIndexData || r.end > *index_pos) {
          corrupt("expected an index-data record at byte " + std::to_string(at));
        }
        check_index_entries(at, r, records, chunk_pos);
      }
    }
  }

 private:
  struct Record {
    std::map<std::string, std::string, std::less<>> fields;
    uint64_t data_len = 0;
    uint64_t end = 0;  // first byte after the record's data

    std::optional<uint8_t> op() const {
      auto it = fields.find("op");
      if (it == fields.end() || it->second.size() != 1) return std::nullopt;
      return static_cast<uint8_t>(it->second[0]);
    }
    template <class T>
    std::optional<T> number(std::string_view name) const {
      auto it = fields.find(name);
      if (it == fields.end() || it->second.size() != sizeof(T)) return std::nullopt;
      T value = 0;  // little-endian on disk
      for (size_t i = sizeof(T); i-- > 0;) {
        value = static_cast<T>((value << 8) | static_cast<uint8_t>(it->second[i]));
      }
      return value;
    }
  };

  [[noreturn]] void corrupt(const std::string& what) {
    fail(file_, "corrupt: " + what + " (a damaged copy?). Copy it again, or try " +
                    reindex_hint(file_) + ".");
  }

  size_t read_bytes(uint64_t pos, char* out, size_t n) {
    if (pos >= size_) return 0;
    n = static_cast<size_t>(std::min<uint64_t>(n, size_ - pos));
    in_.clear();
    in_.seekg(static_cast<std::streamoff>(pos));
    in_.read(out, static_cast<std::streamsize>(n));
    if (static_cast<size_t>(in_.gcount()) != n) {
      fail(file_, "read error at byte " + std::to_string(pos));
    }
    return n;
  }

  uint32_t read_u32(uint64_t pos, const std::string& where, bool in_data) {
    std::array<unsigned char, 4> b{};
    if (read_bytes(pos, reinterpret_cast<char*>(b.data()), b.size()) < b.size()) {
      fail(file_, truncated(file_, size_, where, in_data));
    }
    return uint32_t{b[0]} | uint32_t{b[1]} << 8 | uint32_t{b[2]} << 16 | uint32_t{b[3]} << 24;
  }

  // Fields of u32 length + "name=value", as in record headers and connection records' data.
  std::map<std::string, std::string, std::less<>> parse_fields(std::string_view bytes,
                                                               uint64_t pos) {
    return parse_fields(bytes, "the record at byte " + std::to_string(pos));
  }
  std::map<std::string, std::string, std::less<>> parse_fields(std::string_view bytes,
                                                               const std::string& record) {
    std::map<std::string, std::string, std::less<>> fields;
    while (!bytes.empty()) {
      // (fewer than 4 bytes left: no room for a field's length)
      if (bytes.size() < 4 || read_le32(bytes.data()) > bytes.size() - 4) {
        corrupt("malformed fields in " + record);
      }
      const uint32_t len = read_le32(bytes.data());
      const std::string_view field = bytes.substr(4, len);
      const auto eq = field.find('=');
      if (eq == std::string_view::npos) corrupt("malformed fields in " + record);
      fields.emplace(std::string(field.substr(0, eq)), std::string(field.substr(eq + 1)));
      bytes.remove_prefix(4 + len);
    }
    return fields;
  }

  static uint32_t read_le32(const char* p) {
    const auto* b = reinterpret_cast<const unsigned char*>(p);
    return uint32_t{b[0]} | uint32_t{b[1]} << 8 | uint32_t{b[2]} << 16 | uint32_t{b[3]} << 24;
  }

  // A record: [u32 header length][header fields][u32 data length][data]. The data is only
  // bounds-checked, except where rosbag parses it as fields too (connection records).
  Record read_record(uint64_t pos, const std::string& where, bool in_data = true,
                     bool data_has_fields = false) {
    Record r;
    const uint32_t header_len = read_u32(pos, where, in_data);
    if (header_len > kMaxRecordHeader) {
      corrupt("the record at byte " + std::to_string(pos) + " claims a " +
              std::to_string(header_len) + "-byte header");
    }
    if (pos + 4 + header_len > size_) fail(file_, truncated(file_, size_, where, in_data));
    std::string bytes(header_len, '\0');
    read_bytes(pos + 4, bytes.data(), bytes.size());
    r.fields = parse_fields(bytes, pos);
    const uint64_t data_pos = pos + 8 + header_len;
    r.data_len = read_u32(data_pos - 4, where, in_data);
    r.end = data_pos + r.data_len;
    if (r.end > size_) fail(file_, truncated(file_, size_, where, in_data));
    if (data_has_fields) {
      if (r.data_len > kMaxConnectionData) {
        corrupt("the connection record at byte " + std::to_string(pos) + " claims " +
                std::to_string(r.data_len) + " bytes");
      }
      bytes.assign(r.data_len, '\0');
      read_bytes(data_pos, bytes.data(), bytes.size());
      parse_fields(bytes, pos);
    }
    return r;
  }

  // A record inside a chunk: its opcode and connection id.
  struct ChunkRecord {
    uint8_t op = 0;
    uint32_t conn = 0;
  };

  // The chunk's data, uncompressed, walked record by record: offset in the chunk -> record.
  std::map<uint64_t, ChunkRecord> chunk_records(uint64_t chunk_pos, const Record& chunk) {
    const auto at = " in the chunk at byte " + std::to_string(chunk_pos);
    const auto it = chunk.fields.find("compression");
    const auto size = chunk.number<uint32_t>("size");
    if (it == chunk.fields.end() || !size) corrupt("a chunk header without compression or size" + at);
    if (*size > kMaxChunkSize) {
      corrupt("the chunk at byte " + std::to_string(chunk_pos) + " claims " +
              std::to_string(*size) + " bytes uncompressed");
    }
    const std::string& compression = it->second;
    std::string stored(chunk.data_len, '\0');
    read_bytes(chunk.end - chunk.data_len, stored.data(), stored.size());
    std::string data;
    if (compression == "none") {
      if (*size != chunk.data_len) corrupt("an uncompressed chunk whose size field differs from its length" + at);
      data = std::move(stored);
    } else if (compression == "bz2" || compression == "lz4") {
      data.assign(*size, '\0');
      unsigned int produced = *size;
      const bool ok =
          compression == "bz2"
              ? BZ2_bzBuffToBuffDecompress(data.data(), &produced, stored.data(),
                                           static_cast<unsigned int>(stored.size()), 0, 0) == BZ_OK
              : roslz4_buffToBuffDecompress(stored.data(), static_cast<unsigned int>(stored.size()),
                                            data.data(), &produced) == ROSLZ4_OK;
      if (!ok || produced != *size) corrupt("the " + compression + " data does not decompress to its size" + at);
    } else {
      fail(file_, "chunk compression '" + compression + "'" + at +
                      " is not supported (ROS 1 bags use none, bz2 or lz4)");
    }

    std::map<uint64_t, ChunkRecord> records;
    std::string_view rest = data;
    uint64_t offset = 0;
    while (!rest.empty()) {
      const auto here = " at offset " + std::to_string(offset) + at;
      if (rest.size() < 8) corrupt("a record cut short" + here);
      const uint32_t header_len = read_le32(rest.data());
      if (header_len > rest.size() - 8) corrupt("a record header longer than its chunk" + here);
      const uint32_t data_len = read_le32(rest.data() + 4 + header_len);
      if (data_len > rest.size() - 8 - header_len) corrupt("a record longer than its chunk" + here);
      Record r;
      r.fields = parse_fields(rest.substr(4, header_len), "the record" + here);
      const auto op = r.op();
      const auto conn = r.number<uint32_t>("conn");
      if (op == kOpMessageData) {
        if (!conn || !r.number<uint64_t>("time")) corrupt("a message record without conn or time" + here);
      } else if (op == kOpConnection) {
        if (!conn || r.fields.find("topic") == r.fields.end()) corrupt("a connection record without conn or topic" + here);
        parse_fields(rest.substr(8 + header_len, data_len), "the connection record" + here);
      } else {
        corrupt("a record that is neither a message nor a connection" + here);
      }
      records[offset] = {*op, *conn};
      const uint64_t length = uint64_t{8} + header_len + data_len;
      rest.remove_prefix(length);
      offset += length;
    }
    return records;
  }

  // An index-data record: (time, offset) entries; each offset starts the record rosbag reads,
  // past connection records, up to a message of the index's connection.
  void check_index_entries(uint64_t pos, const Record& index,
                           const std::map<uint64_t, ChunkRecord>& records, uint64_t chunk_pos) {
    const auto here = " in the index-data record at byte " + std::to_string(pos);
    const auto ver = index.number<uint32_t>("ver");
    const auto conn = index.number<uint32_t>("conn");
    const auto count = index.number<uint32_t>("count");
    if (!ver || *ver != 1 || !conn || !count || index.data_len != uint64_t{*count} * 12) {
      corrupt("malformed fields" + here);
    }
    std::string entries(index.data_len, '\0');
    read_bytes(index.end - index.data_len, entries.data(), entries.size());
    for (uint32_t i = 0; i < *count; ++i) {
      const uint32_t offset = read_le32(entries.data() + 12 * i + 8);
      auto it = records.find(offset);
      while (it != records.end() && it->second.op == kOpConnection) ++it;
      if (records.find(offset) == records.end() || it == records.end() || it->second.conn != *conn) {
        corrupt("entry " + std::to_string(i) + here + " points at offset " + std::to_string(offset) +
                " of the chunk at byte " + std::to_string(chunk_pos) +
                ", where no message of its connection starts");
      }
    }
  }

  fs::path file_;
  uint64_t size_ = 0;
  std::ifstream in_;
};

}  // namespace

struct Ros1BagReader::Impl {
  fs::path file;
  rosbag::Bag bag;
  std::optional<std::vector<TopicInfo>> topics;

  // Runs a rosbag call, turning what it throws into a RecordingError naming the file and what
  // was being read.
  template <class F>
  decltype(auto) guarded(const std::string& context, F&& f) {
    try {
      return f();
    } catch (const rosbag::BagUnindexedException&) {
      fail(file, context + ": the bag has no index. " + reindex_hint(file) + ".");
    } catch (const ros::Exception& e) {  // BagException and serialisation overruns
      fail(file, context + ": " + e.what() + " (a corrupt bag?)");
    } catch (const std::bad_alloc&) {
      fail(file, context + ": a length field is implausibly large (corrupt bag)");
    } catch (const std::length_error&) {
      fail(file, context + ": a length field is implausibly large (corrupt bag)");
    }
  }

  const std::vector<TopicInfo>& topic_list() {
    if (topics) return *topics;
    std::map<std::string, TopicInfo> by_name;
    std::map<std::string, std::set<std::string>> types;
    guarded("reading the index", [&] {
      rosbag::View all(bag);
      for (const rosbag::ConnectionInfo* c : all.getConnections()) {
        const uint32_t id = c->id;
        rosbag::View one(bag, [id](const rosbag::ConnectionInfo* x) { return x->id == id; });
        TopicInfo& info = by_name[c->topic];
        info.name = c->topic;
        info.message_count += one.size();
        types[c->topic].insert(c->datatype);
      }
    });
    std::vector<TopicInfo> list;
    for (auto& [name, info] : by_name) {
      for (const auto& type : types[name]) info.type += (info.type.empty() ? "" : " | ") + type;
      list.push_back(std::move(info));
    }
    topics = std::move(list);
    return *topics;
  }

  std::string describe_topics() {
    const auto& list = topic_list();
    if (list.empty()) return "the bag has no topics";
    std::string out = "the bag has";
    for (size_t i = 0; i < list.size(); ++i) {
      out += (i ? ", " : " ") + list[i].name + " [" + list[i].type + ", " +
             std::to_string(list[i].message_count) +
             (list[i].message_count == 1 ? " message]" : " messages]");
    }
    return out;
  }

  // Fails unless `topic` is in the bag with only types from `accepted`.
  void check_topic(const std::string& role, const std::string& topic,
                   const std::vector<std::string_view>& accepted) {
    const auto& list = topic_list();
    auto it =
        std::find_if(list.begin(), list.end(), [&](const TopicInfo& t) { return t.name == topic; });
    std::string wanted;
    for (auto a : accepted) wanted += (wanted.empty() ? "" : " or ") + std::string(a);
    if (it == list.end()) {
      fail(file, "topic '" + topic + "' (" + role + ", " + wanted + ") not found; " +
                     describe_topics() + ". Set TopicNames::" + role +
                     " to one of them, or to \"\" to skip it.");
    }
    std::string_view types = it->type;
    for (size_t start = 0; start <= types.size();) {
      auto end = types.find(" | ", start);
      if (end == std::string_view::npos) end = types.size();
      const auto type = types.substr(start, end - start);
      if (std::find(accepted.begin(), accepted.end(), type) == accepted.end()) {
        fail(file, "topic '" + topic + "' (" + role + ") is " + std::string(type) + ", expected " +
                       wanted + "; " + describe_topics() + ".");
      }
      start = end + 3;
    }
  }

  template <class Msg>
  boost::shared_ptr<Msg> instantiate(const rosbag::MessageInstance& m) {
    // Every vector element needs at least one byte of the message: a claimed length beyond that
    // is damage, refused before it is allocated (bad_alloc, reported by guarded()).
    ros1::AllocationLimit limit(size_t{32} * m.size() + (size_t{1} << 20));
    auto msg = guarded("topic '" + m.getTopic() + "'", [&] { return m.instantiate<Msg>(); });
    if (!msg) {
      fail(file, "topic '" + m.getTopic() + "': the " + m.getDataType() +
                     " definition stored in the bag (MD5 " + m.getMD5Sum() +
                     ") differs from this build's (" + ros::message_traits::md5sum<Msg>() +
                     "); migrate the bag with `rosbag fix`");
    }
    return msg;
  }

  std::string where(const std::string& topic, const ros::Time& stamp) {
    std::ostringstream s;
    s.precision(17);
    s << "topic '" << topic << "', message stamped " << ros1::to_seconds(stamp) << " s";
    return s.str();
  }

  // A message as our struct; what cannot be converted fails naming the topic and stamp.
  template <class Msg>
  auto convert(const Msg& msg, const std::string& topic) {
    try {
      return ros1::from_ros(msg);
    } catch (const std::invalid_argument& e) {
      fail(file, where(topic, msg.header.stamp) + ": " + e.what());
    }
  }
};

Ros1BagReader::Ros1BagReader(const fs::path& file) {
  StructureCheck(file).run();
  // After the check: constructing a rosbag::Bag loads its encryption plugins (milliseconds).
  impl_ = std::make_unique<Impl>();
  impl_->file = file;
  impl_->guarded("opening", [&] { impl_->bag.open(file.string(), rosbag::bagmode::Read); });
}

Ros1BagReader::~Ros1BagReader() = default;

std::vector<TopicInfo> Ros1BagReader::topics() { return impl_->topic_list(); }

void Ros1BagReader::read(const TopicNames& topics, const RecordingVisitor& visitor) {
  Impl& d = *impl_;
  const std::vector<std::string_view> camera_types{kImageType, kCompressedImageType};
  if (!topics.camera.empty()) d.check_topic("camera", topics.camera, camera_types);
  if (!topics.imu.empty()) d.check_topic("imu", topics.imu, {kImuType});
  if (!topics.joints.empty()) d.check_topic("joints", topics.joints, {kJointStateType});
  if (!topics.gait.empty()) d.check_topic("gait", topics.gait, {kGaitType});

  // Only topics with a callback are read; the others were checked above.
  std::vector<std::string> names;
  if (!topics.camera.empty() && visitor.on_camera) names.push_back(topics.camera);
  if (!topics.imu.empty() && visitor.on_imu) names.push_back(topics.imu);
  if (!topics.joints.empty() && visitor.on_joints) names.push_back(topics.joints);
  if (!topics.gait.empty() && visitor.on_gait) names.push_back(topics.gait);
  if (names.empty()) return;

  rosbag::View view(d.bag, rosbag::TopicQuery(names));
  auto it = d.guarded("reading", [&] { return view.begin(); });
  while (it != view.end()) {
    const rosbag::MessageInstance& m = *it;
    const std::string& topic = m.getTopic();
    // Decoding stays inside the error translation; the callbacks run outside it, so their own
    // exceptions reach the caller unchanged.
    if (topic == topics.camera) {
      CameraFrame frame = m.getDataType() == kImageType
                              ? d.convert(*d.instantiate<ros1::Image>(m), topic)
                              : d.convert(*d.instantiate<ros1::CompressedImage>(m), topic);
      visitor.on_camera(std::move(frame));
    } else if (topic == topics.imu) {
      visitor.on_imu(d.convert(*d.instantiate<ros1::Imu>(m), topic));
    } else if (topic == topics.joints) {
      visitor.on_joints(d.convert(*d.instantiate<ros1::JointState>(m), topic));
    } else if (topic == topics.gait) {
      visitor.on_gait(d.convert(*d.instantiate<ros1::Vector3Stamped>(m), topic));
    }
    d.guarded("reading topic '" + topic + "'", [&] { ++it; });
  }
}

}  // namespace crossgait::data
