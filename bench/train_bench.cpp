// Training throughput: one optimiser step (zero_grad, forward, loss, backward, step) of each of
// the four training stages, as crossgait/train/trainer.cpp runs it, on random inputs of the
// preset's shapes, for both presets and 1 or 2 intra-op threads (fp32, CPU).
// The same steps in PyTorch eager: bench/train_bench.py; both side by side:
// bench/run_train_bench.sh.
//
//   crossgait_bench_train [--stage NAME] [--preset NAME] [--threads N]   (filters; default: all)
//
// Prints one TSV line per (stage, preset, threads), after a '#' header:
//   stage preset threads batch ms_per_step samples_per_s
// ms_per_step is the median over the timed steps; samples_per_s = batch / median (images/s for
// the MAE, windows/s for the others).
//
// Timing (the same rule in train_bench.py): warm-up steps (2, or 1 if the first takes more than
// 1 s), then n = clamp(ceil(1.5 s / last warm-up step), 3, 25) steps, each timed on its own.
//
// Batches are fixed here, not the presets' (the paper's MAE step, 128 images of 224 px through
// ViT-B, is minutes on a 2-core CPU): kBatches below, the same in train_bench.py, chosen to keep
// a step to a few seconds on such a machine. At batch 1 (paper MAE) the optimiser step over the
// 112 M parameters is a larger share of the step than at the paper's batch.
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "crossgait/config/config.h"
#include "crossgait/train/optimiser.h"
#include "crossgait/train/trainer.h"
#include "crossgait/models/fusion.h"
#include "crossgait/models/projection_head.h"
#include "crossgait/models/regressor.h"
#include "crossgait/models/supcon_loss.h"
#include "crossgait/models/triplet_loss.h"
#include "crossgait/models/vit_mae.h"
#include "crossgait/runtime/caching_allocator.h"
#include "crossgait/util/heap_reuse.h"

namespace {

using namespace crossgait;
namespace nn = torch::nn;

struct BatchOf {
  const char* stage;
  const char* preset;
  int64_t batch;
};

// Samples per step (keep equal to BATCHES in bench/train_bench.py).
constexpr BatchOf kBatches[] = {
    {"mae", "paper", 1},          {"mae", "small", 16},        {"ts", "paper", 4},
    {"ts", "small", 16},          {"fusion", "paper", 128},    {"fusion", "small", 256},
    {"regressor", "paper", 1024}, {"regressor", "small", 1024},
};

int64_t batch_of(const std::string& stage, const std::string& preset) {
  for (const auto& b : kBatches) {
    if (stage == b.stage && preset == b.preset) return b.batch;
  }
  std::fprintf(stderr, "no batch for %s/%s\n", stage.c_str(), preset.c_str());
  std::exit(2);
}

// The optimiser exactly as the trainer builds it.
using train::make_optimizer;

// --- timing -------------------------------------------------------------------------------

double seconds_of(const std::function<void()>& step) {
  const auto start = std::chrono::steady_clock::now();
  step();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// Median seconds per step (see the rule at the top of the file).
double median_step_seconds(const std::function<void()>& step) {
  double last = seconds_of(step);
  if (last <= 1.0) last = seconds_of(step);
  const int n = std::clamp(static_cast<int>(std::ceil(1.5 / std::max(last, 1e-9))), 3, 25);
  std::vector<double> times;
  for (int i = 0; i < n; ++i) times.push_back(seconds_of(step));
  std::sort(times.begin(), times.end());
  return n % 2 ? times[n / 2] : 0.5 * (times[n / 2 - 1] + times[n / 2]);
}

struct Filter {
  std::string stage, preset;
  int threads = 0;
};

void report(const Filter& filter, const std::string& stage, const std::string& preset,
            int64_t batch, const std::function<void()>& step) {
  for (int threads : {1, 2}) {
    if (filter.threads && filter.threads != threads) continue;
    torch::set_num_threads(threads);
    const double s = median_step_seconds(step);
    std::printf("%s\t%s\t%d\t%lld\t%.3f\t%.2f\n", stage.c_str(), preset.c_str(), threads,
                static_cast<long long>(batch), s * 1e3, static_cast<double>(batch) / s);
    std::fflush(stdout);
  }
}

// --- the four stages, each step as in trainer.cpp -------------------------------------------

void bench_mae(const Filter& filter, const std::string& preset, const Config& c) {
  const int64_t b = batch_of("mae", preset), s = c.vision.image_size, L = c.vision.num_patches();
  models::MaskedAutoencoderViT mae(c.vision);
  mae->train();
  auto optimizer = make_optimizer(*mae, c.train.mae, /*mae_betas=*/true);
  const auto images = torch::randn({b, 3, s, s});
  report(filter, "mae", preset, b, [&] {
    const auto noise = torch::rand({b, L});
    auto out = mae->forward(images, noise);
    optimizer->zero_grad();
    out.loss.backward();
    optimizer->step();
    (void)out.loss.item<double>();
  });
}

void bench_ts(const Filter& filter, const std::string& preset, const Config& c) {
  const int64_t b = batch_of("ts", preset), T = c.ts.window;
  models::CausalCnnEncoder encoder(c.ts);
  encoder->train();
  auto optimizer = make_optimizer(*encoder, c.train.ts, false);
  const auto series = torch::randn({b, c.ts.input_channels, T});
  std::mt19937_64 rng(0);
  // draw_triplet_sample draws the positive length uniformly in [1, T] and the anchor length in
  // [that, T]; the encoder's cost follows them. So that every timed step (and train_bench.py)
  // does the same work, the lengths are pinned to about their expected values and the drawn
  // offsets folded into range; the series and offsets stay random.
  const int64_t positive = T / 2, anchor = (3 * T) / 4;
  report(filter, "ts", preset, b, [&] {
    auto sample = models::draw_triplet_sample(b, b, T, c.ts.triplet_negatives, rng);
    for (int64_t j = 0; j < b; ++j) {
      const int64_t inside = sample.positive_begin[j] - sample.anchor_begin[j];
      sample.anchor_begin[j] %= T - anchor + 1;
      sample.positive_begin[j] = sample.anchor_begin[j] + inside % (anchor - positive + 1);
    }
    for (auto& row : sample.negative_begin) {
      for (auto& begin : row) begin %= T - positive + 1;
    }
    sample.positive_length = positive;
    sample.anchor_length = anchor;
    auto loss = models::triplet_loss(encoder, series, series, sample);
    optimizer->zero_grad();
    loss.backward();
    optimizer->step();
    (void)loss.item<double>();
  });
}

// The module a fusion-stage step trains (the trainer's FusionStageModelImpl): fusion + SupCon head.
struct FusionStageModel : nn::Module {
  explicit FusionStageModel(const Config& config) : fusion(models::make_fusion(config)) {
    register_module("fusion", fusion);
    head = register_module("head", models::ProjectionHead(fusion->output_dim(), config.fusion));
  }
  std::shared_ptr<models::FusionModule> fusion;
  models::ProjectionHead head{nullptr};
};

int64_t image_tokens(const Config& c) {  // cls + the visible patches
  return 1 + static_cast<int64_t>(c.vision.num_patches() * (1.0 - c.vision.mask_ratio));
}

void bench_fusion(const Filter& filter, const std::string& preset, const Config& c) {
  const int64_t b = batch_of("fusion", preset);
  FusionStageModel model(c);
  model.train();
  auto optimizer = make_optimizer(model, c.train.fusion, false);
  const auto z_ts = torch::randn({b, c.ts.out_dim});
  const auto z_img = torch::randn({b, image_tokens(c), c.vision.embed_dim});
  const auto labels = torch::randint(0, 5, {b}, torch::kInt64);
  report(filter, "fusion", preset, b, [&] {
    auto loss = models::supcon_loss(model.head->forward(model.fusion->forward(z_ts, z_img)), labels,
                                    c.fusion.temperature, c.fusion.base_temperature);
    optimizer->zero_grad();
    loss.backward();
    optimizer->step();
    (void)loss.item<double>();
  });
}

void bench_regressor(const Filter& filter, const std::string& preset, const Config& c) {
  const int64_t b = batch_of("regressor", preset);
  models::GaitRegressor regressor(c.ts.out_dim, c.regressor);
  regressor->train();
  auto optimizer = make_optimizer(*regressor, c.train.regressor, false);
  const auto z = torch::randn({b, c.ts.out_dim});
  const auto y = torch::rand({b, 2});
  report(filter, "regressor", preset, b, [&] {
    auto loss = torch::mse_loss(regressor->forward(z), y);
    optimizer->zero_grad();
    loss.backward();
    optimizer->step();
    (void)loss.item<double>();
  });
}

}  // namespace

int main(int argc, char** argv) {
  const char* usage = "usage: crossgait_bench_train [--stage mae|ts|fusion|regressor] [--preset paper|small] "
                      "[--threads 1|2]\n";
  Filter filter;
  if (argc % 2 == 0) {
    std::fputs(usage, stderr);
    return 2;
  }
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string flag = argv[i], value = argv[i + 1];
    if (flag == "--stage") {
      filter.stage = value;
    } else if (flag == "--preset") {
      filter.preset = value;
    } else if (flag == "--threads") {
      filter.threads = std::atoi(value.c_str());
    } else {
      std::fputs(usage, stderr);
      return 2;
    }
  }
  using Bench = void (*)(const Filter&, const std::string&, const Config&);
  const std::pair<const char*, Bench> stages[] = {
      {"mae", bench_mae}, {"ts", bench_ts}, {"fusion", bench_fusion}, {"regressor", bench_regressor}};
  // As `crossgait train` does.
  crossgait::util::keep_freed_memory_in_the_heap();
  crossgait::runtime::install_caching_cpu_allocator();
  torch::manual_seed(0);
  std::printf("# stage\tpreset\tthreads\tbatch\tms_per_step\tsamples_per_s\n");
  for (const auto& [stage, run] : stages) {
    if (!filter.stage.empty() && filter.stage != stage) continue;
    for (const char* preset : {"paper", "small"}) {
      if (!filter.preset.empty() && filter.preset != preset) continue;
      run(filter, preset, load_preset(preset));
    }
  }
  return 0;
}
