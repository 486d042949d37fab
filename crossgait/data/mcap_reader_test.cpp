// The truth comes from an independent writer: testdata/mcap_writer/write_mcap.mjs (Node.js,
// @mcap/core with @foxglove/cdr, zstd and lz4 from npm), which writes each file together with
// the values it put in it. Set up with: npm ci --prefix crossgait/data/testdata/mcap_writer
#include "crossgait/data/mcap_reader.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <opencv2/core.hpp>
#include <sstream>
#include <string>
#include <vector>

namespace crossgait::data {
namespace {

namespace fs = std::filesystem;

// --- running the writer -----------------------------------------------------------------------

// Runs a shell command; its exit status and combined output.
std::pair<int, std::string> run(const std::string& command) {
  std::string output;
  FILE* pipe = popen((command + " 2>&1").c_str(), "r");
  if (pipe == nullptr) return {-1, "popen failed"};
  std::array<char, 4096> buffer;
  for (size_t n; (n = fread(buffer.data(), 1, buffer.size(), pipe)) > 0;) {
    output.append(buffer.data(), n);
  }
  const int status = pclose(pipe);
  return {status, output};
}

std::string shell_quoted(const fs::path& path) { return "'" + path.string() + "'"; }

class TempDir {
 public:
  TempDir()
      : path_(fs::temp_directory_path() / ("crossgait_mcap_test_" + std::to_string(getpid()))) {
    fs::create_directories(path_);
  }
  ~TempDir() {
    std::error_code ignored;
    fs::remove_all(path_, ignored);
  }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

const fs::path& temp_dir() {
  static const TempDir dir;
  return dir.path();
}

std::string read_bytes(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

std::string hex(size_t value) {
  std::ostringstream out;
  out << std::hex << value;
  return out.str();
}

// The recording that `options` describe, from write_mcap.mjs. Recordings are cached in the
// temporary directory under a hash of the writer, its package lock and the options, because
// CTest runs each test in its own process and Node takes about 0.4 s per file.
fs::path recording(const std::string& options) {
  static std::map<std::string, fs::path> known;
  if (const auto it = known.find(options); it != known.end()) return it->second;
  const fs::path writer_dir =
      fs::path(CROSSGAIT_SOURCE_DIR) / "crossgait/data/testdata/mcap_writer";
  const std::string script = read_bytes(writer_dir / "write_mcap.mjs");
  const std::string lock = read_bytes(writer_dir / "package-lock.json");
  const std::string key = hex(std::hash<std::string>{}(script + '\0' + lock + '\0' + options));
  const fs::path cache =
      fs::temp_directory_path() / ("crossgait_mcap_writer_cache_" + std::to_string(getuid()));
  const fs::path out = cache / (key + ".mcap");
  const fs::path expected = cache / (key + ".mcap.expected.txt");
  if (!fs::exists(out) || !fs::exists(expected)) {
    auto [found, node] = run("command -v node");
    while (!node.empty() && (node.back() == '\n' || node.back() == '\r')) node.pop_back();
    if (found != 0) ADD_FAILURE() << "node is not on PATH: the MCAP tests need Node.js";
    if (!fs::exists(writer_dir / "node_modules")) {
      ADD_FAILURE() << "the writer's npm packages are missing: run "
                    << "npm ci --prefix crossgait/data/testdata/mcap_writer";
    }
    // Written beside the cache, then renamed in: parallel test processes may race here.
    const fs::path fresh = temp_dir() / (key + ".mcap");
    const auto [status, output] =
        run(shell_quoted(node) + " " + shell_quoted(writer_dir / "write_mcap.mjs") + " " +
            shell_quoted(fresh) + " " + options);
    if (status != 0 || !fs::exists(fresh)) {
      ADD_FAILURE() << "write_mcap.mjs " << options << " failed:\n" << output;
      return fresh;
    }
    fs::create_directories(cache);
    fs::rename(fresh.string() + ".expected.txt", expected);
    fs::rename(fresh, out);
  }
  known[options] = out;
  return out;
}

fs::path write_bytes(const std::string& name, const std::string& bytes) {
  const fs::path path = temp_dir() / name;
  // A new file each time: ext4 flushes a truncated-and-rewritten file to disk on close, which
  // made the many-cuts tests wait on the disk.
  fs::remove(path);
  std::ofstream(path, std::ios::binary)
      .write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  return path;
}

// --- what the writer wrote --------------------------------------------------------------------

struct Expected {
  std::string kind;  // imu, joints, image, png, gait
  int64_t sec = 0;
  uint32_t nanosec = 0;
  std::vector<double> values;  // imu: angular velocity then linear acceleration; joints: effort;
                               // gait: step height, hip splay
  std::vector<std::string> names;
  int frame = 0;
  std::string encoding;
  int width = 0;
  int height = 0;
};

std::vector<Expected> expected_messages(const fs::path& recording_path) {
  std::ifstream in(recording_path.string() + ".expected.txt");
  std::vector<Expected> out;
  for (std::string line; std::getline(in, line);) {
    std::istringstream tokens(line);
    Expected e;
    tokens >> e.kind >> e.sec >> e.nanosec;
    std::string token;
    const auto number = [&] {
      tokens >> token;
      return std::strtod(token.c_str(), nullptr);  // correctly rounded: JS printed round-trip
    };
    if (e.kind == "imu") {
      for (int i = 0; i < 6; ++i) e.values.push_back(number());
    } else if (e.kind == "joints") {
      size_t n = 0;
      tokens >> n;
      e.names.resize(n);
      for (auto& name : e.names) tokens >> name;
      tokens >> n;
      for (size_t i = 0; i < n; ++i) e.values.push_back(number());
    } else if (e.kind == "image") {
      tokens >> e.frame >> e.encoding >> e.width >> e.height;
    } else if (e.kind == "png") {
      tokens >> e.frame >> e.width >> e.height;
    } else if (e.kind == "gait") {
      for (int i = 0; i < 2; ++i) e.values.push_back(number());
    }
    out.push_back(std::move(e));
  }
  return out;
}

double stamp_of(const Expected& e) {
  return static_cast<double>(e.sec) + static_cast<double>(e.nanosec) * 1e-9;
}

// The writer's pattern (pixel() and gray() in write_mcap.mjs), as RGB.
cv::Vec3b expected_pixel(int frame, int x, int y, const std::string& encoding) {
  if (encoding == "mono8") {
    const auto g = static_cast<uint8_t>((x * 10 + y * 20 + frame * 5) & 255);
    return {g, g, g};
  }
  return {static_cast<uint8_t>((x * 20 + frame * 7) & 255),
          static_cast<uint8_t>((y * 30 + frame * 11) & 255),
          static_cast<uint8_t>((x * y + frame * 13) & 255)};
}

void expect_image(const CameraFrame& frame, const Expected& e) {
  EXPECT_EQ(frame.stamp, stamp_of(e));
  ASSERT_EQ(frame.rgb.type(), CV_8UC3);
  ASSERT_EQ(frame.rgb.cols, e.width);
  ASSERT_EQ(frame.rgb.rows, e.height);
  int wrong = 0;
  for (int y = 0; y < e.height; ++y) {
    for (int x = 0; x < e.width; ++x) {
      wrong += frame.rgb.at<cv::Vec3b>(y, x) != expected_pixel(e.frame, x, y, e.encoding);
    }
  }
  EXPECT_EQ(wrong, 0) << e.kind << " frame " << e.frame << " (" << e.encoding << ")";
}

// --- reading --------------------------------------------------------------------------------

struct Received {
  std::vector<std::string> order;  // kinds, in callback order
  std::vector<CameraFrame> frames;
  std::vector<ImuSample> imu;
  std::vector<JointStateSample> joints;
  std::vector<GaitSample> gait;
};

Received read_all(const fs::path& path, const TopicNames& topics) {
  Received got;
  RecordingVisitor visitor;
  visitor.on_camera = [&](CameraFrame&& f) {
    got.order.push_back("camera");
    got.frames.push_back(std::move(f));
  };
  visitor.on_imu = [&](const ImuSample& s) {
    got.order.push_back("imu");
    got.imu.push_back(s);
  };
  visitor.on_joints = [&](const JointStateSample& s) {
    got.order.push_back("joints");
    got.joints.push_back(s);
  };
  visitor.on_gait = [&](const GaitSample& s) {
    got.order.push_back("gait");
    got.gait.push_back(s);
  };
  McapRecordingReader(path).read(topics, visitor);
  return got;
}

std::vector<const Expected*> of_kind(const std::vector<Expected>& all, const std::string& kind) {
  std::vector<const Expected*> out;
  for (const auto& e : all) {
    if (e.kind == kind) out.push_back(&e);
  }
  return out;
}

std::string error_of(const std::function<void()>& action) {
  try {
    action();
  } catch (const RecordingError& e) {
    return e.what();
  }
  ADD_FAILURE() << "no RecordingError";
  return {};
}

void read_everything(const fs::path& path) {
  McapRecordingReader reader(path);
  reader.topics();
  RecordingVisitor visitor;
  visitor.on_camera = [](CameraFrame&&) {};
  visitor.on_imu = [](const ImuSample&) {};
  visitor.on_joints = [](const JointStateSample&) {};
  reader.read(TopicNames{}, visitor);
  TopicNames compressed;
  compressed.camera = "/camera/image_raw/compressed";
  reader.read(compressed, visitor);
}

// Top-level records of a file, for the tests that damage one.
struct RecordAt {
  uint8_t opcode;
  size_t offset;
  size_t length;  // of the content
};

std::vector<RecordAt> records_of(const std::string& bytes) {
  std::vector<RecordAt> out;
  for (size_t at = 8; at + 9 <= bytes.size() - 8;) {
    uint64_t length = 0;
    for (int i = 7; i >= 0; --i) length = length << 8 | static_cast<uint8_t>(bytes[at + 1 + i]);
    out.push_back({static_cast<uint8_t>(bytes[at]), at, static_cast<size_t>(length)});
    if (bytes[at] == 0x02) break;  // footer
    at += 9 + length;
  }
  return out;
}

const RecordAt& first(const std::vector<RecordAt>& records, uint8_t opcode) {
  for (const auto& r : records) {
    if (r.opcode == opcode) return r;
  }
  throw std::runtime_error("no record with opcode " + std::to_string(opcode));
}

bool contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

// --- every variant reads back exactly what was written -----------------------------------------

struct Variant {
  const char* name;
  const char* options;
};

class McapVariantTest : public ::testing::TestWithParam<Variant> {};

TEST_P(McapVariantTest, ReadsBackEveryValueExactly) {
  const fs::path path = recording(GetParam().options);
  const std::vector<Expected> expected = expected_messages(path);
  ASSERT_FALSE(expected.empty());

  McapRecordingReader reader(path);
  std::map<std::string, std::pair<std::string, uint64_t>> topics;
  for (const TopicInfo& t : reader.topics()) topics[t.name] = {t.type, t.message_count};
  using Entry = std::pair<std::string, uint64_t>;
  EXPECT_EQ(topics["/imu"], Entry("sensor_msgs/msg/Imu", of_kind(expected, "imu").size()));
  EXPECT_EQ(topics["/joint_states"],
            Entry("sensor_msgs/msg/JointState", of_kind(expected, "joints").size()));
  EXPECT_EQ(topics["/camera/image_raw"],
            Entry("sensor_msgs/msg/Image", of_kind(expected, "image").size()));
  EXPECT_EQ(topics["/camera/image_raw/compressed"],
            Entry("sensor_msgs/msg/CompressedImage", of_kind(expected, "png").size()));
  EXPECT_EQ(topics["/camera/depth/image_raw"], Entry("sensor_msgs/msg/Image", 2));
  EXPECT_EQ(topics["/chatter"], Entry("std_msgs/msg/String", 2));
  EXPECT_EQ(topics["/gait_parameters"],
            Entry("geometry_msgs/msg/Vector3Stamped", of_kind(expected, "gait").size()));
  EXPECT_EQ(topics.size(), 7u);

  const Received got = read_all(path, TopicNames{});
  // File order, across topics.
  std::vector<std::string> order;
  for (const auto& e : expected) {
    // The default topics read no compressed camera and no gait.
    if (e.kind != "png" && e.kind != "gait") order.push_back(e.kind == "image" ? "camera" : e.kind);
  }
  EXPECT_EQ(got.order, order);

  const auto imu = of_kind(expected, "imu");
  ASSERT_EQ(got.imu.size(), imu.size());
  for (size_t i = 0; i < imu.size(); ++i) {
    const ImuSample& s = got.imu[i];
    EXPECT_EQ(s.stamp, stamp_of(*imu[i])) << i;
    const std::vector<double>& v = imu[i]->values;
    EXPECT_EQ(s.angular_velocity, (std::array<double, 3>{v[0], v[1], v[2]})) << i;
    EXPECT_EQ(s.linear_acceleration, (std::array<double, 3>{v[3], v[4], v[5]})) << i;
    // The ramp also holds by construction, independent of the sidecar file.
    EXPECT_EQ(s.linear_acceleration[0], static_cast<double>(i) * 0.125);
    EXPECT_EQ(s.linear_acceleration[1], static_cast<double>(i) * -0.5);
    EXPECT_NEAR(s.angular_velocity[0], std::sin(static_cast<double>(i) * 0.1), 1e-15);
  }

  const auto joints = of_kind(expected, "joints");
  ASSERT_EQ(got.joints.size(), joints.size());
  for (size_t j = 0; j < joints.size(); ++j) {
    const JointStateSample& s = got.joints[j];
    EXPECT_EQ(s.stamp, stamp_of(*joints[j])) << j;
    // Simulation-time stamps (about 10 s) keep nanoseconds in a double.
    EXPECT_EQ(std::llround((s.stamp - static_cast<double>(joints[j]->sec)) * 1e9),
              joints[j]->nanosec)
        << j;
    EXPECT_EQ(s.names, joints[j]->names) << j;
    EXPECT_EQ(s.effort, joints[j]->values) << j;
    EXPECT_EQ(s.effort.size(), j % 10 == 9 ? 0u : 12u) << j;
  }

  const auto images = of_kind(expected, "image");
  ASSERT_EQ(got.frames.size(), images.size());
  for (size_t k = 0; k < images.size(); ++k) expect_image(got.frames[k], *images[k]);

  // The PNG topic, with the other topics not wanted.
  TopicNames compressed;
  compressed.camera = "/camera/image_raw/compressed";
  compressed.imu = "";
  compressed.joints = "";
  const Received png = read_all(path, compressed);
  const auto pngs = of_kind(expected, "png");
  EXPECT_TRUE(png.imu.empty());
  EXPECT_TRUE(png.joints.empty());
  ASSERT_EQ(png.frames.size(), pngs.size());
  for (size_t k = 0; k < pngs.size(); ++k) expect_image(png.frames[k], *pngs[k]);

  // The gait topic (geometry_msgs/msg/Vector3Stamped), alone.
  TopicNames gait_only;
  gait_only.camera = gait_only.imu = gait_only.joints = "";
  gait_only.gait = "/gait_parameters";
  const Received gait = read_all(path, gait_only);
  const auto gaits = of_kind(expected, "gait");
  ASSERT_FALSE(gaits.empty());
  ASSERT_EQ(gait.gait.size(), gaits.size());
  EXPECT_TRUE(gait.imu.empty());
  for (size_t g = 0; g < gaits.size(); ++g) {
    EXPECT_EQ(gait.gait[g].stamp, stamp_of(*gaits[g])) << g;
    EXPECT_EQ(gait.gait[g].step_height, gaits[g]->values[0]) << g;
    EXPECT_EQ(gait.gait[g].hip_splay, gaits[g]->values[1]) << g;
  }
}

INSTANTIATE_TEST_SUITE_P(
    Recordings, McapVariantTest,
    ::testing::Values(Variant{"ChunkedUncompressed", "--compression none"},
                      Variant{"ChunkedZstd", "--compression zstd"},
                      Variant{"ChunkedLz4", "--compression lz4"},
                      Variant{"Unchunked", "--unchunked"},
                      Variant{"ZstdNoSummary", "--compression zstd --no-summary"},
                      Variant{"UnchunkedNoSummary", "--unchunked --no-summary"},
                      Variant{"Lz4NoStatistics", "--compression lz4 --no-statistics"},
                      Variant{"ZstdBigEndianCdr", "--compression zstd --big-endian"},
                      Variant{"UnknownOpcode", "--unchunked --unknown-record --no-summary"},
                      Variant{"OneBigChunk", "--compression lz4 --chunk-size 100000000"}),
    [](const ::testing::TestParamInfo<Variant>& info) { return info.param.name; });

// --- topics -----------------------------------------------------------------------------------

TEST(McapReader, MissingTopicNamesItAndListsTheTopicsPresent) {
  for (const char* options : {"--compression zstd", "--compression zstd --no-summary"}) {
    const fs::path path = recording(options);
    TopicNames topics;
    topics.imu = "/imu/data";
    const std::string error = error_of([&] { read_all(path, topics); });
    EXPECT_TRUE(contains(error, path.string())) << error;
    EXPECT_TRUE(contains(error, "'/imu/data'")) << error;
    for (const char* present : {"/imu (sensor_msgs/msg/Imu)", "/joint_states", "/camera/image_raw",
                                "/camera/image_raw/compressed", "/chatter"}) {
      EXPECT_TRUE(contains(error, present)) << error;
    }
  }
}

TEST(McapReader, WrongTypeForATopicIsAnError) {
  TopicNames topics;
  topics.imu = "/joint_states";
  const std::string error = error_of([&] { read_all(recording("--compression none"), topics); });
  EXPECT_TRUE(contains(error, "'/joint_states'")) << error;
  EXPECT_TRUE(contains(error, "sensor_msgs/msg/JointState")) << error;
  EXPECT_TRUE(contains(error, "sensor_msgs/msg/Imu")) << error;
  TopicNames gait;
  gait.gait = "/chatter";
  const std::string gait_error = error_of([&] { read_all(recording("--compression none"), gait); });
  EXPECT_TRUE(contains(gait_error, "geometry_msgs/msg/Vector3Stamped")) << gait_error;
}

TEST(McapReader, UnwantedTopicsAndMissingCallbacksAreSkipped) {
  TopicNames topics;
  topics.camera = "";
  topics.joints = "/definitely/not/in/the/file/but/unwanted";
  topics.joints = "";
  int imu = 0;
  RecordingVisitor visitor;
  visitor.on_imu = [&](const ImuSample&) { ++imu; };  // no camera or joints callbacks
  McapRecordingReader(recording("--compression lz4")).read(topics, visitor);
  EXPECT_EQ(imu, 200);
  // A wanted topic without a callback is still checked, then not decoded.
  McapRecordingReader(recording("--compression lz4")).read(TopicNames{}, visitor);
  EXPECT_EQ(imu, 400);
}

TEST(McapReader, UnsupportedImageEncodingNamesTopicAndEncoding) {
  TopicNames topics;
  topics.camera = "/camera/depth/image_raw";
  const fs::path path = recording("--compression zstd");
  const std::string error = error_of([&] { read_all(path, topics); });
  EXPECT_TRUE(contains(error, path.string())) << error;
  EXPECT_TRUE(contains(error, "/camera/depth/image_raw")) << error;
  EXPECT_TRUE(contains(error, "16UC1")) << error;
  EXPECT_TRUE(contains(error, "offset")) << error;
}

TEST(McapReader, SequenceCountPastTheMessageIsAnError) {
  // In an unchunked file, find a JointState message and make its name count absurd.
  const fs::path path = recording("--unchunked");
  std::string bytes = read_bytes(path);
  const auto records = records_of(bytes);
  // Channel ids follow registration order in write_mcap.mjs: imu 0, joints 1.
  for (const RecordAt& r : records) {
    if (r.opcode != 0x05 || bytes[r.offset + 9] != 1) continue;
    // Message: channel 2 + sequence 4 + times 16, then CDR header 4, stamp 8, frame_id "" 4+1,
    // padding 3, then the name count.
    const size_t count = r.offset + 9 + 2 + 4 + 16 + 4 + 8 + 5 + 3;
    ASSERT_EQ(bytes[count], 12);
    bytes[count + 3] = 0x7f;
    const fs::path bad = write_bytes("bad_count.mcap", bytes);
    const std::string error = error_of([&] { read_everything(bad); });
    EXPECT_TRUE(contains(error, "bad_count.mcap")) << error;
    EXPECT_TRUE(contains(error, "/joint_states")) << error;
    EXPECT_TRUE(contains(error, "sequence 'name' claims")) << error;
    EXPECT_TRUE(contains(error, "byte offset " + std::to_string(r.offset))) << error;
    return;
  }
  FAIL() << "no joint state message found";
}

// --- damaged files
// --------------------------------------------------------------------------------

TEST(McapReader, ChunkCrcMismatchNamesFileAndOffset) {
  // A byte flipped in an uncompressed chunk's records, a zstd chunk whose stored CRC alone is
  // wrong, and a byte flipped in an lz4 chunk's compressed data.
  for (const char* options : {"--compression none", "--compression zstd", "--compression lz4"}) {
    std::string bytes = read_bytes(recording(options));
    const RecordAt chunk = first(records_of(bytes), 0x06);
    const size_t content = chunk.offset + 9;
    const std::string compression(options + 14);
    if (compression == "zstd") {
      bytes[content + 24] ^= 0x01;  // uncompressed_crc, after three uint64 fields
    } else {
      bytes[content + chunk.length - 40] ^= 0x10;
    }
    const fs::path bad = write_bytes("bad_crc_" + compression + ".mcap", bytes);
    const std::string error = error_of([&] { read_everything(bad); });
    EXPECT_TRUE(contains(error, bad.string())) << error;
    EXPECT_TRUE(contains(error, "byte offset " + std::to_string(chunk.offset))) << error;
    if (compression != "lz4") {
      EXPECT_TRUE(contains(error, "chunk CRC mismatch")) << error;
    }
  }
}

TEST(McapReader, DataSectionCrcMismatchNamesFileAndOffset) {
  // The attachment is skipped, so only the data-section CRC can see a flipped byte in it.
  for (const char* options : {"--unchunked", "--compression zstd --no-summary"}) {
    std::string bytes = read_bytes(recording(options));
    const auto records = records_of(bytes);
    const RecordAt attachment = first(records, 0x09);
    bytes[attachment.offset + 9 + attachment.length - 10] ^= 0x55;
    const fs::path bad = write_bytes("bad_data_crc.mcap", bytes);
    const std::string error = error_of([&] { read_everything(bad); });
    EXPECT_TRUE(contains(error, bad.string())) << error;
    EXPECT_TRUE(contains(error, "data section CRC mismatch")) << error;
    EXPECT_TRUE(contains(error, "byte offset " + std::to_string(first(records, 0x0F).offset)))
        << error;
  }
}

// Cuts points: every byte near both ends, and a spread in between.
std::vector<size_t> cut_points(size_t size, size_t spread) {
  std::vector<size_t> cuts;
  for (size_t n = 0; n < size; ++n) {
    if (n < 200 || size - n < 200 || n % (size / spread + 1) == 0) cuts.push_back(n);
  }
  return cuts;
}

TEST(McapReader, TruncatedFilesAreErrorsNamingFileAndOffset) {
  for (const char* options : {"--small --compression zstd", "--small --compression lz4",
                              "--small --unchunked", "--small --compression none --no-summary"}) {
    const std::string bytes = read_bytes(recording(options));
    for (size_t n : cut_points(bytes.size(), 300)) {
      const fs::path cut = write_bytes("cut.mcap", bytes.substr(0, n));
      const std::string error = error_of([&] { read_everything(cut); });
      ASSERT_TRUE(contains(error, cut.string()) && contains(error, "offset"))
          << options << ", cut at " << n << ": " << error;
    }
  }
}

TEST(McapReader, CutDataSectionBeforeAnIntactEndIsAnError) {
  // The data section cut short, then the original DataEnd, summary, footer and magic: the
  // reader sees an intact end, so it is the record walk itself that must notice.
  for (const char* options :
       {"--small --compression zstd --no-summary", "--small --unchunked --no-summary",
        "--small --compression lz4", "--small --unchunked"}) {
    const std::string bytes = read_bytes(recording(options));
    const size_t data_end = first(records_of(bytes), 0x0F).offset;
    const std::string tail = bytes.substr(data_end);
    for (size_t n : cut_points(data_end, 300)) {
      if (n < 8) continue;
      const fs::path cut = write_bytes("cut_tail.mcap", bytes.substr(0, n) + tail);
      const std::string error = error_of([&] { read_everything(cut); });
      ASSERT_TRUE(contains(error, cut.string()) && contains(error, "offset"))
          << options << ", cut at " << n << ": " << error;
    }
  }
}

TEST(McapReader, CorruptBytesGiveRecordingErrorsNeverCrashes) {
  // Flips bytes throughout small files: each read must end normally or in a RecordingError
  // (no other exception, and under the sanitizers no out-of-bounds access). With a summary,
  // the chunk, data-section and summary CRCs cover every byte, so every flip is an error.
  struct Case {
    const char* options;
    bool every_byte_checked;
  };
  for (const Case& c :
       {Case{"--small --compression zstd", true}, Case{"--small --compression lz4", true},
        Case{"--small --compression none", true},
        Case{"--small --unchunked --no-summary", false}}) {
    const std::string bytes = read_bytes(recording(c.options));
    int trials = 0;
    std::vector<size_t> unnoticed;
    for (size_t at = 0; at < bytes.size(); at += 7) {
      std::string damaged = bytes;
      damaged[at] = static_cast<char>(damaged[at] ^ (at % 2 ? 0xFF : 0x80));
      const fs::path bad = write_bytes("flipped.mcap", damaged);
      ++trials;
      try {
        read_everything(bad);
        unnoticed.push_back(at);
      } catch (const RecordingError&) {
      }
    }
    if (c.every_byte_checked) {
      EXPECT_EQ(unnoticed, std::vector<size_t>{}) << c.options;
    } else {
      EXPECT_LT(unnoticed.size(), trials / 10u) << c.options;
    }
  }
}

TEST(McapReader, NotAnMcapFileOrMissingFileIsAnError) {
  const fs::path text = write_bytes("text.mcap", "#ROSBAG V2.0\nnot mcap at all, not at all\n");
  EXPECT_TRUE(contains(error_of([&] { McapRecordingReader{text}; }), "not an MCAP file"));
  const std::string missing = error_of([&] { McapRecordingReader{temp_dir() / "missing.mcap"}; });
  EXPECT_TRUE(contains(missing, "missing.mcap")) << missing;
}

}  // namespace
}  // namespace crossgait::data
