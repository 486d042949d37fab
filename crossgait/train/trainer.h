// `crossgait train`: the paper's four stages (MAE, causal CNN, fusion, regressor), in order, each reading the previous
// stages' frozen weights, resumable after any interruption.
//
// A run folder holds
//   config.yaml                 the config of the run (an architecture change later is refused)
//   mae/ ts/                    stage folders shared by every variant
//   fusion/ regressor/ model/   the CROSS-GAiT variant (cross_attention fusion)
//   variants/<name>/{fusion, regressor, model}/   the Table I ablations and STERLING
// and each stage folder: checkpoint.pt (after every epoch, atomic: config, epoch, weights,
// optimiser and RNG state), metrics.csv (per step and per epoch), and for the MAE
// reconstructions.png (the paper's Fig. 4 on validation images).
//
// Re-running the same command continues from the last completed epoch and gives the same
// weights as an uninterrupted run (same seed; bit-exact with one thread).
#pragma once

#include <torch/torch.h>

#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "crossgait/bundle/model_bundle.h"
#include "crossgait/config/config.h"
#include "crossgait/config/methods.h"
#include "crossgait/train/distributed.h"
#include "crossgait/train/training_data.h"

namespace crossgait::train {

enum class Stage { kMae, kTimeSeries, kFusion, kRegressor };
const char* stage_name(Stage stage);                    // mae, ts, fusion, regressor
std::optional<Stage> parse_stage(const std::string& name);

// Table I's models, trained by the same command: a variant is a learned method (methods.h),
// whose fusion sets fusion.variant. TrainingError listing the names for an unknown one.
const Method& find_variant(const std::string& name);

struct TrainProgress {
  Stage stage = Stage::kMae;
  std::string phase;          // "train", "validate", "encode" (frozen encoders, once per stage)
  int epoch = 0, epochs = 0;  // epoch is 0-based
  int64_t step = 0, steps = 0;  // within the epoch (phase) / its total
  double loss = 0;            // this step's loss (train)
  double samples_per_s = 0;
  double eta_s = 0;           // stage remaining, estimated
};

struct TrainOptions {
  Config config;
  std::filesystem::path data;
  std::filesystem::path out;
  std::optional<Stage> only_stage;   // else all four
  std::string variant = std::string(kCrossGait);  // a learned method's key
  std::function<void(const TrainProgress&)> on_progress;
  std::function<void(const std::string&)> on_message;  // "stage mae: resumed at epoch 3", ...
  // Data-parallel ranks (distributed.h; from rank_environment_from_env()): nothing or a world of
  // one trains in this process alone. Rank 0 alone writes the run folder; the others read the
  // stage checkpoints it writes, so with several machines --out is on a shared filesystem.
  std::optional<RankEnvironment> ranks;
  // Tests of resuming after kill -9: > 0 raises SIGKILL after this many optimiser steps (all
  // stages of this call together).
  int64_t kill_after_steps = 0;
};

struct StageResult {
  Stage stage;
  int epochs_run = 0;       // in this call (0: already complete)
  double final_train_loss = 0;  // mean over the last epoch run (NaN if none ran)
  double final_val_loss = 0;
  double seconds = 0;
  int kept_epoch = 0;       // the epoch (1-based) whose weights the stage hands on (train.<stage>.keep)
};

struct TrainResult {
  std::vector<StageResult> stages;
  std::optional<std::filesystem::path> model;  // the bundle, once all four stages are complete
};

// Runs the stages. TrainingError for bad input or a run folder that does not match.
TrainResult train(const TrainOptions& options);

// Where a variant's stage folder is inside a run.
std::filesystem::path stage_dir(const std::filesystem::path& run, Stage stage,
                                const std::string& variant);
std::filesystem::path model_dir(const std::filesystem::path& run, const std::string& variant);

}  // namespace crossgait::train
