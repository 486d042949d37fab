// Latency of each network at batch 1 (inference, fp32), for both presets and 1 or 2 threads.
// The same modules in PyTorch eager: bench/modules_bench.py; both: bench/run_modules_bench.sh.
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include "crossgait/config/config.h"
#include "crossgait/gait/dynamic_window.h"
#include "crossgait/models/causal_cnn.h"
#include "crossgait/models/cross_attention_fusion.h"
#include "crossgait/models/mlp_fusion.h"
#include "crossgait/models/regressor.h"
#include "crossgait/models/vit_mae.h"

namespace {

using namespace crossgait;

// Runs `step` under the benchmark loop with the requested thread count, after a warm-up.
template <class Step>
void timed(benchmark::State& state, Step step) {
  torch::set_num_threads(static_cast<int>(state.range(1)));
  torch::NoGradGuard no_grad;
  for (int i = 0; i < 3; ++i) step();
  for (auto _ : state) benchmark::DoNotOptimize(step());
}

Config preset_of(const benchmark::State& state) {
  return load_preset(state.range(0) == 0 ? "paper" : "small");
}

void BM_VisionEncoder(benchmark::State& state, double mask_ratio) {
  auto c = preset_of(state);
  models::MaskedAutoencoderViT mae(c.vision);
  mae->eval();
  auto image = torch::randn({1, 3, c.vision.image_size, c.vision.image_size});
  auto noise = models::masking_noise(1, c.vision.num_patches(), 0);
  timed(state, [&] { return mae->encode(image, mask_ratio, noise).tokens; });
}

void BM_TimeSeriesEncoder(benchmark::State& state) {
  auto c = preset_of(state);
  models::CausalCnnEncoder encoder(c.ts);
  encoder->eval();
  auto x = torch::randn({1, c.ts.input_channels, c.ts.window});
  timed(state, [&] { return encoder->forward(x); });
}

int visible_tokens(const Config& c) {
  return 1 + static_cast<int>(c.vision.num_patches() * (1.0 - c.vision.mask_ratio));
}

void BM_CrossAttentionFusion(benchmark::State& state) {
  auto c = preset_of(state);
  models::CrossAttentionFusion fusion(c.ts.out_dim, c.vision.embed_dim, c.fusion);
  fusion->eval();
  auto z_ts = torch::randn({1, c.ts.out_dim});
  auto z_img = torch::randn({1, visible_tokens(c), c.vision.embed_dim});
  timed(state, [&] { return fusion->forward(z_ts, z_img); });
}

void BM_MlpFusion(benchmark::State& state) {
  auto c = preset_of(state);
  models::MlpFusion fusion(c.ts.out_dim, c.vision.embed_dim, c.fusion);
  fusion->eval();
  auto z_ts = torch::randn({1, c.ts.out_dim});
  auto z_img = torch::randn({1, visible_tokens(c), c.vision.embed_dim});
  timed(state, [&] { return fusion->forward(z_ts, z_img); });
}

void BM_Regressor(benchmark::State& state) {
  auto c = preset_of(state);
  models::GaitRegressor regressor(c.ts.out_dim, c.regressor);
  regressor->eval();
  auto z = torch::randn({1, c.ts.out_dim});
  timed(state, [&] { return regressor->forward(z); });
}

void BM_DynamicWindow(benchmark::State& state) {
  gait::DynamicWindow window{WindowConfig{}};
  double x = 0;
  for (auto _ : state) {
    x += 0.001;
    benchmark::DoNotOptimize(window.update({0.1 + 0.1 * std::sin(x), 0.1}));
  }
}

// Arguments: {preset (0 paper, 1 small), threads}.
void presets_and_threads(benchmark::internal::Benchmark* b) {
  b->ArgNames({"preset", "threads"});
  for (int preset : {0, 1}) {
    for (int threads : {1, 2}) b->Args({preset, threads});
  }
  b->Unit(benchmark::kMillisecond)->Repetitions(5)->ReportAggregatesOnly(true);
}

BENCHMARK_CAPTURE(BM_VisionEncoder, masked, 0.75)->Apply(presets_and_threads);
BENCHMARK_CAPTURE(BM_VisionEncoder, unmasked, 0.0)->Apply(presets_and_threads);
BENCHMARK(BM_TimeSeriesEncoder)->Apply(presets_and_threads);
BENCHMARK(BM_CrossAttentionFusion)->Apply(presets_and_threads);
BENCHMARK(BM_MlpFusion)->Apply(presets_and_threads);
BENCHMARK(BM_Regressor)->Apply(presets_and_threads);
BENCHMARK(BM_DynamicWindow)->Unit(benchmark::kNanosecond);

}  // namespace

BENCHMARK_MAIN();
