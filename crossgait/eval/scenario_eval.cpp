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
#include <thread>

#include <opencv2/imgproc.hpp>

#include "crossgait/eval/engine_gait_source.h"
#include "crossgait/eval/scenario_report.h"
#include "crossgait/eval/scenario_results.h"
#include "crossgait/sim/terrain.h"
#include "crossgait/util/atomic_file.h"
#include "crossgait/util/line_plot.h"

namespace crossgait::eval {
namespace fs = std::filesystem;

namespace {

fs::path model_of(const ScenarioEvalOptions& o, const std::string& key) {
  if (key == kCrossGait) return o.model;
  return o.model.parent_path() / "variants" / key / "model";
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
    if (!is_learned_method(m)) continue;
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

// A plot that cannot be written is this command's error, naming the file.
void write_png(const cv::Mat& image, const fs::path& png) {
  try {
    util::write_png_atomic(image, png);
  } catch (const util::FileWriteError& e) {
    throw ScenarioEvalError(e.what());
  }
}

}  // namespace

int engine_threads(const ScenarioEvalOptions& o, int cores) {
  if (o.threads > 0) return o.threads;
  return o.shards > 1 ? std::max(1, cores / o.shards) : 0;
}

ScenarioEvalResult evaluate_scenarios(const ScenarioEvalOptions& o) {
  auto say = [&](const std::string& s) {
    if (o.on_message) o.on_message(s);
  };
  if (o.trials < 1) throw ScenarioEvalError("--trials must be at least 1");
  std::vector<const sim::Scenario*> scenarios;
  for (int id : o.scenarios) scenarios.push_back(&sim::scenario(id));
  // The methods: those asked for, or every one whose model exists.
  for (const auto& k : o.methods) table_ii_label(k);  // unknown keys are errors
  std::vector<std::string> methods;
  const bool all = o.methods.empty();
  for (const auto& m : table_ii_methods()) {
    const bool wanted = all || std::find(o.methods.begin(), o.methods.end(), m.key) != o.methods.end();
    if (!wanted) continue;
    if (is_learned_method(m.key) && o.model.empty()) {
      if (!all) throw ScenarioEvalError(m.table_ii_label + " is a learned method: give its model with --model RUN/model");
      say("skipping " + m.table_ii_label + ": a learned method needs --model RUN/model");
      continue;  // without a model, "all" means the rows that need none
    }
    if (is_learned_method(m.key) && !fs::exists(model_of(o, m.key) / "bundle.yaml")) {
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

  if (o.shards < 1 || o.shard < 0 || o.shard >= o.shards) {
    throw ScenarioEvalError("--shard " + std::to_string(o.shard) + "/" + std::to_string(o.shards) +
                            ": K/N with 0 <= K < N");
  }
  fs::create_directories(o.out);
  check_settings(o.out / "settings.txt", settings_of(o, methods));
  const fs::path csv = o.shards == 1 ? o.out / "results.csv"
                                     : o.out / ("results.shard" + std::to_string(o.shard) + "of" +
                                                std::to_string(o.shards) + ".csv");
  // Every results file in the folder: this run's and the other shards'.
  std::set<std::string> have;
  const auto read_all = [&] {
    std::vector<TrialResult> all;
    have.clear();
    for (const auto& file : results_files(o.out)) {
      for (auto& r : read_results(file)) {
        const auto key = trial_key(r.scenario, r.method, r.seed);
        if (have.count(key) || !fs::exists(trace_path(o.out, r.scenario, r.method, r.seed))) continue;
        have.insert(key);
        all.push_back(std::move(r));
      }
    }
    return all;
  };
  std::vector<TrialResult> done = read_all();
  // The trials in a fixed order; a shard takes every shards-th of them.
  const unsigned last_seed = o.first_seed + static_cast<unsigned>(o.trials);  // one past
  std::set<std::string> mine;
  int index = 0, todo = 0, missing = 0;
  for (const auto* s : scenarios) {
    for (const auto& m : methods) {
      for (unsigned seed = o.first_seed; seed < last_seed; ++seed, ++index) {
        const auto key = trial_key(s->id, m, seed);
        if (index % o.shards == o.shard) mine.insert(key);
        if (have.count(key)) continue;
        ++missing;
        todo += index % o.shards == o.shard;
      }
    }
  }
  const int total = static_cast<int>(scenarios.size() * methods.size()) * o.trials;
  if (missing < total) {
    say("continuing: " + std::to_string(total - missing) + " of " + std::to_string(total) + " trials already in " +
        o.out.string());
  }
  if (o.shards > 1) {
    say("shard " + std::to_string(o.shard) + "/" + std::to_string(o.shards) + ": " + std::to_string(mine.size()) +
        " of the " + std::to_string(total) + " trials, " + std::to_string(todo) + " of them to run");
  }

  PredefinedGaits gaits;
  std::optional<BaselineCalibration> calibration;
  std::map<std::string, gait::GaitParameters> labels;
  const int threads = engine_threads(o, static_cast<int>(std::max(1u, std::thread::hardware_concurrency())));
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
      auto engine = std::make_unique<EngineGaitSource>(model_of(o, method), threads);
      if (labels.empty()) labels = engine->labels();
      return engine;
    };
    for (const auto* s : scenarios) {
      for (unsigned seed = o.first_seed; seed < last_seed; ++seed) {
        const auto key = trial_key(s->id, method, seed);
        if (have.count(key) || !mine.count(key)) continue;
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
        line << "[" << (total - todo + ran) << "/" << total << "] scenario " << s->id << " " << table_ii_label(method)
             << " seed " << seed << ": " << (m.success ? "success" : m.failure_reason) << std::fixed
             << std::setprecision(1) << " at " << m.time_to_goal << " s, " << m.distance << " m (wall "
             << m.wall_seconds << " s, ETA " << std::setprecision(0) << elapsed / ran * (todo - ran) << " s)";
        say(line.str());
      }
    }
  }
  // The folder's trials of this evaluation's scenarios, methods and seeds (done holds each once).
  const auto in_scope = [&](const TrialResult& r) {
    return std::find(o.scenarios.begin(), o.scenarios.end(), r.scenario) != o.scenarios.end() &&
           std::find(methods.begin(), methods.end(), r.method) != methods.end() && r.seed >= o.first_seed &&
           r.seed < last_seed;
  };
  ScenarioEvalResult result;
  if (o.shards > 1) {
    done = read_all();  // the other shards may have finished meanwhile
    const auto present = std::count_if(done.begin(), done.end(), in_scope);
    if (present < total) {
      say("shard " + std::to_string(o.shard) + "/" + std::to_string(o.shards) + " is done; " + std::to_string(present) +
          " of " + std::to_string(total) + " trials are in " + o.out.string() +
          ": the table is written once every shard has finished (by the last, or by a run without --shard)");
      result.complete = false;
      result.trials = done;
      result.files.push_back(csv);
      return result;
    }
  }
  // Labels for the unseen-terrain report when every learned trial came from an earlier run.
  if (labels.empty()) {
    for (const auto& m : methods) {
      if (is_learned_method(m)) {
        labels = EngineGaitSource(model_of(o, m)).labels();
        break;
      }
    }
  }

  for (const auto& r : done) {
    if (in_scope(r)) result.trials.push_back(r);
  }
  result.files.push_back(csv);
  result.table_markdown = table_ii_markdown(result.trials, o.scenarios, methods);
  std::ostringstream table;
  table << "# Table II: closed-loop scenarios (simulator)\n\n" << o.trials << " trials per scenario and method, seeds "
        << o.first_seed << "-" << last_seed - 1
        << ". Success rate over all trials (successes/trials; 95 % Wilson interval); the other metrics are mean ± "
           "standard deviation over the successful trials only (– when none succeeded).\n\n"
        << result.table_markdown;
  write_text_atomically(o.out / "table.md", table.str());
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
      m.source = table_ii_label(method);
      const auto png = o.out / "trajectories" / ("scenario" + std::to_string(s->id) + "_" + method + ".png");
      sim::plot_trajectory(*s, m, png);
      result.files.push_back(png);
      traces.emplace_back(method, std::move(m.trace));
    }
    if (traces.empty()) continue;
    const auto png = o.out / ("gaits_scenario" + std::to_string(s->id) + ".png");
    write_png(util::render_grid({gait_panel(*s, traces, true), gait_panel(*s, traces, false)}, 1), png);
    result.files.push_back(png);
    // Over time for CROSS-GAiT (else the first learned method, else the oracle).
    auto first_trace = [&](const std::function<bool(const std::string&)>& wanted) -> const Traces::value_type* {
      for (const auto& t : traces) {
        if (wanted(t.first)) return &t;
      }
      return nullptr;
    };
    const auto* chosen = first_trace([](const std::string& key) { return key == kCrossGait; });
    if (!chosen) chosen = first_trace([](const std::string& key) { return is_learned_method(key); });
    if (!chosen) chosen = first_trace([](const std::string& key) { return key == "oracle"; });
    if (chosen) {
      const auto time_png = o.out / ("gait_over_time_scenario" + std::to_string(s->id) + ".png");
      write_png(time_panel(*s, chosen->first, chosen->second), time_png);
      result.files.push_back(time_png);
    }
  }
  result.unseen_markdown = unseen_markdown(result.trials, o.out, labels, methods);
  write_text_atomically(o.out / "unseen.md", "# Unseen terrains\n\n" + result.unseen_markdown);
  result.files.push_back(o.out / "unseen.md");
  return result;
}

}  // namespace crossgait::eval
