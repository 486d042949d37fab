// Table I's results and how they are shown and stored: the table (Markdown, the paper's
// layout), results.csv, predictions.csv and a confusion-matrix PNG per method. No LibTorch here.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "crossgait/config/methods.h"
#include "crossgait/eval/metrics.h"
#include "crossgait/eval/svc.h"

namespace crossgait::eval {

// One SVC fit and score: a method, a masking, a seed.
struct SeedRun {
  int training = 0;               // which training (EmbeddingEvaluation::training_seeds)
  uint64_t seed = 0;              // the masking of every split and the CV folds
  double c = 0, gamma = 0;        // the SVC chosen
  double cv_accuracy = 0;         // of the chosen C (NaN without CV)
  int folds = 0;                  // of the CV (0: none, C = 1)
  bool grouped_folds = false;     // the folds kept each recording whole
  int support_vectors = 0;
  ClassificationMetrics metrics;  // on the test split
  // On the validation split (recordings no stage trained on, scored like the test split): the
  // figure to select models by. NaN without validation recordings.
  double val_accuracy = 0;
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
  bool images = true;  // some model reads images (else masking does not apply)
  std::string vision_precision = "fp32";
  int64_t train_windows = 0, val_windows = 0;
  std::vector<WindowRef> test;            // the scored windows, in order
  // The train.seed of each training evaluated (one model, or several trained alike with other
  // seeds, merged by merge_trainings); SeedRun::training indexes it.
  std::vector<int> training_seeds;
  std::vector<MethodRun> runs;            // every method found, masked then unmasked
  std::vector<std::string> missing;       // methods not trained in this run (with their path)
  // Passes of a vision encoder over a split's images: the variants that share the MAE share
  // them, so at most (masked: seeds, unmasked: 1) x 3 splits per distinct encoder.
  int64_t image_passes = 0;
};

// mean and sample standard deviation (n - 1; 0 for one value).
struct MeanStd {
  double mean = 0, std = 0;
};
MeanStd mean_std(const std::vector<double>& values);

// A figure of a method over its runs: with several trainings, the mean ± std over the trainings
// of each training's mean over its seeds (the spread that training adds); with one training,
// mean ± std over the seeds. Non-finite values are left out; nullopt if none is left.
std::optional<MeanStd> over_trainings(const MethodRun& run, const std::function<double(const SeedRun&)>& value);

// Evaluations of several trainings of one run's models (the same dataset and windows, each
// model trained with another train.seed) as one: each method's seeds of every training. A
// method without training (the hand-made features) is taken from the first only. EvalError if
// the evaluations do not share their dataset, test windows and maskings.
EmbeddingEvaluation merge_trainings(std::vector<EmbeddingEvaluation> evaluations);

// Where format_report calls a gap out (percentage points, masked): CV on a method's own
// training recordings above its validation accuracy; validation against test; the std over
// trainings of the test accuracy.
inline constexpr double kMemorisationGapPoints = 10, kSelectionGapPoints = 5, kTrainingSpreadPoints = 2;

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
