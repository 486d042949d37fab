// The simulator drives the runtime engine through the GaitSource interface.
#include "crossgait/eval/engine_gait_source.h"

#include <gtest/gtest.h>

#include <set>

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

// Shards that share a machine run the encoder on fewer threads (scenario_eval.h); their walks must
// be the walks of one process on the bundle's threads, to the bit.
TEST(EngineGaitSource, TheWalkDoesNotDependOnTheEncodersThreads) {
  const auto dir = testing::make_temp_dir("engine_gait_source_threads");
  const auto model = testing::save_untrained_simulator_bundle(dir, sim::joint_names(), {{"hard", {0.03, 0.09}}, {"rocks", {0.03, 0.20}}});
  auto walk = [&](int threads) {
    EngineGaitSource source(model, threads);
    auto scenario = sim::scenario(2);
    scenario.time_limit = 6.0;  // s: past the 4 s of history, so the model's gaits drive the walk
    const auto m = sim::run_scenario(scenario, source, sim::RunOptions{});
    EXPECT_GT(source.nominal_ticks(), 10u);
    return m.trace;
  };
  const auto one = walk(1), two = walk(2);
  ASSERT_EQ(one.size(), two.size());
  ASSERT_FALSE(one.empty());
  std::set<double> step_heights;  // the model's gaits, not a constant, drove the walk
  for (const auto& p : one) step_heights.insert(p.gait.step_height);
  EXPECT_GT(step_heights.size(), 2u);
  for (size_t i = 0; i < one.size(); ++i) {
    ASSERT_EQ(one[i].x, two[i].x) << "at " << one[i].time << " s";
    ASSERT_EQ(one[i].y, two[i].y) << "at " << one[i].time << " s";
    ASSERT_EQ(one[i].gait.step_height, two[i].gait.step_height) << "at " << one[i].time << " s";
    ASSERT_EQ(one[i].gait.hip_splay, two[i].gait.hip_splay) << "at " << one[i].time << " s";
  }
}

}  // namespace
}  // namespace crossgait::eval
