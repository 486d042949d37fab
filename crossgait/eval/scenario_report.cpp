#include "crossgait/eval/scenario_report.h"

#include <cmath>
#include <functional>
#include <iomanip>
#include <sstream>

#include <opencv2/imgproc.hpp>

#include "crossgait/eval/metrics.h"
#include "crossgait/eval/scenario_results.h"
#include "crossgait/sim/gait_source.h"
#include "crossgait/sim/terrain.h"
#include "crossgait/util/line_plot.h"

namespace crossgait::eval {
namespace fs = std::filesystem;

namespace {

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

cv::Scalar terrain_colour(const std::string& name) {
  const auto& look = sim::terrain(name).looks.front();
  return {look.rgb1[2] * 255, look.rgb1[1] * 255, look.rgb1[0] * 255};
}

double gait_distance(const gait::GaitParameters& a, const gait::GaitParameters& b) {
  // In units of each parameter's range (0.03-0.30 m step, 0.05-0.20 m splay).
  return std::hypot((a.step_height - b.step_height) / 0.27, (a.hip_splay - b.hip_splay) / 0.15);
}

}  // namespace

const std::string& table_ii_label(const std::string& key) {
  for (const auto& m : table_ii_methods()) {
    if (m.key == key) return m.table_ii_label;
  }
  std::string keys;
  for (const auto& m : table_ii_methods()) keys += (keys.empty() ? "" : ", ") + m.key;
  throw ScenarioEvalError("unknown method '" + key + "': use " + keys);
}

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
    t << "| " << (first ? "**success rate (%) ↑**" : "") << " | " << table_ii_label(method) << " |";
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
      t << "| " << (first ? std::string("**") + metric.name + "**" : "") << " | " << table_ii_label(method) << " |";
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

// One panel of the gaits plot with the course's terrains as a band along the bottom.
cv::Mat gait_panel(const sim::Scenario& scenario, const Traces& traces, bool step_height) {
  util::LinePlot plot;
  plot.title = "scenario " + std::to_string(scenario.id) + " (" + scenario.description + "): " +
               (step_height ? "step height" : "hip splay") + " along the course, first seed";
  plot.x_label = "x along the course (m); band: terrain under the robot";
  plot.y_label = step_height ? "step height (m)" : "hip splay (m)";
  for (const auto& [key, trace] : traces) {
    util::Series s;
    s.label = table_ii_label(key);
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
  plot.title = "scenario " + std::to_string(scenario.id) + ": " + table_ii_label(method) + " over time, first seed";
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
    if (!is_learned_method(method)) continue;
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
      md << "| " << table_ii_label(method) << " | " << terrain << " | " << (seen ? "yes" : "**no**") << " | " << gaits.size()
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

}  // namespace crossgait::eval
