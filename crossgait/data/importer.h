// Robot recordings (manifest) in, training dataset out: resampling, windowing, image crops,
// per-recording reports, normalisation statistics and the gait-cost labels.
#pragma once

#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "crossgait/config/config.h"
#include "crossgait/data/csv_recording.h"
#include "crossgait/data/dataset.h"
#include "crossgait/data/manifest.h"
#include "crossgait/data/synchroniser.h"

namespace crossgait::data {

struct ImportProgress {
  size_t recording = 0, recordings = 0;  // current (0-based) and total
  std::string file;
  uint64_t frames = 0, windows = 0;      // so far, this recording
  uint64_t total_windows = 0;            // so far, all recordings
};

struct RecordingReport {
  std::string file, terrain;
  Split split = Split::kTrain;
  bool camera = true;                 // false: windows every window_every s, no images
  uint64_t frames = 0;                // camera frames in the time range (no camera: window ends)
  uint64_t windows = 0;               // frames with a full proprioceptive window
  uint64_t frames_without_window = 0;  // too early (< 4 s of data) or across a gap
  uint64_t frames_outside_range = 0;
  SyncReport sync;
  std::vector<CsvFileReport> csv_files;  // CSV recordings: what each file held
  std::vector<std::string> warnings;     // implausible units and the like, for the user to check
  std::string summary() const;
};

struct ImportReport {
  std::vector<RecordingReport> recordings;
  uint64_t windows = 0;
  uint64_t bytes_read = 0;
  double seconds = 0;
  gait::LabelTable labels;  // no rows when no recording has a gait
  std::vector<std::string> warnings;  // the dataset's (the recordings' are in their reports)
};

struct ImportOptions {
  Config config;  // vision.crop, ts.{sample_rate_hz, window}, cost, train.seed (channels follow the data)
  std::function<void(const ImportProgress&)> on_progress;  // called every few frames
};

// Imports every recording of the manifest into `out` (written atomically). A recording that
// gives no window, a topic that is missing, a channel set that differs from the first
// recording's is a RecordingError naming the recording.
ImportReport import_dataset(const Manifest& manifest, const std::filesystem::path& out,
                            const ImportOptions& options);

}  // namespace crossgait::data
