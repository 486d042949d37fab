#include "crossgait/eval/scenario_results.h"

#include <algorithm>
#include <fstream>
#include <iomanip>
#include <sstream>

#include "crossgait/util/atomic_file.h"

namespace crossgait::eval {
namespace fs = std::filesystem;

namespace {

const std::string kHeader =
    "scenario,method,seed,success,failure_reason,cumulative_joint_effort,rms_imu_energy_density,time_to_goal,"
    "distance,wall_seconds";

std::vector<std::string> split_csv(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string cell;
  while (std::getline(ss, cell, ',')) out.push_back(cell);
  if (!line.empty() && line.back() == ',') out.emplace_back();
  return out;
}

}  // namespace

std::string trial_key(int scenario, const std::string& method, unsigned seed) {
  return std::to_string(scenario) + "/" + method + "/" + std::to_string(seed);
}

std::vector<TrialResult> read_results(const fs::path& csv) {
  std::vector<TrialResult> rows;
  std::ifstream in(csv);
  if (!in) return rows;
  std::string line;
  if (!std::getline(in, line)) return rows;
  if (line != kHeader) {
    throw ScenarioEvalError(csv.string() + ": not a results file of this version (header differs); move it away or "
                            "choose another --out");
  }
  while (std::getline(in, line)) {
    const auto c = split_csv(line);
    if (c.size() != 10) continue;
    try {
      TrialResult t;
      t.scenario = std::stoi(c[0]);
      t.method = c[1];
      t.seed = static_cast<unsigned>(std::stoul(c[2]));
      t.success = c[3] == "1";
      t.failure_reason = c[4];
      t.cumulative_joint_effort = std::stod(c[5]);
      t.rms_imu_energy_density = std::stod(c[6]);
      t.time_to_goal = std::stod(c[7]);
      t.distance = std::stod(c[8]);
      t.wall_seconds = std::stod(c[9]);
      rows.push_back(t);
    } catch (const std::exception&) {
      // a line cut by a crash: that trial runs again
    }
  }
  return rows;
}

std::vector<fs::path> results_files(const fs::path& out) {
  std::vector<fs::path> files;
  std::error_code ec;
  for (const auto& entry : fs::directory_iterator(out, ec)) {
    const std::string name = entry.path().filename().string();
    const bool shard = name.rfind("results.shard", 0) == 0 && name.size() > 4 && name.substr(name.size() - 4) == ".csv";
    if (name == "results.csv" || shard) files.push_back(entry.path());
  }
  std::sort(files.begin(), files.end());
  return files;
}

void append_result(const fs::path& csv, const TrialResult& t) {
  const bool fresh = !fs::exists(csv) || fs::file_size(csv) == 0;
  bool torn = false;  // a last line cut by a crash or a full disk: the new row must not join it
  if (!fresh) {
    std::ifstream in(csv, std::ios::binary);
    in.seekg(-1, std::ios::end);
    torn = in.get() != '\n';
  }
  std::ofstream out(csv, std::ios::app);
  if (fresh) out << kHeader << "\n";
  if (torn) out << "\n";
  out << std::setprecision(10) << t.scenario << "," << t.method << "," << t.seed << "," << (t.success ? 1 : 0) << ","
      << t.failure_reason << "," << t.cumulative_joint_effort << "," << t.rms_imu_energy_density << ","
      << t.time_to_goal << "," << t.distance << "," << t.wall_seconds << "\n";
  out.flush();
  if (!out) throw ScenarioEvalError(csv.string() + ": cannot append a result (disk full or not writable?)");
}

void write_text_atomically(const fs::path& file, const std::string& text) {
  fs::create_directories(file.parent_path());
  try {
    util::write_file_atomically(file, text);
  } catch (const util::FileWriteError& e) {
    throw ScenarioEvalError(e.what());
  }
}

void check_settings(const fs::path& file, const std::map<std::string, std::string>& now) {
  std::map<std::string, std::string> all;
  std::ifstream in(file);
  for (std::string line; std::getline(in, line);) {
    const auto space = line.find(' ');
    if (space != std::string::npos) all[line.substr(0, space)] = line.substr(space + 1);
  }
  for (const auto& [key, value] : now) {
    const auto old = all.find(key);
    if (old != all.end() && old->second != value) {
      throw ScenarioEvalError(file.parent_path().string() + " holds trials made with " + key + " = " + old->second +
                              ", not " + value + " (a retrained model or other settings): choose another --out, " +
                              "or delete the folder to start again");
    }
    all[key] = value;
  }
  std::ostringstream t;
  for (const auto& [key, value] : all) t << key << " " << value << "\n";
  write_text_atomically(file, t.str());
}

fs::path trace_path(const fs::path& out, int scenario, const std::string& method, unsigned seed) {
  return out / "traces" / ("scenario" + std::to_string(scenario) + "_" + method + "_seed" + std::to_string(seed) + ".csv");
}

void write_trace(const fs::path& file, const sim::RunMetrics& m) {
  std::ostringstream s;
  s << "time,x,y,z,step_height,hip_splay,terrain\n" << std::setprecision(6);
  for (const auto& p : m.trace) {
    s << p.time << "," << p.x << "," << p.y << "," << p.z << "," << p.gait.step_height << "," << p.gait.hip_splay << ","
      << p.terrain << "\n";
  }
  write_text_atomically(file, s.str());
}

std::vector<sim::TracePoint> read_trace(const fs::path& file) {
  std::vector<sim::TracePoint> trace;
  std::ifstream in(file);
  std::string line;
  if (!std::getline(in, line)) return trace;
  while (std::getline(in, line)) {
    const auto c = split_csv(line);
    if (c.size() != 7) continue;
    sim::TracePoint p;
    p.time = std::stod(c[0]);
    p.x = std::stod(c[1]);
    p.y = std::stod(c[2]);
    p.z = std::stod(c[3]);
    p.gait = {std::stod(c[4]), std::stod(c[5])};
    p.terrain = c[6];
    trace.push_back(p);
  }
  return trace;
}

}  // namespace crossgait::eval
