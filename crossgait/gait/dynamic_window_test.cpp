#include "crossgait/gait/dynamic_window.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

namespace crossgait::gait {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

TEST(DynamicWindow, FirstPredictionIsClampedThenRateLimited) {
  DynamicWindow window{WindowConfig{}};
  auto g = window.update({0.5, 0.0});
  EXPECT_DOUBLE_EQ(g.step_height, 0.30);
  EXPECT_DOUBLE_EQ(g.hip_splay, 0.05);
  g = window.update({0.03, 0.20});
  EXPECT_NEAR(g.step_height, 0.29, 1e-12);
  EXPECT_NEAR(g.hip_splay, 0.06, 1e-12);
  g = window.update({0.295, 0.065});  // within the rate limit: reached exactly
  EXPECT_DOUBLE_EQ(g.step_height, 0.295);
  EXPECT_DOUBLE_EQ(g.hip_splay, 0.065);
}

TEST(DynamicWindow, ConfiguredStartIsRateLimitedFrom) {
  WindowConfig c;
  c.start_step_height = 0.12;
  c.start_hip_splay = 0.09;
  DynamicWindow window(c);
  auto g = window.update({0.30, 0.05});
  EXPECT_NEAR(g.step_height, 0.13, 1e-12);
  EXPECT_NEAR(g.hip_splay, 0.08, 1e-12);
}

TEST(DynamicWindow, NaNHoldsTheLastValueAndInfinityPullsToTheBound) {
  DynamicWindow window{WindowConfig{}};
  window.update({0.10, 0.10});
  auto g = window.update({kNaN, kInf});
  EXPECT_DOUBLE_EQ(g.step_height, 0.10);
  EXPECT_NEAR(g.hip_splay, 0.11, 1e-12);
  g = window.update({-kInf, kNaN});
  EXPECT_NEAR(g.step_height, 0.09, 1e-12);
  EXPECT_NEAR(g.hip_splay, 0.11, 1e-12);
}

TEST(DynamicWindow, NaNBeforeAnyValueGivesTheMiddleOfTheBounds) {
  DynamicWindow window{WindowConfig{}};
  auto g = window.update({kNaN, kNaN});
  EXPECT_DOUBLE_EQ(g.step_height, 0.165);
  EXPECT_DOUBLE_EQ(g.hip_splay, 0.125);
  g = window.update({0.03, kNaN});  // rate-limited from the middle: no jump
  EXPECT_NEAR(g.step_height, 0.155, 1e-12);
  EXPECT_DOUBLE_EQ(g.hip_splay, 0.125);
}

TEST(DynamicWindow, NeverLeavesBoundsOrExceedsTheRateForAnyInput) {
  const WindowConfig c;
  DynamicWindow window(c);
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> wide(-5, 5);
  std::uniform_int_distribution<int> kind(0, 9);
  auto draw = [&]() -> double {
    switch (kind(rng)) {
      case 0: return kNaN;
      case 1: return kInf;
      case 2: return -kInf;
      case 3: return std::numeric_limits<double>::max();
      case 4: return std::numeric_limits<double>::denorm_min();
      default: return wide(rng) * 0.1;
    }
  };
  GaitParameters last{};
  bool has_last = false;
  for (int i = 0; i < 100000; ++i) {
    auto g = window.update({draw(), draw()});
    ASSERT_TRUE(std::isfinite(g.step_height) && std::isfinite(g.hip_splay));
    ASSERT_GE(g.step_height, c.step_height_min);
    ASSERT_LE(g.step_height, c.step_height_max);
    ASSERT_GE(g.hip_splay, c.hip_splay_min);
    ASSERT_LE(g.hip_splay, c.hip_splay_max);
    if (has_last) {
      ASSERT_LE(std::abs(g.step_height - last.step_height), c.max_step_height_change + 1e-12);
      ASSERT_LE(std::abs(g.hip_splay - last.hip_splay), c.max_hip_splay_change + 1e-12);
    }
    last = g;
    has_last = true;
    if (i % 10000 == 0) {
      window.reset();
      has_last = false;
    }
  }
}

}  // namespace
}  // namespace crossgait::gait
