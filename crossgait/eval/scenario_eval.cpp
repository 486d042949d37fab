#include "crossgait/eval/scenario_eval.h"


#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <iomanip>
#include <functional>
#include <memory>
#include <optional>
#include <set>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "crossgait/eval/engine_gait_source.h"
#include "crossgait/eval/metrics.h"
#include "crossgait/sim/terrain.h"
#include "crossgait/util/atomic_file.h"
#include "crossgait/util/line_plot.h"

namespace crossgait::eval {
namespace fs = std::filesystem;

namespace {

bool is_learned(const std::string& key) {
  const Method* m = find_method(key);
  return m && m->learned();
}

fs::path model_of(const ScenarioEvalOptions& o, const std::string& key) {
  if (key == kCrossGait) return o.model;
  return o.model.parent_path() / "variants" / key / "model";
}

const std::string kHeader =
    "scenario,method,seed,success,failure_reason,cumulative_joint_effort,rms_imu_energy_density,time_to_goal,"
    "distance,wall_seconds";

std::string trial_key(int scenario, const std::string& method, unsigned seed) {
  return std::to_string(scenario) + "/" + method + "/" + std::to_string(seed);
}

std::vector<std::string> split_csv(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string cell;
  while (std::getline(ss, cell, ',')) out.push_back(cell);
  if (!line.empty() && line.back() == ',') out.emplace_back();
  return out;
}

// Rows of an earlier (possibly interrupted) evaluation; a torn last line is ignored.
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

void append_result(const fs::path& csv, const TrialResult& t) {
  const bool fresh = !fs::exists(csv) || fs::file_size(csv) == 0;
  std::ofstream out(csv, std::ios::app);
  if (fresh) out << kHeader << "\n";
  out << std::setprecision(10) << t.scenario << "," << t.method << "," << t.seed << "," << (t.success ? 1 : 0) << ","
      << t.failure_reason << "," << t.cumulative_joint_effort << "," << t.rms_imu_energy_density << ","
      << t.time_to_goal << "," << t.distance << "," << t.wall_seconds << "\n";
  out.flush();
  if (!out) throw ScenarioEvalError(csv.string() + ": cannot append a result (disk full or not writable?)");
}

void write_atomic(const fs::path& file, const std::string& text) {
  fs::create_directories(file.parent_path());
  try {
    util::write_file_atomically(file, text);
  } catch (const util::FileWriteError& e) {
    throw ScenarioEvalError(e.what());
  }
}

// What stored trials depend on, one "key value" line each: a re-run with another model or other
// settings must not mix its trials with the old ones.
std::map<std::string, std::string> settings_of(const ScenarioEvalOptions& o, const std::vector<std::string>& methods) {
  std::map<std::string, std::string> s;
  auto text = [](auto... v) {
    std::ostringstream t;
    t << std::setprecision(10);
    ((t << v << " "), ...);
    std::string r = t.str();
    r.pop_back();
    return r;
  };
  s["forward_speed"] = text(o.forward_speed);
  s["time_limit_s"] = text(o.time_limit_s);
  if (std::find(methods.begin(), methods.end(), "fixed") != methods.end()) {
    s["fixed_gait"] = text(o.fixed_gait.step_height, o.fixed_gait.hip_splay);
  }
  for (const auto& m : methods) {
    if (!is_learned(m)) continue;
    // The weights' content (re-running a finished training rewrites the same bytes).
    std::ifstream in(model_of(o, m) / "weights.pth", std::ios::binary);
    uint64_t hash = 1469598103934665603ull;  // FNV-1a
    std::vector<char> buffer(1 << 20);
    while (in.read(buffer.data(), static_cast<std::streamsize>(buffer.size())) || in.gcount() > 0) {
      for (std::streamsize i = 0; i < in.gcount(); ++i) {
        hash = (hash ^ static_cast<unsigned char>(buffer[static_cast<size_t>(i)])) * 1099511628211ull;
      }
    }
    std::ostringstream hex;
    hex << std::hex << hash;
    s["model." + m] = text(fs::absolute(model_of(o, m)).lexically_normal().string(), "weights", hex.str());
  }
  return s;
}

// Refuses a folder whose trials were made with other settings; records the settings otherwise.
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
  write_atomic(file, t.str());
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
  write_atomic(file, s.str());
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

struct Stats {
  double mean = NAN, std = NAN;
  int n = 0;
};
Stats stats_of(const std::vector<double>& v) {
  Stats s;
  s.n = static_cast<int>(v.size());
  if (v.empty()) return s;
  double sum = 0;
  for (double x : v) sum += x;
  s.mean = sum / s.n;
  double ss = 0;
  for (double x : v) ss += (x - s.mean) * (x - s.mean);
  s.std = s.n > 1 ? std::sqrt(ss / (s.n - 1)) : 0;
  return s;
}

std::string format_stat(const Stats& s, int precision) {
  if (s.n == 0) return "–";
  std::ostringstream o;
  o << std::fixed << std::setprecision(precision) << s.mean << " ± " << s.std;
  return o.str();
}

const std::string& label_of(const std::string& key) {
  for (const auto& m : table_ii_methods()) {
    if (m.key == key) return m.table_ii_label;
  }
  std::string keys;
  for (const auto& m : table_ii_methods()) keys += (keys.empty() ? "" : ", ") + m.key;
  throw ScenarioEvalError("unknown method '" + key + "': use " + keys);
}

}  // namespace

std::string table_ii_markdown(const std::vector<TrialResult>& trials, const std::vector<int>& scenario_ids,
                              const std::vector<std::string>& methods) {
  std::ostringstream t;
  t << "| metric | method |";
  for (int id : scenario_ids) t << " scenario " << id << " |";
  t << "\n|---|---|";
  for (size_t i = 0; i < scenario_ids.size(); ++i) t << "---|";
  t << "\n";
  struct Metric {
    const char* name;
    int precision;
    std::function<double(const TrialResult&)> value;
  };
  const std::vector<Metric> metrics = {
      {"cumulative joint effort (N m s) ↓", 0, [](const TrialResult& r) { return r.cumulative_joint_effort; }},
      {"RMS IMU energy density ↓", 3, [](const TrialResult& r) { return r.rms_imu_energy_density; }},
      {"time to reach goal (s) ↓", 1, [](const TrialResult& r) { return r.time_to_goal; }},
  };
  auto of = [&](int id, const std::string& method) {
    std::vector<const TrialResult*> v;
    for (const auto& r : trials) {
      if (r.scenario == id && r.method == method) v.push_back(&r);
    }
    return v;
  };
  bool first = true;
  for (const auto& method : methods) {
    t << "| " << (first ? "**success rate (%) ↑**" : "") << " | " << label_of(method) << " |";
    first = false;
    for (int id : scenario_ids) {
      const auto v = of(id, method);
      int ok = 0;
      for (const auto* r : v) ok += r->success ? 1 : 0;
      if (v.empty()) {
        t << " – |";
      } else {
        const auto ci = wilson_interval(ok, static_cast<int64_t>(v.size()));
        t << " " << std::lround(100.0 * ok / static_cast<double>(v.size())) << " (" << ok << "/" << v.size() << "; "
          << std::lround(100 * ci.low) << "–" << std::lround(100 * ci.high) << ") |";
      }
    }
    t << "\n";
  }
  for (const auto& metric : metrics) {
    first = true;
    for (const auto& method : methods) {
      t << "| " << (first ? std::string("**") + metric.name + "**" : "") << " | " << label_of(method) << " |";
      first = false;
      for (int id : scenario_ids) {
        std::vector<double> values;
        for (const auto* r : of(id, method)) {
          if (r->success) values.push_back(metric.value(*r));
        }
        t << " " << format_stat(stats_of(values), metric.precision) << " |";
      }
      t << "\n";
    }
  }
  return t.str();
}

namespace {

cv::Scalar terrain_colour(const std::string& name) {
  const auto& look = sim::terrain(name).looks.front();
  return {look.rgb1[2] * 255, look.rgb1[1] * 255, look.rgb1[0] * 255};
}

// One panel of the gaits plot with the course's terrains as a band along the bottom.
using Traces = std::vector<std::pair<std::string, std::vector<sim::TracePoint>>>;  // in the table's order

cv::Mat gait_panel(const sim::Scenario& scenario, const Traces& traces, bool step_height) {
  util::LinePlot plot;
  plot.title = "scenario " + std::to_string(scenario.id) + " (" + scenario.description + "): " +
               (step_height ? "step height" : "hip splay") + " along the course, first seed";
  plot.x_label = "x along the course (m); band: terrain under the robot";
  plot.y_label = step_height ? "step height (m)" : "hip splay (m)";
  for (const auto& [key, trace] : traces) {
    util::Series s;
    s.label = label_of(key);
    s.thickness = key == kCrossGait ? 3 : 1;
    for (const auto& p : trace) {
      s.x.push_back(p.x);
      s.y.push_back(step_height ? p.gait.step_height : p.gait.hip_splay);
    }
    plot.series.push_back(std::move(s));
  }
  // Pin the axes to the course and the gait window so every panel and run compares.
  util::Series frame;
  frame.line = false;
  frame.x = {scenario.course.patches.front().x_begin, scenario.course.patches.back().x_end};
  frame.y = step_height ? std::vector<double>{0.0, 0.32} : std::vector<double>{0.03, 0.22};
  frame.colour = cv::Scalar(255, 255, 255);
  plot.series.push_back(frame);
  const int w = 1000, h = 380;
  cv::Mat img = util::render_line_plot(plot, w, h);
  const auto axes = util::layout_axes(plot, w, h);
  const int band = 16;
  const int y1 = axes.area.y + axes.area.height, y0 = y1 - band;
  for (const auto& p : scenario.course.patches) {
    const int xa = static_cast<int>(std::max<double>(axes.to_pixel(p.x_begin, 0).x, axes.area.x));
    const int xb = static_cast<int>(std::min<double>(axes.to_pixel(p.x_end, 0).x, axes.area.x + axes.area.width));
    if (xb <= xa) continue;
    cv::rectangle(img, cv::Point(xa, y0), cv::Point(xb, y1), terrain_colour(p.terrain), cv::FILLED);
    cv::putText(img, p.terrain, {xa + 3, y1 - 4}, cv::FONT_HERSHEY_SIMPLEX, 0.38, {255, 255, 255}, 1, cv::LINE_AA);
  }
  const int xg = static_cast<int>(axes.to_pixel(scenario.goal_x, 0).x);
  cv::line(img, {xg, axes.area.y}, {xg, y0}, {0, 0, 0}, 1, cv::LINE_AA);
  cv::putText(img, "goal", {xg + 3, y0 - 6}, cv::FONT_HERSHEY_SIMPLEX, 0.4, {0, 0, 0}, 1, cv::LINE_AA);
  return img;
}

// One method's gait over time with the terrain under the torso as a band (the paper's Fig. 1,
// bottom, for one run).
cv::Mat time_panel(const sim::Scenario& scenario, const std::string& method, const std::vector<sim::TracePoint>& trace) {
  util::LinePlot plot;
  plot.title = "scenario " + std::to_string(scenario.id) + ": " + label_of(method) + " over time, first seed";
  plot.x_label = "time (s); band: terrain under the torso";
  plot.y_label = "m";
  util::Series step, splay;
  step.label = "step height";
  splay.label = "hip splay";
  step.thickness = splay.thickness = 2;
  for (const auto& p : trace) {
    step.x.push_back(p.time);
    step.y.push_back(p.gait.step_height);
    splay.x.push_back(p.time);
    splay.y.push_back(p.gait.hip_splay);
  }
  util::Series frame;
  frame.line = false;
  frame.x = {0.0, trace.empty() ? 1.0 : trace.back().time};
  frame.y = {0.0, 0.32};
  frame.colour = cv::Scalar(255, 255, 255);
  plot.series = {step, splay, frame};
  const int w = 1000, h = 380;
  cv::Mat img = util::render_line_plot(plot, w, h);
  const auto axes = util::layout_axes(plot, w, h);
  const int y1 = axes.area.y + axes.area.height, y0 = y1 - 16;
  for (size_t i = 0; i < trace.size();) {
    size_t j = i;
    while (j + 1 < trace.size() && trace[j + 1].terrain == trace[i].terrain) ++j;
    const double t_end = j + 1 < trace.size() ? trace[j + 1].time : trace[j].time;
    const int xa = static_cast<int>(axes.to_pixel(trace[i].time, 0).x);
    const int xb = static_cast<int>(axes.to_pixel(t_end, 0).x);
    cv::rectangle(img, cv::Point(xa, y0), cv::Point(std::max(xb, xa + 1), y1), terrain_colour(trace[i].terrain), cv::FILLED);
    if (xb - xa > 40) {
      cv::putText(img, trace[i].terrain, {xa + 3, y1 - 4}, cv::FONT_HERSHEY_SIMPLEX, 0.38, {255, 255, 255}, 1, cv::LINE_AA);
    }
    i = j + 1;
  }
  return img;
}

double gait_distance(const gait::GaitParameters& a, const gait::GaitParameters& b) {
  // In units of each parameter's range (0.03-0.30 m step, 0.05-0.20 m splay).
  return std::hypot((a.step_height - b.step_height) / 0.27, (a.hip_splay - b.hip_splay) / 0.15);
}

std::string unseen_markdown(const std::vector<TrialResult>& trials, const fs::path& out,
                            const std::map<std::string, gait::GaitParameters>& labels,
                            const std::vector<std::string>& methods) {
  std::ostringstream md;
  md << "Terrains the training never saw (no recording in the dataset) against the training labels. "
        "Gaits are the engine's output while the torso was on the terrain, after the first 5 s (start-up), "
        "over every trial of every evaluated scenario. Distance: in units of each parameter's range.\n\n";
  const auto oracle = sim::default_oracle_table();
  md << "Training labels:";
  for (const auto& [t, g] : labels) md << " " << t << " (" << g.step_height << ", " << g.hip_splay << ")";
  md << "\n\n| method | terrain | seen in training | ticks | mean step height (m) | mean hip splay (m) | "
        "nearest training label | its distance | best gait on the grid (oracle) |\n|---|---|---|---|---|---|---|---|---|\n";
  bool any = false;
  for (const auto& method : methods) {
    if (!is_learned(method)) continue;
    std::map<std::string, std::vector<gait::GaitParameters>> by_terrain;
    for (const auto& r : trials) {
      if (r.method != method) continue;
      for (const auto& p : read_trace(trace_path(out, r.scenario, r.method, r.seed))) {
        if (p.time < 5) continue;
        by_terrain[sim::terrain(p.terrain).name].push_back(p.gait);
      }
    }
    for (const auto& [terrain, gaits] : by_terrain) {
      gait::GaitParameters mean{0, 0};
      for (const auto& g : gaits) mean.step_height += g.step_height, mean.hip_splay += g.hip_splay;
      mean.step_height /= static_cast<double>(gaits.size());
      mean.hip_splay /= static_cast<double>(gaits.size());
      std::string nearest = "–";
      double best = INFINITY;
      for (const auto& [t, g] : labels) {
        const double d = gait_distance(mean, g);
        if (d < best) best = d, nearest = t;
      }
      const bool seen = labels.count(terrain) > 0;
      const auto o = oracle.find(terrain);
      md << "| " << label_of(method) << " | " << terrain << " | " << (seen ? "yes" : "**no**") << " | " << gaits.size()
         << " | " << std::fixed << std::setprecision(3) << mean.step_height << " | " << mean.hip_splay << " | "
         << nearest << " | " << std::setprecision(2) << best << " | ";
      if (o != oracle.end()) md << std::setprecision(2) << "(" << o->second.step_height << ", " << o->second.hip_splay << ")";
      md << " |\n";
      any = true;
    }
  }
  if (!any) md << "| – | – | – | – | – | – | – | – | – |\n\n(no learned method was evaluated)\n";
  return md.str();
}

}  // namespace

ScenarioEvalResult evaluate_scenarios(const ScenarioEvalOptions& o) {
  auto say = [&](const std::string& s) {
    if (o.on_message) o.on_message(s);
  };
  if (o.trials < 1) throw ScenarioEvalError("--trials must be at least 1");
  std::vector<const sim::Scenario*> scenarios;
  for (int id : o.scenarios) scenarios.push_back(&sim::scenario(id));
  // The methods: those asked for, or every one whose model exists.
  for (const auto& k : o.methods) label_of(k);  // unknown keys are errors
  std::vector<std::string> methods;
  const bool all = o.methods.empty();
  for (const auto& m : table_ii_methods()) {
    const bool wanted = all || std::find(o.methods.begin(), o.methods.end(), m.key) != o.methods.end();
    if (!wanted) continue;
    if (is_learned(m.key) && o.model.empty()) {
      if (!all) throw ScenarioEvalError(m.table_ii_label + " is a learned method: give its model with --model RUN/model");
      continue;  // without a model, "all" means the rows that need none
    }
    if (is_learned(m.key) && !fs::exists(model_of(o, m.key) / "bundle.yaml")) {
      const std::string why = m.table_ii_label + ": no model bundle at " + model_of(o, m.key).string() +
                              (m.key == kCrossGait ? " (train one with crossgait train)"
                                                     : " (train it with crossgait train --variant " + m.key + ")");
      if (!all) throw ScenarioEvalError(why);
      say("skipping " + why);
      continue;
    }
    methods.push_back(m.key);
  }
  if (methods.empty()) throw ScenarioEvalError("no method to evaluate");

  fs::create_directories(o.out);
  check_settings(o.out / "settings.txt", settings_of(o, methods));
  const fs::path csv = o.out / "results.csv";
  std::vector<TrialResult> done = read_results(csv);
  std::set<std::string> have;
  for (const auto& r : done) {
    if (fs::exists(trace_path(o.out, r.scenario, r.method, r.seed))) have.insert(trial_key(r.scenario, r.method, r.seed));
  }
  int todo = 0;
  const unsigned last_seed = o.first_seed + static_cast<unsigned>(o.trials);  // one past
  for (const auto* s : scenarios) {
    for (const auto& m : methods) {
      for (unsigned seed = o.first_seed; seed < last_seed; ++seed) todo += have.count(trial_key(s->id, m, seed)) ? 0 : 1;
    }
  }
  const int total = static_cast<int>(scenarios.size() * methods.size()) * o.trials;
  if (todo < total) say("continuing: " + std::to_string(total - todo) + " of " + std::to_string(total) + " trials already in " + csv.string());

  PredefinedGaits gaits;
  std::optional<BaselineCalibration> calibration;
  std::map<std::string, gait::GaitParameters> labels;
  const auto t0 = std::chrono::steady_clock::now();
  int ran = 0;
  for (const auto& method : methods) {
    std::unique_ptr<sim::GaitSource> source;
    auto make_source = [&]() -> std::unique_ptr<sim::GaitSource> {
      if (method == "fixed") return std::make_unique<sim::FixedGait>(o.fixed_gait);
      if (method == "oracle") return std::make_unique<sim::TerrainOracleGait>(sim::default_oracle_table(), gaits.normal);
      if (method == "pronav" || method == "amco") {
        if (!calibration) {
          say("calibrating the baselines on hard ground (one walk per predefined gait)");
          calibration = calibrate_on_hard_ground(sim::SimConfig{}, gaits);
        }
        if (method == "pronav") return std::make_unique<ProNavLikeGait>(*calibration, gaits);
        return std::make_unique<AmcoLikeGait>(*calibration, gaits);
      }
      auto engine = std::make_unique<EngineGaitSource>(model_of(o, method));
      if (labels.empty()) labels = engine->labels();
      return engine;
    };
    for (const auto* s : scenarios) {
      for (unsigned seed = o.first_seed; seed < last_seed; ++seed) {
        if (have.count(trial_key(s->id, method, seed))) continue;
        if (!source) source = make_source();
        sim::Scenario course = *s;
        if (o.time_limit_s > 0) course.time_limit = std::min(course.time_limit, o.time_limit_s);
        sim::RunOptions ro;
        ro.seed = seed;
        ro.forward_speed = o.forward_speed;
        if (o.video && method == kCrossGait && seed == o.first_seed) {
          ro.video = o.out / "videos" / ("scenario" + std::to_string(s->id) + "_" + method + ".mp4");
        }
        const auto m = sim::run_scenario(course, *source, ro);
        write_trace(trace_path(o.out, s->id, method, ro.seed), m);
        TrialResult t{s->id, method, ro.seed, m.success, m.failure_reason, m.cumulative_joint_effort,
                      m.rms_imu_energy_density, m.time_to_goal, m.distance, m.wall_seconds};
        append_result(csv, t);
        done.push_back(t);
        ++ran;
        const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
        std::ostringstream line;
        line << "[" << (total - todo + ran) << "/" << total << "] scenario " << s->id << " " << label_of(method)
             << " seed " << seed << ": " << (m.success ? "success" : m.failure_reason) << std::fixed
             << std::setprecision(1) << " at " << m.time_to_goal << " s, " << m.distance << " m (wall "
             << m.wall_seconds << " s, ETA " << std::setprecision(0) << elapsed / ran * (todo - ran) << " s)";
        say(line.str());
      }
    }
  }
  // Labels for the unseen-terrain report when every learned trial came from an earlier run.
  if (labels.empty()) {
    for (const auto& m : methods) {
      if (is_learned(m)) {
        labels = EngineGaitSource(model_of(o, m)).labels();
        break;
      }
    }
  }

  ScenarioEvalResult result;
  for (const auto& r : done) {
    const bool in_scope = std::find(o.scenarios.begin(), o.scenarios.end(), r.scenario) != o.scenarios.end() &&
                          std::find(methods.begin(), methods.end(), r.method) != methods.end() &&
                          r.seed >= o.first_seed && r.seed < last_seed;
    if (in_scope) result.trials.push_back(r);
  }
  result.files.push_back(csv);
  result.table_markdown = table_ii_markdown(result.trials, o.scenarios, methods);
  std::ostringstream table;
  table << "# Table II: closed-loop scenarios (simulator)\n\n" << o.trials << " trials per scenario and method, seeds "
        << o.first_seed << "-" << last_seed - 1
        << ". Success rate over all trials (successes/trials; 95 % Wilson interval); the other metrics are mean ± "
           "standard deviation over the successful trials only (– when none succeeded).\n\n"
        << result.table_markdown;
  write_atomic(o.out / "table.md", table.str());
  result.files.push_back(o.out / "table.md");

  for (const auto* s : scenarios) {
    Traces traces;
    for (const auto& method : methods) {
      sim::RunMetrics m;
      m.trace = read_trace(trace_path(o.out, s->id, method, o.first_seed));
      if (m.trace.empty()) continue;
      for (const auto& r : result.trials) {
        if (r.scenario == s->id && r.method == method && r.seed == o.first_seed) {
          m.success = r.success;
          m.failure_reason = r.failure_reason;
          m.time_to_goal = r.time_to_goal;
        }
      }
      m.source = label_of(method);
      const auto png = o.out / "trajectories" / ("scenario" + std::to_string(s->id) + "_" + method + ".png");
      sim::plot_trajectory(*s, m, png);
      result.files.push_back(png);
      traces.emplace_back(method, std::move(m.trace));
    }
    if (traces.empty()) continue;
    const auto png = o.out / ("gaits_scenario" + std::to_string(s->id) + ".png");
    util::write_png_atomic(util::render_grid({gait_panel(*s, traces, true), gait_panel(*s, traces, false)}, 1), png);
    result.files.push_back(png);
    // Over time for CROSS-GAiT (else the first learned method, else the oracle).
    auto first_trace = [&](const std::function<bool(const std::string&)>& wanted) -> const Traces::value_type* {
      for (const auto& t : traces) {
        if (wanted(t.first)) return &t;
      }
      return nullptr;
    };
    const auto* chosen = first_trace([](const std::string& key) { return key == kCrossGait; });
    if (!chosen) chosen = first_trace(is_learned);
    if (!chosen) chosen = first_trace([](const std::string& key) { return key == "oracle"; });
    if (chosen) {
      const auto time_png = o.out / ("gait_over_time_scenario" + std::to_string(s->id) + ".png");
      util::write_png_atomic(time_panel(*s, chosen->first, chosen->second), time_png);
      result.files.push_back(time_png);
    }
  }
  result.unseen_markdown = unseen_markdown(result.trials, o.out, labels, methods);
  write_atomic(o.out / "unseen.md", "# Unseen terrains\n\n" + result.unseen_markdown);
  result.files.push_back(o.out / "unseen.md");
  return result;
}

}  // namespace crossgait::eval
