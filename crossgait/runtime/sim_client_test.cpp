// The simulator drives the runtime engine through the GaitSource interface.
#include "crossgait/runtime/sim_client.h"

#include <gtest/gtest.h>

#include "crossgait/data/synchroniser.h"
#include "crossgait/models/test_support.h"
#include "crossgait/runtime/engine.h"
#include "crossgait/sim/robot.h"
#include "crossgait/sim/scenario.h"

namespace crossgait::runtime {
namespace {

TEST(EngineGaitSource, WalksAScenarioOnTheEnginesGaitFromItsSensors) {
  // An untrained bundle of the simulator's channels: what is tested is the plumbing (the
  // engine sees the bags' stream, becomes nominal after 4 s, the gait stays in bounds).
  const char* config_text = R"(
vision: {image_size: 32, patch_size: 8, embed_dim: 32, depth: 2, num_heads: 2,
         decoder_embed_dim: 32, decoder_depth: 1, decoder_num_heads: 2}
ts: {channels: 8, depth: 2, reduced_size: 16, out_dim: 16}
fusion: {num_heads: 2, head_dim: 8, ffn_dim: 32, num_self_attention: 1, mlp_hidden: 32,
         projection_hidden: 16, projection_dim: 8}
regressor: {hidden: [16]}
)";
  const auto dir = testing::make_temp_dir("sim_client");
  auto bundle = train::ModelBundle::with_fresh_modules(parse_config(config_text, "sim_client_test"));
  bundle.classes = {"hard", "rocks"};
  bundle.channel_names = data::channel_names(sim::joint_names());
  bundle.mean.assign(18, 0.0f);
  bundle.std.assign(18, 10.0f);
  bundle.labels = {{"hard", {0.03, 0.09}}, {"rocks", {0.03, 0.20}}};
  train::save_model_bundle(bundle, dir / "model");

  EngineGaitSource source(dir / "model");
  EXPECT_TRUE(source.needs_camera());
  auto scenario = sim::scenario(2);
  scenario.time_limit = 7.0;  // s: enough for 4 s of history and some nominal ticks
  sim::RunOptions options;
  const auto metrics = sim::run_scenario(scenario, source, options);
  EXPECT_EQ(metrics.source, "cross-gait (cross_attention)");
  ASSERT_FALSE(metrics.trace.empty());
  const auto& w = bundle.config.window;
  for (const auto& p : metrics.trace) {
    ASSERT_GE(p.gait.step_height, w.step_height_min - 1e-12);
    ASSERT_LE(p.gait.step_height, w.step_height_max + 1e-12);
    ASSERT_GE(p.gait.hip_splay, w.hip_splay_min - 1e-12);
    ASSERT_LE(p.gait.hip_splay, w.hip_splay_max + 1e-12);
  }
  EXPECT_GT(source.nominal_ticks(), 10u);  // camera and proprioception reached the model
  EXPECT_EQ(source.last_health(), Health::kNominal);
}

}  // namespace
}  // namespace crossgait::runtime
