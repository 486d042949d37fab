#include "crossgait/data/synchroniser.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>

namespace crossgait::data {
namespace {

// IMU at 200 Hz and joints at 100 Hz, every channel a ramp: linear interpolation is exact.
ProprioceptionTrack ramp_track(double seconds, int joints = 12) {
  ProprioceptionTrack track(SyncOptions{});
  for (int k = 0; k <= seconds * 200; ++k) {
    const double t = 100.0 + k / 200.0;
    track.add_imu({t, {t, 2 * t, 3 * t}, {-t, 0.5 * t, 1.0}});
  }
  for (int k = 0; k <= seconds * 100; ++k) {
    const double t = 100.0 + k / 100.0;
    JointStateSample s{t, {}, {}};
    for (int j = 0; j < joints; ++j) {
      s.names.push_back("j" + std::to_string(j));
      s.effort.push_back(j * t);
    }
    track.add_joints(s);
  }
  track.finish();
  return track;
}

TEST(Synchroniser, WindowsAreTheRampAtTheGridTimes) {
  auto track = ramp_track(10);
  ASSERT_EQ(track.channels(), 18);
  std::vector<float> w(18 * 100);
  EXPECT_FALSE(track.window_ending_at(103.0, w.data()));  // needs 3.96 s of history
  ASSERT_TRUE(track.window_ending_at(105.0, w.data()));
  for (int k = 0; k < 100; ++k) {
    const double t = 105.0 - (99 - k) / 25.0;
    EXPECT_NEAR(w[0 * 100 + k], t, 1e-4);       // acc x
    EXPECT_NEAR(w[2 * 100 + k], 3 * t, 1e-4);   // acc z
    EXPECT_NEAR(w[3 * 100 + k], -t, 1e-4);      // gyro x
    EXPECT_NEAR(w[5 * 100 + k], 1.0, 1e-6);     // gyro z
    EXPECT_NEAR(w[(6 + 7) * 100 + k], 7 * t, 1e-3);  // effort of joint 7
  }
  EXPECT_EQ(channel_names(track.joint_names())[6], "effort/j0");
}

TEST(Synchroniser, DropsAndCountsBadSamples) {
  ProprioceptionTrack track(SyncOptions{});
  const double nan = std::numeric_limits<double>::quiet_NaN();
  track.add_imu({1.0, {0, 0, 9.8}, {0, 0, 0}});
  track.add_imu({1.0, {0, 0, 9.8}, {0, 0, 0}});    // duplicate
  track.add_imu({1.2, {nan, 0, 9.8}, {0, 0, 0}});  // NaN
  track.add_imu({1.1, {0, 0, 9.8}, {0, 0, 0}});
  track.add_imu({1.05, {0, 0, 9.8}, {0, 0, 0}});   // out of order
  track.add_joints({1.0, {"a"}, {}});              // no effort
  track.add_joints({1.0, {"a"}, {1.0}});
  track.finish();
  const auto& r = track.report();
  EXPECT_EQ(r.imu_messages, 5u);
  EXPECT_EQ(r.imu_duplicates, 1u);
  EXPECT_EQ(r.imu_non_finite, 1u);
  EXPECT_EQ(r.imu_out_of_order, 1u);
  EXPECT_EQ(r.joint_missing_effort, 1u);
  EXPECT_NE(r.summary().find("1 IMU samples with NaN/Inf dropped"), std::string::npos);
}

TEST(Synchroniser, GapsBreakWindows) {
  ProprioceptionTrack track(SyncOptions{});
  for (int k = 0; k < 2000; ++k) {
    const double t = k / 100.0;
    if (t > 8.0 && t < 9.0) continue;  // a 1 s silence
    track.add_imu({t, {0, 0, 9.8}, {0, 0, 0}});
    track.add_joints({t, {"a"}, {1.0}});
  }
  track.finish();
  EXPECT_EQ(track.report().gaps, 2u);  // one in each stream
  std::vector<float> w(7 * 100);
  EXPECT_TRUE(track.window_ending_at(7.5, w.data()));
  EXPECT_FALSE(track.window_ending_at(10.0, w.data()));  // spans the gap
  EXPECT_TRUE(track.window_ending_at(13.5, w.data()));
}

}  // namespace
}  // namespace crossgait::data
