// Where a run's gait parameters come from. The scenario runner only knows this interface: a fixed
// gait, a script, a terrain oracle, and later the learned engine and the evaluation baselines.
//
// A source sees the sensor stream exactly as the bags carry it (camera frames at 20 Hz, IMU and
// joint states at their rates, simulation-time stamps), in stamp order, and is asked for the gait
// at each control tick.
#pragma once

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "crossgait/data/recording.h"
#include "crossgait/gait/gait_parameters.h"

namespace crossgait::sim {

// What the runner tells a source at a control tick. The terrains are ground truth: only oracles
// (and diagnostics) may use them; a learned source must rely on the sensors.
struct GaitQuery {
  double stamp = 0;            // s, simulation time
  std::string terrain;         // under the torso centre
  std::string terrain_ahead;   // under the ground the camera looks at (0.6 m ahead)
  std::string terrain_behind;  // under the rear feet (0.4 m behind)
};

class GaitSource {
 public:
  virtual ~GaitSource() = default;
  virtual std::string name() const = 0;
  // Whether the source reads camera frames (the runner renders only if someone needs them).
  virtual bool needs_camera() const { return false; }
  // The bottom-centre square of the camera frame the source reads, px (0: the whole frame). The
  // runner then has the camera draw only that square and sends it as the frame.
  virtual int camera_crop() const { return 0; }
  // Called once before a run.
  virtual void reset() {}
  virtual void on_camera(const data::CameraFrame& frame) {}
  virtual void on_imu(const data::ImuSample& sample) {}
  virtual void on_joints(const data::JointStateSample& sample) {}
  // The gait for this tick (step height m, hip splay m).
  virtual gait::GaitParameters gait(const GaitQuery& query) = 0;
};

class FixedGait : public GaitSource {
 public:
  explicit FixedGait(gait::GaitParameters gait) : gait_(gait) {}
  std::string name() const override;
  gait::GaitParameters gait(const GaitQuery&) override { return gait_; }

 private:
  gait::GaitParameters gait_;
};

// Piecewise constant over time: each entry holds from its start time until the next one.
class ScriptedGait : public GaitSource {
 public:
  struct Segment {
    double start = 0;  // s
    gait::GaitParameters gait;
  };
  // Segments sorted by start; std::invalid_argument if empty or unsorted.
  explicit ScriptedGait(std::vector<Segment> segments);
  std::string name() const override { return "scripted"; }
  gait::GaitParameters gait(const GaitQuery& query) override;

 private:
  std::vector<Segment> segments_;
};

// Knows the terrain under the robot and looks its gait up in a table (an upper bound for any
// gait-switching method: perfect terrain recognition, no lag). Across a boundary (the camera's
// ground, the torso and the rear feet on different terrains) it takes the larger step height and
// the wider splay of their gaits, so no leg meets a terrain with a gait too low for it.
class TerrainOracleGait : public GaitSource {
 public:
  // Terrains missing from the table use `fallback`.
  TerrainOracleGait(std::map<std::string, gait::GaitParameters> table, gait::GaitParameters fallback);
  std::string name() const override { return "terrain-oracle"; }
  gait::GaitParameters gait(const GaitQuery& query) override;

 private:
  std::map<std::string, gait::GaitParameters> table_;
  gait::GaitParameters fallback_;
};

// The entry of a per-terrain table for a terrain's name or one of its looks' names ("concrete"
// finds "hard"); table.end() if neither is there. SimError for a name no terrain knows.
std::map<std::string, gait::GaitParameters>::const_iterator find_terrain_entry(
    const std::map<std::string, gait::GaitParameters>& table, const std::string& name);

// The oracle's default table: each terrain's best gait measured on the gait grid (docs/simulator.md).
std::map<std::string, gait::GaitParameters> default_oracle_table();

// "H,S" in metres (e.g. "0.21,0.05") -> gait; SimError naming the text and the expected form.
gait::GaitParameters parse_gait(const std::string& text);

}  // namespace crossgait::sim
