// Table I: how well a trained model's fused embeddings Z_comb separate the terrains. For
// CROSS-GAiT and each ablation/baseline trained in the same run (table_i_methods()), the
// embeddings of the training split fit an SVC (svc.h) and those of the test split are scored
// (metrics.h), with the paper's masking at inference and without, repeated over seeds.
// The header is LibTorch-free, so the command-line layer compiles without it.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "crossgait/eval/embedding_report.h"
#include "crossgait/eval/svc.h"

namespace crossgait::eval {

struct EmbeddingEvalProgress {
  std::string method;  // Method::key
  bool masked = true;
  uint64_t seed = 0;
  std::string split;   // "train", "val" or "test" (embedding), "svc" (fitting: done = total = 0)
  int64_t done = 0, total = 0;  // windows embedded
};

struct EmbeddingEvalOptions {
  // RUN/model (the CROSS-GAiT bundle) or RUN; its variants are RUN/variants/<name>/model.
  std::filesystem::path model;
  std::filesystem::path data;    // the HDF5 dataset (train and test splits)
  int seeds = 3;                 // seeds 1..N: masking of both splits and the CV folds
  int64_t max_windows = 0;       // > 0: at most this many windows per split, spread over classes
  bool masked = true, unmasked = true;
  int threads = 0;               // LibTorch intra-op threads (0: the model's train.threads)
  // The vision encoder's arithmetic (runtime/vision_inference.h): fp32 as trained, or the
  // runtime's bf16 / int8, to measure what a faster precision costs in accuracy.
  std::string vision_precision = "fp32";
  // Variants whose vision encoder has the same weights (the run's variants share the MAE) share
  // its passes over the images; false: each encodes them itself (the same results, slower).
  bool share_image_passes = true;
  // Table I's classical row: the SVC on hand-made features of the windows (window_features.h).
  bool features = true;
  // Non-empty: every window's embedding of every model and masking (the first seed's masking),
  // one CSV per model and masking, written here (see write_embeddings_csv).
  std::filesystem::path embeddings_out;
  SvcSearchOptions svc = {};     // its seed is replaced by each run's seed
  std::function<void(const EmbeddingEvalProgress&)> on_progress = nullptr;
  std::function<void(const std::string&)> on_message = nullptr;  // one line per fit, warnings
};

// The CROSS-GAiT bundle folder for --model: the folder itself if it holds bundle.yaml, else its
// model/ subfolder. EvalError naming the path and `crossgait train` otherwise.
std::filesystem::path resolve_model_dir(const std::filesystem::path& model);

// Runs the evaluation. EvalError for a missing model or dataset, a dataset whose classes or
// channels are not the model's, or a split without windows; a variant that was not trained is
// listed in `missing`, not an error.
EmbeddingEvaluation evaluate_embeddings(const EmbeddingEvalOptions& options);

// Several trainings of a run's models (RUN/model of each), each evaluated as evaluate_embeddings
// does and merged (merge_trainings): Table I over trainings. One model: evaluate_embeddings.
EmbeddingEvaluation evaluate_embeddings_over_trainings(const EmbeddingEvalOptions& options,
                                                       const std::vector<std::filesystem::path>& models);

// The windows of a split kept by max_windows, as indices into `classes` (each window's class),
// ascending: per class in proportion to its share (at least one), evenly spaced inside the class
// so its whole span is sampled. All of them if max_windows <= 0 or there are no more.
std::vector<size_t> spread_subset(const std::vector<int>& classes, int num_classes, int64_t max_windows);

}  // namespace crossgait::eval
