// Table I's results and how they are shown and stored: the table (Markdown, the paper's
// layout), results.csv, predictions.csv and a confusion-matrix PNG per method. No LibTorch here.
#pragma once

#include <cstdint>
#include <filesystem>
#include <string>
#include <vector>

#include "crossgait/config/methods.h"
#include "crossgait/eval/metrics.h"

namespace crossgait::eval {

// One SVC fit and score: a method, a masking, a seed.
struct SeedRun {
  uint64_t seed = 0;              // the masking of both splits and the CV folds
  double c = 0, gamma = 0;        // the SVC chosen
  double cv_accuracy = 0;         // of the chosen C (NaN without CV)
  int folds = 0;                  // of the CV (0: none, C = 1)
  bool grouped_folds = false;     // the folds kept each recording whole
  int support_vectors = 0;
  ClassificationMetrics metrics;  // on the test split
  std::vector<int> predicted;     // per test window, in EmbeddingEvaluation::test order
};

struct MethodRun {
  std::string method;  // Method::key, a row of table_i_methods()
  bool masked = true;  // vision.mask_at_inference: paper (masked) or none
  int64_t dim = 0;     // embedding width
  std::vector<SeedRun> seeds;
};

// A test window: its class and index inside its class group of the dataset.
struct WindowRef {
  int cls = 0;
  int64_t index = 0;
};

struct EmbeddingEvaluation {
  std::filesystem::path model, data;
  std::vector<std::string> classes;
  double mask_ratio = 0.75;
  std::string vision_precision = "fp32";
  int64_t train_windows = 0;
  std::vector<WindowRef> test;            // the scored windows, in order
  std::vector<MethodRun> runs;            // every method found, masked then unmasked
  std::vector<std::string> missing;       // methods not trained in this run (with their path)
  // Passes of a vision encoder over a split's images: the variants that share the MAE share
  // them, so at most (masked: seeds, unmasked: 1) x 2 splits per distinct encoder.
  int64_t image_passes = 0;
};

// mean and sample standard deviation (n - 1; 0 for one value).
struct MeanStd {
  double mean = 0, std = 0;
};
MeanStd mean_std(const std::vector<double>& values);

// Table I for one masking, as Markdown in percent, mean ± std over the seeds; empty if no method
// ran with that masking.
std::string format_table(const EmbeddingEvaluation& e, bool masked);
// Both tables with a heading each, the set-up, the missing methods and the paper's numbers.
std::string format_report(const EmbeddingEvaluation& e);

// Writes into `dir` (created): table.md, results.csv, predictions.csv and confusion_<method>.png
// (the confusion summed over seeds: masked and unmasked side by side), each
// atomically. Returns the files written. EvalError naming the file when one cannot be written
// (a full disk): that file and those not yet written keep their previous contents.
std::vector<std::filesystem::path> write_embedding_report(const EmbeddingEvaluation& e,
                                                          const std::filesystem::path& dir);

// Writes text to a temporary file beside `file` and renames it into place.
void write_text_atomic(const std::filesystem::path& file, const std::string& text);

}  // namespace crossgait::eval
