// A stage's checkpoint (RUN/<stage>/checkpoint.pt, written after every epoch): a LibTorch archive
// with a format tag and version, the stage, the epoch and step reached, the run's config, the
// weights, the optimiser state and both random generators' states, so that a resumed stage
// continues bit-exactly where the last complete epoch ended.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <filesystem>
#include <limits>
#include <random>
#include <string>

#include "crossgait/config/config.h"
#include "crossgait/train/trainer.h"

namespace crossgait::train {

constexpr int kCheckpointFormatVersion = 1;

struct StageCheckpoint {
  int epoch = 0;            // complete epochs
  int64_t step = 0;         // optimiser steps
  std::string config_yaml;  // the config the stage trained with
  // The epoch with the lowest validation loss so far (1-based; 0: none yet) and that loss; its
  // weights are in best_weights_file() when the stage keeps its best epoch.
  int best_epoch = 0;
  double best_val = std::numeric_limits<double>::quiet_NaN();
};

// Where a stage that keeps its best epoch (train.<stage>.keep: best_val) holds that epoch's
// weights: beside the checkpoint.
std::filesystem::path best_weights_file(const std::filesystem::path& checkpoint);

// The weights alone, written atomically (TrainingError naming the file if it cannot be); read
// into `model` (TrainingError naming the file and the fix if it is damaged or does not fit).
void save_best_weights(const std::filesystem::path& file, torch::nn::Module& model);
void load_best_weights(const std::filesystem::path& file, torch::nn::Module& model);

// Writes atomically (a temporary beside the file, synced, renamed): a crash or a full disk leaves
// the previous checkpoint; TrainingError naming the file otherwise.
void save_stage_checkpoint(const std::filesystem::path& file, Stage stage, const StageCheckpoint& meta,
                           torch::nn::Module& model, torch::optim::Optimizer& optimizer, const std::mt19937_64& rng);

// Loads into `model` (and the optimiser and the random generators when given). Any damage, another
// stage's or version's checkpoint, or a config that changes the architecture is a TrainingError
// naming the file and the fix; nothing is modified on disk.
StageCheckpoint load_stage_checkpoint(const std::filesystem::path& file, Stage stage, const Config& config,
                                      torch::nn::Module& model, torch::optim::Optimizer* optimizer,
                                      std::mt19937_64* rng);

// What must stay equal between the runs that share a folder: everything that shapes weights or
// embeddings (training hyper-parameters may change, e.g. more epochs), as YAML.
std::string architecture_yaml(Config config);

// The first line that differs between two texts, as "'old' became 'new'"; "" if they are equal.
std::string first_difference(const std::string& a, const std::string& b);

}  // namespace crossgait::train
