// The simulator drives the runtime engine through the GaitSource interface.
#include "crossgait/eval/engine_gait_source.h"

#include <gtest/gtest.h>

#include "crossgait/testing/test_support.h"
#include "crossgait/runtime/engine.h"
#include "crossgait/testing/test_bundle.h"
#include "crossgait/sim/robot.h"
#include "crossgait/sim/scenario.h"

namespace crossgait::eval {
namespace {

TEST(EngineGaitSource, WalksAScenarioOnTheEnginesGaitFromItsSensors) {
  // What is tested is the plumbing: the engine sees the bags' stream, becomes nominal after
  // 4 s, the gait stays in bounds.
  const auto dir = testing::make_temp_dir("engine_gait_source");
  const auto model = testing::save_untrained_simulator_bundle(dir, sim::joint_names(), {{"hard", {0.03, 0.09}}, {"rocks", {0.03, 0.20}}});

  EngineGaitSource source(model);
  EXPECT_TRUE(source.needs_camera());
  auto scenario = sim::scenario(2);
  scenario.time_limit = 7.0;  // s: enough for 4 s of history and some nominal ticks
  sim::RunOptions options;
  const auto metrics = sim::run_scenario(scenario, source, options);
  EXPECT_EQ(metrics.source, "cross-gait (cross_attention)");
  ASSERT_FALSE(metrics.trace.empty());
  const WindowConfig w;  // the tiny config keeps the default window
  for (const auto& p : metrics.trace) {
    ASSERT_GE(p.gait.step_height, w.step_height_min - 1e-12);
    ASSERT_LE(p.gait.step_height, w.step_height_max + 1e-12);
    ASSERT_GE(p.gait.hip_splay, w.hip_splay_min - 1e-12);
    ASSERT_LE(p.gait.hip_splay, w.hip_splay_max + 1e-12);
  }
  EXPECT_GT(source.nominal_ticks(), 10u);  // camera and proprioception reached the model
  EXPECT_EQ(source.last_health(), runtime::Health::kNominal);
}

}  // namespace
}  // namespace crossgait::eval
