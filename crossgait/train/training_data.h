// The dataset as training sees it: windows of one split, turned into normalised tensors, read
// from the HDF5 file as batches are needed (never loaded whole) on a worker thread that runs
// ahead of the training step.
#pragma once

#include <torch/torch.h>

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <exception>
#include <filesystem>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "crossgait/config/config.h"
#include "crossgait/data/dataset.h"

namespace crossgait::train {

// Bad training input or run state (missing labels, a checkpoint from another run): the message
// names the file and what to do.
class TrainingError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// One window of the dataset: its class (terrain) and its index inside that class's group.
struct SampleRef {
  int cls = 0;
  int64_t index = 0;
  bool flip = false;  // mirror the image left-right (MAE augmentation), drawn by the caller
};

struct Batch {
  torch::Tensor images;  // [B, 3, S, S] float, ImageNet-normalised (undefined if not asked)
  torch::Tensor series;  // [B, C, T] float, per-channel normalised (undefined if not asked)
  torch::Tensor labels;  // [B] int64 class index
  Batch to(const torch::Device& device) const;
};

// What a batch should carry.
struct BatchContent {
  bool images = false;
  bool series = false;
};

class TrainingData {
 public:
  // Opens the dataset; TrainingError if it does not fit the config (channels, window length).
  TrainingData(const std::filesystem::path& file, const Config& config);

  const std::filesystem::path& file() const { return file_; }
  const data::DatasetInfo& info() const { return reader_.info(); }
  int num_classes() const { return static_cast<int>(info().classes.size()); }
  // The windows of a split, in file order. The authors' layout has no recordings: its windows
  // are split per class into contiguous 70 / 15 / 15 % blocks (adjacent windows overlap, so
  // contiguous blocks leak far less than a random split would).
  const std::vector<SampleRef>& split(data::Split split) const;
  // The dataset's row of the recording a window came from (-1 in the authors' layout).
  int recording_of(const SampleRef& ref) const { return reader_.recording_of(ref.cls, ref.index); }
  // When a window ends (s, its recording's clock; NaN in the authors' layout).
  double stamp_of(const SampleRef& ref) const { return reader_.stamp_of(ref.cls, ref.index); }
  // Per-channel normalisation (the dataset's, or computed on the training split if absent).
  const std::vector<float>& mean() const { return mean_; }
  const std::vector<float>& std() const { return std_; }
  // Each class's gait label [num_classes, 2] (step height, hip splay in m), from the dataset's
  // label table; TrainingError naming the dataset and `crossgait label` if it has none.
  torch::Tensor gait_targets() const;
  std::map<std::string, gait::GaitParameters> gait_labels() const;
  // True when the dataset's recordings were all made without gait parameters ('gait: none': a
  // wheeled robot's logs): it can have no gait labels, and the regressor stage has nothing to learn.
  bool recordings_without_gait() const;
  // The recordings whose windows carry no camera crop (empty for the authors' layout).
  std::vector<std::string> recordings_without_images() const;

  // Reads and converts windows (not thread-safe: one reader at a time, the prefetcher's).
  Batch load(const std::vector<SampleRef>& refs, BatchContent content) const;

 private:
  std::filesystem::path file_;
  Config config_;
  data::DatasetReader reader_;
  std::vector<SampleRef> splits_[3];
  std::vector<float> mean_, std_;
};

// Loads a list of batches in order on a worker thread, `depth` batches ahead of next().
// Errors on the worker reach the caller from next(). Destruction stops the worker.
class BatchPrefetcher {
 public:
  BatchPrefetcher(const TrainingData& data, std::vector<std::vector<SampleRef>> batches,
                  BatchContent content, int depth = 2);
  ~BatchPrefetcher();
  BatchPrefetcher(const BatchPrefetcher&) = delete;
  BatchPrefetcher& operator=(const BatchPrefetcher&) = delete;
  // The next batch, or nothing after the last.
  std::optional<Batch> next();

 private:
  void run();
  const TrainingData& data_;
  std::vector<std::vector<SampleRef>> batches_;
  BatchContent content_;
  size_t depth_;
  std::mutex mutex_;
  std::condition_variable changed_;
  std::deque<Batch> ready_;
  size_t produced_ = 0, consumed_ = 0;
  bool stop_ = false;
  std::exception_ptr error_;
  std::thread worker_;
};

// The device training runs on, from config.train.device: the one place tensors are placed.
// TrainingError if CUDA is asked for and this LibTorch has none.
torch::Device training_device(const Config& config);

}  // namespace crossgait::train
