#include "crossgait/data/importer.h"

#include <opencv2/imgproc.hpp>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <optional>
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
  out.gait = camera ? "" : t.gait;
  return out;
}

// The gait a recording was walked with, from its gait topic: constant within [from, to] (one
// recording is one trial of the cost table), else a RecordingError saying how it varies.
gait::GaitParameters gait_from_samples(const std::vector<GaitSample>& samples, double from,
                                       double to, const std::string& topic,
                                       const std::string& where) {
  constexpr double kTolerance = 1e-4;  // m: a controller republishing its setpoint, not a change
  std::optional<GaitSample> lo, hi;
  size_t used = 0;
  for (const auto& s : samples) {
    if (s.stamp < from || s.stamp > to) continue;
    if (!std::isfinite(s.step_height) || !std::isfinite(s.hip_splay)) {
      throw RecordingError(where + ": gait topic '" + topic + "' has a non-finite value at " +
                           std::to_string(s.stamp) + " s");
    }
    if (!lo) lo = hi = s;
    lo->step_height = std::min(lo->step_height, s.step_height);
    lo->hip_splay = std::min(lo->hip_splay, s.hip_splay);
    hi->step_height = std::max(hi->step_height, s.step_height);
    hi->hip_splay = std::max(hi->hip_splay, s.hip_splay);
    ++used;
  }
  if (used == 0) {
    throw RecordingError(where + ": no message on gait topic '" + topic + "' inside the time range (" +
                         std::to_string(samples.size()) +
                         " in the file); give the gait as 'gait: {step_height, hip_splay}' instead");
  }
  if (hi->step_height - lo->step_height > kTolerance || hi->hip_splay - lo->hip_splay > kTolerance) {
    char text[256];
    std::snprintf(text, sizeof text,
                  ": the gait on '%s' changes within the recording (step height %.4f..%.4f m, hip "
                  "splay %.4f..%.4f m); a recording is one gait trial: split it with 'time_range' "
                  "into constant-gait entries",
                  topic.c_str(), lo->step_height, hi->step_height, lo->hip_splay, hi->hip_splay);
    throw RecordingError(where + text);
  }
  const gait::GaitParameters gait{(lo->step_height + hi->step_height) / 2,
                                  (lo->hip_splay + hi->hip_splay) / 2};
  if (gait.step_height < 0 || gait.step_height > 1 || gait.hip_splay < 0 || gait.hip_splay > 1) {
    throw RecordingError(where + ": gait topic '" + topic +
                         "' carries values outside [0, 1] m: x must be the step height and y the "
                         "hip splay, in metres");
  }
  return gait;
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
    std::vector<GaitSample> gait_samples;
    reader->read(only(entry.topics, false),
                 {nullptr, [&](const ImuSample& s) { track.add_imu(s); },
                  [&](const JointStateSample& s) { track.add_joints(s); },
                  [&](const GaitSample& s) { gait_samples.push_back(s); }});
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
    const gait::GaitParameters gait =
        entry.gait_from_topic() ? gait_from_samples(gait_samples, from, to, entry.topics.gait, where)
                                : entry.gait;
    auto terms = gait::trial_terms(entry.terrain, gait, series);
    if (!entry.gait_cost) terms.samples = 0;  // data, but no trial of the gait-cost table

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
                          writer->append(class_index, ts.data(), crop.data, gait, frame.stamp,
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
    rows.push_back({name, entry.terrain, rec.split, gait, static_cast<int64_t>(rec.windows), terms});
    report.recordings.push_back(rec);
    if (options.on_progress) {
      options.on_progress({i + 1, manifest.recordings.size(), name, rec.frames, rec.windows, report.windows});
    }
  }

  // Per-channel statistics over the training split only: statistics from validation or test
  // windows would leak them into training, so a manifest without training windows is an error.
  std::vector<float> mean(static_cast<size_t>(channels)), std(static_cast<size_t>(channels));
  if (train_samples == 0) {
    throw RecordingError(manifest.source.string() + ": the training split holds no window: give at least one recording of each terrain "
                         "split: train (or leave split unset so that import assigns one)");
  }
  for (size_t ch = 0; ch < static_cast<size_t>(channels); ++ch) {
    const double m = sum[ch] / static_cast<double>(train_samples);
    const double var = std::max(0.0, sum_sq[ch] / static_cast<double>(train_samples) - m * m);
    mean[ch] = static_cast<float>(m);
    std[ch] = static_cast<float>(std::max(std::sqrt(var), 1e-6));
  }
  std::vector<gait::TrialTerms> trials;
  for (const auto& r : rows) trials.push_back(r.terms);
  for (const auto& terrain : classes) {
    if (std::none_of(rows.begin(), rows.end(), [&](const RecordingRow& r) { return r.terrain == terrain && r.terms.samples > 0; })) {
      throw RecordingError(manifest.source.string() + ": terrain '" + terrain + "' has no gait-cost trial (all its "
                           "recordings are marked gait_cost: false), so it would get no gait label: give it at "
                           "least one recording walked with a fixed gait that did not stall");
    }
  }
  report.labels = gait::compute_labels(trials, c.cost);
  writer->finish(rows, mean, std, report.labels);
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_time).count();
  return report;
}

}  // namespace crossgait::data
