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
#include "crossgait/gait/dynamic_window.h"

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
// per terrain (ties: the first in input order).
LabelTable compute_labels(const std::vector<TrialTerms>& trials, const CostConfig& weights);

std::string label_table_csv(const LabelTable& table);
std::string label_table_yaml(const LabelTable& table);

// The paper's Fig. 3: one heat map per terrain over step height x hip splay, the chosen gait
// circled; writes <dir>/cost_<terrain>.png and <dir>/cost_all.png. Returns the files written.
std::vector<std::filesystem::path> draw_cost_heatmaps(const LabelTable& table,
                                                      const std::filesystem::path& dir);

}  // namespace crossgait::gait
