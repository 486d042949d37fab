#include "crossgait/sim/collect.h"

#include <unistd.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <fstream>
#include <iomanip>
#include <set>
#include <sstream>
#include <thread>

#include <yaml-cpp/yaml.h>

#include "crossgait/data/recording_writer.h"
#include "crossgait/data/synchroniser.h"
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
  Simulator sim(spec.course.patches.empty() ? single_terrain_course(spec.terrain, -2, length) : spec.course, so);
  const int gait_every = std::max(1, static_cast<int>(std::lround(1.0 / (config.gait_rate_hz * config.dt))));

  // Eq. (6) terms from the streams resampled as `crossgait import` resamples them (25 Hz, the
  // model's rate), so that this table and the imported dataset's labels agree.
  data::ProprioceptionTrack track(data::SyncOptions{});
  data::RecordingVisitor tap;
  tap.on_imu = [&](const data::ImuSample& s) {
    track.add_imu(s);
    if (sink.on_imu) sink.on_imu(s);
  };
  tap.on_joints = [&](const data::JointStateSample& s) {
    track.add_joints(s);
    if (sink.on_joints) sink.on_joints(s);
  };
  tap.on_camera = sink.on_camera;

  double settled_x = 0;
  bool settled = false;
  ProgressWatch progress(sim.state().position[0], 0.3);  // for stop_when_stuck
  const bool crosses_terrains = !spec.course.patches.empty();  // only such walks are cut by path
  for (long step = 0; sim.time() < total; ++step) {
    const auto state = sim.state();
    if (crosses_terrains && step % gait_every == 0) out.path.push_back(terrain_query(sim));
    if (!settled && state.time >= config.settle_seconds) settled = true, settled_x = state.position[0];
    sim.set_command({spec.gait.step_height, spec.gait.hip_splay, spec.speed, heading_command(state)});
    sim.step(tap);
    if (sim.fallen()) {
      out.fell = true;
      break;
    }
    const auto now = sim.state();
    progress.update(now.position[0], now.time);
    if (spec.stop_when_stuck > 0 && progress.seconds_without_progress(now.time) > spec.stop_when_stuck) break;
  }
  const auto end = sim.state();
  out.sim_seconds = end.time;
  const double walked = end.time - config.settle_seconds;
  out.mean_speed = settled && walked > 0 ? (end.position[0] - settled_x) / walked : 0;
  out.stalled = !out.fell && out.mean_speed < config.stall_fraction * spec.speed;
  track.finish();
  const auto series = track.report().imu_messages && track.report().joint_messages
                          ? track.resample(track.start() + config.settle_seconds, std::min(track.end(), track.start() + total))
                          : std::vector<std::vector<double>>{};
  if (!series.empty() && series[0].size() >= 2) {
    out.terms = gait::trial_terms(spec.terrain, spec.gait, series);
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
          specs.push_back({t, {h, s}, v, seed * 100003u + (same_world ? world : static_cast<unsigned>(specs.size())), {}});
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

// A course per pair of terrains (in the given order): strips of strip_length alternating
// between the two, the first under the start. The walk with the second terrain's gait starts on
// the second terrain, so each walk first meets the other terrain with its own gait.
std::vector<std::pair<TrialSpec, std::array<std::string, 2>>> boundary_walk_specs(
    const std::vector<std::string>& terrains, const CollectOptions& o) {
  std::vector<std::pair<TrialSpec, std::array<std::string, 2>>> out;
  if (!(o.boundary_seconds > 0) || terrains.size() < 2) return out;
  const double speed = o.config.speeds.empty() ? 0.5 : o.config.speeds.front();
  unsigned world = 0;
  for (size_t i = 0; i < terrains.size(); ++i) {
    for (size_t j = i + 1; j < terrains.size(); ++j) {
      TrialSpec spec;
      spec.terrain = terrains[i] + "/" + terrains[j];
      spec.speed = speed;
      spec.seed = o.seed * 100003u + 50000u + 2 * static_cast<unsigned>(o.boundary_repeats) * world++;
      out.push_back({spec, {terrains[i], terrains[j]}});
    }
  }
  return out;
}

// The alternating strips of a boundary walk that starts on `first`.
Course strip_course(const std::string& first, const std::string& second, double strip, double length) {
  Course c;
  double x = -2;
  for (int k = 0; x < length; ++k) {
    // The first boundary 2 m past the start: the camera sees it after the first 4 s of history.
    const double end = k == 0 ? std::max(strip, 2.0) : x + strip;
    c.patches.push_back({k % 2 == 0 ? first : second, x, std::min(end, length), -1});
    x = end;
  }
  return c;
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

std::string demanding_terrain(const GaitQuery& where, const std::map<std::string, gait::GaitParameters>& labels) {
  std::string best;
  for (const auto* name : {&where.terrain_behind, &where.terrain, &where.terrain_ahead}) {
    if (name->empty()) continue;
    const auto it = find_terrain_entry(labels, *name);
    if (it == labels.end()) continue;
    if (best.empty()) {
      best = it->first;
      continue;
    }
    const auto& a = it->second;
    const auto& b = labels.at(best);
    if (a.step_height > b.step_height || (a.step_height == b.step_height && a.hip_splay > b.hip_splay)) {
      best = it->first;
    }
  }
  return best;
}

std::vector<TerrainRange> terrain_ranges(const std::vector<GaitQuery>& path,
                                         const std::map<std::string, gait::GaitParameters>& labels, double from,
                                         double min_seconds) {
  std::vector<TerrainRange> runs;
  for (size_t i = 0; i < path.size(); ++i) {
    const double end = i + 1 < path.size() ? path[i + 1].stamp : path[i].stamp;
    if (end <= from) continue;
    const auto t = demanding_terrain(path[i], labels);
    if (!runs.empty() && runs.back().terrain == t) {
      runs.back().end = end;
    } else {
      runs.push_back({t, std::max(from, path[i].stamp), end});
    }
  }
  std::vector<TerrainRange> kept;
  for (const auto& r : runs) {
    if (!r.terrain.empty() && r.end - r.begin >= min_seconds) kept.push_back(r);
  }
  return kept;
}

namespace {

std::string straight_walk_name(const TrialSpec& spec, data::RecordingFormat format) {
  return spec.terrain + "_h" + cm(spec.gait.step_height) + "_s" + cm(spec.gait.hip_splay) + "_v" + cm(spec.speed) +
         data::recording_extension(format);
}

std::filesystem::path shard_file(const std::filesystem::path& out, const std::string& stem, int shard, int shards) {
  return out / (stem + ".shard" + std::to_string(shard) + "of" + std::to_string(shards) + ".yaml");
}

// Shard `shard` of `shards` walks every shards-th walk of a list, from the shard-th.
bool in_shard(size_t index, int shard, int shards) {
  return static_cast<int>(index % static_cast<size_t>(shards)) == shard;
}
size_t walks_in_shard(size_t walks, int shard, int shards) {
  size_t n = 0;
  for (size_t i = 0; i < walks; ++i) n += in_shard(i, shard, shards);
  return n;
}

void write_or_throw(const std::filesystem::path& file, const std::string& text) {
  try {
    util::write_file_atomically(file, text);
  } catch (const util::FileWriteError& e) {
    throw SimError(e.what());
  }
}

constexpr int kOutcomesFormatVersion = 1;

// A shard's straight walks, as much as the label table and the report need: exact doubles, so
// that every shard computes the same table as one process would.
void write_outcomes(const std::filesystem::path& file, const std::map<size_t, TrialOutcome>& outcomes,
                    const CollectOptions& o) {
  std::ostringstream y;
  y << std::setprecision(17) << "# Written by crossgait sim collect --shard " << o.shard << "/" << o.shards
    << ": this shard's straight walks, read by the other shards for the label table.\nformat_version: "
    << kOutcomesFormatVersion << "\nshard: " << o.shard << "\nshards: " << o.shards << "\ntrials:\n";
  for (const auto& [index, t] : outcomes) {
    y << "  - {index: " << index << ", file: " << straight_walk_name(t.spec, o.format) << ", seed: " << t.spec.seed
      << ", fell: " << (t.fell ? "true" : "false") << ", stalled: " << (t.stalled ? "true" : "false")
      << ", mean_speed: " << t.mean_speed << ", angular_velocity_rms: " << t.terms.angular_velocity_rms
      << ", vertical_acceleration_rms: " << t.terms.vertical_acceleration_rms
      << ", joint_effort_rms: " << t.terms.joint_effort_rms << ", samples: " << t.terms.samples
      << ", sim_seconds: " << t.sim_seconds << ", wall_seconds: " << t.wall_seconds << "}\n";
  }
  write_or_throw(file, y.str());
}

// Another shard's outcomes, checked against the walks this shard's options give it.
std::map<size_t, TrialOutcome> read_outcomes(const std::filesystem::path& file, int shard,
                                             const std::vector<TrialSpec>& specs, const CollectOptions& o) {
  const std::string fix = ": run every shard with the same options (--terrains, gaits, speeds, --seed, --format) and --out";
  std::map<size_t, TrialOutcome> out;
  try {
    const auto root = YAML::LoadFile(file.string());
    if (!root["format_version"] || root["format_version"].as<int>() != kOutcomesFormatVersion) {
      throw SimError(file.string() + ": format_version is not " + std::to_string(kOutcomesFormatVersion) +
                     ": it was written by another crossgait; collect that shard again");
    }
    if (root["shards"].as<int>() != o.shards || root["shard"].as<int>() != shard) {
      throw SimError(file.string() + ": written by shard " + root["shard"].as<std::string>() + "/" +
                     root["shards"].as<std::string>() + fix);
    }
    for (const auto& n : root["trials"]) {
      const auto index = n["index"].as<size_t>();
      if (index >= specs.size() || !in_shard(index, shard, o.shards) ||
          n["seed"].as<unsigned>() != specs[index].seed ||
          n["file"].as<std::string>() != straight_walk_name(specs[index], o.format)) {
        throw SimError(file.string() + ": walk " + n["index"].as<std::string>() + " (" + n["file"].as<std::string>() +
                       ") is not this collection's" + fix);
      }
      TrialOutcome t;
      t.spec = specs[index];
      t.fell = n["fell"].as<bool>();
      t.stalled = n["stalled"].as<bool>();
      t.mean_speed = n["mean_speed"].as<double>();
      t.terms.terrain = t.spec.terrain;
      t.terms.gait = t.spec.gait;
      t.terms.angular_velocity_rms = n["angular_velocity_rms"].as<double>();
      t.terms.vertical_acceleration_rms = n["vertical_acceleration_rms"].as<double>();
      t.terms.joint_effort_rms = n["joint_effort_rms"].as<double>();
      t.terms.samples = n["samples"].as<uint64_t>();
      t.sim_seconds = n["sim_seconds"].as<double>();
      t.wall_seconds = n["wall_seconds"].as<double>();
      out[index] = t;
    }
  } catch (const YAML::Exception& e) {
    throw SimError(file.string() + ": unreadable (" + e.msg + "): collect that shard again");
  }
  const size_t expected = walks_in_shard(specs.size(), shard, o.shards);
  if (out.size() != expected) {
    throw SimError(file.string() + ": holds " + std::to_string(out.size()) + " walks, not " + std::to_string(expected) + fix);
  }
  return out;
}

// Waits until every other shard's outcomes are in `out`, and returns them with this shard's.
std::map<size_t, TrialOutcome> gather_outcomes(std::map<size_t, TrialOutcome> all, const std::vector<TrialSpec>& specs,
                                               const CollectOptions& o) {
  const auto start = std::chrono::steady_clock::now();
  std::set<int> missing;
  for (int k = 0; k < o.shards; ++k) {
    if (k != o.shard) missing.insert(k);
  }
  double next_word = 0;
  while (!missing.empty()) {
    for (auto it = missing.begin(); it != missing.end();) {
      const auto file = shard_file(o.out, "outcomes", *it, o.shards);
      if (std::filesystem::exists(file)) {
        all.merge(read_outcomes(file, *it, specs, o));
        it = missing.erase(it);
      } else {
        ++it;
      }
    }
    if (missing.empty()) break;
    const double waited = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    std::string names;
    for (int k : missing) names += (names.empty() ? "" : ", ") + shard_file(o.out, "outcomes", k, o.shards).string();
    if (waited > o.shard_wait_seconds) {
      throw SimError("shard " + std::to_string(o.shard) + "/" + std::to_string(o.shards) + ": after " +
                     std::to_string(static_cast<long>(waited)) + " s, still no " + names +
                     ": start the missing shards with the same options and --out (a folder every shard can "
                     "write, or copy their outcomes files in), or raise --shard-wait");
    }
    if (waited >= next_word) {
      if (o.waiting) o.waiting("shard " + std::to_string(o.shard) + "/" + std::to_string(o.shards) +
                               ": straight walks done; waiting for the other shards' (" + names + ")");
      next_word = waited + 60;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
  }
  return all;
}

}  // namespace

CollectReport collect(const CollectOptions& o) {
  const auto wall_start = std::chrono::steady_clock::now();
  if (o.shards < 1 || o.shard < 0 || o.shard >= o.shards) {
    throw SimError("--shard " + std::to_string(o.shard) + "/" + std::to_string(o.shards) +
                   ": expected K/N with 0 <= K < N");
  }
  CollectReport report;
  const auto terrains = o.terrains.empty() ? training_terrain_names() : o.terrains;
  const auto specs = grid_specs(terrains, o.config, o.seed, /*same_world=*/false);
  std::error_code ec;
  std::filesystem::create_directories(o.out / "bags", ec);
  if (ec || ::access((o.out / "bags").c_str(), W_OK) != 0) {
    throw SimError(o.out.string() + ": cannot create or write the output folder (" + ec.message() +
                   "): choose a writable --out");
  }
  const bool sharded = o.shards > 1;
  const auto is_mine = [&](size_t index) { return in_shard(index, o.shard, o.shards); };
  if (sharded) std::filesystem::remove(shard_file(o.out, "outcomes", o.shard, o.shards), ec);  // an earlier run's
  const data::TopicNames topics;
  std::ostringstream manifest;
  manifest << "# Written by crossgait sim collect: one recording per (terrain, gait, speed).\n";
  if (sharded) {
    manifest << "# Shard " << o.shard << " of " << o.shards << " (every " << o.shards
             << "-th walk): import it together with the other shards' manifests, e.g.\n"
             << "#   crossgait import --manifest manifest.shard0of" << o.shards << ".yaml ... --manifest manifest.shard"
             << o.shards - 1 << "of" << o.shards << ".yaml --out dataset.h5\n";
  }
  manifest << "defaults:\n  topics: {camera: " << topics.camera << ", imu: " << topics.imu
           << ", joints: " << topics.joints << "}\nrecordings:\n";
  const double total = o.config.settle_seconds + o.config.seconds_per_trial;
  // One walk into one bag, the gait on its own topic too.
  auto record = [&](const TrialSpec& spec, const SimConfig& config, const std::filesystem::path& file) {
    const auto writer = data::open_recording_writer(file, o.format);
    auto& bag = *writer;
    double next_gait_stamp = 0;
    data::RecordingVisitor sink;
    sink.on_imu = [&](const data::ImuSample& s) { bag.write_imu(topics.imu, s); };
    sink.on_joints = [&](const data::JointStateSample& s) {
      bag.write_joints(topics.joints, s);
      if (s.stamp >= next_gait_stamp) {
        bag.write_gait("/gait_parameters", s.stamp, spec.gait.step_height, spec.gait.hip_splay);
        next_gait_stamp += 1.0 / config.gait_rate_hz;
      }
    };
    sink.on_camera = [&](data::CameraFrame&& f) { bag.write_camera(topics.camera, f, o.compressed_images); };
    auto outcome = run_trial(spec, config, true, sink);
    bag.close();
    return outcome;
  };
  const auto boundary_specs = boundary_walk_specs(terrains, o);
  const size_t boundary_count = boundary_specs.size() * 2 * static_cast<size_t>(o.boundary_repeats);
  // The straight walks and the boundary walks are each dealt out from the shard-th.
  const size_t my_walks =
      walks_in_shard(specs.size(), o.shard, o.shards) + walks_in_shard(boundary_count, o.shard, o.shards);
  size_t done = 0;
  std::map<size_t, TrialOutcome> outcomes;  // by index in specs
  for (size_t index = 0; index < specs.size(); ++index) {
    if (!is_mine(index)) continue;
    const auto& spec = specs[index];
    const std::string name = straight_walk_name(spec, o.format);
    const auto file = o.out / "bags" / name;
    const TrialOutcome outcome = record(spec, o.config, file);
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
    const auto& kept = outcomes[index] = outcome;
    if (o.progress) o.progress({++done, my_walks, &kept});
  }
  if (sharded) {
    write_outcomes(shard_file(o.out, "outcomes", o.shard, o.shards), outcomes, o);
    outcomes = gather_outcomes(std::move(outcomes), specs, o);
  }
  for (auto& [index, t] : outcomes) report.grid.trials.push_back(std::move(t));
  for (const auto& t : terrains) {
    const bool any = std::any_of(report.grid.trials.begin(), report.grid.trials.end(),
                                 [&](const TrialOutcome& x) { return x.spec.terrain == t && x.usable(); });
    if (!any) throw SimError(t + ": every gait fell or stalled, so it has no gait label: nothing written to " + o.out.string());
  }
  report.grid.table = usable_labels(report.grid.trials, o.weights);

  // Boundary walks, each with the label gait of one of its two terrains: the robot meets the
  // other terrain with a gait that is not yet its own, as a learned source does until it adapts.
  auto boundary_config = o.config;
  boundary_config.seconds_per_trial = o.boundary_seconds;
  size_t boundary_index = 0;  // over every shard's boundary walks, skipped ones included
  for (const auto& course_spec : boundary_specs) {
    std::vector<gait::GaitParameters> gaits;
    for (const auto& t : course_spec.second) {
      const auto& g = report.grid.table.best.at(t);
      if (std::none_of(gaits.begin(), gaits.end(), [&](const gait::GaitParameters& x) {
            return x.step_height == g.step_height && x.hip_splay == g.hip_splay;
          })) {
        gaits.push_back(g);
      }
    }
    for (size_t w = 0; w < 2 * static_cast<size_t>(o.boundary_repeats); ++w) {
      const size_t k = w % 2, repeat = w / 2;
      if (!is_mine(boundary_index++)) continue;
      ++done;
      if (k >= gaits.size()) continue;  // both terrains share a label: one walk
      auto spec = course_spec.first;
      spec.gait = gaits[k];
      spec.seed += static_cast<unsigned>(w);
      // Legs caught with a gait too low: the straight walks hold plenty of that already.
      spec.stop_when_stuck = 3;
      const auto& [a, b] = course_spec.second;
      spec.course = strip_course(k == 0 ? a : b, k == 0 ? b : a, o.strip_length,
                                 spec.speed * boundary_config.seconds_per_trial * 1.2 + 6);
      const std::string name = "boundary_" + a + "_" + b + "_h" + cm(spec.gait.step_height) + "_s" +
                               cm(spec.gait.hip_splay) + (repeat ? "_" + std::to_string(repeat + 1) : "") +
                               data::recording_extension(o.format);
      const auto file = o.out / "bags" / name;
      auto outcome = record(spec, boundary_config, file);
      if (o.progress) o.progress({done, my_walks, &outcome});
      // A walk that fell is data up to a second before the fall (then the robot is going down).
      if (outcome.fell) {
        while (!outcome.path.empty() && outcome.path.back().stamp > outcome.sim_seconds - 1.0) outcome.path.pop_back();
      }
      // A window needs 4 s of history (the model's time series); a range needs 10 frames.
      const auto ranges = terrain_ranges(outcome.path, report.grid.table.best,
                                         std::max(o.config.settle_seconds, 4.0), 0.5);
      if (ranges.empty()) {
        std::filesystem::remove(file);
        if (outcome.fell) {
          ++report.skipped;
          report.skipped_trials.push_back(name + " (fell)");
        }
        continue;
      }
      if (outcome.fell) report.truncated_trials.push_back(name);
      ++report.boundary_walks;
      for (const auto& r : ranges) {
        ++report.boundary_ranges;
        manifest << "  - file: bags/" << name << "\n    terrain: " << r.terrain << "\n    gait: {step_height: "
                 << spec.gait.step_height << ", hip_splay: " << spec.gait.hip_splay << "}\n    time_range: ["
                 << r.begin << ", " << r.end << "]\n    split: train\n    gait_cost: false\n";
      }
    }
  }

  report.manifest = sharded ? shard_file(o.out, "manifest", o.shard, o.shards) : o.out / "manifest.yaml";
  write_or_throw(report.manifest, manifest.str());
  if (o.shard == 0) {  // one writer: every shard has the same table
    std::filesystem::create_directories(o.out / "labels");
    report.heatmaps = gait::draw_cost_heatmaps(report.grid.table, o.out / "labels");
  }
  report.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  return report;
}

}  // namespace crossgait::sim
