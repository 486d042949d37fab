// Table II and its figures from stored trials (scenario_results.h): the table in the paper's
// layout, the gaits along each course, one method's gait over time, and the unseen-terrain report.
#pragma once

#include <opencv2/core.hpp>

#include <filesystem>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "crossgait/config/methods.h"
#include "crossgait/eval/scenario_results.h"
#include "crossgait/gait/gait_parameters.h"
#include "crossgait/sim/scenario.h"

namespace crossgait::eval {

// A method's Table II label; ScenarioEvalError listing the keys for an unknown one.
const std::string& table_ii_label(const std::string& key);

// Table II in Markdown, the paper's layout (metric groups of rows, a column per scenario):
// success rate over all trials with its 95 % Wilson interval, the other metrics mean ± sample
// std over the successful ones.
std::string table_ii_markdown(const std::vector<TrialResult>& trials, const std::vector<int>& scenario_ids,
                              const std::vector<std::string>& methods);

// (method key, its first-seed trace), in the table's order.
using Traces = std::vector<std::pair<std::string, std::vector<sim::TracePoint>>>;

// Step height (or hip splay) along the course per method, the terrains as a band underneath.
cv::Mat gait_panel(const sim::Scenario& scenario, const Traces& traces, bool step_height);
// One method's gait over time, the terrain under the torso underneath.
cv::Mat time_panel(const sim::Scenario& scenario, const std::string& method, const std::vector<sim::TracePoint>& trace);

// The learned methods' mean gaits per terrain (from the traces in `out`) against the training
// labels and the oracle's table, terrains the training never saw marked.
std::string unseen_markdown(const std::vector<TrialResult>& trials, const std::filesystem::path& out,
                            const std::map<std::string, gait::GaitParameters>& labels,
                            const std::vector<std::string>& methods);

}  // namespace crossgait::eval
