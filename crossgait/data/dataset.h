// The training dataset (HDF5). The authors' layout, so their data and ours interchange:
//
//   /<terrain>/time_series  [N, C, T] float32   C = 18 channels (acc xyz, gyro xyz, joints), T = 100 samples
//   /<terrain>/image        [N, 224, 224, 3] uint8, RGB bottom-centre crops (ours: absent when no
//                           recording had a camera; zeros for the windows of one without)
//
// plus ours (absent in the authors' files, which still load):
//   /<terrain>/gait [N, 2] float32 (step height, hip splay used, m), stamp [N] float64 (s),
//   recording [N] int32 (row of /recordings)
//   /recordings/{file, terrain, split, gait, windows, terms, images}   one row per recording
//     (images: 1 if its windows carry camera crops; gait NaN for a recording with 'gait: none')
//   /normalisation/{mean, std} [C] float32, from the training split
//   /labels/{...} the gait-cost table (written by `crossgait label`)
//   root attributes: format, format_version, class_names, channel_names, source_manifest,
//   sample_rate_hz
#pragma once

#include <array>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "crossgait/data/manifest.h"
#include "crossgait/gait/gait_cost.h"

namespace crossgait::data {

constexpr int kDatasetFormatVersion = 2;  // 2: recordings without images; 1 is still read
constexpr int kDatasetImageSize = 224;  // px, the authors' layout

class DatasetError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct RecordingRow {
  std::string file;
  std::string terrain;
  Split split = Split::kTrain;
  gait::GaitParameters gait;
  int64_t windows = 0;
  gait::TrialTerms terms;  // raw gait-cost terms of this recording
  bool images = true;      // its windows carry camera crops
};

struct DatasetInfo {
  int format_version = 0;  // 0: the authors' layout (no metadata)
  std::vector<std::string> classes;
  std::vector<int64_t> counts;  // windows per class
  std::vector<std::string> channel_names;
  int channels = 18, window = 100;
  double sample_rate_hz = 25;
  std::string source_manifest;
  std::vector<RecordingRow> recordings;
  bool images = true;  // the file holds image datasets (false: no recording had a camera)
  std::vector<float> mean, std;  // empty when absent
  std::optional<gait::LabelTable> labels;
};

// Streams windows into a new dataset; the file appears (renamed from a temporary) on finish().
class DatasetWriter {
 public:
  DatasetWriter(const std::filesystem::path& file, std::vector<std::string> classes,
                std::vector<std::string> channel_names, int window, double sample_rate_hz,
                const std::string& source_manifest, bool images = true);
  ~DatasetWriter();  // without finish(): the temporary file is removed, nothing is left behind

  // One window: time_series [C * T] channel-major, image 224x224x3 RGB (contiguous), or null for
  // a recording without a camera.
  void append(int class_index, const float* time_series, const uint8_t* image,
              const gait::GaitParameters& gait, double stamp, int recording);

  void finish(const std::vector<RecordingRow>& recordings, const std::vector<float>& mean,
              const std::vector<float>& std, const gait::LabelTable& labels);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Reads either layout.
class DatasetReader {
 public:
  explicit DatasetReader(const std::filesystem::path& file);
  ~DatasetReader();
  const DatasetInfo& info() const { return info_; }
  // One window: [C * T] floats and 224*224*3 bytes (either may be null: not read). Asking for the
  // image of a dataset without images is a DatasetError.
  void read(int class_index, int64_t index, float* time_series, uint8_t* image) const;
  // The recording row of a window (-1 in the authors' layout).
  int recording_of(int class_index, int64_t index) const;
  // The stamp (s, the recording's clock) at which a window ends (NaN in the authors' layout).
  double stamp_of(int class_index, int64_t index) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  DatasetInfo info_;
};

// Replaces the /labels group of an existing dataset (our layout) with `table`, in place.
void write_labels(const std::filesystem::path& file, const gait::LabelTable& table);

}  // namespace crossgait::data
