// The gait cost of paper eq. (6) and the per-terrain labels it gives.
//
//   C(g, terrain) = exp(alpha * w~ + beta * a~_z + gamma * J~)
//
// w: RMS angular-velocity magnitude (rad/s), a_z: RMS vertical acceleration with gravity
// removed (its trial mean subtracted; m/s^2), J: RMS joint effort over all joints (Nm), each
// measured over a whole trial and normalised by its mean over all (terrain, gait) trials.
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "crossgait/config/config.h"
#include "crossgait/gait/gait_parameters.h"

namespace crossgait::gait {

// One trial's raw terms (several recordings of one terrain and gait are merged by samples).
struct TrialTerms {
  std::string terrain;
  GaitParameters gait;
  double angular_velocity_rms = 0;      // rad/s
  double vertical_acceleration_rms = 0;  // m/s^2
  double joint_effort_rms = 0;           // Nm
  uint64_t samples = 0;
};

// The terms of one trial from resampled channels (acc xyz, gyro xyz, efforts...).
TrialTerms trial_terms(const std::string& terrain, const GaitParameters& gait,
                       const std::vector<std::vector<double>>& channels);

struct CostRow {
  TrialTerms terms;
  double w = 0, a_z = 0, j = 0;  // normalised terms
  double cost = 0;
  bool chosen = false;           // the lowest cost of its terrain
};

struct LabelTable {
  CostConfig weights;
  std::vector<CostRow> rows;                      // terrain order of first appearance
  std::map<std::string, GaitParameters> best;     // terrain -> its label
  std::vector<std::string> terrains;
};

// Merges trials of the same (terrain, gait), normalises, evaluates eq. (6), picks the argmin
// per terrain (ties: the first in input order). Trials without samples (recordings that are
// data but no gait-cost trial) are left out.
LabelTable compute_labels(const std::vector<TrialTerms>& trials, const CostConfig& weights);

// The same grid measured over several seeds (other worlds, other sensor noise): each
// (terrain, gait)'s cost over the seeds, and whether each terrain's best gait is clear of the
// seed-to-seed spread. A gait missing from a seed's table (it fell or stalled there) has
// infinite cost in that seed, so it cannot be best.
struct CellSpread {
  std::string terrain;
  GaitParameters gait;
  double mean = 0, std = 0;  // cost over the seeds it was measured in (sample std)
  int seeds = 0;             // how many seeds' tables hold it
};
struct TerrainSpread {
  std::string terrain;
  GaitParameters best, runner_up;  // lowest and second-lowest mean cost among the gaits of every seed
  double best_mean = 0, runner_up_mean = 0;
  double margin = 0;   // runner_up_mean - best_mean (infinite without a runner-up)
  double spread = 0;   // the larger std of the two costs over the seeds
  // The std over the seeds of each seed's runner-up cost minus its best cost: the spread of the
  // margin itself. Where a seed's gaits share one world (sim grid) this is the one to compare:
  // the world's difficulty moves every gait's cost alike and cancels in the difference.
  double margin_spread = 0;
  bool clear = false;  // margin > margin_spread (and > 0)
  std::vector<GaitParameters> per_seed_best;  // each seed's own label
};
struct CostSpread {
  std::vector<CellSpread> cells;  // terrain order of the first table, then gait order
  std::vector<TerrainSpread> terrains;
};
// std::invalid_argument for no tables or a terrain no gait of which is in every seed.
CostSpread cost_spread(const std::vector<LabelTable>& tables);

std::string label_table_csv(const LabelTable& table);
std::string label_table_yaml(const LabelTable& table);

// The paper's Fig. 3: one heat map per terrain over step height x hip splay, the chosen gait
// circled; writes <dir>/cost_<terrain>.png and <dir>/cost_all.png. Returns the files written.
std::vector<std::filesystem::path> draw_cost_heatmaps(const LabelTable& table,
                                                      const std::filesystem::path& dir);

}  // namespace crossgait::gait
