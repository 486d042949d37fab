#include <gtest/gtest.h>
#include <rosbag/bag.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <functional>
#include <iterator>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "crossgait/data/recording.h"
#include "crossgait/data/ros1_bag_reader.h"
#include "crossgait/data/ros1_bag_writer.h"
#include "crossgait/data/ros1_messages.h"

namespace crossgait::data {
namespace {

namespace fs = std::filesystem;

constexpr int kImuCount = 400;
constexpr int kJointCount = 100;
constexpr int kFrameCount = 4;
constexpr int kPngCount = 3;
constexpr int kGaitCount = 10;
const std::vector<std::string> kJointNames = {"FL_hip",   "FL_thigh", "FL_calf",  "FR_hip",
                                              "FR_thigh", "FR_calf",  "RL_hip",   "RL_thigh",
                                              "RL_calf",  "RR_hip",   "RR_thigh", "RR_calf"};

// Stamps a little off the 5 ms grid, so the nanoseconds are not all zero.
double imu_stamp(int i) { return 100.0 + i * 0.005 + 3e-9; }

ImuSample imu_sample(int i) {
  ImuSample s;
  s.stamp = imu_stamp(i);
  s.linear_acceleration = {0.01 * i, -9.81 + 1e-3 * i, std::sin(0.1 * i)};  // ramp and sine
  s.angular_velocity = {std::sin(0.05 * i), std::cos(0.05 * i), -1e-4 * i};
  return s;
}

JointStateSample joint_sample(int i) {
  JointStateSample s;
  s.stamp = 100.0 + i * 0.02 + 1e-7;
  s.names = kJointNames;
  for (size_t j = 0; j < kJointNames.size(); ++j) s.effort.push_back(0.5 * j - 2.0 + 0.03 * i);
  return s;
}

// Every pixel different in every channel, so any channel swap or row shift shows.
cv::Mat coloured_rgb(int seed, int width = 40, int height = 30) {
  cv::Mat rgb(height, width, CV_8UC3);
  for (int y = 0; y < height; ++y) {
    for (int x = 0; x < width; ++x) {
      rgb.at<cv::Vec3b>(y, x) =
          cv::Vec3b(static_cast<uint8_t>(7 * x + seed), static_cast<uint8_t>(11 * y + 3 * seed),
                    static_cast<uint8_t>(5 * (x + y) + 128));
    }
  }
  return rgb;
}

bool same_pixels(const cv::Mat& a, const cv::Mat& b) {
  return a.type() == b.type() && a.size() == b.size() && cv::norm(a, b, cv::NORM_INF) == 0;
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const RecordingError& e) {
    return e.what();
  }
  return "(no RecordingError)";
}

bool contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

class TempDir {
 public:
  explicit TempDir(const std::string& name) {
    static std::atomic<int> counter{0};
    dir_ =
        fs::temp_directory_path() / ("crossgait_ros1_" + name + "_" + std::to_string(::getpid()) +
                                     "_" + std::to_string(counter++));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  fs::path operator/(const std::string& name) const { return dir_ / name; }
  const fs::path& path() const { return dir_; }

 private:
  fs::path dir_;
};

std::string compression_name(BagCompression c) {
  switch (c) {
    case BagCompression::kNone:
      return "None";
    case BagCompression::kBz2:
      return "Bz2";
    case BagCompression::kLz4:
      return "Lz4";
  }
  return "?";
}

// The standard recording of these tests: every kind of message the writer has.
void write_standard_bag(const fs::path& file, BagCompression compression) {
  Ros1BagWriter w(file, compression);
  for (int i = 0; i < kImuCount; ++i) {
    w.write_imu("/imu", imu_sample(i));
    if (i % 4 == 0 && i / 4 < kJointCount) w.write_joints("/joint_states", joint_sample(i / 4));
    if (i % 100 == 0) {
      const int k = i / 100;
      w.write_camera("/camera/image_raw", {imu_stamp(i), coloured_rgb(k)});
      if (k < kPngCount) {
        w.write_camera("/camera/compressed", {imu_stamp(i) + 1e-3, coloured_rgb(50 + k)}, true);
      }
    }
    if (i % 40 == 0) w.write_gait("/gait", imu_stamp(i), 0.08 + 0.001 * i, 0.1 - 0.0001 * i);
  }
  w.close();
}

struct Collected {
  std::vector<CameraFrame> frames;
  std::vector<ImuSample> imu;
  std::vector<JointStateSample> joints;
  std::vector<GaitSample> gait;
  std::vector<double> stamps;  // all, in delivery order
};

Collected read_all(RecordingReader& reader, const TopicNames& names = {}) {
  Collected c;
  RecordingVisitor v;
  v.on_camera = [&](CameraFrame&& f) {
    c.stamps.push_back(f.stamp);
    c.frames.push_back(std::move(f));
  };
  v.on_imu = [&](const ImuSample& s) {
    c.stamps.push_back(s.stamp);
    c.imu.push_back(s);
  };
  v.on_joints = [&](const JointStateSample& s) {
    c.stamps.push_back(s.stamp);
    c.joints.push_back(s);
  };
  v.on_gait = [&](const GaitSample& s) {
    c.stamps.push_back(s.stamp);
    c.gait.push_back(s);
  };
  reader.read(names, v);
  return c;
}

uint64_t stamp_ns(double stamp) {
  const double sec = std::floor(stamp);
  return static_cast<uint64_t>(sec) * 1'000'000'000 +
         static_cast<uint64_t>(std::llround((stamp - sec) * 1e9));
}

std::string read_file(const fs::path& file) {
  std::ifstream in(file, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), {});
}

void write_file(const fs::path& file, const std::string& bytes) {
  std::ofstream out(file, std::ios::binary);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// The bag header record's index_pos field: where the index (connections, chunk infos) starts.
size_t index_pos_offset(const std::string& bag) {
  const auto at = bag.find("index_pos=");
  EXPECT_NE(at, std::string::npos);
  return at + std::strlen("index_pos=");
}

uint64_t index_pos(const std::string& bag) {
  uint64_t pos = 0;
  std::memcpy(&pos, bag.data() + index_pos_offset(bag), sizeof(pos));
  return pos;
}

class Ros1BagCompression : public ::testing::TestWithParam<BagCompression> {};

TEST_P(Ros1BagCompression, ReadsBackWhatTheWriterWrote) {
  TempDir dir("roundtrip");
  const auto file = dir / "run.bag";
  write_standard_bag(file, GetParam());

  Ros1BagReader reader(file);
  const auto topics = reader.topics();
  ASSERT_EQ(topics.size(), 5u);
  const std::map<std::string, std::pair<std::string, uint64_t>> expected = {
      {"/camera/compressed", {"sensor_msgs/CompressedImage", kPngCount}},
      {"/camera/image_raw", {"sensor_msgs/Image", kFrameCount}},
      {"/gait", {"geometry_msgs/Vector3Stamped", kGaitCount}},
      {"/imu", {"sensor_msgs/Imu", kImuCount}},
      {"/joint_states", {"sensor_msgs/JointState", kJointCount}}};
  for (const auto& t : topics) {
    ASSERT_TRUE(expected.count(t.name)) << t.name;
    EXPECT_EQ(t.type, expected.at(t.name).first) << t.name;
    EXPECT_EQ(t.message_count, expected.at(t.name).second) << t.name;
  }

  const Collected c = read_all(reader);
  ASSERT_EQ(c.imu.size(), size_t{kImuCount});
  ASSERT_EQ(c.joints.size(), size_t{kJointCount});
  ASSERT_EQ(c.frames.size(), size_t{kFrameCount});
  for (size_t i = 1; i < c.stamps.size(); ++i) {
    ASSERT_LE(c.stamps[i - 1], c.stamps[i]) << "not in log-time order at message " << i;
  }
  for (int i = 0; i < kImuCount; ++i) {
    const ImuSample want = imu_sample(i);
    const ImuSample& got = c.imu[i];
    EXPECT_EQ(stamp_ns(got.stamp), stamp_ns(want.stamp)) << i;
    EXPECT_NEAR(got.stamp, want.stamp, 1e-9) << i;
    EXPECT_EQ(got.linear_acceleration, want.linear_acceleration) << i;  // bit-exact doubles
    EXPECT_EQ(got.angular_velocity, want.angular_velocity) << i;
  }
  for (int i = 0; i < kJointCount; ++i) {
    const JointStateSample want = joint_sample(i);
    EXPECT_NEAR(c.joints[i].stamp, want.stamp, 1e-9) << i;
    EXPECT_EQ(c.joints[i].names, want.names) << i;
    EXPECT_EQ(c.joints[i].effort, want.effort) << i;
  }
  for (int k = 0; k < kFrameCount; ++k) {
    EXPECT_NEAR(c.frames[k].stamp, imu_stamp(100 * k), 1e-9) << k;
    EXPECT_TRUE(same_pixels(c.frames[k].rgb, coloured_rgb(k))) << k;
  }

  // The PNG topic, read on its own.
  const Collected png = read_all(reader, {"/camera/compressed", "", "", ""});
  ASSERT_EQ(png.frames.size(), size_t{kPngCount});
  EXPECT_TRUE(png.imu.empty());
  for (int k = 0; k < kPngCount; ++k) {
    EXPECT_NEAR(png.frames[k].stamp, imu_stamp(100 * k) + 1e-3, 1e-9) << k;
    EXPECT_TRUE(same_pixels(png.frames[k].rgb, coloured_rgb(50 + k))) << k;
  }

  // The gait topic (not read by default), on its own.
  EXPECT_TRUE(c.gait.empty());
  const Collected gait = read_all(reader, {"", "", "", "/gait"});
  ASSERT_EQ(gait.gait.size(), size_t{kGaitCount});
  for (int g = 0; g < kGaitCount; ++g) {
    const int i = 40 * g;
    EXPECT_NEAR(gait.gait[g].stamp, imu_stamp(i), 1e-9) << g;
    EXPECT_EQ(gait.gait[g].step_height, 0.08 + 0.001 * i) << g;
    EXPECT_EQ(gait.gait[g].hip_splay, 0.1 - 0.0001 * i) << g;
  }
}

TEST_P(Ros1BagCompression, TruncatedBagsAreRecordingErrorsAtEveryLength) {
  TempDir dir("truncated");
  const auto file = dir / "full.bag";
  write_standard_bag(file, GetParam());
  const std::string bag = read_file(file);
  const size_t size = bag.size();
  const size_t index = index_pos(bag);
  ASSERT_GT(index, 4117u);
  ASSERT_LT(index, size);
  // Version line, then the header record: [u32 length][header][u32 length][padding].
  uint32_t header_len = 0, padding_len = 0;
  std::memcpy(&header_len, bag.data() + 13, 4);
  std::memcpy(&padding_len, bag.data() + 17 + header_len, 4);
  const size_t header_end = 13 + 8 + header_len + padding_len;

  std::vector<size_t> cuts = {0,
                              1,
                              5,
                              8,
                              9,
                              12,
                              13,
                              14,
                              17,
                              100,
                              header_end - 1,
                              header_end,
                              header_end + 1,
                              header_end + 20,
                              index - 1,
                              index,
                              index + 1,
                              index + 4,
                              index + 50,
                              size - 200,
                              size - 64,
                              size - 10,
                              size - 1};
  for (int k = 1; k < 16; ++k) cuts.push_back(size * k / 16);
  const auto cut_file = dir / "cut.bag";
  for (const size_t cut : cuts) {
    SCOPED_TRACE("cut at " + std::to_string(cut) + " of " + std::to_string(size));
    write_file(cut_file, bag.substr(0, cut));
    const std::string error = error_of([&] {
      auto reader = open_recording(cut_file);
      read_all(*reader);
    });
    EXPECT_TRUE(contains(error, cut_file.string())) << error;
    if (cut >= std::strlen("#ROSBAG V")) {
      EXPECT_TRUE(contains(error, "truncated")) << error;
    }
    // Once the header record is whole, reindexing recovers whatever whole chunks follow.
    EXPECT_EQ(contains(error, "rosbag reindex " + cut_file.string()), cut >= header_end) << error;
  }
}

// Where each index-data record's (time, offset) entries start in the file: the bag's records
// walked from the version line, [u32 length][header][u32 length][data].
std::vector<std::pair<size_t, uint32_t>> index_entry_blocks(const std::string& bag) {
  std::vector<std::pair<size_t, uint32_t>> blocks;  // data position, entry count
  size_t pos = 13;
  const size_t index = index_pos(bag);
  while (pos < index) {
    uint32_t header_len = 0, data_len = 0;
    std::memcpy(&header_len, bag.data() + pos, 4);
    const std::string header = bag.substr(pos + 4, header_len);
    std::memcpy(&data_len, bag.data() + pos + 4 + header_len, 4);
    if (header.find(std::string("op=\x04", 4)) != std::string::npos) {
      blocks.emplace_back(pos + 8 + header_len, data_len / 12);
    }
    pos += 8 + header_len + data_len;
  }
  return blocks;
}

// rosbag seeks to every offset of the index and trusts the lengths it finds there: an offset
// damaged to point anywhere but a message of that connection is an error naming the file, not a
// crash (as a power cut or a bad copy can leave it).
TEST_P(Ros1BagCompression, DamagedIndexOffsetsAreRecordingErrors) {
  TempDir dir("offsets");
  const auto file = dir / "full.bag";
  write_standard_bag(file, GetParam());
  const std::string bag = read_file(file);
  const auto blocks = index_entry_blocks(bag);
  ASSERT_EQ(blocks.size(), 5u);  // one chunk, five connections
  const auto damaged = dir / "damaged.bag";
  std::vector<uint32_t> firsts;  // each connection's first message
  for (const auto& block : blocks) {
    ASSERT_GT(block.second, 0u);
    firsts.push_back(0);
    std::memcpy(&firsts.back(), bag.data() + block.first + 8, 4);
  }
  int cases = 0;
  for (size_t b = 0; b < blocks.size(); ++b) {
    const size_t at = blocks[b].first;
    const uint32_t first = firsts[b];
    // Far past the chunk, one byte into a message, and another connection's message.
    for (const uint32_t offset : {first + 0x60000000u, first + 1, firsts[(b + 1) % firsts.size()]}) {
      SCOPED_TRACE("offset " + std::to_string(first) + " -> " + std::to_string(offset));
      std::string copy = bag;
      std::memcpy(copy.data() + at + 8, &offset, 4);
      write_file(damaged, copy);
      const std::string error = error_of([&] {
        auto reader = open_recording(damaged);
        read_all(*reader);
      });
      EXPECT_TRUE(contains(error, damaged.string() + ": corrupt")) << error;
      EXPECT_TRUE(contains(error, "points at offset " + std::to_string(offset))) << error;
      ++cases;
    }
  }
  EXPECT_EQ(cases, 15);
  // The undamaged bag still reads.
  Ros1BagReader reader(file);
  EXPECT_EQ(read_all(reader).imu.size(), size_t{kImuCount});
}

INSTANTIATE_TEST_SUITE_P(AllCompressions, Ros1BagCompression,
                         ::testing::Values(BagCompression::kNone, BagCompression::kBz2,
                                           BagCompression::kLz4),
                         [](const auto& info) { return compression_name(info.param); });

// Encodings the writer does not produce, written through rosbag directly.
TEST(Ros1Bag, DecodesRawEncodingsWithRowPaddingAndJpeg) {
  TempDir dir("encodings");
  const auto file = dir / "encodings.bag";
  const cv::Mat rgb = coloured_rgb(9, 37, 23);  // odd width: rows are not word-aligned
  cv::Mat grey;
  cv::cvtColor(rgb, grey, cv::COLOR_RGB2GRAY);
  cv::Mat grey_rgb;
  cv::cvtColor(grey, grey_rgb, cv::COLOR_GRAY2RGB);

  const auto image = [](const std::string& encoding, const cv::Mat& pixels, int padding) {
    ros1::Image msg;
    msg.header.stamp = ros::Time(50, 123456789);
    msg.height = static_cast<uint32_t>(pixels.rows);
    msg.width = static_cast<uint32_t>(pixels.cols);
    msg.encoding = ros1::to_ros(encoding);
    const size_t row = pixels.cols * pixels.elemSize();
    msg.step = static_cast<uint32_t>(row + padding);
    msg.data.assign(size_t{msg.step} * msg.height, 0xEE);  // padding bytes must be skipped
    for (int y = 0; y < pixels.rows; ++y) {
      std::memcpy(msg.data.data() + y * msg.step, pixels.ptr(y), row);
    }
    return msg;
  };
  cv::Mat bgr, rgba, bgra;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  cv::cvtColor(rgb, rgba, cv::COLOR_RGB2RGBA);
  cv::cvtColor(rgb, bgra, cv::COLOR_RGB2BGRA);
  std::vector<uint8_t> jpeg;
  ASSERT_TRUE(cv::imencode(".jpg", bgr, jpeg, {cv::IMWRITE_JPEG_QUALITY, 95}));
  cv::Mat jpeg_rgb;
  cv::cvtColor(cv::imdecode(jpeg, cv::IMREAD_COLOR), jpeg_rgb, cv::COLOR_BGR2RGB);
  {
    rosbag::Bag bag(file.string(), rosbag::bagmode::Write);
    bag.setCompression(rosbag::compression::LZ4);
    const ros::Time t(50, 123456789);
    bag.write("/rgb8", t, image("rgb8", rgb, 0));
    bag.write("/rgb8_padded", t, image("rgb8", rgb, 5));
    bag.write("/bgr8", t, image("bgr8", bgr, 3));
    bag.write("/rgba8", t, image("rgba8", rgba, 0));
    bag.write("/bgra8", t, image("bgra8", bgra, 8));
    bag.write("/mono8", t, image("mono8", grey, 1));
    ros1::CompressedImage c;
    c.header.stamp = t;
    c.format = "bgr8; jpeg compressed bgr8";
    c.data.assign(jpeg.begin(), jpeg.end());
    bag.write("/jpeg", t, c);
  }

  Ros1BagReader reader(file);
  const std::vector<std::pair<std::string, cv::Mat>> cases = {
      {"/rgb8", rgb},  {"/rgb8_padded", rgb}, {"/bgr8", rgb},     {"/rgba8", rgb},
      {"/bgra8", rgb}, {"/mono8", grey_rgb},  {"/jpeg", jpeg_rgb}};
  for (const auto& [topic, want] : cases) {
    const Collected c = read_all(reader, {topic, "", "", ""});
    ASSERT_EQ(c.frames.size(), 1u) << topic;
    EXPECT_EQ(stamp_ns(c.frames[0].stamp), 50'123'456'789u) << topic;
    EXPECT_TRUE(same_pixels(c.frames[0].rgb, want)) << topic;
  }
}

TEST(Ros1Bag, UnsupportedEncodingsNameThemselvesAndTheSupportedOnes) {
  TempDir dir("unsupported");
  const auto file = dir / "depth.bag";
  {
    rosbag::Bag bag(file.string(), rosbag::bagmode::Write);
    ros1::Image depth;
    depth.header.stamp = ros::Time(7, 0);
    depth.width = 4, depth.height = 2, depth.step = 8, depth.encoding = "16UC1";
    depth.data.assign(16, 1);
    bag.write("/depth", depth.header.stamp, depth);
    ros1::CompressedImage c;
    c.header.stamp = ros::Time(8, 0);
    c.format = "16UC1; compressedDepth png";
    c.data.assign(10, 0);
    bag.write("/depth/compressedDepth", c.header.stamp, c);
    ros1::Image broken = depth;
    broken.encoding = "rgb8";  // 4x2 rgb8 needs 24 bytes, has 16
    bag.write("/broken", broken.header.stamp, broken);
  }
  Ros1BagReader reader(file);
  auto error = error_of([&] { read_all(reader, {"/depth", "", "", ""}); });
  EXPECT_TRUE(contains(error, file.string())) << error;
  EXPECT_TRUE(contains(error, "topic '/depth'")) << error;
  EXPECT_TRUE(contains(error, "unsupported image encoding '16UC1'")) << error;
  EXPECT_TRUE(contains(error, "rgb8, bgr8, rgba8, bgra8, mono8")) << error;

  error = error_of([&] { read_all(reader, {"/depth/compressedDepth", "", "", ""}); });
  EXPECT_TRUE(contains(error, "unsupported CompressedImage format '16UC1; compressedDepth png'"))
      << error;
  EXPECT_TRUE(contains(error, "jpeg, png")) << error;

  error = error_of([&] { read_all(reader, {"/broken", "", "", ""}); });
  EXPECT_TRUE(contains(error, "inconsistent rgb8 image (4x2, step 8, 16 bytes")) << error;
}

TEST(Ros1Bag, MissingTopicListsTheTopicsPresent) {
  TempDir dir("missing");
  const auto file = dir / "run.bag";
  write_standard_bag(file, BagCompression::kNone);
  Ros1BagReader reader(file);
  const auto error = error_of([&] { read_all(reader, {"/camera/image_raw", "/imu_typo", "", ""}); });
  EXPECT_TRUE(contains(error, file.string() + ": topic '/imu_typo' (imu, sensor_msgs/Imu) not "
                                              "found"))
      << error;
  EXPECT_TRUE(contains(error, "/imu [sensor_msgs/Imu, 400 messages]")) << error;
  EXPECT_TRUE(contains(error, "/joint_states [sensor_msgs/JointState, 100 messages]")) << error;
  EXPECT_TRUE(contains(error, "/camera/compressed [sensor_msgs/CompressedImage, 3 messages]"))
      << error;
  EXPECT_TRUE(contains(error, "TopicNames::imu")) << error;
}

TEST(Ros1Bag, WrongTopicTypeIsAnError) {
  TempDir dir("wrongtype");
  const auto file = dir / "run.bag";
  write_standard_bag(file, BagCompression::kNone);
  Ros1BagReader reader(file);
  auto error = error_of([&] { read_all(reader, {"/imu", "", "", ""}); });
  EXPECT_TRUE(contains(error,
                       "topic '/imu' (camera) is sensor_msgs/Imu, expected "
                       "sensor_msgs/Image or sensor_msgs/CompressedImage"))
      << error;
  error = error_of([&] { read_all(reader, {"", "", "/gait", ""}); });
  EXPECT_TRUE(contains(error,
                       "topic '/gait' (joints) is geometry_msgs/Vector3Stamped, "
                       "expected sensor_msgs/JointState"))
      << error;
  error = error_of([&] { read_all(reader, {"", "", "", "/imu"}); });
  EXPECT_TRUE(contains(error, "topic '/imu' (gait) is sensor_msgs/Imu, expected "
                              "geometry_msgs/Vector3Stamped"))
      << error;
}

TEST(Ros1Bag, EmptyTopicNamesAndCallbacksSkipTopics) {
  TempDir dir("skip");
  const auto file = dir / "imu_only.bag";
  {
    Ros1BagWriter w(file);
    for (int i = 0; i < 5; ++i) w.write_imu("/imu", imu_sample(i));
  }
  Ros1BagReader reader(file);
  // No camera or joint topic in the bag: fine when they are not wanted.
  const Collected c = read_all(reader, {"", "/imu", "", ""});
  EXPECT_EQ(c.imu.size(), 5u);
  // A named topic is checked even without a callback.
  RecordingVisitor imu_only;
  int count = 0;
  imu_only.on_imu = [&](const ImuSample&) { ++count; };
  EXPECT_TRUE(contains(error_of([&] { reader.read({}, imu_only); }), "'/camera/image_raw'"));
  // Named, present, without a callback: checked, not decoded.
  reader.read({"", "/imu", "", ""}, RecordingVisitor{});
  EXPECT_EQ(count, 0);
}

TEST(Ros1Bag, UnindexedBagSuggestsReindexWhichFixesIt) {
  TempDir dir("unindexed");
  const auto file = dir / "run.bag";
  write_standard_bag(file, BagCompression::kLz4);
  // What `rosbag record` leaves when killed: index_pos still 0, no index at the end.
  std::string bag = read_file(file);
  const uint64_t index = index_pos(bag);
  bag.resize(index);
  std::memset(bag.data() + index_pos_offset(bag), 0, sizeof(uint64_t));
  write_file(file, bag);

  const auto error = error_of([&] { Ros1BagReader reader(file); });
  EXPECT_TRUE(contains(error, file.string() + ": the bag has no index")) << error;
  EXPECT_TRUE(contains(error, "`rosbag reindex " + file.string() + "`")) << error;

  // The advice works: rosbag's own tool (Python) restores every message.
  const std::string command = std::string(CROSSGAIT_PYTHON) + " /usr/bin/rosbag reindex '" +
                              file.string() + "' > /dev/null 2>&1";
  if (!fs::exists("/usr/bin/rosbag")) GTEST_SKIP() << "rosbag tool not installed (ros-core)";
  ASSERT_EQ(std::system(command.c_str()), 0) << command;
  Ros1BagReader fixed(file);
  const Collected c = read_all(fixed);
  EXPECT_EQ(c.imu.size(), size_t{kImuCount});
  EXPECT_EQ(c.joints.size(), size_t{kJointCount});
  EXPECT_EQ(c.frames.size(), size_t{kFrameCount});
}

TEST(Ros1Bag, NotABagIsARecordingError) {
  TempDir dir("notabag");
  const auto text = dir / "notes.bag";
  write_file(text, "just some text, long enough to look like something\n");
  auto error = error_of([&] { Ros1BagReader reader(text); });
  EXPECT_TRUE(contains(error, text.string() + ": not a ROS 1 bag")) << error;
  error = error_of([&] { open_recording(text); });
  EXPECT_TRUE(contains(error, text.string() + ": not a supported recording")) << error;
  EXPECT_TRUE(contains(error, "ROS 1 bags")) << error;
  EXPECT_TRUE(contains(error, "MCAP")) << error;

  const auto old = dir / "old.bag";
  write_file(old, "#ROSBAG V1.2\n" + std::string(100, 'x'));
  error = error_of([&] { open_recording(old); });
  EXPECT_TRUE(contains(error, "ROS bag format V1.2 is not supported")) << error;

  const auto db3 = dir / "ros2.db3";
  write_file(db3, std::string("SQLite format 3\0", 16) + std::string(100, '\0'));
  EXPECT_TRUE(contains(error_of([&] { open_recording(db3); }), "ros2 bag convert"));

  const auto empty = dir / "empty.bag";
  write_file(empty, "");
  EXPECT_TRUE(contains(error_of([&] { Ros1BagReader reader(empty); }), "empty file"));
  EXPECT_TRUE(contains(error_of([&] { open_recording(dir / "absent.bag"); }), "cannot open"));
  EXPECT_TRUE(contains(error_of([&] { Ros1BagReader reader(dir / "absent.bag"); }), "cannot open"));
}

// The bag that crashed `crossgait import` with four bytes changed (a message's header field
// length, an index offset): rosbag read a record header there and ran off its buffer (SIGSEGV).
TEST(Ros1Bag, TheBagWithFourBytesChangedIsAnError) {
  const fs::path file =
      fs::path(CROSSGAIT_SOURCE_DIR) / "crossgait/data/testdata/ros1_bag_four_bytes_changed.bag";
  const std::string error = error_of([&] {
    auto reader = open_recording(file);
    read_all(*reader);
  });
  EXPECT_TRUE(contains(error, file.string() +
                                  ": corrupt: malformed fields in the record at offset 122570 in "
                                  "the chunk at byte 4117"))
      << error;
  EXPECT_TRUE(contains(error, "rosbag reindex")) << error;
}

TEST(Ros1Bag, OpenRecordingPicksTheBagReaderByContent) {
  TempDir dir("sniff");
  const auto file = dir / "recording.mcap";  // the extension does not matter
  write_standard_bag(file, BagCompression::kBz2);
  auto reader = open_recording(file);
  ASSERT_NE(dynamic_cast<Ros1BagReader*>(reader.get()), nullptr);
  EXPECT_EQ(read_all(*reader).imu.size(), size_t{kImuCount});
}

TEST(Ros1Bag, WriterIsAtomic) {
  TempDir dir("atomic");
  const auto file = dir / "out.bag";
  {
    Ros1BagWriter w(file, BagCompression::kLz4);
    EXPECT_EQ(w.temporary_path(), fs::path(file.string() + ".tmp-" + std::to_string(::getpid())));
    for (int i = 0; i < 10; ++i) w.write_imu("/imu", imu_sample(i));
    EXPECT_FALSE(fs::exists(file));
    EXPECT_TRUE(fs::exists(w.temporary_path()));
    w.close();
    EXPECT_TRUE(fs::exists(file));
    EXPECT_FALSE(fs::exists(w.temporary_path()));
    GTEST_FLAG_SET(death_test_style, "threadsafe");
    EXPECT_DEATH(w.write_imu("/imu", imu_sample(11)), "broken invariant: open: Ros1BagWriter: a write after close");
    w.close();  // again: nothing
  }
  Ros1BagReader reader(file);
  EXPECT_EQ(read_all(reader, {"", "/imu", "", ""}).imu.size(), 10u);

  // The destructor closes too.
  const auto second = dir / "second.bag";
  { Ros1BagWriter(second).write_imu("/imu", imu_sample(0)); }
  EXPECT_TRUE(fs::exists(second));
  for (const auto& entry : fs::directory_iterator(dir.path())) {
    EXPECT_FALSE(contains(entry.path().string(), ".tmp-")) << entry.path();
  }
}

TEST(Ros1Bag, WriterDiscardsTheBagWhenUnwinding) {
  TempDir dir("unwind");
  const auto file = dir / "aborted.bag";
  fs::path temporary;
  try {
    Ros1BagWriter w(file);
    temporary = w.temporary_path();
    w.write_imu("/imu", imu_sample(0));
    throw std::runtime_error("simulation failed");
  } catch (const std::runtime_error&) {
  }
  EXPECT_FALSE(fs::exists(file));
  EXPECT_FALSE(fs::exists(temporary));
}

TEST(Ros1Bag, WriterRejectsBadInput) {
  TempDir dir("badinput");
  Ros1BagWriter w(dir / "bad.bag");
  ImuSample s = imu_sample(0);
  s.stamp = -1;
  EXPECT_THROW(w.write_imu("/imu", s), std::invalid_argument);
  s.stamp = std::nan("");
  EXPECT_THROW(w.write_imu("/imu", s), std::invalid_argument);
  s.stamp = 4294967296.0;
  EXPECT_THROW(w.write_imu("/imu", s), std::invalid_argument);
  EXPECT_THROW(w.write_camera("/cam", {1.0, cv::Mat(4, 4, CV_8UC1)}), std::invalid_argument);
  JointStateSample j = joint_sample(0);
  j.effort.pop_back();
  EXPECT_THROW(w.write_joints("/joint_states", j), std::invalid_argument);
  EXPECT_THROW(Ros1BagWriter(dir / "no/such/dir/x.bag"), RecordingError);
  // Stamp 0 is a legal header stamp (logged at rosbag's earliest time, 1 ns).
  s.stamp = 0;
  w.write_imu("/imu", s);
  j.stamp = 0;
  j.effort.clear();  // effort is optional
  w.write_joints("/joint_states", j);
  w.close();
  Ros1BagReader reader(dir / "bad.bag");
  const Collected c = read_all(reader, {"", "/imu", "/joint_states", ""});
  ASSERT_EQ(c.imu.size(), 1u);
  EXPECT_EQ(c.imu[0].stamp, 0.0);
  ASSERT_EQ(c.joints.size(), 1u);
  EXPECT_EQ(c.joints[0].names, kJointNames);
  EXPECT_TRUE(c.joints[0].effort.empty());
}

// An independent reader: ROS's own Python rosbag module must agree on what we wrote.
constexpr const char* kPythonCheck = R"py(
import sys
try:
    import rosbag
except ImportError:
    sys.exit(3)
bag = rosbag.Bag(sys.argv[1])
info = bag.get_type_and_topic_info()
for name, t in sorted(info.topics.items()):
    print("topic", name, t.msg_type, t.message_count)
msgs = {}
for topic, msg, t in bag.read_messages():
    msgs.setdefault(topic, []).append((msg, t))
imu = msgs["/imu"]
print("imu_stamp_ns", imu[7][0].header.stamp.to_nsec())
print("imu_log_ns", imu[7][1].to_nsec())
print("imu_ax", repr(imu[123][0].linear_acceleration.x))
print("imu_az", repr(imu[123][0].linear_acceleration.z))
print("imu_wy", repr(imu[399][0].angular_velocity.y))
joints = msgs["/joint_states"][42][0]
print("joint_name", joints.name[7])
print("joint_effort", repr(joints.effort[7]))
image = msgs["/camera/image_raw"][2][0]
pixel = image.data[3 * (5 * image.width + 9) + 1]  # row 5, column 9, green
print("image", image.width, image.height, image.encoding, image.step, pixel)
png = msgs["/camera/compressed"][1][0]
print("png", png.format.replace(" ", "_"), png.data[1:4].decode())
gait = msgs["/gait"][3][0]
print("gait", repr(gait.vector.x), repr(gait.vector.y))
)py";

TEST(Ros1Bag, PythonRosbagAgrees) {
  TempDir dir("python");
  const auto file = dir / "run.bag";
  write_standard_bag(file, BagCompression::kLz4);
  const auto script = dir / "check.py";
  write_file(script, kPythonCheck);
  const std::string command =
      std::string(CROSSGAIT_PYTHON) + " '" + script.string() + "' '" + file.string() + "' 2>&1";
  FILE* pipe = ::popen(command.c_str(), "r");
  ASSERT_NE(pipe, nullptr);
  std::string output;
  std::array<char, 4096> buffer{};
  for (size_t n; (n = std::fread(buffer.data(), 1, buffer.size(), pipe)) > 0;) {
    output.append(buffer.data(), n);
  }
  const int status = ::pclose(pipe);
  if (WIFEXITED(status) && WEXITSTATUS(status) == 3) {
    GTEST_SKIP() << "Python rosbag not installed (apt-get install ros-core python3-rosbag)";
  }
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << command << "\n" << output;

  std::map<std::string, std::vector<std::string>> lines;
  std::istringstream in(output);
  for (std::string line; std::getline(in, line);) {
    std::istringstream words(line);
    std::string key, word;
    words >> key;
    if (key == "topic") words >> key;  // keyed by topic name
    auto& values = lines[key];
    while (words >> word) values.push_back(word);
  }
  const auto value = [&](const std::string& key, size_t i = 0) {
    const auto& v = lines[key];
    return i < v.size() ? v[i] : std::string("(missing)");
  };
  const auto number = [&](const std::string& key, size_t i = 0) {
    return std::strtod(value(key, i).c_str(), nullptr);  // repr() round-trips exactly
  };
  EXPECT_EQ(value("/imu", 0), "sensor_msgs/Imu");
  EXPECT_EQ(value("/imu", 1), std::to_string(kImuCount));
  EXPECT_EQ(value("/joint_states", 1), std::to_string(kJointCount));
  EXPECT_EQ(value("/camera/image_raw", 0), "sensor_msgs/Image");
  EXPECT_EQ(value("/camera/image_raw", 1), std::to_string(kFrameCount));
  EXPECT_EQ(value("/camera/compressed", 1), std::to_string(kPngCount));
  EXPECT_EQ(value("/gait", 0), "geometry_msgs/Vector3Stamped");
  EXPECT_EQ(value("/gait", 1), std::to_string(kGaitCount));

  EXPECT_EQ(value("imu_stamp_ns"), "100035000003");  // 100 + 7 * 0.005 + 3e-9 s, to the ns
  EXPECT_EQ(value("imu_log_ns"), "100035000003");
  EXPECT_EQ(number("imu_ax"), imu_sample(123).linear_acceleration[0]);
  EXPECT_EQ(number("imu_az"), imu_sample(123).linear_acceleration[2]);
  EXPECT_EQ(number("imu_wy"), imu_sample(399).angular_velocity[1]);
  EXPECT_EQ(value("joint_name"), kJointNames[7]);
  EXPECT_EQ(number("joint_effort"), joint_sample(42).effort[7]);
  const cv::Mat rgb = coloured_rgb(2);
  EXPECT_EQ(value("image", 0), "40");
  EXPECT_EQ(value("image", 1), "30");
  EXPECT_EQ(value("image", 2), "rgb8");
  EXPECT_EQ(value("image", 3), "120");
  EXPECT_EQ(value("image", 4), std::to_string(rgb.at<cv::Vec3b>(5, 9)[1]));
  EXPECT_EQ(value("png", 0), "rgb8;_png_compressed_bgr8");
  EXPECT_EQ(value("png", 1), "PNG");
  EXPECT_EQ(number("gait", 0), 0.08 + 0.001 * 120);
  EXPECT_EQ(number("gait", 1), 0.1 - 0.0001 * 120);
}

}  // namespace
}  // namespace crossgait::data
