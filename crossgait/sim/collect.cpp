#include "crossgait/sim/collect.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <sstream>

#include "crossgait/data/ros1_bag_writer.h"
#include "crossgait/sim/scenario.h"
#include "crossgait/sim/simulator.h"
#include "crossgait/util/atomic_file.h"

namespace crossgait::sim {

TrialOutcome run_trial(const TrialSpec& spec, const SimConfig& config, bool camera,
                       const data::RecordingVisitor& sink) {
  const auto wall_start = std::chrono::steady_clock::now();
  TrialOutcome out;
  out.spec = spec;
  SimulatorOptions so;
  so.config = config;
  so.seed = spec.seed;
  so.camera = camera;
  const double total = config.settle_seconds + config.seconds_per_trial;
  const double length = spec.speed * total * 1.2 + 4;
  Simulator sim(single_terrain_course(spec.terrain, -2, length), so);

  // Eq. (6) channels from the joint-state instants (the latest IMU sample at each).
  std::vector<std::vector<double>> channels(6 + kJoints);
  data::ImuSample last_imu;
  bool have_imu = false;
  data::RecordingVisitor tap;
  tap.on_imu = [&](const data::ImuSample& s) {
    last_imu = s;
    have_imu = true;
    if (sink.on_imu) sink.on_imu(s);
  };
  tap.on_joints = [&](const data::JointStateSample& s) {
    if (have_imu && s.stamp >= config.settle_seconds) {
      for (int k = 0; k < 3; ++k) channels[k].push_back(last_imu.linear_acceleration[k]);
      for (int k = 0; k < 3; ++k) channels[3 + k].push_back(last_imu.angular_velocity[k]);
      for (int j = 0; j < kJoints; ++j) channels[6 + j].push_back(s.effort[j]);
    }
    if (sink.on_joints) sink.on_joints(s);
  };
  tap.on_camera = sink.on_camera;

  double settled_x = 0;
  bool settled = false;
  while (sim.time() < total) {
    const auto state = sim.state();
    if (!settled && state.time >= config.settle_seconds) settled = true, settled_x = state.position[0];
    sim.set_command({spec.gait.step_height, spec.gait.hip_splay, spec.speed, heading_command(state)});
    sim.step(tap);
    if (sim.fallen()) {
      out.fell = true;
      break;
    }
  }
  const auto end = sim.state();
  out.sim_seconds = end.time;
  const double walked = end.time - config.settle_seconds;
  out.mean_speed = settled && walked > 0 ? (end.position[0] - settled_x) / walked : 0;
  out.stalled = !out.fell && out.mean_speed < config.stall_fraction * spec.speed;
  if (!channels[0].empty()) {
    out.terms = gait::trial_terms(spec.terrain, spec.gait, channels);
  } else {
    out.terms.terrain = spec.terrain;
    out.terms.gait = spec.gait;
  }
  out.wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  return out;
}

namespace {

// same_world: every gait of a terrain walks one world (stones, ridges, look, lighting, sensor
// noise), so that the grid compares the gaits alone; else each trial draws its own, so that a
// dataset sees many worlds of each terrain.
std::vector<TrialSpec> grid_specs(const std::vector<std::string>& terrains, const SimConfig& config, unsigned seed,
                                  bool same_world) {
  std::vector<TrialSpec> specs;
  unsigned world = 0;
  for (const auto& t : terrains) {
    terrain(t);  // unknown names fail before any work
    ++world;
    for (double h : config.step_heights) {
      for (double s : config.hip_splays) {
        for (double v : config.speeds) {
          specs.push_back({t, {h, s}, v, seed * 100003u + (same_world ? world : static_cast<unsigned>(specs.size()))});
        }
      }
    }
  }
  return specs;
}

gait::LabelTable usable_labels(const std::vector<TrialOutcome>& trials, const CostConfig& weights) {
  std::vector<gait::TrialTerms> terms;
  for (const auto& t : trials) {
    if (t.usable() && t.terms.samples > 0) terms.push_back(t.terms);
  }
  if (terms.empty()) throw SimError("every trial fell or stalled: no gait cost can be computed");
  return gait::compute_labels(terms, weights);
}

std::string cm(double metres) {
  return std::to_string(static_cast<int>(std::lround(metres * 100)));
}

}  // namespace

GridResult evaluate_gait_grid(const std::vector<std::string>& terrains, const SimConfig& config,
                              const CostConfig& weights, unsigned seed,
                              const std::function<void(const GridProgress&)>& progress) {
  GridResult r;
  const auto specs = grid_specs(terrains, config, seed, /*same_world=*/true);
  for (const auto& spec : specs) {
    r.trials.push_back(run_trial(spec, config, false));
    if (progress) progress({r.trials.size(), specs.size(), &r.trials.back()});
  }
  r.table = usable_labels(r.trials, weights);
  return r;
}

CollectReport collect(const CollectOptions& o) {
  const auto wall_start = std::chrono::steady_clock::now();
  CollectReport report;
  const auto terrains = o.terrains.empty() ? training_terrain_names() : o.terrains;
  const auto specs = grid_specs(terrains, o.config, o.seed, /*same_world=*/false);
  std::error_code ec;
  std::filesystem::create_directories(o.out / "bags", ec);
  if (ec || ::access((o.out / "bags").c_str(), W_OK) != 0) {
    throw SimError(o.out.string() + ": cannot create or write the output folder (" + ec.message() +
                   "): choose a writable --out");
  }
  const data::TopicNames topics;
  std::ostringstream manifest;
  manifest << "# Written by crossgait sim collect: one recording per (terrain, gait, speed).\n"
           << "defaults:\n  topics: {camera: " << topics.camera << ", imu: " << topics.imu
           << ", joints: " << topics.joints << "}\nrecordings:\n";
  const double total = o.config.settle_seconds + o.config.seconds_per_trial;
  for (const auto& spec : specs) {
    const std::string name = spec.terrain + "_h" + cm(spec.gait.step_height) + "_s" + cm(spec.gait.hip_splay) +
                             "_v" + cm(spec.speed) + ".bag";
    const auto file = o.out / "bags" / name;
    TrialOutcome outcome;
    {
      data::Ros1BagWriter bag(file);
      double next_gait_stamp = 0;
      data::RecordingVisitor sink;
      sink.on_imu = [&](const data::ImuSample& s) { bag.write_imu(topics.imu, s); };
      sink.on_joints = [&](const data::JointStateSample& s) {
        bag.write_joints(topics.joints, s);
        if (s.stamp >= next_gait_stamp) {
          bag.write_gait("/gait_parameters", s.stamp, spec.gait.step_height, spec.gait.hip_splay);
          next_gait_stamp += 1.0 / o.config.gait_rate_hz;
        }
      };
      sink.on_camera = [&](data::CameraFrame&& f) { bag.write_camera(topics.camera, f, o.compressed_images); };
      outcome = run_trial(spec, o.config, true, sink);
      bag.close();
    }
    if (!outcome.fell) {
      ++report.written;
      manifest << "  - file: bags/" << name << "\n    terrain: " << spec.terrain << "\n    gait: {step_height: "
               << spec.gait.step_height << ", hip_splay: " << spec.gait.hip_splay << "}\n    time_range: ["
               << o.config.settle_seconds << ", " << total << "]\n";
      // A stalled walk is what the robot feels with its legs caught in this terrain: the model
      // must see it, but its cost is infinite, so it must never be the terrain's label.
      if (outcome.stalled) {
        manifest << "    gait_cost: false\n";
        ++report.stalled;
        report.stalled_trials.push_back(name);
      }
    } else {
      // A fall is no data of the terrain (the robot lies on it): no recording.
      std::filesystem::remove(file);
      ++report.skipped;
      report.skipped_trials.push_back(name + " (fell)");
    }
    report.grid.trials.push_back(outcome);
    if (o.progress) o.progress({report.grid.trials.size(), specs.size(), &report.grid.trials.back()});
  }
  for (const auto& t : terrains) {
    const bool any = std::any_of(report.grid.trials.begin(), report.grid.trials.end(),
                                 [&](const TrialOutcome& x) { return x.spec.terrain == t && x.usable(); });
    if (!any) throw SimError(t + ": every gait fell or stalled, so it has no gait label: nothing written to " + o.out.string());
  }
  report.manifest = o.out / "manifest.yaml";
  try {
    util::write_file_atomically(report.manifest, manifest.str());
  } catch (const util::FileWriteError& e) {
    throw SimError(e.what());
  }
  report.grid.table = usable_labels(report.grid.trials, o.weights);
  std::filesystem::create_directories(o.out / "labels");
  report.heatmaps = gait::draw_cost_heatmaps(report.grid.table, o.out / "labels");
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  return report;
}

}  // namespace crossgait::sim
