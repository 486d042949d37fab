// The recording manifest: which files hold which terrain walked with which gait.
//
//   defaults:                       # optional, applies to every recording
//     topics: {camera: /camera/image_raw, imu: /imu, joints: /joint_states}
//   recordings:
//     - file: bags/grass_030_009.bag   # relative to the manifest's folder
//       terrain: grass
//       gait: {step_height: 0.03, hip_splay: 0.09}   # metres
//       time_range: [5.0, 65.0]        # optional, s from the recording's first message
//       split: test                    # optional: train | val | test (else assigned)
//       gait_cost: false               # optional (default true): data of its terrain, but not a
//                                      # trial of the gait-cost table (e.g. a walk that stalled)
//       topics: {camera: /front/image} # optional override of the defaults
//     - file: bags/sand_run.bag
//       terrain: sand
//       topics: {gait: /gait_parameters}  # no 'gait': read it from this topic instead
//
// A gait topic (geometry_msgs/Vector3Stamped, x = step height, y = hip splay, m) may also be set
// under defaults.topics; a recording with fixed 'gait' values ignores it. The gait must be
// constant within a recording (one recording = one trial of the gait-cost table).
// 'gait: none' marks a recording walked (or driven) without gait parameters: data of its
// terrain, never a trial of the gait-cost table.
//
// Recordings without a camera ('topics: {camera: none}', or CSV recordings) give windows every
// 'window_every' seconds (default 0.2; also under defaults) instead of one per camera frame.
//
// CSV recordings (csv_recording.h) name per-sensor files instead of 'file'; the column mapping
// may sit under defaults and each recording give only its files:
//
//   defaults:
//     imu: {time: time, acc: [ax, ay, az], gyro: [wx, wy, wz]}
//     proprio: {time: time, channels: [curL, curR, velL, velR]}
//   recordings:
//     - imu: {file: imu_03.csv}
//       proprio: {file: pro_03.csv}
//       terrain: gravel
//       gait: none
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "crossgait/data/csv_recording.h"
#include "crossgait/data/recording.h"
#include "crossgait/gait/gait_parameters.h"

namespace crossgait::data {

enum class Split { kTrain = 0, kVal = 1, kTest = 2 };
const char* split_name(Split split);

constexpr double kDefaultWindowEvery = 0.2;  // s between windows of a recording without a camera

struct RecordingEntry {
  std::filesystem::path file;  // absolute (resolved against the manifest's folder); CSV: the IMU file
  std::optional<CsvRecording> csv;  // set: a CSV recording (then `file` is csv->imu.file)
  std::string terrain;
  gait::GaitParameters gait;   // m; read from topics.gait at import when that is set
  bool has_gait = true;        // false: 'gait: none' (then gait_cost is false)
  bool gait_from_topic() const { return !topics.gait.empty(); }
  // Camera frames to pair windows with; else windows every window_every seconds.
  bool has_camera() const { return !csv && !topics.camera.empty(); }
  double window_every = kDefaultWindowEvery;  // s, recordings without a camera
  // The recording's name in reports: the file, or a CSV recording's files.
  std::string name() const;
  std::optional<std::pair<double, double>> time_range;  // s from the first message
  std::optional<Split> split;
  // false: the windows are data of the terrain, but the recording is no trial of the gait-cost
  // table, so its gait can never become a label (a walk that stalled has infinite cost).
  bool gait_cost = true;
  TopicNames topics;
  // Where it is listed, for messages: the manifest file and the index in its list.
  std::filesystem::path listed_in;
  size_t listed_at = 0;
  std::string where() const;  // "<manifest>: recording <index> (<name>)"
};

struct Manifest {
  std::filesystem::path source;  // the manifest file (merged: the files joined by " + ")
  std::string text;              // its YAML, stored in the dataset for provenance
  std::vector<RecordingEntry> recordings;
  // Terrain names in order of first appearance: the class indices.
  std::vector<std::string> terrains() const;
};

// Loads and checks a manifest: unknown keys, missing fields and files that do not exist are a
// RecordingError naming the manifest, the recording (index and file) and the field.
Manifest load_manifest(const std::filesystem::path& file);

// Several manifests as one (e.g. the shards of one `sim collect`): their recordings in the
// order given, each with its own manifest's defaults; the texts joined, each under a comment
// naming its file. RecordingError if a recording (file and time range) is listed in two of them.
Manifest merge_manifests(const std::vector<Manifest>& manifests);

// Assigns train/val/test to recordings without an explicit split, per terrain, so that each
// terrain with >= 3 recordings has at least one validation and one test recording
// (fractions 0.7 / 0.15 / 0.15, deterministic for a seed). Splits are by recording, never by
// window: windows of one recording overlap and would leak.
std::vector<Split> assign_splits(const Manifest& manifest, unsigned seed = 0);

}  // namespace crossgait::data
