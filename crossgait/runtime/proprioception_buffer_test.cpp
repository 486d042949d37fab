// The robot-side proprioception rings: the 25 Hz window against signals whose values at any
// instant are known by hand (linear in time, so linear interpolation must be exact), and what
// is dropped or restarted on bad stamps.
#include "crossgait/runtime/proprioception_buffer.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

namespace crossgait::runtime {
namespace {

constexpr double kRate = 25;
constexpr int kWindow = 100;  // 4 s

// IMU channel c at time t and joint j's effort at time t: straight lines.
double imu_value(int c, double t) { return (c + 1) * 0.5 * t - c; }
double effort(int j, double t) { return 3.0 * j - 0.25 * t; }

data::ImuSample imu_at(double t) {
  data::ImuSample s;
  s.stamp = t;
  for (int c = 0; c < 3; ++c) {
    s.linear_acceleration[c] = imu_value(c, t);
    s.angular_velocity[c] = imu_value(c + 3, t);
  }
  return s;
}

// Published in another order than the model's, with an extra joint the model does not use.
data::JointStateSample joints_at(double t) {
  data::JointStateSample s;
  s.stamp = t;
  s.names = {"knee", "extra", "hip"};
  s.effort = {effort(1, t), 99.0, effort(0, t)};
  return s;
}

ProprioceptionBuffer make_buffer(size_t capacity = 8192) {
  return ProprioceptionBuffer({"hip", "knee"}, kRate, kWindow, /*max_gap_s=*/0.1, /*clock_jump_s=*/1.0, capacity);
}

// IMU at 250 Hz and joints at 125 Hz with uneven stamps (offsets within each period), from t0.
void fill(ProprioceptionBuffer& b, double t0, double seconds) {
  for (int i = 0; t0 + i / 250.0 <= t0 + seconds; ++i) b.add_imu(imu_at(t0 + i / 250.0 + 0.0013 * ((i * 7) % 3)));
  for (int i = 0; t0 + i / 125.0 <= t0 + seconds; ++i) b.add_joints(joints_at(t0 + i / 125.0 + 0.0021 * ((i * 5) % 3)));
}

TEST(ProprioceptionBuffer, TheWindowIsTheSignalsAtTheModelRateEndingAtTheTick) {
  auto b = make_buffer();
  fill(b, 10.0, 5.0);
  ASSERT_EQ(b.channels(), 8);
  std::vector<float> w(static_cast<size_t>(b.channels()) * kWindow);
  const double end = 14.7;
  ASSERT_TRUE(b.window_ending_at(end, w.data()));
  for (int k = 0; k < kWindow; ++k) {
    const double t = end - (kWindow - 1 - k) / kRate;
    for (int c = 0; c < 6; ++c) EXPECT_NEAR(w[c * kWindow + k], imu_value(c, t), 2e-5 * std::abs(imu_value(c, t)) + 1e-5);
    for (int j = 0; j < 2; ++j) EXPECT_NEAR(w[(6 + j) * kWindow + k], effort(j, t), 1e-5 * std::abs(effort(j, t)) + 1e-5);
  }
  EXPECT_EQ(b.counters().missing_joints, 0u);
  EXPECT_GT(b.counters().imu_accepted, 1200u);
  EXPECT_GT(b.counters().joints_accepted, 600u);
}

TEST(ProprioceptionBuffer, AWindowNotCoveredByBothStreamsIsRefused) {
  auto b = make_buffer();
  fill(b, 0.0, 5.0);
  std::vector<float> w(8 * kWindow);
  EXPECT_FALSE(b.window_ending_at(3.0, w.data()));  // starts at -0.96 s, before the first sample
  EXPECT_FALSE(b.window_ending_at(5.5, w.data()));  // ends after the newest sample
  EXPECT_TRUE(b.window_ending_at(4.9, w.data()));
  // A 0.3 s hole in the IMU (max gap 0.1 s): windows that span it are refused.
  auto g = make_buffer();
  for (int i = 0; i <= 2000; ++i) {  // 0-8 s
    const double t = i / 250.0;
    if (t < 2.0 || t > 2.3) g.add_imu(imu_at(t));
  }
  for (int i = 0; i <= 1000; ++i) g.add_joints(joints_at(i / 125.0));
  EXPECT_FALSE(g.window_ending_at(4.9, w.data()));
  EXPECT_TRUE(g.window_ending_at(2.35 + (kWindow - 1) / kRate, w.data()));  // starts after it
}

TEST(ProprioceptionBuffer, TheRingsKeepOnlyTheNewestSamples) {
  auto b = make_buffer(/*capacity=*/1500);  // 6 s of IMU at 250 Hz, 12 s of joints at 125 Hz
  fill(b, 0.0, 20.0);
  std::vector<float> w(8 * kWindow);
  EXPECT_FALSE(b.window_ending_at(8.0, w.data()));  // its IMU samples were overwritten
  ASSERT_TRUE(b.window_ending_at(19.9, w.data()));
  EXPECT_NEAR(w[kWindow - 1], imu_value(0, 19.9), 1e-4);
  EXPECT_NEAR(w[7 * kWindow + kWindow - 1], effort(1, 19.9), 1e-4);
}

TEST(ProprioceptionBuffer, BadSamplesAreCountedAndDropped) {
  auto b = make_buffer();
  fill(b, 0.0, 5.0);
  const auto before = b.counters();
  auto nan_imu = imu_at(5.1);
  nan_imu.angular_velocity[1] = std::numeric_limits<double>::quiet_NaN();
  b.add_imu(nan_imu);
  b.add_imu(imu_at(4.5));  // backwards, within the clock-jump threshold
  auto short_joints = joints_at(5.2);
  short_joints.effort.pop_back();
  b.add_joints(short_joints);
  auto without_knee = joints_at(5.3);
  without_knee.names[0] = "ankle";
  b.add_joints(without_knee);
  EXPECT_EQ(b.counters().non_finite, before.non_finite + 1);
  EXPECT_EQ(b.counters().backwards, before.backwards + 1);
  EXPECT_EQ(b.counters().missing_joints, before.missing_joints + 2);
  EXPECT_EQ(b.counters().imu_accepted, before.imu_accepted);
  EXPECT_EQ(b.counters().joints_accepted, before.joints_accepted);
  // None of them reached the window.
  std::vector<float> w(8 * kWindow);
  ASSERT_TRUE(b.window_ending_at(4.9, w.data()));
  for (float v : w) EXPECT_TRUE(std::isfinite(v));
}

TEST(ProprioceptionBuffer, AClockThatJumpsBackRestartsBothRings) {
  auto b = make_buffer();
  fill(b, 100.0, 5.0);
  b.add_imu(imu_at(3.0));  // 102 s behind (a replayed bag, a reset clock)
  EXPECT_EQ(b.counters().clock_jumps, 1u);
  EXPECT_EQ(b.last_imu(), 3.0);
  EXPECT_EQ(b.last_joints(), -std::numeric_limits<double>::infinity());
  std::vector<float> w(8 * kWindow);
  EXPECT_FALSE(b.window_ending_at(104.0, w.data()));
  fill(b, 3.0, 5.0);
  EXPECT_TRUE(b.window_ending_at(7.9, w.data()));
  EXPECT_NEAR(w[6 * kWindow + kWindow - 1], effort(0, 7.9), 1e-4);
}

TEST(ProprioceptionBuffer, MoreJointsThanItHoldsIsRefused) {
  std::vector<std::string> names(ProprioceptionBuffer::kMaxJoints + 1, "j");
  EXPECT_THROW(ProprioceptionBuffer(names, kRate, kWindow, 0.1, 1.0), std::invalid_argument);
}

}  // namespace
}  // namespace crossgait::runtime
