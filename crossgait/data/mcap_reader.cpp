#include "crossgait/data/mcap_reader.h"

#include "crossgait/data/ros2_messages.h"

#include <lz4frame.h>
#include <zstd.h>

#include <algorithm>
#include <array>
#include <bit>
#include <cctype>
#include <climits>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <limits>
#include <map>
#include <opencv2/core.hpp>
#include <optional>
#include <set>
#include <span>
#include <sstream>
#include <string>
#include <string_view>
#include <type_traits>
#include <utility>
#include <vector>

namespace crossgait::data {
namespace {

using Bytes = std::span<const uint8_t>;

constexpr std::array<uint8_t, 8> kMagic = {0x89, 'M', 'C', 'A', 'P', '0', '\r', '\n'};
constexpr uint64_t kPrefixSize = 9;                 // opcode + uint64 content length
constexpr uint64_t kFooterSize = kPrefixSize + 20;  // the Footer record has a fixed length

enum Opcode : uint8_t {
  kHeader = 0x01,
  kFooter = 0x02,
  kSchema = 0x03,
  kChannel = 0x04,
  kMessage = 0x05,
  kChunk = 0x06,
  kStatistics = 0x0B,
  kDataEnd = 0x0F,
};

template <class... Args>
std::string cat(const Args&... args) {
  std::ostringstream out;
  (out << ... << args);
  return out.str();
}

std::string hex32(uint32_t value) {
  char text[16];
  std::snprintf(text, sizeof text, "0x%08x", value);
  return text;
}

// A malformed record or message; the caller adds the file, the offset and the topic.
class Malformed : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// CRC-32 as zlib computes it (reflected polynomial 0xEDB88320), which MCAP uses. Slicing by 8
// keeps the whole-data-section check close to memory speed.
constexpr auto kCrcTables = [] {
  std::array<std::array<uint32_t, 256>, 8> t{};
  for (uint32_t n = 0; n < 256; ++n) {
    uint32_t c = n;
    for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
    t[0][n] = c;
  }
  for (uint32_t n = 0; n < 256; ++n) {
    for (int s = 1; s < 8; ++s) t[s][n] = (t[s - 1][n] >> 8) ^ t[0][t[s - 1][n] & 0xFF];
  }
  return t;
}();

uint32_t load_le32(const uint8_t* p) {
  return uint32_t{p[0]} | uint32_t{p[1]} << 8 | uint32_t{p[2]} << 16 | uint32_t{p[3]} << 24;
}

uint64_t load_le64(const uint8_t* p) {
  return uint64_t{load_le32(p)} | uint64_t{load_le32(p + 4)} << 32;
}

class Crc32 {
 public:
  void update(Bytes bytes) {
    const auto& t = kCrcTables;
    const uint8_t* p = bytes.data();
    size_t n = bytes.size();
    uint32_t c = state_;
    for (; n >= 8; p += 8, n -= 8) {
      const uint32_t lo = load_le32(p) ^ c;
      const uint32_t hi = load_le32(p + 4);
      c = t[7][lo & 0xFF] ^ t[6][(lo >> 8) & 0xFF] ^ t[5][(lo >> 16) & 0xFF] ^ t[4][lo >> 24] ^
          t[3][hi & 0xFF] ^ t[2][(hi >> 8) & 0xFF] ^ t[1][(hi >> 16) & 0xFF] ^ t[0][hi >> 24];
    }
    for (; n > 0; ++p, --n) c = t[0][(c ^ *p) & 0xFF] ^ (c >> 8);
    state_ = c;
  }
  uint32_t value() const { return ~state_; }

 private:
  uint32_t state_ = 0xFFFFFFFFu;
};

uint32_t crc32(Bytes bytes) {
  Crc32 crc;
  crc.update(bytes);
  return crc.value();
}

// Bounds-checked little-endian reader of MCAP record fields.
class ByteCursor {
 public:
  explicit ByteCursor(Bytes bytes) : bytes_(bytes) {}

  size_t position() const { return pos_; }
  size_t remaining() const { return bytes_.size() - pos_; }

  Bytes take(uint64_t n, std::string_view field) {
    if (n > remaining()) {
      throw Malformed(cat(field, " needs ", n, " bytes at byte ", pos_,
                          " of the record, which has ", remaining(), " left"));
    }
    const Bytes out = bytes_.subspan(pos_, n);
    pos_ += n;
    return out;
  }
  uint8_t u8(std::string_view field) { return take(1, field)[0]; }
  uint16_t u16(std::string_view field) {
    const Bytes b = take(2, field);
    return static_cast<uint16_t>(b[0] | b[1] << 8);
  }
  uint32_t u32(std::string_view field) { return load_le32(take(4, field).data()); }
  uint64_t u64(std::string_view field) { return load_le64(take(8, field).data()); }
  std::string str(std::string_view field) {
    const Bytes b = take(u32(field), field);
    return {b.begin(), b.end()};
  }

 private:
  Bytes bytes_;
  size_t pos_ = 0;
};

// --- MCAP records -----------------------------------------------------------------------------

struct SchemaInfo {
  std::string name;
  std::string encoding;
};

struct ChannelInfo {
  uint16_t schema_id = 0;
  std::string topic;
  std::string message_encoding;
};

// The schemas and channels of a file, and per-channel message counts where known.
struct Catalogue {
  std::map<uint16_t, SchemaInfo> schemas;
  std::map<uint16_t, ChannelInfo> channels;
  std::map<uint16_t, uint64_t> counts;
  bool has_counts = false;

  std::string type_of(const ChannelInfo& channel) const {
    const auto it = schemas.find(channel.schema_id);
    return it == schemas.end() ? std::string() : it->second.name;
  }

  // "/a (type), /b (type)" for messages about missing or mistyped topics.
  std::string listing() const {
    std::string out;
    std::set<std::string> seen;  // a topic may be on several channels
    for (const auto& [id, channel] : channels) {
      std::string entry = cat(channel.topic, " (", type_of(channel), ")");
      if (!seen.insert(entry).second) continue;
      out += (out.empty() ? "" : ", ") + entry;
    }
    return out.empty() ? "no topics" : out;
  }
};

void parse_schema(Bytes content, Catalogue& catalogue) {
  ByteCursor in(content);
  const uint16_t id = in.u16("schema id");
  SchemaInfo schema;
  schema.name = in.str("schema name");
  schema.encoding = in.str("schema encoding");
  in.take(in.u32("schema data length"), "schema data");
  catalogue.schemas.insert_or_assign(id, std::move(schema));
}

uint16_t parse_channel(Bytes content, Catalogue& catalogue) {
  ByteCursor in(content);
  const uint16_t id = in.u16("channel id");
  ChannelInfo channel;
  channel.schema_id = in.u16("channel schema id");
  channel.topic = in.str("channel topic");
  channel.message_encoding = in.str("channel message encoding");
  in.take(in.u32("channel metadata length"), "channel metadata");
  catalogue.channels.insert_or_assign(id, std::move(channel));
  return id;
}

void parse_statistics(Bytes content, Catalogue& catalogue) {
  ByteCursor in(content);
  in.take(8 + 2 + 4 * 4 + 8 + 8, "statistics counts and times");
  ByteCursor counts(in.take(in.u32("channel message counts length"), "channel message counts"));
  while (counts.remaining() > 0) {
    const uint16_t channel = counts.u16("channel message count");
    catalogue.counts[channel] = counts.u64("channel message count");
  }
  catalogue.has_counts = true;
}

struct MessageRecord {
  uint16_t channel_id = 0;
  Bytes data;
};

MessageRecord parse_message(Bytes content) {
  ByteCursor in(content);
  MessageRecord message;
  message.channel_id = in.u16("message channel id");
  in.take(4 + 8 + 8, "message sequence and times");
  message.data = in.take(in.remaining(), "message data");
  return message;
}

// Where a record is, for error messages.
struct Where {
  explicit Where(uint64_t file_offset) : offset(file_offset) {}
  Where(uint64_t chunk_offset, uint64_t record) : offset(chunk_offset), in_chunk(record) {}

  uint64_t offset;                   // in the file (of the chunk, for a record inside one)
  std::optional<uint64_t> in_chunk;  // in the chunk's uncompressed records
};

// The parts of the file known after opening it: its size, the footer and the summary.
struct McapFile {
  explicit McapFile(const std::filesystem::path& file);

  [[noreturn]] void fail(const Where& where, std::string_view what) const {
    const std::string place = where.in_chunk
                                  ? cat("in the chunk at byte offset ", where.offset, ", at byte ",
                                        *where.in_chunk, " of its uncompressed records")
                                  : cat("at byte offset ", where.offset);
    throw RecordingError(cat("MCAP file '", path.string(), "': ", what, " [", place, "]"));
  }
  [[noreturn]] void fail(uint64_t offset, std::string_view what) const {
    fail(Where(offset), what);
  }
  // For problems with the file as a whole (topics), which have no one offset.
  [[noreturn]] void fail(std::string_view what) const {
    throw RecordingError(cat("MCAP file '", path.string(), "': ", what));
  }

  std::filesystem::path path;
  uint64_t size = 0;
  uint64_t data_limit = 0;  // the data section ends by here: the summary start, or the footer
  Catalogue summary;
  bool summary_has_channels = false;
};

McapFile::McapFile(const std::filesystem::path& file) : path(file) {
  std::error_code error;
  size = std::filesystem::file_size(path, error);
  std::ifstream in(path, std::ios::binary);
  if (error || !in) {
    throw RecordingError(cat("cannot open MCAP file '", path.string(),
                             "': ", error ? error.message() : "open failed"));
  }
  const auto read_at = [&](uint64_t offset, uint8_t* out, uint64_t n) {
    in.seekg(static_cast<std::streamoff>(offset));
    in.read(reinterpret_cast<char*>(out), static_cast<std::streamsize>(n));
    if (static_cast<uint64_t>(in.gcount()) != n) fail(offset, "cannot read the file");
  };
  const char* truncated =
      "the file is truncated (a recording that was not closed cleanly?); the MCAP CLI's "
      "`mcap recover` can salvage the records that are complete";

  std::array<uint8_t, 8> magic{};
  read_at(0, magic.data(), std::min<uint64_t>(size, magic.size()));
  if (!std::equal(magic.begin(), magic.begin() + std::min<uint64_t>(size, 8), kMagic.begin())) {
    fail(0, "no MCAP magic (\\x89MCAP0\\r\\n) at the start: not an MCAP file");
  }
  if (size < magic.size() + kFooterSize + magic.size()) {
    fail(size, cat("the file ends after ", size, " bytes, before a Footer: ", truncated));
  }
  read_at(size - magic.size(), magic.data(), magic.size());
  if (magic != kMagic) fail(size, cat("no closing MCAP magic at the end: ", truncated));

  const uint64_t footer_offset = size - magic.size() - kFooterSize;
  std::array<uint8_t, kFooterSize> footer{};
  read_at(footer_offset, footer.data(), footer.size());
  if (footer[0] != kFooter || load_le64(&footer[1]) != kFooterSize - kPrefixSize) {
    fail(footer_offset, cat("no Footer record before the closing magic: ", truncated));
  }
  const uint64_t summary_start = load_le64(&footer[9]);
  const uint32_t summary_crc = load_le32(&footer[25]);
  data_limit = footer_offset;
  if (summary_start == 0) return;  // no summary: everything comes from the data section

  if (summary_start < magic.size() + kPrefixSize || summary_start > footer_offset) {
    fail(footer_offset, cat("the Footer's summary_start ", summary_start,
                            " is outside the file: the file is corrupt"));
  }
  data_limit = summary_start;
  // The summary CRC covers the summary, the summary offsets and the footer up to the CRC.
  std::vector<uint8_t> summary_bytes(footer_offset + kFooterSize - 4 - summary_start);
  read_at(summary_start, summary_bytes.data(), summary_bytes.size());
  if (summary_crc != 0 && crc32(summary_bytes) != summary_crc) {
    fail(summary_start, cat("summary CRC mismatch (stored ", hex32(summary_crc), ", computed ",
                            hex32(crc32(summary_bytes)), "): the file is corrupt"));
  }
  const Bytes records = Bytes(summary_bytes).first(footer_offset - summary_start);
  for (uint64_t at = 0; at < records.size();) {
    const Where where{summary_start + at};
    if (records.size() - at < kPrefixSize) fail(where, "a summary record is cut off");
    const uint8_t opcode = records[at];
    const uint64_t length = load_le64(&records[at + 1]);
    if (length > records.size() - at - kPrefixSize) {
      fail(where, cat("a summary record claims ", length, " bytes, past the footer"));
    }
    const Bytes content = records.subspan(at + kPrefixSize, length);
    try {
      if (opcode == kSchema) parse_schema(content, summary);
      if (opcode == kChannel) parse_channel(content, summary);
      if (opcode == kStatistics) parse_statistics(content, summary);
    } catch (const Malformed& e) {
      fail(where, e.what());
    }
    at += kPrefixSize + length;
  }
  summary_has_channels = !summary.channels.empty();
}

// Decompression target that grows as output appears, to one byte past the size the chunk
// declares: a corrupt size then neither makes us allocate it nor hides extra output.
class Output {
 public:
  Output(std::vector<uint8_t>& buffer, uint64_t expected, size_t compressed)
      : buffer_(buffer),
        cap_(expected == std::numeric_limits<uint64_t>::max() ? expected : expected + 1),
        first_(std::max<uint64_t>(uint64_t{compressed} * 4, 1 << 20)) {}

  // Makes room to write; false when the output already passed the declared size.
  bool make_room() {
    if (used_ < window()) return true;
    if (buffer_.size() >= cap_) return false;
    buffer_.resize(std::min<uint64_t>(cap_, std::max<uint64_t>(buffer_.size() * 2, first_)));
    return true;
  }
  uint8_t* next() { return buffer_.data() + used_; }
  size_t room() const { return window() - used_; }
  void advance(size_t n) { used_ += n; }
  size_t used() const { return used_; }
  Bytes bytes() const { return Bytes(buffer_).first(used_); }

 private:
  // The buffer is kept between chunks; only its first cap_ bytes are used for this one.
  size_t window() const { return std::min<uint64_t>(buffer_.size(), cap_); }

  std::vector<uint8_t>& buffer_;
  uint64_t cap_;
  uint64_t first_;
  size_t used_ = 0;
};

struct Lz4Free {
  void operator()(LZ4F_dctx* context) const { LZ4F_freeDecompressionContext(context); }
};
struct ZstdFree {
  void operator()(ZSTD_DCtx* context) const { ZSTD_freeDCtx(context); }
};

// Reads the data section front to back, checking the chunk and data-section CRCs.
class DataSectionReader {
 public:
  explicit DataSectionReader(const McapFile& file) : file_(file) {}

  // Calls on_record(opcode, content, where) for every Schema, Channel and Message record, at
  // the top level or inside a chunk, in file order. Malformed from it is reported at `where`.
  template <class OnRecord>
  void run(OnRecord&& on_record);

 private:
  void read_exact(uint8_t* out, uint64_t n, uint64_t offset);
  void skip(uint64_t n, uint64_t offset);
  Bytes chunk_records(Bytes content);
  Bytes unzstd(Bytes compressed, uint64_t expected);
  Bytes unlz4(Bytes compressed, uint64_t expected);

  const McapFile& file_;
  std::ifstream in_;
  Crc32 crc_;
  std::vector<uint8_t> content_;
  std::vector<uint8_t> plain_;
  std::unique_ptr<ZSTD_DCtx, ZstdFree> zstd_;
  std::unique_ptr<LZ4F_dctx, Lz4Free> lz4_;
};

void DataSectionReader::read_exact(uint8_t* out, uint64_t n, uint64_t offset) {
  in_.read(reinterpret_cast<char*>(out), static_cast<std::streamsize>(n));
  if (static_cast<uint64_t>(in_.gcount()) != n) {
    file_.fail(offset, "unexpected end of file (was it truncated while being read?)");
  }
}

void DataSectionReader::skip(uint64_t n, uint64_t offset) {
  // Skipped records still count towards the data-section CRC, so they are read, in pieces.
  std::array<uint8_t, 64 * 1024> block;
  while (n > 0) {
    const uint64_t piece = std::min<uint64_t>(n, block.size());
    read_exact(block.data(), piece, offset);
    crc_.update(Bytes(block).first(piece));
    n -= piece;
  }
}

template <class OnRecord>
void DataSectionReader::run(OnRecord&& on_record) {
  in_.open(file_.path, std::ios::binary);
  if (!in_) file_.fail(0, "cannot open the file");
  in_.seekg(static_cast<std::streamoff>(kMagic.size()));
  crc_.update(kMagic);
  const auto deliver = [&](uint8_t opcode, Bytes content, const Where& where) {
    if (opcode != kSchema && opcode != kChannel && opcode != kMessage) return;
    try {
      on_record(opcode, content, where);
    } catch (const Malformed& e) {
      file_.fail(where, e.what());
    }
  };

  const uint64_t limit = file_.data_limit;
  for (uint64_t pos = kMagic.size();;) {
    if (limit - pos < kPrefixSize) {
      file_.fail(pos, pos == limit ? "the data section ends without a DataEnd record"
                                   : "a record is cut off before the summary or footer");
    }
    std::array<uint8_t, kPrefixSize> prefix{};
    read_exact(prefix.data(), prefix.size(), pos);
    const uint8_t opcode = prefix[0];
    const uint64_t length = load_le64(&prefix[1]);
    if (length > limit - pos - kPrefixSize) {
      file_.fail(pos, cat("a record (opcode ", static_cast<int>(opcode), ") claims ", length,
                          " bytes, past the end of the data section at byte offset ", limit,
                          ": the file is truncated or corrupt"));
    }
    if (pos == kMagic.size() && opcode != kHeader) {
      file_.fail(pos, "the first record is not a Header record");
    }
    if (opcode == kDataEnd) {
      // Its CRC covers every byte before it, from the leading magic on.
      const uint32_t computed = crc_.value();
      std::array<uint8_t, 4> stored_bytes{};
      if (length < stored_bytes.size()) file_.fail(pos, "the DataEnd record is too short");
      read_exact(stored_bytes.data(), stored_bytes.size(), pos);
      const uint32_t stored = load_le32(stored_bytes.data());
      if (stored != 0 && stored != computed) {
        file_.fail(pos, cat("data section CRC mismatch (stored ", hex32(stored), ", computed ",
                            hex32(computed), "): the file is corrupt"));
      }
      return;
    }
    crc_.update(prefix);
    if (opcode == kSchema || opcode == kChannel || opcode == kMessage || opcode == kChunk) {
      content_.resize(length);
      read_exact(content_.data(), length, pos);
      crc_.update(content_);
      if (opcode != kChunk) {
        deliver(opcode, content_, Where(pos));
      } else {
        Bytes records;
        try {
          records = chunk_records(content_);
        } catch (const Malformed& e) {
          file_.fail(pos, cat("bad chunk: ", e.what()));
        }
        for (uint64_t at = 0; at < records.size();) {
          const Where where{pos, at};
          if (records.size() - at < kPrefixSize) file_.fail(where, "a record is cut off");
          const uint8_t inner = records[at];
          const uint64_t inner_length = load_le64(&records[at + 1]);
          if (inner_length > records.size() - at - kPrefixSize) {
            file_.fail(where, cat("a record claims ", inner_length, " bytes, past the chunk end"));
          }
          deliver(inner, records.subspan(at + kPrefixSize, inner_length), where);
          at += kPrefixSize + inner_length;
        }
      }
    } else {
      skip(length, pos);  // Header, attachments, metadata, indexes and unknown opcodes
    }
    pos += kPrefixSize + length;
  }
}

Bytes DataSectionReader::chunk_records(Bytes content) {
  ByteCursor in(content);
  in.take(8 + 8, "chunk message times");
  const uint64_t uncompressed_size = in.u64("chunk uncompressed_size");
  const uint32_t uncompressed_crc = in.u32("chunk uncompressed_crc");
  const std::string compression = in.str("chunk compression");
  const Bytes records = in.take(in.u64("chunk records length"), "chunk records");
  Bytes plain;
  if (compression.empty()) {
    if (records.size() != uncompressed_size) {
      throw Malformed(cat("an uncompressed chunk of ", records.size(),
                          " bytes declares uncompressed_size ", uncompressed_size));
    }
    plain = records;
  } else if (compression == "zstd") {
    plain = unzstd(records, uncompressed_size);
  } else if (compression == "lz4") {
    plain = unlz4(records, uncompressed_size);
  } else {
    throw Malformed(
        cat("chunk compression '", compression, "' is not supported (supported: none, zstd, lz4)"));
  }
  if (uncompressed_crc != 0 && crc32(plain) != uncompressed_crc) {
    throw Malformed(cat("chunk CRC mismatch (stored ", hex32(uncompressed_crc), ", computed ",
                        hex32(crc32(plain)), "): the file is corrupt"));
  }
  return plain;
}

// The checks common to both decompressors, once the input is used up or output overflowed.
Bytes checked_output(const Output& out, uint64_t expected, bool complete, const char* codec) {
  if (out.used() > expected) {
    throw Malformed(
        cat(codec, " data decompresses to more than the declared uncompressed_size ", expected));
  }
  if (!complete) throw Malformed(cat(codec, " data ends inside a frame (truncated?)"));
  if (out.used() != expected) {
    throw Malformed(cat(codec, " data decompresses to ", out.used(),
                        " bytes, not the declared uncompressed_size ", expected));
  }
  return out.bytes();
}

Bytes DataSectionReader::unzstd(Bytes compressed, uint64_t expected) {
  if (!zstd_) {
    zstd_.reset(ZSTD_createDCtx());
    if (!zstd_) throw std::bad_alloc();
  }
  ZSTD_DCtx_reset(zstd_.get(), ZSTD_reset_session_only);
  Output out(plain_, expected, compressed.size());
  ZSTD_inBuffer in{compressed.data(), compressed.size(), 0};
  size_t hint = 1;
  while (out.make_room()) {
    ZSTD_outBuffer target{out.next(), out.room(), 0};
    const size_t consumed_before = in.pos;
    hint = ZSTD_decompressStream(zstd_.get(), &target, &in);
    if (ZSTD_isError(hint)) throw Malformed(cat("zstd: ", ZSTD_getErrorName(hint)));
    out.advance(target.pos);
    if (hint == 0 && in.pos == in.size) break;                // every frame is complete
    if (target.pos == 0 && in.pos == consumed_before) break;  // input ends inside a frame
  }
  return checked_output(out, expected, hint == 0 && in.pos == in.size, "zstd");
}

Bytes DataSectionReader::unlz4(Bytes compressed, uint64_t expected) {
  if (!lz4_) {
    LZ4F_dctx* context = nullptr;
    if (LZ4F_isError(LZ4F_createDecompressionContext(&context, LZ4F_VERSION))) {
      throw std::bad_alloc();
    }
    lz4_.reset(context);
  } else {
    LZ4F_resetDecompressionContext(lz4_.get());  // an earlier chunk may have failed mid-frame
  }
  Output out(plain_, expected, compressed.size());
  size_t consumed = 0;
  size_t hint = 1;
  while (out.make_room()) {
    size_t produced = out.room();
    size_t taken = compressed.size() - consumed;
    hint = LZ4F_decompress(lz4_.get(), out.next(), &produced, compressed.data() + consumed, &taken,
                           nullptr);
    if (LZ4F_isError(hint)) throw Malformed(cat("lz4: ", LZ4F_getErrorName(hint)));
    out.advance(produced);
    consumed += taken;
    if (hint == 0 && consumed == compressed.size()) break;  // every frame is complete
    if (produced == 0 && taken == 0) break;                 // input ends inside a frame
  }
  return checked_output(out, expected, hint == 0 && consumed == compressed.size(), "lz4");
}

// --- topics -----------------------------------------------------------------------------------

enum class Role : uint8_t { kNone, kImage, kCompressedImage, kImu, kJoints, kGait };

// "sensor_msgs/msg/Imu" and the ROS 1 spelling "sensor_msgs/Imu" name the same type.
std::string canonical_type(std::string type) {
  const auto at = type.find("/msg/");
  if (at != std::string::npos) type.erase(at, 4);
  return type;
}

struct WantedTopic {
  const std::string* name;
  const char* purpose;
  const char* types;  // for messages
};

// The role of a channel for the wanted topics; RecordingError if its topic is wanted but its
// type or encoding cannot be read.
Role classify(const McapFile& file, const Catalogue& catalogue, const ChannelInfo& channel,
              const TopicNames& topics) {
  const std::string type = canonical_type(catalogue.type_of(channel));
  const auto check = [&](const char* purpose, const char* expected, Role role) {
    if (role == Role::kNone) {
      file.fail(cat("topic '", channel.topic, "' (", purpose, ") has type '",
                    catalogue.type_of(channel), "', not ", expected,
                    "; the file has: ", catalogue.listing()));
    }
    if (channel.message_encoding != "cdr") {
      file.fail(cat("topic '", channel.topic, "' (", purpose, ") has message encoding '",
                    channel.message_encoding, "', not cdr"));
    }
    return role;
  };
  if (!topics.camera.empty() && channel.topic == topics.camera) {
    return check("camera", "sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage",
                 type == "sensor_msgs/Image"             ? Role::kImage
                 : type == "sensor_msgs/CompressedImage" ? Role::kCompressedImage
                                                         : Role::kNone);
  }
  if (!topics.imu.empty() && channel.topic == topics.imu) {
    return check("IMU", "sensor_msgs/msg/Imu",
                 type == "sensor_msgs/Imu" ? Role::kImu : Role::kNone);
  }
  if (!topics.joints.empty() && channel.topic == topics.joints) {
    return check("joint states", "sensor_msgs/msg/JointState",
                 type == "sensor_msgs/JointState" ? Role::kJoints : Role::kNone);
  }
  if (!topics.gait.empty() && channel.topic == topics.gait) {
    return check("gait parameters", "geometry_msgs/msg/Vector3Stamped",
                 type == "geometry_msgs/Vector3Stamped" ? Role::kGait : Role::kNone);
  }
  return Role::kNone;
}

// Decodes one message; malformed content becomes a RecordingError naming the topic.
template <class Decode>
auto decode_or_fail(const McapFile& file, const ChannelInfo& channel, const Catalogue& catalogue,
                    const Where& where, Decode&& decode) {
  try {
    return decode();
  } catch (const CdrError& e) {
    file.fail(where,
              cat("topic '", channel.topic, "' (", catalogue.type_of(channel), "): ", e.what()));
  } catch (const Malformed& e) {
    file.fail(where,
              cat("topic '", channel.topic, "' (", catalogue.type_of(channel), "): ", e.what()));
  } catch (const cv::Exception& e) {
    file.fail(where, cat("topic '", channel.topic, "' (", catalogue.type_of(channel),
                         "): OpenCV: ", e.what()));
  }
}

}  // namespace

struct McapRecordingReader::Impl {
  explicit Impl(const std::filesystem::path& path) : file(path) {}

  // Schemas, channels and message counts from one pass over the data section (done once).
  const Catalogue& streamed() {
    if (streamed_catalogue) return *streamed_catalogue;
    Catalogue catalogue;
    catalogue.schemas = file.summary.schemas;
    catalogue.channels = file.summary.channels;
    DataSectionReader reader(file);
    reader.run([&](uint8_t opcode, Bytes content, const Where&) {
      if (opcode == kSchema) parse_schema(content, catalogue);
      if (opcode == kChannel) parse_channel(content, catalogue);
      if (opcode == kMessage) {
        const MessageRecord message = parse_message(content);
        if (!catalogue.channels.contains(message.channel_id)) {
          throw Malformed(cat("a message on channel ", message.channel_id,
                              ", which no Channel record before it defines"));
        }
        ++catalogue.counts[message.channel_id];
      }
    });
    catalogue.has_counts = true;
    streamed_catalogue = std::move(catalogue);
    return *streamed_catalogue;
  }

  McapFile file;
  std::optional<Catalogue> streamed_catalogue;
};

McapRecordingReader::McapRecordingReader(const std::filesystem::path& file)
    : impl_(std::make_unique<Impl>(file)) {}

McapRecordingReader::~McapRecordingReader() = default;

std::vector<TopicInfo> McapRecordingReader::topics() {
  const McapFile& file = impl_->file;
  const Catalogue& catalogue =
      file.summary_has_channels && file.summary.has_counts ? file.summary : impl_->streamed();
  std::vector<TopicInfo> topics;
  for (const auto& [id, channel] : catalogue.channels) {
    const auto count = catalogue.counts.find(id);
    const uint64_t messages = count == catalogue.counts.end() ? 0 : count->second;
    const std::string& topic = channel.topic;  // named: clang 14 cannot capture bindings
    const std::string type = catalogue.type_of(channel);
    const auto same = std::find_if(topics.begin(), topics.end(), [&](const TopicInfo& t) {
      return t.name == topic && t.type == type;
    });
    if (same != topics.end()) {
      same->message_count += messages;  // one topic recorded on several channels
    } else {
      topics.push_back({channel.topic, type, messages});
    }
  }
  return topics;
}

void McapRecordingReader::read(const TopicNames& topics, const RecordingVisitor& visitor) {
  const McapFile& file = impl_->file;
  // Check every wanted topic before delivering anything.
  const Catalogue& known = file.summary_has_channels ? file.summary : impl_->streamed();
  const WantedTopic wanted[] = {
      {&topics.camera, "camera", "sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage"},
      {&topics.imu, "IMU", "sensor_msgs/msg/Imu"},
      {&topics.joints, "joint states", "sensor_msgs/msg/JointState"},
      {&topics.gait, "gait parameters", "geometry_msgs/msg/Vector3Stamped"},
  };
  for (const WantedTopic& want : wanted) {
    if (want.name->empty()) continue;
    bool found = false;
    for (const auto& [id, channel] : known.channels) {
      if (channel.topic != *want.name) continue;
      found = true;
      classify(file, known, channel, topics);
    }
    if (!found) {
      file.fail(cat("no topic '", *want.name, "' (", want.purpose, ", ", want.types,
                    "); the file has: ", known.listing(),
                    ". Set the topic names to ones the file has."));
    }
  }

  Catalogue catalogue;
  catalogue.schemas = file.summary.schemas;
  catalogue.channels = file.summary.channels;
  std::vector<Role> roles(std::numeric_limits<uint16_t>::max() + 1, Role::kNone);
  for (const auto& [id, channel] : catalogue.channels) {
    roles[id] = classify(file, catalogue, channel, topics);
  }
  DataSectionReader reader(file);
  reader.run([&](uint8_t opcode, Bytes content, const Where& where) {
    if (opcode == kSchema) {
      parse_schema(content, catalogue);
      return;
    }
    if (opcode == kChannel) {
      const uint16_t id = parse_channel(content, catalogue);
      roles[id] = classify(file, catalogue, catalogue.channels.at(id), topics);
      return;
    }
    const MessageRecord message = parse_message(content);
    const Role role = roles[message.channel_id];
    if (role == Role::kNone) {
      if (!catalogue.channels.contains(message.channel_id)) {
        throw Malformed(cat("a message on channel ", message.channel_id,
                            ", which no Channel record before it defines"));
      }
      return;
    }
    const ChannelInfo& channel = catalogue.channels.at(message.channel_id);
    const auto decode = [&](auto decoder) {
      return decode_or_fail(file, channel, catalogue, where, [&] { return decoder(message.data); });
    };
    switch (role) {
      case Role::kImage:
        if (visitor.on_camera) visitor.on_camera(decode(ros2::decode_image));
        break;
      case Role::kCompressedImage:
        if (visitor.on_camera) visitor.on_camera(decode(ros2::decode_compressed_image));
        break;
      case Role::kImu:
        if (visitor.on_imu) visitor.on_imu(decode(ros2::decode_imu));
        break;
      case Role::kJoints:
        if (visitor.on_joints) visitor.on_joints(decode(ros2::decode_joint_state));
        break;
      case Role::kGait:
        if (visitor.on_gait) visitor.on_gait(decode(ros2::decode_gait));
        break;
      case Role::kNone:
        break;
    }
  });
}

}  // namespace crossgait::data
