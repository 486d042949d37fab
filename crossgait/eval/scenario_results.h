// What an `eval scenarios` folder stores (scenario_eval.h lists the folder): one row per trial
// in results.csv, appended as each trial ends; each trial's trace (gait and position over time);
// settings.txt, what the stored trials depend on.
#pragma once

#include <filesystem>
#include <map>
#include <stdexcept>
#include <string>
#include <vector>

#include "crossgait/sim/scenario.h"

namespace crossgait::eval {

class ScenarioEvalError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct TrialResult {
  int scenario = 0;
  std::string method;
  unsigned seed = 0;
  bool success = false;
  std::string failure_reason;
  double cumulative_joint_effort = 0, rms_imu_energy_density = 0, time_to_goal = 0, distance = 0;
  double wall_seconds = 0;
};

// "scenario/method/seed": a trial's identity in a folder.
std::string trial_key(int scenario, const std::string& method, unsigned seed);

// The rows of an earlier (possibly interrupted) evaluation; a torn last line is ignored (that
// trial runs again), a file of another version is a ScenarioEvalError.
std::vector<TrialResult> read_results(const std::filesystem::path& csv);
// The folder's results files: results.csv and the shards' results.shard<K>of<N>.csv, in name order.
std::vector<std::filesystem::path> results_files(const std::filesystem::path& out);
// Appends one row (the header first into a new file); ScenarioEvalError if it cannot.
void append_result(const std::filesystem::path& csv, const TrialResult& trial);

// Refuses a folder whose trials were made with other settings (ScenarioEvalError naming the key,
// both values and the fix); records the settings otherwise.
void check_settings(const std::filesystem::path& file, const std::map<std::string, std::string>& now);

std::filesystem::path trace_path(const std::filesystem::path& out, int scenario, const std::string& method,
                                 unsigned seed);
void write_trace(const std::filesystem::path& file, const sim::RunMetrics& metrics);
std::vector<sim::TracePoint> read_trace(const std::filesystem::path& file);  // empty if missing

// util::write_file_atomically with its error as a ScenarioEvalError; creates the folder.
void write_text_atomically(const std::filesystem::path& file, const std::string& text);

}  // namespace crossgait::eval
