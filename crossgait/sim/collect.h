// Data collection in the simulator: every (terrain, gait, speed) walked for a while, written as
// ROS 1 bags plus a manifest that `crossgait import` reads like any robot's; and the same trials
// without the camera for the gait-cost grid (which gait is best on which terrain).
#pragma once

#include <filesystem>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "crossgait/config/config.h"
#include "crossgait/data/recording.h"
#include "crossgait/data/recording_writer.h"
#include "crossgait/gait/gait_cost.h"
#include "crossgait/sim/gait_source.h"
#include "crossgait/sim/sim_config.h"
#include "crossgait/sim/terrain.h"

namespace crossgait::sim {

struct TrialSpec {
  std::string terrain;  // a boundary walk: "A/B", the two terrains of its course
  gait::GaitParameters gait;
  double speed = 0.5;   // m/s
  unsigned seed = 0;
  Course course;        // no patches: a straight course of `terrain` alone
  double stop_when_stuck = 0;  // s without 0.3 m of progress that end the walk early; 0: never
};

struct TrialOutcome {
  TrialSpec spec;
  bool fell = false;      // fell before the end
  bool stalled = false;   // mean speed below stall_fraction of the command
  double mean_speed = 0;  // m/s after the settling time
  gait::TrialTerms terms;  // eq. (6) terms after the settling time
  double sim_seconds = 0, wall_seconds = 0;
  // At the gait rate, on a spec's own course only: where the robot stood (the terrains under its
  // rear feet, torso and camera view), so a walk across boundaries can be cut into stretches of
  // one terrain each.
  std::vector<GaitQuery> path;
  bool usable() const { return !fell && !stalled; }
};

// Walks one trial: settle_seconds + seconds_per_trial on the spec's course. The sensor stream
// goes to `sink` (camera frames only if `camera`).
TrialOutcome run_trial(const TrialSpec& spec, const SimConfig& config, bool camera,
                       const data::RecordingVisitor& sink = {});

struct GridProgress {
  size_t done = 0, total = 0;
  const TrialOutcome* last = nullptr;
};

struct GridResult {
  std::vector<TrialOutcome> trials;
  // Eq. (6) over the usable trials (a gait that falls or stalls has infinite cost: it is left
  // out, as it cannot be a label).
  gait::LabelTable table;
};

// The gait grid (config step_heights x hip_splays) on each terrain at each speed, no camera.
// Every gait of a terrain walks the same world for a seed, so the costs differ by the gaits
// alone (collect, by contrast, gives each recording a world of its own).
GridResult evaluate_gait_grid(const std::vector<std::string>& terrains, const SimConfig& config,
                              const CostConfig& weights, unsigned seed,
                              const std::function<void(const GridProgress&)>& progress = {});

// The training terrain a window belongs to while the robot straddles a boundary: of the
// terrains under its rear feet, its torso and the camera's view, the one whose label is the most
// demanding (the highest step, then the widest splay). The legs must clear what they stand in
// until the rear feet have left it, and be ready for what the camera sees. Names missing from
// `labels` are ignored; "" if none is known.
std::string demanding_terrain(const GaitQuery& where, const std::map<std::string, gait::GaitParameters>& labels);

struct TerrainRange {
  std::string terrain;
  double begin = 0, end = 0;  // s from the recording's start
};

// Cuts a walk's path into runs of one demanding_terrain, from `from` to the end of the path.
// Runs shorter than `min_seconds` are dropped (too few windows to be a recording of their own),
// and so are the parts before `from`.
std::vector<TerrainRange> terrain_ranges(const std::vector<GaitQuery>& path,
                                         const std::map<std::string, gait::GaitParameters>& labels, double from,
                                         double min_seconds);

struct CollectOptions {
  std::filesystem::path out;         // folder: bags/, manifest.yaml, labels/
  std::vector<std::string> terrains;  // empty: the five training terrains
  SimConfig config;
  CostConfig weights;
  unsigned seed = 0;
  bool compressed_images = false;    // PNG CompressedImage instead of raw Image
  data::RecordingFormat format = data::RecordingFormat::kRos1Bag;  // ROS 1 bags or ROS 2 MCAP
  // Boundary walks: for each pair of terrains, a course of alternating strips walked once with
  // each terrain's label gait, so that the model sees the camera on one terrain while the legs
  // are still in the other (docs/simulator.md). 0: none.
  double boundary_seconds = 20;      // s of walking per boundary walk
  double strip_length = 2.0;         // m per strip
  int boundary_repeats = 2;          // walks per pair and gait, each in a world of its own
  // Shard `shard` of `shards` (processes or machines that share `out`): every shards-th walk,
  // from the shard-th, into manifest.shard<K>of<N>.yaml. The boundary walks need every
  // terrain's label, so each shard writes its straight walks' outcomes to
  // outcomes.shard<K>of<N>.yaml and waits (at most shard_wait_seconds) for the others' before
  // its share of them. `crossgait import` takes the shards' manifests together.
  int shard = 0, shards = 1;
  double shard_wait_seconds = 12 * 3600;
  std::function<void(const std::string&)> waiting;  // called about once a minute while waiting
  std::function<void(const GridProgress&)> progress;
};

struct CollectReport {
  std::filesystem::path manifest;
  size_t written = 0;                 // recordings in the manifest, stalled ones included (this shard's)
  size_t stalled = 0;                 // of those, walks that stalled: gait_cost: false
  size_t skipped = 0;                 // fell: no recording
  size_t boundary_walks = 0;          // boundary walks written (each listed once per terrain range)
  size_t boundary_ranges = 0;         // their entries in the manifest
  std::vector<std::string> skipped_trials, stalled_trials;
  std::vector<std::string> truncated_trials;  // boundary walks that fell, kept up to 1 s before
  GridResult grid;                    // every shard's straight walks (no path for the others')
  std::vector<std::filesystem::path> heatmaps;  // written by shard 0 alone
  double seconds = 0;
};

// Writes <out>/bags/<terrain>_h<cm>_s<cm>_v<cm/s>.bag per trial that did not fall, <out>/manifest.yaml
// (a trial that stalled is data of its terrain, the legs caught in it, but no gait-cost trial: it
// is listed with gait_cost: false, so its gait can never be the terrain's label) (atomically)
// and the gait-cost heat maps in <out>/labels/. Then the boundary walks,
// <out>/bags/boundary_<A>_<B>_h<cm>_s<cm>.bag, each listed once per terrain_ranges() range with
// that range's time_range, gait_cost: false and split: train (one walk's ranges overlap by the
// 4 s history, so they must not be split apart). The labels that decide the ranges come from
// this collection's straight walks; a boundary walk that fell is kept up to 1 s before its
// fall. SimError if `out` is not writable or a terrain is unknown; with shards, also if another
// shard's outcomes come from other options or do not come within shard_wait_seconds.
CollectReport collect(const CollectOptions& options);

}  // namespace crossgait::sim
