// CDR reading and the ROS 2 message decoders against bytes laid out by hand from the XCDR1
// rules (each primitive aligned to its size counted from the end of the 4-byte encapsulation
// header; strings are a uint32 length that counts the NUL, then the bytes and the NUL).
#include "crossgait/data/ros2_messages.h"

#include <gtest/gtest.h>

#include <cstring>
#include <string>
#include <vector>

namespace crossgait::data {
namespace {

// Appends little-endian primitives with XCDR1 alignment, the way a hand would lay them out.
class HandCdr {
 public:
  HandCdr() : bytes_{0, 1, 0, 0} {}  // encapsulation: plain CDR, little-endian
  template <class T>
  HandCdr& put(T value) {
    while ((bytes_.size() - 4) % sizeof(T) != 0) bytes_.push_back(0xAA);  // padding bytes
    unsigned char raw[sizeof(T)];
    std::memcpy(raw, &value, sizeof(T));
    bytes_.insert(bytes_.end(), raw, raw + sizeof(T));
    return *this;
  }
  HandCdr& str(const std::string& s) {
    put<uint32_t>(static_cast<uint32_t>(s.size() + 1));
    bytes_.insert(bytes_.end(), s.begin(), s.end());
    bytes_.push_back(0);
    return *this;
  }
  HandCdr& header(int32_t sec, uint32_t nanosec, const std::string& frame) {
    return put(sec).put(nanosec).str(frame);
  }
  std::vector<uint8_t> bytes() const { return bytes_; }

 private:
  std::vector<uint8_t> bytes_;
};

TEST(CdrReader, AlignsFromTheEndOfTheEncapsulationHeader) {
  // uint8 1, then a uint32 at body offset 4 (3 padding bytes), then a float64 at offset 8.
  const std::vector<uint8_t> m{0, 1, 0, 0, 7, 0xAA, 0xAA, 0xAA, 0x78, 0x56, 0x34, 0x12,
                               0, 0, 0, 0, 0, 0, 0xF8, 0x3F};
  CdrReader cdr(m);
  EXPECT_EQ(cdr.read<uint8_t>("a"), 7);
  EXPECT_EQ(cdr.read<uint32_t>("b"), 0x12345678u);
  EXPECT_EQ(cdr.read<double>("c"), 1.5);
  EXPECT_EQ(cdr.remaining(), 0u);
}

TEST(CdrReader, ReadsBigEndianWhenTheHeaderSaysSo) {
  const std::vector<uint8_t> m{0, 0, 0, 0, 0x12, 0x34, 0x56, 0x78};
  CdrReader cdr(m);
  EXPECT_EQ(cdr.read<uint32_t>("x"), 0x12345678u);
}

TEST(CdrReader, RefusesShortMessagesUnknownEncapsulationsAndHugeCounts) {
  EXPECT_THROW(CdrReader(std::vector<uint8_t>{0, 1}), CdrError);
  EXPECT_THROW(CdrReader(std::vector<uint8_t>{0, 2, 0, 0}), CdrError);  // PL_CDR (XCDR1 mutable)
  const std::vector<uint8_t> m{0, 1, 0, 0, 0xFF, 0xFF, 0xFF, 0x7F, 1, 2};
  CdrReader cdr(m);
  try {
    cdr.count("effort", sizeof(double));
    FAIL() << "a count of 2^31-1 doubles in 2 bytes must be refused";
  } catch (const CdrError& e) {
    EXPECT_NE(std::string(e.what()).find("effort"), std::string::npos) << e.what();
  }
}

TEST(Ros2Messages, DecodesAnImu) {
  HandCdr m;
  m.header(12, 500000000, "imu_link");
  for (double q : {0.0, 0.0, 0.0, 1.0}) m.put(q);               // orientation
  for (int i = 0; i < 9; ++i) m.put(0.0);                      // its covariance
  for (double w : {0.1, -0.2, 0.3}) m.put(w);                  // angular velocity
  for (int i = 0; i < 9; ++i) m.put(0.0);
  for (double a : {1.0, 2.0, 9.81}) m.put(a);                  // linear acceleration
  for (int i = 0; i < 9; ++i) m.put(0.0);
  const ImuSample s = ros2::decode_imu(m.bytes());
  EXPECT_DOUBLE_EQ(s.stamp, 12.5);
  EXPECT_EQ(s.angular_velocity, (std::array<double, 3>{0.1, -0.2, 0.3}));
  EXPECT_EQ(s.linear_acceleration, (std::array<double, 3>{1.0, 2.0, 9.81}));
  auto cut = m.bytes();
  cut.resize(cut.size() - 8);
  EXPECT_THROW(ros2::decode_imu(cut), CdrError);
}

TEST(Ros2Messages, DecodesJointStatesAndRefusesEffortsThatDoNotMatchTheNames) {
  HandCdr m;
  m.header(3, 0, "");
  m.put<uint32_t>(2).str("FL_knee").str("FR_knee");
  m.put<uint32_t>(0);                                  // position: empty
  m.put<uint32_t>(0);                                  // velocity: empty
  m.put<uint32_t>(2).put(-4.5).put(6.25);              // effort
  const JointStateSample s = ros2::decode_joint_state(m.bytes());
  EXPECT_DOUBLE_EQ(s.stamp, 3.0);
  EXPECT_EQ(s.names, (std::vector<std::string>{"FL_knee", "FR_knee"}));
  EXPECT_EQ(s.effort, (std::vector<double>{-4.5, 6.25}));

  HandCdr bad;
  bad.header(3, 0, "").put<uint32_t>(2).str("a").str("b").put<uint32_t>(0).put<uint32_t>(0);
  bad.put<uint32_t>(1).put(1.0);
  EXPECT_THROW(ros2::decode_joint_state(bad.bytes()), CdrError);
}

TEST(Ros2Messages, DecodesGaitParametersAndRawImages) {
  HandCdr g;
  g.header(1, 250000000, "base").put(0.12).put(0.09).put(0.0);
  const GaitSample gait = ros2::decode_gait(g.bytes());
  EXPECT_DOUBLE_EQ(gait.stamp, 1.25);
  EXPECT_DOUBLE_EQ(gait.step_height, 0.12);
  EXPECT_DOUBLE_EQ(gait.hip_splay, 0.09);

  HandCdr image;
  image.header(2, 0, "camera").put<uint32_t>(1).put<uint32_t>(2).str("rgb8").put<uint8_t>(0).put<uint32_t>(6);
  image.put<uint32_t>(6);
  for (uint8_t v : {10, 20, 30, 40, 50, 60}) image.put(v);
  const CameraFrame frame = ros2::decode_image(image.bytes());
  ASSERT_EQ(frame.rgb.rows, 1);
  ASSERT_EQ(frame.rgb.cols, 2);
  EXPECT_EQ(frame.rgb.at<cv::Vec3b>(0, 1), cv::Vec3b(40, 50, 60));

  HandCdr short_pixels;
  short_pixels.header(2, 0, "").put<uint32_t>(2).put<uint32_t>(2).str("rgb8").put<uint8_t>(0).put<uint32_t>(6);
  short_pixels.put<uint32_t>(6);
  for (int i = 0; i < 6; ++i) short_pixels.put<uint8_t>(0);  // 2 rows of 6 bytes claimed, 1 given
  EXPECT_THROW(ros2::decode_image(short_pixels.bytes()), CdrError);
}

}  // namespace
}  // namespace crossgait::data
