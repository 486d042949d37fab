// Simulator subcommands: sim collect (bags + manifest), sim grid (gait-cost grid, no camera),
// sim run (one scenario with a gait source, optional video and plot), sim bench.
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <iomanip>
#include <iostream>
#include <set>
#include <sstream>
#include <tuple>

#include "crossgait/cli/common.h"
#include "crossgait/config/config.h"
#include "crossgait/eval/engine_gait_source.h"
#include "crossgait/sim/collect.h"
#include "crossgait/sim/scenario.h"
#include "crossgait/sim/simulator.h"
#include "crossgait/util/atomic_file.h"

namespace crossgait::cli {

namespace {

// A status line on a terminal (rewritten in place), a line per trial otherwise.
class TrialProgressBar {
 public:
  TrialProgressBar() : tty_(::isatty(STDERR_FILENO) != 0), start_(std::chrono::steady_clock::now()) {}
  void operator()(const sim::GridProgress& p) {
    const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    const auto& t = *p.last;
    const int width = 24, filled = static_cast<int>(width * static_cast<double>(p.done) / p.total);
    const double eta = p.done ? seconds / p.done * (p.total - p.done) : 0;
    std::fprintf(stderr, "%s[%s%s] trial %zu/%zu  %-10s h %.2f s %.2f v %.1f: %.2f m/s%s  %.1f s  eta %.0f s%s",
                 tty_ ? "\r\033[K" : "", std::string(static_cast<size_t>(filled), '#').c_str(),
                 std::string(static_cast<size_t>(width - filled), '.').c_str(), p.done, p.total,
                 t.spec.terrain.c_str(), t.spec.gait.step_height, t.spec.gait.hip_splay, t.spec.speed, t.mean_speed,
                 t.fell ? " FELL" : t.stalled ? " STALLED" : "", t.wall_seconds, eta, tty_ ? "" : "\n");
    if (tty_ && p.done == p.total) std::fprintf(stderr, "\n");
  }

 private:
  bool tty_;
  std::chrono::steady_clock::time_point start_;
};

void print_table(const sim::GridResult& grid) {
  std::cout << "gait cost (eq. 6) per terrain; rows step height, columns hip splay; '-' fell or stalled:\n";
  for (const auto& terrain : grid.table.terrains) {
    std::cout << "  " << terrain << "\n    step\\splay";
    std::vector<double> splays, heights;
    for (const auto& t : grid.trials) {
      if (std::find(splays.begin(), splays.end(), t.spec.gait.hip_splay) == splays.end()) splays.push_back(t.spec.gait.hip_splay);
      if (std::find(heights.begin(), heights.end(), t.spec.gait.step_height) == heights.end()) heights.push_back(t.spec.gait.step_height);
    }
    for (double s : splays) std::cout << std::setw(8) << s;
    std::cout << "\n";
    for (double h : heights) {
      std::cout << "    " << std::setw(10) << h;
      for (double s : splays) {
        const gait::CostRow* row = nullptr;
        for (const auto& r : grid.table.rows) {
          if (r.terms.terrain == terrain && r.terms.gait.step_height == h && r.terms.gait.hip_splay == s) row = &r;
        }
        std::ostringstream cell;
        if (row) cell << std::fixed << std::setprecision(2) << row->cost << (row->chosen ? "*" : " ");
        else cell << "- ";
        std::cout << std::setw(8) << cell.str();
      }
      std::cout << "\n";
    }
    const auto& best = grid.table.best.at(terrain);
    std::cout << "    best: step height " << best.step_height << " m, hip splay " << best.hip_splay << " m\n";
  }
}

std::string gait_text(const gait::GaitParameters& g) {
  std::ostringstream s;
  s << "(" << g.step_height << ", " << g.hip_splay << ")";
  return s.str();
}

// The grid over several seeds: mean ± std of every cost, each terrain's best gait and whether it
// is clear of the seed-to-seed spread; also spread.csv in `out` if given.
void print_spread(const gait::CostSpread& spread, size_t seeds, const std::string& out) {
  std::cout << "\ncost over " << seeds << " seeds, mean ± std ('-': fell or stalled in some seed):\n";
  std::ostringstream csv;
  csv << "terrain,step_height_m,hip_splay_m,seeds,cost_mean,cost_std\n";
  for (const auto& t : spread.terrains) {
    std::vector<double> heights, splays;
    for (const auto& c : spread.cells) {
      if (c.terrain != t.terrain) continue;
      csv << c.terrain << "," << c.gait.step_height << "," << c.gait.hip_splay << "," << c.seeds << "," << c.mean << ","
          << c.std << "\n";
      if (std::find(heights.begin(), heights.end(), c.gait.step_height) == heights.end()) heights.push_back(c.gait.step_height);
      if (std::find(splays.begin(), splays.end(), c.gait.hip_splay) == splays.end()) splays.push_back(c.gait.hip_splay);
    }
    std::sort(heights.begin(), heights.end());
    std::sort(splays.begin(), splays.end());
    std::cout << "  " << t.terrain << "\n    step\\splay";
    for (double s : splays) std::cout << std::setw(13) << s;
    std::cout << "\n";
    for (double h : heights) {
      std::cout << "    " << std::setw(10) << h;
      for (double s : splays) {
        std::ostringstream cell;
        for (const auto& c : spread.cells) {
          if (c.terrain == t.terrain && c.gait.step_height == h && c.gait.hip_splay == s) {
            if (c.seeds == static_cast<int>(seeds)) {
              cell << std::fixed << std::setprecision(2) << c.mean << "±" << c.std;
            } else {
              cell << "-";
            }
          }
        }
        std::cout << std::setw(14) << (cell.str().empty() ? "-" : cell.str());
      }
      std::cout << "\n";
    }
    std::cout << "    best " << gait_text(t.best) << " at " << std::fixed << std::setprecision(3) << t.best_mean
              << ", runner-up " << gait_text(t.runner_up) << " at " << t.runner_up_mean << ": margin " << t.margin
              << (t.clear ? " > " : " <= ") << "its spread over the seeds " << t.margin_spread
              << (t.clear ? " (clear)" : " (NOT clear)") << ", cost spread " << t.spread
              << std::defaultfloat << "; per seed:";
    for (const auto& g : t.per_seed_best) std::cout << " " << gait_text(g);
    std::cout << "\n";
  }
  std::set<std::pair<double, double>> distinct;
  for (const auto& t : spread.terrains) distinct.insert({t.best.step_height, t.best.hip_splay});
  std::cout << distinct.size() << " distinct best gaits for " << spread.terrains.size() << " terrains\n";
  if (!out.empty()) {
    util::write_file_atomically(std::filesystem::path(out) / "spread.csv", csv.str());
    std::cout << "spread: " << (std::filesystem::path(out) / "spread.csv").string() << "\n";
  }
}

struct CommonSimOptions {
  double seconds = -1;
  std::vector<double> speeds;
  unsigned seed = 0;
  std::vector<std::string> terrains;
};

sim::SimConfig sim_config(const CommonSimOptions& o) {
  sim::SimConfig c;
  if (o.seconds > 0) c.seconds_per_trial = o.seconds;
  if (!o.speeds.empty()) c.speeds = o.speeds;
  for (double v : c.speeds) {
    if (!(v > 0 && v <= 1.5)) throw sim::SimError("--speeds: " + std::to_string(v) + " m/s is outside (0, 1.5]");
  }
  return c;
}

void add_common(CLI::App& cmd, CommonSimOptions& o) {
  cmd.add_option("--seconds", o.seconds, "Seconds of walking per (terrain, gait, speed) (default 8)")
      ->check(CLI::Range(1.0, 600.0));
  cmd.add_option("--speeds", o.speeds, "Forward speeds in m/s (default 0.3,0.6)")->delimiter(',');
  cmd.add_option("--seed", o.seed, "Seed of the worlds and the sensor noise (default 0)");
  cmd.add_option("--terrains", o.terrains, "Terrains (default: hard, grass, vegetation, sand, pebbles)")
      ->delimiter(',');
}

}  // namespace

void add_sim_commands(CLI::App& app) {
  auto* sim_cmd = app.add_subcommand("sim", "MuJoCo simulator: collect data, walk scenarios, benchmark");
  sim_cmd->require_subcommand(1);

  // sim collect
  auto* collect = sim_cmd->add_subcommand("collect", "Walk every (terrain, gait, speed); write ROS 1 bags (or ROS 2 MCAP) + manifest.yaml");
  auto co = std::make_shared<CommonSimOptions>();
  auto out = std::make_shared<std::string>();
  auto compressed = std::make_shared<bool>(false);
  add_common(*collect, *co);
  collect->add_option("--out", *out, "Output folder (bags/, manifest.yaml, labels/)")->required();
  collect->add_flag("--compressed", *compressed, "Store camera frames as PNG CompressedImage");
  auto boundary_seconds = std::make_shared<double>(sim::CollectOptions{}.boundary_seconds);
  collect->add_option("--boundary-seconds", *boundary_seconds,
                      "Seconds of each boundary walk (a course of alternating strips per pair of terrains, "
                      "walked with each one's label gait; 0: none; default 20)")
      ->check(CLI::Range(0.0, 600.0));
  auto format = std::make_shared<std::string>("bag");
  collect->add_option("--format", *format, "bag (ROS 1 bags) or mcap (ROS 2 bags: rosbag2's MCAP profile, zstd chunks)")
      ->check(CLI::IsMember({"bag", "mcap"}));
  auto shard = std::make_shared<std::string>();
  collect->add_option("--shard", *shard,
                      "K/N: walk every N-th trial from the K-th (0-based) into manifest.shardKofN.yaml, for N "
                      "processes or machines sharing --out; import takes all N manifests");
  auto shard_wait = std::make_shared<double>(sim::CollectOptions{}.shard_wait_seconds);
  collect->add_option("--shard-wait", *shard_wait,
                      "Seconds a shard waits for the others' straight walks (their outcomes.shard*.yaml in --out) "
                      "before its boundary walks (default 43200)")
      ->check(CLI::PositiveNumber);
  collect->callback([co, out, compressed, boundary_seconds, format, shard, shard_wait] {
    sim::CollectOptions o;
    o.out = *out;
    o.terrains = co->terrains;
    for (const auto& t : o.terrains) sim::terrain(t);
    o.config = sim_config(*co);
    o.seed = co->seed;
    o.compressed_images = *compressed;
    o.format = *format == "mcap" ? data::RecordingFormat::kMcap : data::RecordingFormat::kRos1Bag;
    o.boundary_seconds = *boundary_seconds;
    if (!shard->empty()) std::tie(o.shard, o.shards) = parse_shard(*shard);
    o.shard_wait_seconds = *shard_wait;
    o.waiting = [](const std::string& line) { std::cerr << line << "\n"; };
    TrialProgressBar bar;
    o.progress = std::ref(bar);
    auto r = sim::collect(o);
    print_table(r.grid);
    for (const auto& s : r.skipped_trials) std::cout << "skipped " << s << "\n";
    for (const auto& s : r.stalled_trials) std::cout << "stalled (kept as data, no gait-cost trial) " << s << "\n";
    for (const auto& s : r.truncated_trials) std::cout << "fell (kept up to 1 s before the fall) " << s << "\n";
    std::cout << "wrote " << r.written << " recordings (" << r.stalled << " of them stalled) and "
              << r.manifest.string() << " (" << r.skipped << " fell, skipped), " << r.boundary_walks
              << " boundary walks as " << r.boundary_ranges << " terrain ranges, in " << std::fixed << std::setprecision(1) << r.seconds << " s; heat maps "
              << (r.heatmaps.empty() ? "by shard 0 in " : "in ") << (std::filesystem::path(*out) / "labels").string() << "\n"
              << "next: crossgait import --manifest " << r.manifest.string()
              << (o.shards > 1 ? " --manifest ... (every shard's)" : "") << " --out dataset.h5\n";
  });

  // sim grid
  auto* grid = sim_cmd->add_subcommand("grid", "Gait-cost grid per terrain without the camera (fast), heat maps");
  auto go = std::make_shared<CommonSimOptions>();
  auto grid_out = std::make_shared<std::string>();
  auto grid_seeds = std::make_shared<int>(1);
  add_common(*grid, *go);
  grid->add_option("--out", *grid_out, "Folder for the heat maps, costs_seed<N>.csv (every term) and spread.csv");
  grid->add_option("--seeds", *grid_seeds,
                   "Repeat the grid on seeds SEED .. SEED+N-1 and report each cost's spread over them (default 1)")
      ->check(CLI::Range(1, 100));
  grid->callback([go, grid_out, grid_seeds] {
    const auto terrains = go->terrains.empty() ? sim::training_terrain_names() : go->terrains;
    if (!grid_out->empty()) std::filesystem::create_directories(*grid_out);
    std::vector<gait::LabelTable> tables;
    for (int k = 0; k < *grid_seeds; ++k) {
      const unsigned seed = go->seed + static_cast<unsigned>(k);
      if (*grid_seeds > 1) std::cerr << "seed " << seed << "\n";
      TrialProgressBar bar;
      auto r = sim::evaluate_gait_grid(terrains, sim_config(*go), CostConfig{}, seed, std::ref(bar));
      if (k == 0) {
        if (*grid_seeds > 1) std::cout << "seed " << seed << ": ";
        print_table(r);
        if (!grid_out->empty()) {
          auto files = gait::draw_cost_heatmaps(r.table, *grid_out);
          std::cout << "heat maps (seed " << seed << "): " << files.back().string() << "\n";
        }
      }
      if (!grid_out->empty()) {
        util::write_file_atomically(std::filesystem::path(*grid_out) / ("costs_seed" + std::to_string(seed) + ".csv"),
                                    gait::label_table_csv(r.table));
      }
      tables.push_back(std::move(r.table));
    }
    if (tables.size() > 1) print_spread(gait::cost_spread(tables), tables.size(), *grid_out);
  });

  // sim run
  auto* run = sim_cmd->add_subcommand("run", "Walk one of the paper's scenarios with a gait source");
  struct RunArgs {
    int scenario = 1;
    std::string gait, video, plot, model;
    bool oracle = false;
    unsigned seed = 0;
    double speed = 0.5;
  };
  auto ra = std::make_shared<RunArgs>();
  run->add_option("--scenario", ra->scenario, "Scenario 1-4 (paper section V-D)")->required();
  run->add_option("--gait", ra->gait, "Fixed gait STEP_HEIGHT,HIP_SPLAY in m, e.g. 0.21,0.05");
  run->add_flag("--oracle", ra->oracle, "Terrain oracle: each terrain's best gait from the grid");
  run->add_option("--model", ra->model, "A trained model bundle (RUN/model): the runtime engine picks the gait");
  run->add_option("--seed", ra->seed, "Seed (default 0)");
  run->add_option("--speed", ra->speed, "Forward speed command, m/s (default 0.5)")->check(CLI::Range(0.05, 1.5));
  run->add_option("--video", ra->video, "Write a video of the run (.mp4)");
  run->add_option("--plot", ra->plot, "Write a top-down trajectory plot (.png)");
  run->callback([ra] {
    const auto& scenario = sim::scenario(ra->scenario);
    std::unique_ptr<sim::GaitSource> source;
    if (!ra->model.empty()) {
      source = std::make_unique<eval::EngineGaitSource>(ra->model);
    } else if (ra->oracle) {
      source = std::make_unique<sim::TerrainOracleGait>(sim::default_oracle_table(), gait::GaitParameters{0.12, 0.09});
    } else if (!ra->gait.empty()) {
      source = std::make_unique<sim::FixedGait>(sim::parse_gait(ra->gait));
    } else {
      throw sim::SimError("sim run: give --gait H,S (e.g. --gait 0.21,0.05), --oracle or --model RUN/model");
    }
    sim::RunOptions o;
    o.seed = ra->seed;
    o.forward_speed = ra->speed;
    o.video = ra->video;
    auto m = sim::run_scenario(scenario, *source, o);
    std::cout << "scenario " << scenario.id << " (" << scenario.description << "), " << m.source << ": "
              << (m.success ? "SUCCESS" : "FAILED (" + m.failure_reason + ")") << "\n"
              << std::fixed << std::setprecision(2) << "  time " << m.time_to_goal << " s, progress " << m.distance
              << " m of " << scenario.goal_x - scenario.start_x << " m\n  cumulative joint effort "
              << m.cumulative_joint_effort << " N m s\n  RMS IMU energy density " << m.rms_imu_energy_density
              << "\n  wall " << m.wall_seconds << " s (" << m.sim_seconds / std::max(m.wall_seconds, 1e-9)
              << "x real time)\n";
    if (!ra->video.empty()) std::cout << "  video: " << ra->video << "\n";
    if (!ra->plot.empty()) {
      sim::plot_trajectory(scenario, m, ra->plot);
      std::cout << "  plot: " << ra->plot << "\n";
    }
  });

  // sim bench
  auto* bench = sim_cmd->add_subcommand(
      "bench",
      "Per terrain: physics steps per second, then walks with the camera at its rate (the whole frame, and the "
      "crop the engine reads), and camera frames/s");
  bench->callback([] {
    sim::SimConfig c;
    const int steps = 2500;
    // What the engine reads of a frame (both presets), and so what Table II's camera draws.
    const int crop = VisionConfig{}.crop;
    // A walk of `steps` with the robot trotting: seconds of wall time per simulated second.
    auto walk = [&](const std::string& terrain, bool camera, int camera_crop, int& frames) {
      sim::SimulatorOptions so;
      so.camera = camera;
      so.camera_crop = camera_crop;
      sim::Simulator s(sim::single_terrain_course(terrain, -2, 8), so);
      s.set_command({0.12, 0.09, 0.5, 0});
      data::RecordingVisitor sink;
      frames = 0;
      if (camera) sink.on_camera = [&](data::CameraFrame&&) { ++frames; };
      const auto start = std::chrono::steady_clock::now();
      for (int i = 0; i < steps; ++i) s.step(sink);
      return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() / (steps * c.dt);
    };
    std::cout << "x real time (simulated seconds per wall second); the camera at " << c.camera_rate_hz
              << " Hz, drawing its whole " << c.camera_width << "x" << c.camera_height << " frame or only the "
              << crop << " px crop the engine reads (Table II)\n"
              << "terrain      physics steps/s  physics alone   whole frame  frames/s   crop " << crop
              << "  frames/s\n";
    const double target = 10;
    std::vector<std::string> met, missed;
    for (const auto& t : sim::terrain_names()) {
      int frames = 0, crop_frames = 0;
      const double physics = walk(t, false, 0, frames);
      const double whole = walk(t, true, 0, frames);
      const double cropped = walk(t, true, crop, crop_frames);
      // The camera's share of a walk: its frames over the time they added.
      auto fps = [&](double with_camera, int n) { return n / std::max(1e-9, (with_camera - physics) * steps * c.dt); };
      std::cout << std::left << std::setw(12) << t << std::right << std::fixed << std::setprecision(0) << std::setw(16)
                << 1.0 / (physics * c.dt) << std::setw(15) << std::setprecision(1) << 1.0 / physics << std::setw(14)
                << 1.0 / whole << std::setw(10) << std::setprecision(0) << fps(whole, frames) << std::setw(11)
                << std::setprecision(1) << 1.0 / cropped << std::setw(10) << std::setprecision(0)
                << fps(cropped, crop_frames) << "\n";
      std::ostringstream entry;
      entry << t << " " << std::fixed << std::setprecision(1) << 1.0 / cropped << "x";
      (1.0 / cropped >= target ? met : missed).push_back(entry.str());
    }
    auto join = [](const std::vector<std::string>& v) {
      std::string out;
      for (const auto& x : v) out += (out.empty() ? "" : ", ") + x;
      return out.empty() ? std::string("none") : out;
    };
    std::cout << "target >= " << std::setprecision(0) << target << "x real time with the camera as Table II draws it: met on "
              << met.size() << " of " << met.size() + missed.size() << " terrains (" << join(met) << "); not on "
              << join(missed) << "\n";
  });
}

}  // namespace crossgait::cli
