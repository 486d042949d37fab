#include "crossgait/train/training_data.h"

#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>

#include "crossgait/data/image_preprocess.h"

namespace crossgait::train {

Batch Batch::to(const torch::Device& device) const {
  Batch b;
  if (images.defined()) b.images = images.to(device);
  if (series.defined()) b.series = series.to(device);
  if (labels.defined()) b.labels = labels.to(device);
  return b;
}

torch::Device training_device(const Config& config) {
  if (config.train.device == "cuda") {
    if (!torch::cuda::is_available()) {
      throw TrainingError(
          "train.device is cuda, but this LibTorch has no CUDA device (Debian's libtorch is "
          "CPU-only): build crossgait against a CUDA LibTorch (docs/training.md, 'On a GPU'), or set "
          "train.device: cpu");
    }
    return torch::Device(torch::kCUDA);
  }
  return torch::Device(torch::kCPU);
}

TrainingData::TrainingData(const std::filesystem::path& file, const Config& config)
    : file_(file), config_(config), reader_(file) {
  const auto& info = reader_.info();
  if (info.channels != config.ts.input_channels || info.window != config.ts.window) {
    throw TrainingError(file.string() + ": windows are " + std::to_string(info.channels) + " x " +
                        std::to_string(info.window) + ", the config expects ts.input_channels x " +
                        "ts.window = " + std::to_string(config.ts.input_channels) + " x " +
                        std::to_string(config.ts.window) + ": set them to match the dataset");
  }
  for (int c = 0; c < static_cast<int>(info.classes.size()); ++c) {
    const int64_t n = info.counts[static_cast<size_t>(c)];
    for (int64_t i = 0; i < n; ++i) {
      data::Split s;
      const int row = reader_.recording_of(c, i);
      if (row >= 0 && row < static_cast<int>(info.recordings.size())) {
        s = info.recordings[static_cast<size_t>(row)].split;
      } else {  // the authors' layout: contiguous blocks per class
        const double at = static_cast<double>(i) / static_cast<double>(n);
        s = at < 0.7 ? data::Split::kTrain : at < 0.85 ? data::Split::kVal : data::Split::kTest;
      }
      splits_[static_cast<int>(s)].push_back({c, i, false});
    }
  }
  if (splits_[0].empty()) throw TrainingError(file.string() + ": the training split holds no window");
  mean_ = info.mean;
  std_ = info.std;
  if (mean_.empty()) {  // the authors' files carry no statistics: compute them on the train split
    const size_t channels = static_cast<size_t>(info.channels), window = static_cast<size_t>(info.window);
    std::vector<double> sum(channels, 0), sum_sq(channels, 0);
    std::vector<float> ts(channels * window);
    for (const auto& ref : splits_[0]) {
      reader_.read(ref.cls, ref.index, ts.data(), nullptr);
      for (size_t ch = 0; ch < channels; ++ch) {
        for (size_t k = 0; k < window; ++k) {
          const double x = ts[ch * window + k];
          sum[ch] += x;
          sum_sq[ch] += x * x;
        }
      }
    }
    const double n = static_cast<double>(splits_[0].size() * window);
    for (size_t ch = 0; ch < channels; ++ch) {
      const double m = sum[ch] / n;
      mean_.push_back(static_cast<float>(m));
      std_.push_back(static_cast<float>(std::max(std::sqrt(std::max(0.0, sum_sq[ch] / n - m * m)), 1e-6)));
    }
  }
}

const std::vector<SampleRef>& TrainingData::split(data::Split split) const {
  return splits_[static_cast<int>(split)];
}

std::map<std::string, gait::GaitParameters> TrainingData::gait_labels() const {
  const auto& info = reader_.info();
  if (!info.labels || info.labels->best.empty()) {
    throw TrainingError(file_.string() + ": the dataset has no gait labels: run `crossgait label " +
                        file_.string() + "` first");
  }
  for (const auto& c : info.classes) {
    if (!info.labels->best.count(c)) {
      throw TrainingError(file_.string() + ": the label table has no gait for terrain '" + c +
                          "': re-run `crossgait label " + file_.string() + "`");
    }
  }
  return info.labels->best;
}

bool TrainingData::recordings_without_gait() const {
  const auto& rows = reader_.info().recordings;
  return !rows.empty() && std::none_of(rows.begin(), rows.end(), [](const data::RecordingRow& r) {
    return std::isfinite(r.gait.step_height);
  });
}

std::vector<std::string> TrainingData::recordings_without_images() const {
  std::vector<std::string> out;
  for (const auto& r : reader_.info().recordings) {
    if (!r.images || !reader_.info().images) out.push_back(r.file);
  }
  return out;
}

torch::Tensor TrainingData::gait_targets() const {
  const auto labels = gait_labels();
  const auto& classes = reader_.info().classes;
  auto out = torch::empty({static_cast<int64_t>(classes.size()), 2});
  for (size_t c = 0; c < classes.size(); ++c) {
    const auto& g = labels.at(classes[c]);
    out[static_cast<int64_t>(c)][0] = g.step_height;
    out[static_cast<int64_t>(c)][1] = g.hip_splay;
  }
  return out;
}

Batch TrainingData::load(const std::vector<SampleRef>& refs, BatchContent content) const {
  const auto& info = reader_.info();
  const int64_t n = static_cast<int64_t>(refs.size());
  const int64_t channels = info.channels, window = info.window;
  const int size = config_.vision.image_size;
  Batch b;
  b.labels = torch::empty({n}, torch::kInt64);
  if (content.series) b.series = torch::empty({n, channels, window});
  if (content.images) b.images = torch::empty({n, 3, size, size});
  std::vector<float> ts(static_cast<size_t>(channels * window));
  cv::Mat rgb(data::kDatasetImageSize, data::kDatasetImageSize, CV_8UC3);
  auto labels = b.labels.accessor<int64_t, 1>();
  for (int64_t i = 0; i < n; ++i) {
    const auto& ref = refs[static_cast<size_t>(i)];
    // Only what the batch holds: a time-series batch never reads (or needs) an image.
    reader_.read(ref.cls, ref.index, content.series ? ts.data() : nullptr, content.images ? rgb.data : nullptr);
    labels[i] = ref.cls;
    if (content.series) {
      float* out = b.series[i].data_ptr<float>();
      for (int64_t ch = 0; ch < channels; ++ch) {
        const float m = mean_[static_cast<size_t>(ch)], inv = 1.0f / std_[static_cast<size_t>(ch)];
        for (int64_t k = 0; k < window; ++k) {
          const size_t at = static_cast<size_t>(ch * window + k);
          out[at] = (ts[at] - m) * inv;
        }
      }
    }
    if (content.images) {
      cv::Mat source = rgb;
      cv::Mat flipped;
      if (ref.flip) {
        cv::flip(rgb, flipped, 1);
        source = flipped;
      }
      b.images[i].copy_(data::to_encoder_input(source, size));
    }
  }
  return b;
}

BatchPrefetcher::BatchPrefetcher(const TrainingData& data,
                                 std::vector<std::vector<SampleRef>> batches, BatchContent content,
                                 int depth)
    : data_(data), batches_(std::move(batches)), content_(content),
      depth_(static_cast<size_t>(std::max(1, depth))) {
  worker_ = std::thread([this] { run(); });
}

BatchPrefetcher::~BatchPrefetcher() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  changed_.notify_all();
  worker_.join();
}

void BatchPrefetcher::run() {
  try {
    for (size_t i = 0; i < batches_.size(); ++i) {
      {
        std::unique_lock<std::mutex> lock(mutex_);
        changed_.wait(lock, [&] { return stop_ || ready_.size() < depth_; });
        if (stop_) return;
      }
      Batch b = data_.load(batches_[i], content_);
      {
        std::lock_guard<std::mutex> lock(mutex_);
        ready_.push_back(std::move(b));
        ++produced_;
      }
      changed_.notify_all();
    }
  } catch (...) {
    std::lock_guard<std::mutex> lock(mutex_);
    error_ = std::current_exception();
  }
  changed_.notify_all();
}

std::optional<Batch> BatchPrefetcher::next() {
  std::unique_lock<std::mutex> lock(mutex_);
  if (consumed_ == batches_.size()) return std::nullopt;
  changed_.wait(lock, [&] { return !ready_.empty() || error_; });
  if (ready_.empty() && error_) std::rethrow_exception(error_);
  Batch b = std::move(ready_.front());
  ready_.pop_front();
  ++consumed_;
  lock.unlock();
  changed_.notify_all();
  return b;
}

}  // namespace crossgait::train
