// Table II: the paper's four closed-loop scenarios in the simulator, several trials (seeds) per
// method, the learned models driven through the same runtime engine the robot runs.
//
// Methods, table_ii_methods() (config/methods.h) in the table's order: ProNav-like and AMCO-like
// (eval/baselines.h), CROSS-GAiT w/o proprioception, w/o vision, CROSS-GAiT, and two reference
// rows: the robot's built-in fixed gait and the terrain oracle (each terrain's best gait from the
// cost grid, known ground truth).
//
// An output folder holds
//   results.csv       one row per trial, appended as each trial ends (a re-run skips the trials
//                     already there, so an interrupted evaluation continues)
//   settings.txt      what the trials depend on (models, speed, fixed gait): a re-run with
//                     others is refused rather than mixed in
//   traces/           each trial's gait and position over time (CSV)
//   table.md          Table II (mean ± std over the successful trials; success rate over all)
//   gaits_scenario<N>.png        step height and hip splay along the course per method, with the
//                                terrain underneath (the paper's Fig. 1, bottom)
//   gait_over_time_scenario<N>.png  CROSS-GAiT's gait over time, terrain under the torso
//   trajectories/scenario<N>_<method>.png   top-down paths (first seed)
//   unseen.md         the learned models' gaits on terrains the training never saw
//   videos/           optional: the first CROSS-GAiT trial of each scenario
#pragma once

#include <filesystem>
#include <functional>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "crossgait/config/methods.h"
#include "crossgait/eval/baselines.h"
#include "crossgait/eval/scenario_report.h"
#include "crossgait/eval/scenario_results.h"
#include "crossgait/sim/scenario.h"

namespace crossgait::eval {

struct ScenarioEvalOptions {
  std::filesystem::path model;        // RUN/model; the ablations are read from RUN/variants/<name>/model;
                                      // empty: only the rows that need no model (fixed, oracle, baselines)
  std::filesystem::path out;          // the output folder
  std::vector<int> scenarios = {1, 2, 3, 4};
  int trials = 10;                    // per scenario and method: seeds first_seed .. first_seed+trials-1
  unsigned first_seed = 0;            // tune on some seeds, report on others never looked at
  std::vector<std::string> methods;   // keys of table_ii_methods(); empty: all (learned ones whose bundle exists)
  gait::GaitParameters fixed_gait = PredefinedGaits{}.normal;
  double forward_speed = 0.5;         // m/s
  bool video = false;                 // a video of the first CROSS-GAiT trial per scenario
  double time_limit_s = 0;            // > 0: caps each trial's simulated time (tests)
  // Shard `shard` of `shards` (processes or machines that share `out`): only every shards-th
  // trial, from the shard-th, into results.shard<K>of<N>.csv; the table and plots are written by
  // whichever run finds every trial done (the last shard, or a run without shards).
  int shard = 0, shards = 1;
  // The learned methods' vision-encoder threads; 0: the bundle's runtime.threads, or with shards
  // the machine's cores over the shards (the shards of one machine share its cores: with more
  // threads than cores, each process's OpenMP threads spin while the others wait for a core).
  int threads = 0;
  std::function<void(const std::string&)> on_message;  // progress lines
};

struct ScenarioEvalResult {
  std::vector<TrialResult> trials;  // every trial of the requested scenarios and methods (done so far)
  bool complete = true;             // false: other shards' trials are missing; no table was written
  std::string table_markdown;       // Table II
  std::string unseen_markdown;      // the unseen-terrain report
  std::vector<std::filesystem::path> files;  // everything written
};

// Runs the missing trials and writes the folder. ScenarioEvalError naming the problem for an
// unknown method, a missing model or a results file of another version; SimError for an
// unknown scenario.
ScenarioEvalResult evaluate_scenarios(const ScenarioEvalOptions& options);

// The learned methods' vision-encoder threads for these options on a machine of `cores` cores
// (0: the bundle's own runtime.threads).
int engine_threads(const ScenarioEvalOptions& options, int cores);

}  // namespace crossgait::eval
