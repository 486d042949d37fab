#include "crossgait/data/importer.h"

#include <opencv2/imgproc.hpp>

#include <chrono>
#include <cmath>
#include <sstream>

#include "crossgait/data/image_crop.h"

namespace crossgait::data {

std::string RecordingReport::summary() const {
  std::ostringstream out;
  out << file << " [" << terrain << ", " << split_name(split) << "]: " << windows << " windows from "
      << frames << " frames";
  if (frames_without_window) out << " (" << frames_without_window << " without a full window)";
  if (frames_outside_range) out << ", " << frames_outside_range << " frames outside time_range";
  out << "; " << sync.summary();
  return out.str();
}

namespace {

// The dataset's 224 px RGB crop of a camera frame.
cv::Mat dataset_crop(const cv::Mat& rgb, int crop, const std::string& source) {
  cv::Mat square = bottom_centre_crop(rgb, crop, source);
  cv::Mat out;
  if (crop != kDatasetImageSize) {
    cv::resize(square, out, cv::Size(kDatasetImageSize, kDatasetImageSize), 0, 0, cv::INTER_AREA);
  } else {
    out = square.clone();  // contiguous
  }
  return out;
}

TopicNames only(const TopicNames& t, bool camera) {
  TopicNames out;
  out.camera = camera ? t.camera : "";
  out.imu = camera ? "" : t.imu;
  out.joints = camera ? "" : t.joints;
  return out;
}

}  // namespace

ImportReport import_dataset(const Manifest& manifest, const std::filesystem::path& out,
                            const ImportOptions& options) {
  const auto start_time = std::chrono::steady_clock::now();
  const auto& c = options.config;
  if (c.vision.crop < kDatasetImageSize) {
    throw RecordingError("vision.crop = " + std::to_string(c.vision.crop) +
                         " px: datasets hold 224 px crops, so the camera crop must be at least 224");
  }
  const auto classes = manifest.terrains();
  const auto splits = assign_splits(manifest, static_cast<unsigned>(c.train.seed));
  SyncOptions sync_options{c.ts.sample_rate_hz, c.ts.window, 0.25, {}};
  const int channels = c.ts.input_channels, window = c.ts.window;

  std::unique_ptr<DatasetWriter> writer;
  ImportReport report;
  std::vector<RecordingRow> rows;
  std::vector<double> sum(static_cast<size_t>(channels), 0), sum_sq(static_cast<size_t>(channels), 0);
  uint64_t train_samples = 0;
  std::vector<float> ts(static_cast<size_t>(channels * window));
  std::vector<std::string> joint_names;

  for (size_t i = 0; i < manifest.recordings.size(); ++i) {
    const auto& entry = manifest.recordings[i];
    const std::string name = entry.file.string();
    const std::string where = manifest.source.string() + ": recording " + std::to_string(i) + " (" + name + ")";
    RecordingReport rec;
    rec.file = name;
    rec.terrain = entry.terrain;
    rec.split = splits[i];
    report.bytes_read += std::filesystem::file_size(entry.file);

    // Pass 1: proprioception only.
    auto reader = open_recording(entry.file);
    auto track_options = sync_options;
    track_options.joint_order = joint_names;  // every recording in the first one's joint order
    ProprioceptionTrack track(track_options);
    reader->read(only(entry.topics, false),
                 {nullptr, [&](const ImuSample& s) { track.add_imu(s); },
                  [&](const JointStateSample& s) { track.add_joints(s); }});
    track.finish();
    rec.sync = track.report();
    if (track.report().imu_messages == 0 || track.report().joint_messages == 0) {
      throw RecordingError(where + ": no " + (track.report().imu_messages == 0 ? "IMU" : "joint-state") +
                           " messages on '" +
                           (track.report().imu_messages == 0 ? entry.topics.imu : entry.topics.joints) + "'");
    }
    if (track.channels() != channels) {
      throw RecordingError(where + ": " + std::to_string(track.channels() - 6) +
                           " joints with effort give " + std::to_string(track.channels()) +
                           " channels, but the config expects ts.input_channels = " +
                           std::to_string(channels) + " (6 IMU + joints): set ts.input_channels");
    }
    if (joint_names.empty()) joint_names = track.joint_names();
    if (!writer) {
      writer = std::make_unique<DatasetWriter>(out, classes, channel_names(joint_names), window,
                                               c.ts.sample_rate_hz, manifest.text);
    }
    double from = track.start(), to = track.end();
    if (entry.time_range) {
      from = track.start() + entry.time_range->first;
      to = std::min(to, track.start() + entry.time_range->second);
    }
    auto series = track.resample(from, to);
    if (series.empty() || series[0].size() < 2) {
      throw RecordingError(where + ": no proprioception inside the time range (" + rec.sync.summary() + ")");
    }
    auto terms = gait::trial_terms(entry.terrain, entry.gait, series);

    // Pass 2: camera frames, each paired with the window that ends at its stamp.
    const int class_index = static_cast<int>(
        std::find(classes.begin(), classes.end(), entry.terrain) - classes.begin());
    auto camera_reader = open_recording(entry.file);
    camera_reader->read(only(entry.topics, true), {[&](CameraFrame&& frame) {
                          if (frame.stamp < from || frame.stamp > to) {
                            ++rec.frames_outside_range;
                            return;
                          }
                          ++rec.frames;
                          if (!track.window_ending_at(frame.stamp, ts.data())) {
                            ++rec.frames_without_window;
                            return;
                          }
                          auto crop = dataset_crop(frame.rgb, c.vision.crop, name);
                          writer->append(class_index, ts.data(), crop.data, entry.gait, frame.stamp,
                                         static_cast<int>(i));
                          ++rec.windows;
                          ++report.windows;
                          if (rec.split == Split::kTrain) {
                            for (int ch = 0; ch < channels; ++ch) {
                              for (int k = 0; k < window; ++k) {
                                const double x = ts[static_cast<size_t>(ch * window + k)];
                                sum[static_cast<size_t>(ch)] += x;
                                sum_sq[static_cast<size_t>(ch)] += x * x;
                              }
                            }
                            train_samples += static_cast<uint64_t>(window);
                          }
                          if (options.on_progress && rec.frames % 8 == 0) {
                            options.on_progress({i, manifest.recordings.size(), name, rec.frames,
                                                 rec.windows, report.windows});
                          }
                        },
                                                   nullptr, nullptr});
    if (rec.windows == 0) {
      throw RecordingError(where + ": gave no window: " + std::to_string(rec.frames) +
                           " camera frames on '" + entry.topics.camera + "' in range, " +
                           std::to_string(rec.frames_without_window) +
                           " without 4 s of proprioception before them (" + rec.sync.summary() + ")");
    }
    rows.push_back({name, entry.terrain, rec.split, entry.gait, static_cast<int64_t>(rec.windows), terms});
    report.recordings.push_back(rec);
    if (options.on_progress) {
      options.on_progress({i + 1, manifest.recordings.size(), name, rec.frames, rec.windows, report.windows});
    }
  }

  // Per-channel statistics over the training split (all of it if it holds no window).
  std::vector<float> mean(static_cast<size_t>(channels)), std(static_cast<size_t>(channels));
  if (train_samples == 0) {
    throw RecordingError(manifest.source.string() + ": the training split holds no window");
  }
  for (size_t ch = 0; ch < static_cast<size_t>(channels); ++ch) {
    const double m = sum[ch] / static_cast<double>(train_samples);
    const double var = std::max(0.0, sum_sq[ch] / static_cast<double>(train_samples) - m * m);
    mean[ch] = static_cast<float>(m);
    std[ch] = static_cast<float>(std::max(std::sqrt(var), 1e-6));
  }
  std::vector<gait::TrialTerms> trials;
  for (const auto& r : rows) trials.push_back(r.terms);
  report.labels = gait::compute_labels(trials, c.cost);
  writer->finish(rows, mean, std, report.labels);
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_time).count();
  return report;
}

}  // namespace crossgait::data
