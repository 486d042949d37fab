#include "crossgait/data/importer.h"

#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <optional>
#include <sstream>

#include "crossgait/data/csv_recording.h"
#include "crossgait/data/image_crop.h"

namespace crossgait::data {

std::string RecordingReport::summary() const {
  std::ostringstream out;
  out << file << " [" << terrain << ", " << split_name(split) << "]: " << windows << " windows from ";
  if (camera) {
    out << frames << " frames";
  } else {
    out << frames << " window ends (no camera)";
  }
  if (frames_without_window) out << " (" << frames_without_window << " without a full window)";
  if (frames_outside_range) out << ", " << frames_outside_range << " frames outside time_range";
  out << "; " << sync.summary();
  for (const auto& csv : csv_files) {
    if (csv.truncated_last_line || csv.repeated_times || csv.backward_times) out << "; " << csv.summary();
  }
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
  // The channel count follows the data (the first recording's IMU + proprioceptive channels).
  int channels = 0;
  const int window = c.ts.window;

  std::unique_ptr<DatasetWriter> writer;
  ImportReport report;
  std::vector<RecordingRow> rows;
  std::vector<double> sum, sum_sq;
  uint64_t train_samples = 0;
  std::vector<float> ts;
  std::vector<std::string> joint_names;

  // Image datasets only when some recording has a camera (a dataset of CSV logs holds none).
  const bool any_camera = std::any_of(manifest.recordings.begin(), manifest.recordings.end(),
                                      [](const RecordingEntry& e) { return e.has_camera(); });
  std::vector<std::string> dataset_channels;  // the first recording's, which every other must match
  std::string channels_from;
  const auto add_window_statistics = [&](const RecordingReport& rec) {
    if (rec.split != Split::kTrain) return;
    for (int ch = 0; ch < channels; ++ch) {
      for (int k = 0; k < window; ++k) {
        const double x = ts[static_cast<size_t>(ch * window + k)];
        sum[static_cast<size_t>(ch)] += x;
        sum_sq[static_cast<size_t>(ch)] += x * x;
      }
    }
    train_samples += static_cast<uint64_t>(window);
  };

  for (size_t i = 0; i < manifest.recordings.size(); ++i) {
    const auto& entry = manifest.recordings[i];
    const std::string name = entry.name();
    const std::string where = entry.where();
    RecordingReport rec;
    rec.file = name;
    rec.terrain = entry.terrain;
    rec.split = splits[i];
    rec.camera = entry.has_camera();
    report.bytes_read += std::filesystem::file_size(entry.file);
    if (entry.csv) report.bytes_read += std::filesystem::file_size(entry.csv->proprio.file);

    // Pass 1: proprioception only.
    auto track_options = sync_options;
    // Bags: every recording in the first one's joint order. CSV: the manifest's column order.
    track_options.joint_order = entry.csv ? entry.csv->proprio.columns : joint_names;
    ProprioceptionTrack track(track_options);
    std::vector<GaitSample> gait_samples;
    const RecordingVisitor proprioception{nullptr, [&](const ImuSample& s) { track.add_imu(s); },
                                          [&](const JointStateSample& s) { track.add_joints(s); },
                                          [&](const GaitSample& s) { gait_samples.push_back(s); }};
    if (entry.csv) {
      rec.csv_files = read_csv_recording(*entry.csv, proprioception);
      for (const auto& f : rec.csv_files) rec.warnings.insert(rec.warnings.end(), f.warnings.begin(), f.warnings.end());
    } else {
      open_recording(entry.file)->read(only(entry.topics, false), proprioception);
    }
    track.finish();
    rec.sync = track.report();
    if (entry.csv) rec.sync.joint_message_name = "proprioception rows (" + entry.csv->proprio.file.filename().string() + ")";
    if (track.report().imu_messages == 0 || track.report().joint_messages == 0) {
      throw RecordingError(where + ": no " + (track.report().imu_messages == 0 ? "IMU" : "joint-state") +
                           " messages on '" +
                           (track.report().imu_messages == 0 ? entry.topics.imu : entry.topics.joints) + "'");
    }
    const auto names = channel_names(track.joint_names(), entry.csv ? "" : "effort/");
    if (dataset_channels.empty()) {
      dataset_channels = names;
      channels_from = name;
    } else if (names != dataset_channels) {
      std::string a, b;
      for (const auto& n : names) a += (a.empty() ? "" : ", ") + n;
      for (const auto& n : dataset_channels) b += (b.empty() ? "" : ", ") + n;
      throw RecordingError(where + ": its channels are [" + a + "] but the first recording's (" + channels_from +
                           ") are [" + b + "]: a dataset has one channel set; import the two robots' logs "
                           "into separate datasets, or name the same columns");
    }
    if (channels == 0) {
      channels = track.channels();
      sum.assign(static_cast<size_t>(channels), 0);
      sum_sq.assign(static_cast<size_t>(channels), 0);
      ts.resize(static_cast<size_t>(channels * window));
    }
    if (joint_names.empty() && !entry.csv) joint_names = track.joint_names();
    if (!writer) {
      writer = std::make_unique<DatasetWriter>(out, classes, dataset_channels, window, c.ts.sample_rate_hz,
                                               manifest.text, any_camera);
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

    const int class_index = static_cast<int>(
        std::find(classes.begin(), classes.end(), entry.terrain) - classes.begin());
    const auto progress = [&] {
      if (options.on_progress && rec.frames % 8 == 0) {
        options.on_progress({i, manifest.recordings.size(), name, rec.frames, rec.windows, report.windows});
      }
    };
    if (entry.has_camera()) {
      // Pass 2: camera frames, each paired with the window that ends at its stamp.
      open_recording(entry.file)->read(only(entry.topics, true), {[&](CameraFrame&& frame) {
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
                                         add_window_statistics(rec);
                                         progress();
                                       },
                                                                   nullptr, nullptr});
    } else {
      // No camera: windows end every window_every seconds, from the first full one. Indexed, so
      // that the ends do not drift.
      const double first_end = from + (window - 1) / c.ts.sample_rate_hz;
      for (int64_t k = 0; first_end + static_cast<double>(k) * entry.window_every <= to; ++k) {
        const double end = first_end + static_cast<double>(k) * entry.window_every;
        ++rec.frames;
        if (!track.window_ending_at(end, ts.data())) {
          ++rec.frames_without_window;
          continue;
        }
        writer->append(class_index, ts.data(), nullptr, gait, end, static_cast<int>(i));
        ++rec.windows;
        ++report.windows;
        add_window_statistics(rec);
        progress();
      }
    }
    if (rec.windows == 0) {
      const double seconds = window / c.ts.sample_rate_hz;
      char span[64];
      std::snprintf(span, sizeof span, "%g s", seconds);
      throw RecordingError(where + ": gave no window: " + std::to_string(rec.frames) +
                           (entry.has_camera() ? " camera frames on '" + entry.topics.camera + "'" : std::string(" window ends")) +
                           " in range, " + std::to_string(rec.frames_without_window) + " without " + span +
                           " of proprioception before them (" + rec.sync.summary() + ")");
    }
    RecordingRow row{name, entry.terrain, rec.split, gait, static_cast<int64_t>(rec.windows), terms};
    row.images = entry.has_camera();
    rows.push_back(row);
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
  // Recordings with gaits need a label for every terrain; when no recording has a gait (a
  // wheeled robot's logs, all 'gait: none') there are no labels at all.
  const bool any_gait = std::any_of(manifest.recordings.begin(), manifest.recordings.end(),
                                    [](const RecordingEntry& e) { return e.has_gait; });
  for (const auto& terrain : classes) {
    if (!any_gait) break;
    if (std::none_of(rows.begin(), rows.end(), [&](const RecordingRow& r) { return r.terrain == terrain && r.terms.samples > 0; })) {
      throw RecordingError(manifest.source.string() + ": terrain '" + terrain + "' has no gait-cost trial (all its "
                           "recordings are marked gait_cost: false), so it would get no gait label: give it at "
                           "least one recording walked with a fixed gait that did not stall");
    }
  }
  if (any_gait) {
    report.labels = gait::compute_labels(trials, c.cost);
  } else {
    report.labels.weights = c.cost;
    report.warnings.push_back(manifest.source.string() +
                              ": no recording has a gait (all 'gait: none'): the dataset has no gait labels, so the "
                              "encoders, the fusion and Table I train on it, the regressor not");
  }
  std::vector<std::string> without_val;
  for (const auto& terrain : manifest.terrains()) {
    if (std::none_of(rows.begin(), rows.end(),
                     [&](const RecordingRow& r) { return r.terrain == terrain && r.split == Split::kVal; })) {
      without_val.push_back(terrain);
    }
  }
  if (!without_val.empty()) {
    std::string list;
    for (const auto& t : without_val) list += (list.empty() ? "" : ", ") + t;
    report.warnings.push_back(manifest.source.string() + ": no validation recording of " + list +
                              ": training has no validation loss there to keep its best epoch by, and Table I no "
                              "selection figure; give such recordings 'split: val' (import assigns one to each "
                              "terrain with 3 or more recordings when split is left unset)");
  }
  writer->finish(rows, mean, std, report.labels);
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_time).count();
  return report;
}

}  // namespace crossgait::data
