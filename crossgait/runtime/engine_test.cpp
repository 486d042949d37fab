// The runtime engine: its output equals the offline model's on the same inputs, and under every
// fault it stays finite, bounded and rate-limited, reports its health, and recovers.
#include "crossgait/runtime/engine.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <iostream>

#include "crossgait/data/image_preprocess.h"
#include "crossgait/data/synchroniser.h"
#include "crossgait/testing/test_support.h"
#include "crossgait/runtime/caching_allocator.h"
#include "crossgait/testing/malloc_counter.h"
#include "crossgait/testing/test_bundle.h"

namespace crossgait::runtime {
namespace {

namespace fs = std::filesystem;


std::vector<std::string> joint_names() {
  std::vector<std::string> names;
  for (int j = 0; j < 12; ++j) names.push_back("joint" + std::to_string(j));
  return names;
}

// A bundle of fresh (untrained) weights, saved so that the engine and the offline reference each
// load their own copy.
fs::path make_bundle() {
  static const fs::path dir = testing::save_tiny_engine_bundle(testing::make_temp_dir("engine_bundle"), joint_names());
  return dir;
}


data::ImuSample imu_at(double t) {
  return {t, {0.3 * std::sin(5 * t), 0.1 * t, 9.81 + std::sin(11 * t)}, {0.2 * std::cos(3 * t), 0.0, 0.05}};
}

data::JointStateSample joints_at(double t) {
  data::JointStateSample s{t, joint_names(), {}};
  for (int j = 0; j < 12; ++j) s.effort.push_back(5 * std::sin(2 * t + j) + j);
  return s;
}

// Streams a robot's sensors into an engine over [from, to): IMU 200 Hz, joints 100 Hz, camera
// 20 Hz, ticks at 60 Hz; `fault(t)` may suppress or alter each message. Checks every tick.
struct Drive {
  std::function<bool(const char* topic, double t)> drop = [](const char*, double) { return false; };
  std::function<void(data::ImuSample&)> alter_imu = [](data::ImuSample&) {};
  std::function<int(double t)> frame_of = [](double t) { return static_cast<int>(std::lround(t * 20)); };
  std::function<double(double t)> clock = [](double t) { return t; };
  std::vector<TickOutput> ticks;
};

void run(Engine& engine, Drive& d, double from, double to, const WindowConfig& bounds) {
  // Integer sub-steps of 1/1200 s: every stream's period is a whole number of them.
  const int64_t first = std::llround(from * 1200), last = std::llround(to * 1200);
  for (int64_t i = first; i < last; ++i) {
    const double t = d.clock(i / 1200.0);
    if (i % 6 == 0 && !d.drop("imu", t)) {
      auto s = imu_at(t);
      d.alter_imu(s);
      engine.on_imu(s);
    }
    if (i % 12 == 0 && !d.drop("joints", t)) engine.on_joints(joints_at(t));
    if (i % 60 == 0 && !d.drop("camera", t)) {
      engine.on_camera({t, testing::test_picture(d.frame_of(t))});
      engine.encode_pending_frame();
    }
    if (i % 20 == 0) {
      const auto out = engine.tick(t);
      ASSERT_TRUE(std::isfinite(out.gait.step_height) && std::isfinite(out.gait.hip_splay)) << t;
      ASSERT_GE(out.gait.step_height, bounds.step_height_min - 1e-12) << t;
      ASSERT_LE(out.gait.step_height, bounds.step_height_max + 1e-12) << t;
      ASSERT_GE(out.gait.hip_splay, bounds.hip_splay_min - 1e-12) << t;
      ASSERT_LE(out.gait.hip_splay, bounds.hip_splay_max + 1e-12) << t;
      if (!d.ticks.empty()) {
        ASSERT_LE(std::abs(out.gait.step_height - d.ticks.back().gait.step_height), bounds.max_step_height_change + 1e-12);
        ASSERT_LE(std::abs(out.gait.hip_splay - d.ticks.back().gait.hip_splay), bounds.max_hip_splay_change + 1e-12);
      }
      d.ticks.push_back(out);
    }
  }
}

Health health_at(const Drive& d, double t) {
  for (const auto& out : d.ticks) {
    if (out.stamp >= t - 1e-9) return out.health;
  }
  return Health::kStarting;
}

// The engine loads its bundle as the node does (BundleParts::kRuntime: the vision encoder packed
// from the file tensor by tensor); the offline model is a full load.
TEST(Engine, OutputEqualsTheOfflineModelOnTheSameInputs) {
  Engine engine(bundle::load_model_bundle(make_bundle(), bundle::BundleParts::kRuntime), {.vision_thread = false});
  auto offline = bundle::load_model_bundle(make_bundle());
  data::SyncOptions sync;
  sync.joint_order = joint_names();
  data::ProprioceptionTrack track(sync);
  Drive d;
  run(engine, d, 0.0, 5.0, offline.config.window);
  for (int64_t i = 0; i < 5 * 1200; ++i) {
    const double t = i / 1200.0;
    if (i % 6 == 0) track.add_imu(imu_at(t));
    if (i % 12 == 0) track.add_joints(joints_at(t));
  }
  track.finish();
  const auto last = d.ticks.back();
  ASSERT_EQ(last.health, Health::kNominal);
  // The engine's window ends at the newest joint sample (100 Hz) at or before the tick.
  const double t_end = std::floor(last.stamp * 100 + 1e-9) / 100;
  std::vector<float> window(18 * 100);
  ASSERT_TRUE(track.window_ending_at(t_end, window.data()));
  auto series = torch::from_blob(window.data(), {1, 18, 100}).clone();
  const auto mean = torch::tensor(offline.mean).view({1, 18, 1}), std = torch::tensor(offline.std).view({1, 18, 1});
  series = (series - mean) / std;
  const double frame_stamp = std::floor(last.stamp * 20 + 1e-9) / 20;
  const auto& v = offline.config.vision;
  const auto image = data::preprocess_camera_frame(testing::test_picture(static_cast<int>(std::lround(frame_stamp * 20))), v, "test");
  torch::NoGradGuard no_grad;
  const auto tokens = offline.vision->encode(image.unsqueeze(0), v.mask_ratio,
                                            models::masking_noise(1, v.num_patches(), Engine::frame_seed(frame_stamp))).tokens;
  // The uncached fusion path: an independent check of the engine's cached keys/values.
  const auto expected = offline.regressor->forward(offline.fusion->forward(offline.ts->forward(series), tokens));
  EXPECT_NEAR(last.proposal.step_height, expected[0][0].item<double>(), 1e-5);
  EXPECT_NEAR(last.proposal.hip_splay, expected[0][1].item<double>(), 1e-5);
  EXPECT_NEAR(last.image_age_s, last.stamp - frame_stamp, 1e-9);
}

TEST(Engine, StartsAtTheSafeGaitThenFollowsTheModel) {
  Engine engine(bundle::load_model_bundle(make_bundle()), {.vision_thread = false});
  Drive d;
  const auto& config = engine.bundle().config;
  run(engine, d, 0.0, 6.0, config.window);
  EXPECT_EQ(d.ticks.front().health, Health::kStarting);
  EXPECT_DOUBLE_EQ(d.ticks.front().gait.step_height, config.runtime.safe_step_height);
  EXPECT_EQ(health_at(d, 4.1), Health::kNominal);  // 4 s of history
  // Nominal: the dynamic window follows the model's proposal at <= 0.01 m per tick.
  EXPECT_NEAR(d.ticks.back().gait.step_height, d.ticks.back().proposal.step_height, 1e-9);
  EXPECT_GT(d.ticks.back().gait.step_height, 0.18);
}

TEST(Engine, CameraLossFallsBackToTheSafeGaitAndRecovers) {
  Engine engine(bundle::load_model_bundle(make_bundle()), {.vision_thread = false});
  const auto& config = engine.bundle().config;
  Drive d;
  d.drop = [](const char* topic, double t) { return std::string(topic) == "camera" && t > 6.0 && t < 9.0; };
  run(engine, d, 0.0, 11.0, config.window);
  EXPECT_EQ(health_at(d, 6.4), Health::kNominal);  // within the 0.5 s timeout
  EXPECT_EQ(health_at(d, 6.6), Health::kCameraLost);
  EXPECT_EQ(health_at(d, 8.9), Health::kCameraLost);
  const auto lost = std::find_if(d.ticks.begin(), d.ticks.end(), [](const TickOutput& o) { return o.stamp > 8.95; });
  EXPECT_NEAR(std::prev(lost)->gait.step_height, config.runtime.safe_step_height, 0.01);  // decayed to safe
  EXPECT_NEAR(std::prev(lost)->gait.hip_splay, config.runtime.safe_hip_splay, 0.01);
  EXPECT_EQ(health_at(d, 9.1), Health::kNominal);
}

TEST(Engine, AFrozenCameraCountsAsLost) {
  Engine engine(bundle::load_model_bundle(make_bundle()), {.vision_thread = false});
  Drive d;
  d.frame_of = [](double t) { return t > 6.0 ? 120 : static_cast<int>(std::lround(t * 20)); };
  run(engine, d, 0.0, 8.0, engine.bundle().config.window);
  EXPECT_EQ(health_at(d, 7.5), Health::kCameraLost);
  EXPECT_GT(engine.stats().frames_frozen, 30u);
}

TEST(Engine, StaleOrNonFiniteProprioceptionFallsBackAndRecovers) {
  Engine engine(bundle::load_model_bundle(make_bundle()), {.vision_thread = false});
  Drive d;
  d.drop = [](const char* topic, double t) { return std::string(topic) == "joints" && t > 5.0 && t < 5.5; };
  d.alter_imu = [](data::ImuSample& s) {
    if (s.stamp > 7.0 && s.stamp < 7.5) s.angular_velocity[1] = std::nan("");
  };
  run(engine, d, 0.0, 12.0, engine.bundle().config.window);
  EXPECT_EQ(health_at(d, 5.3), Health::kProprioceptionLost);
  EXPECT_EQ(health_at(d, 7.3), Health::kProprioceptionLost);
  EXPECT_EQ(engine.stats().proprioception.non_finite, 99u);  // stamps strictly inside (7.0, 7.5) s at 200 Hz
  // A 0.5 s hole is longer than the window's gap limit: back once 4 s of clean history exist.
  EXPECT_EQ(health_at(d, 11.9), Health::kNominal);
}

TEST(Engine, StampsGoingBackwardsAreDroppedAndAClockResetRestartsTheHistory) {
  Engine engine(bundle::load_model_bundle(make_bundle()), {.vision_thread = false});
  Drive d;
  run(engine, d, 0.0, 5.0, engine.bundle().config.window);
  engine.on_imu(imu_at(4.5));  // late, out of order
  EXPECT_EQ(engine.stats().proprioception.backwards, 1u);
  // The clock restarts at 0 (a bag replayed from the start): the old history is discarded.
  Drive again;
  run(engine, again, 0.0, 6.0, engine.bundle().config.window);
  EXPECT_GE(engine.stats().proprioception.clock_jumps, 1u);
  EXPECT_NE(health_at(again, 2.0), Health::kNominal);
  EXPECT_EQ(health_at(again, 5.9), Health::kNominal);
}

TEST(Engine, TheVisionThreadEncodesFramesOffTheTick) {
  Engine engine(bundle::load_model_bundle(make_bundle()));
  for (int k = 0; k < 10; ++k) engine.on_camera({k * 0.05, testing::test_picture(k)});
  engine.wait_for_vision();
  const auto stats = engine.stats();
  EXPECT_EQ(stats.frames_received, 10u);
  EXPECT_EQ(stats.frames_encoded + stats.frames_superseded, 10u);
  EXPECT_GE(stats.frames_encoded, 1u);
  const auto out = engine.tick(0.46);
  EXPECT_NEAR(out.image_age_s, 0.01, 1e-9);  // the newest frame (0.45 s) was encoded
  EXPECT_EQ(out.health, Health::kStarting);  // no proprioception yet
}

// Feeds the sensors for one control period before the tick at t (IMU 200 Hz, joints 100 Hz,
// a new camera frame encoded every third tick); none of it is inside the measured tick.
void feed_until(Engine& engine, double t, int tick_index) {
  const int64_t last = std::llround(t * 1200);
  for (int64_t i = last - 19; i <= last; ++i) {
    if (i % 6 == 0) engine.on_imu(imu_at(i / 1200.0));
    if (i % 12 == 0) engine.on_joints(joints_at(i / 1200.0));
  }
  if (tick_index % 3 == 0) {
    engine.on_camera({t, testing::test_picture(tick_index)});
    engine.encode_pending_frame();
  }
}

TEST(EngineAllocation, TheTickAllocatesNoTensorStorageAfterWarmUp) {
  if (!testing::malloc_counter_active()) GTEST_SKIP() << "malloc is not interposed (sanitizer build)";
  Engine engine(bundle::load_model_bundle(make_bundle()), {.vision_thread = false});
  ASSERT_TRUE(caching_cpu_allocator_installed());
  Drive d;
  run(engine, d, 0.0, 5.0, engine.bundle().config.window);  // history and warm-up
  auto measure = [&](int first, int ticks) {
    testing::MallocCounts total;
    uint64_t system = 0;
    for (int k = first; k < first + ticks; ++k) {
      const double t = k / 60.0;
      feed_until(engine, t, k);
      const auto before = caching_cpu_allocator_stats().system_allocations;
      testing::start_counting_mallocs();
      const auto out = engine.tick(t);
      const auto counts = testing::stop_counting_mallocs();
      system += caching_cpu_allocator_stats().system_allocations - before;
      EXPECT_EQ(out.health, Health::kNominal) << t;  // the model ran
      total.malloc += counts.malloc;
      total.aligned += counts.aligned;
    }
    return std::make_pair(total, system);
  };
  // Control: with the cache bypassed, every tensor of the tick is a fresh posix_memalign, which
  // the counter sees (so the zero below means something).
  set_caching_cpu_allocator_enabled(false);
  const auto [bypassed, bypassed_system] = measure(301, 20);
  set_caching_cpu_allocator_enabled(true);
  EXPECT_GT(bypassed.aligned, 20u * 20u);
  EXPECT_EQ(bypassed_system, bypassed.aligned);
  measure(321, 30);  // the cache refills
  const int ticks = 200;
  const auto [cached, system] = measure(351, ticks);
  EXPECT_EQ(cached.aligned, 0u) << "tensor storage was allocated inside the tick";
  EXPECT_EQ(system, 0u);
  // What remains: LibTorch's per-op objects (TensorImpl, StorageImpl) from operator new.
  const double per_tick = static_cast<double>(cached.malloc) / ticks;
  std::cout << "[ per tick ] storage allocations " << static_cast<double>(cached.aligned) / ticks
            << ", other mallocs " << per_tick << " (cache bypassed: storage "
            << static_cast<double>(bypassed.aligned) / 20 << ", other " << static_cast<double>(bypassed.malloc) / 20
            << ")\n";
  RecordProperty("mallocs_per_tick", std::to_string(per_tick));
}

TEST(EngineVisionPrecision, Bf16KeepsTheOutputFiniteBoundedAndNearFp32) {
  if (const auto why = vision_precision_unavailable(VisionPrecision::kBf16); !why.empty()) GTEST_SKIP() << why;
  auto fp32_bundle = bundle::load_model_bundle(make_bundle());
  auto bf16_bundle = bundle::load_model_bundle(make_bundle());
  bf16_bundle.config.runtime.vision_precision = "bf16";
  Engine fp32(std::move(fp32_bundle), {.vision_thread = false});
  Engine bf16(std::move(bf16_bundle), {.vision_thread = false});
  Drive a, b;
  run(fp32, a, 0.0, 6.0, fp32.bundle().config.window);  // run() checks finite, bounds, rate limit
  run(bf16, b, 0.0, 6.0, bf16.bundle().config.window);
  ASSERT_EQ(a.ticks.size(), b.ticks.size());
  int nominal = 0;
  for (size_t i = 0; i < a.ticks.size(); ++i) {
    ASSERT_EQ(a.ticks[i].health, b.ticks[i].health) << i;
    if (a.ticks[i].health != Health::kNominal) continue;
    ++nominal;
    // The proposal moves by far less than the dynamic window's per-tick limit (0.01 m).
    EXPECT_NEAR(a.ticks[i].proposal.step_height, b.ticks[i].proposal.step_height, 1e-3) << i;
    EXPECT_NEAR(a.ticks[i].proposal.hip_splay, b.ticks[i].proposal.hip_splay, 1e-3) << i;
  }
  EXPECT_GT(nominal, 60);
}

TEST(EngineVisionPrecision, AnUnusablePrecisionIsAnErrorAtConstruction) {
  for (const char* name : {"bf16", "int8"}) {
    auto bundle = bundle::load_model_bundle(make_bundle());
    bundle.config.runtime.vision_precision = name;
    const auto why = vision_precision_unavailable(parse_vision_precision(name));
    if (why.empty()) {
      EXPECT_NO_THROW({ Engine engine(std::move(bundle), {.vision_thread = false}); }) << name;
    } else {
      try {
        Engine engine(std::move(bundle), {.vision_thread = false});
        ADD_FAILURE() << name << " was accepted although: " << why;
      } catch (const std::invalid_argument& e) {
        EXPECT_NE(std::string(e.what()).find("runtime.vision_precision"), std::string::npos) << e.what();
      }
    }
  }
  EXPECT_THROW(parse_vision_precision("fp16"), std::invalid_argument);
}

// A bundle trained on another robot's channels (a wheeled robot's motor currents) is named as
// such when a legged robot's joint efforts arrive; one without a gait regressor (trained on logs
// with 'gait: none') is refused outright.
TEST(EngineChannels, JointStatesWithoutTheModelsChannelsAreNamedAndABundleWithoutGaitsIsRefused) {
  auto bundle = bundle::load_model_bundle(make_bundle());
  Engine engine(std::move(bundle), {.vision_thread = false});
  EXPECT_EQ(engine.missing_channels(joint_names()), "");
  auto shuffled = joint_names();
  std::reverse(shuffled.begin(), shuffled.end());
  shuffled.push_back("extra");
  EXPECT_EQ(engine.missing_channels(shuffled), "");  // by name, in any order
  const std::vector<std::string> wheels = {"current_left", "current_right"};
  const auto why = engine.missing_channels(wheels);
  EXPECT_NE(why.find("[joint0, joint1,"), std::string::npos) << why;
  EXPECT_NE(why.find("offer [current_left, current_right]"), std::string::npos) << why;
  EXPECT_NE(why.find("12 missing"), std::string::npos) << why;

  auto without_gaits = bundle::load_model_bundle(make_bundle());
  without_gaits.labels.clear();
  try {
    Engine refused(std::move(without_gaits), {.vision_thread = false});
    ADD_FAILURE() << "a bundle without gait labels was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("gait: none"), std::string::npos) << e.what();
  }
}

TEST(EngineThreads, TheEngineSetsLibTorchsThreadCount) {
  auto bundle = bundle::load_model_bundle(make_bundle());
  bundle.config.runtime.threads = 1;
  { Engine engine(std::move(bundle), {.vision_thread = false}); }
  EXPECT_EQ(at::get_num_threads(), 1);
  auto two = bundle::load_model_bundle(make_bundle());
  two.config.runtime.threads = 2;
  { Engine engine(std::move(two), {.vision_thread = false}); }
  EXPECT_EQ(at::get_num_threads(), 2);
}

}  // namespace
}  // namespace crossgait::runtime
