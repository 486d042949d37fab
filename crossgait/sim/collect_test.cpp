// Collection and the gait grid: terrains give different best gaits, bags and a manifest that
// import reads, stalled walks kept as data but never as labels, an unwritable --out.
#include "crossgait/sim/collect.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "crossgait/config/config.h"
#include "crossgait/data/importer.h"
#include "crossgait/data/manifest.h"
#include "crossgait/sim/terrain.h"

namespace crossgait::sim {
namespace {

TEST(SimTerrain, BestGaitsDifferAcrossTerrainsAndVegetationNeedsTheHighestSteps) {
  SimConfig c;
  c.seconds_per_trial = 4;
  c.settle_seconds = 1.5;
  c.speeds = {0.5};
  const auto terrains = training_terrain_names();
  auto r = evaluate_gait_grid(terrains, c, CostConfig{}, 0);
  std::set<std::pair<double, double>> distinct;
  double highest_elsewhere = 0;
  for (const auto& t : terrains) {
    ASSERT_TRUE(r.table.best.count(t)) << t << ": every gait fell or stalled";
    const auto& b = r.table.best.at(t);
    distinct.insert({b.step_height, b.hip_splay});
    if (t != "vegetation") highest_elsewhere = std::max(highest_elsewhere, b.step_height);
    std::cout << "  best on " << t << ": (" << b.step_height << ", " << b.hip_splay << ")\n";
  }
  EXPECT_GE(distinct.size(), 4u);
  EXPECT_GT(r.table.best.at("vegetation").step_height, highest_elsewhere);
  EXPECT_EQ(r.table.best.at("hard").step_height, 0.03);
  // Where the feet land at uneven heights, a wider stance steadies the torso (the paper's Fig. 3).
  EXPECT_GT(r.table.best.at("sand").hip_splay, r.table.best.at("hard").hip_splay);
  EXPECT_GT(r.table.best.at("pebbles").hip_splay, r.table.best.at("hard").hip_splay);
  // Low steps get stuck in the vegetation, never on hard ground.
  for (const auto& t : r.trials) {
    if (t.spec.terrain == "vegetation" && t.spec.gait.step_height == 0.03) {
      EXPECT_TRUE(t.stalled);
    }
    if (t.spec.terrain == "hard") {
      EXPECT_TRUE(t.usable()) << t.spec.gait.step_height << "," << t.spec.gait.hip_splay;
    }
  }
}

TEST(SimCollect, WritesBagsAndAManifestThatImportReads) {
  const auto dir = std::filesystem::temp_directory_path() / ("crossgait_sim_collect_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  CollectOptions o;
  o.out = dir;
  o.terrains = {"hard", "grass"};
  o.config.step_heights = {0.03};
  o.config.hip_splays = {0.05, 0.13};
  o.config.speeds = {0.5};
  o.config.settle_seconds = 1.0;
  o.config.seconds_per_trial = 5.0;
  o.boundary_seconds = 8.0;
  const auto report = collect(o);
  EXPECT_EQ(report.written, 4u);
  // A dataset sees a world per recording; the grid walks every gait of a terrain in one world.
  ASSERT_EQ(report.grid.trials.size(), 4u);
  EXPECT_NE(report.grid.trials[0].spec.seed, report.grid.trials[1].spec.seed);
  auto quick = o.config;
  quick.seconds_per_trial = 1.0;
  const auto grid = evaluate_gait_grid({"hard", "grass"}, quick, CostConfig{}, 0);
  ASSERT_EQ(grid.trials.size(), 4u);
  EXPECT_EQ(grid.trials[0].spec.seed, grid.trials[1].spec.seed);
  EXPECT_NE(grid.trials[1].spec.seed, grid.trials[2].spec.seed);  // another terrain, another world
  const auto manifest = data::load_manifest(report.manifest);
  // The boundary walk(s) of hard ground and grass: one per distinct label, each cut into ranges.
  EXPECT_GE(report.boundary_walks, 1u);
  EXPECT_GE(report.boundary_ranges, report.boundary_walks);
  ASSERT_EQ(manifest.recordings.size(), 4u + report.boundary_ranges);
  EXPECT_EQ(manifest.terrains(), (std::vector<std::string>{"hard", "grass"}));
  for (size_t i = 4; i < manifest.recordings.size(); ++i) {
    const auto& r = manifest.recordings[i];
    EXPECT_EQ(r.file.filename().string().rfind("boundary_hard_grass_", 0), 0u) << r.file;
    EXPECT_FALSE(r.gait_cost) << "a boundary walk is no trial of one terrain's gait cost";
    ASSERT_TRUE(r.split.has_value());
    EXPECT_EQ(*r.split, data::Split::kTrain);
    ASSERT_TRUE(r.time_range.has_value());
    EXPECT_GE(r.time_range->first, 4.0) << "a window needs 4 s of history";
    EXPECT_GE(r.time_range->second - r.time_range->first, 0.5);
    EXPECT_LE(r.time_range->second, o.config.settle_seconds + o.boundary_seconds + 0.1);
  }
  auto config = load_preset("small");
  const auto imported = data::import_dataset(manifest, dir / "dataset.h5", {config, {}});
  // Windows need 4 s of history: frames from 4 s to 6 s of each 6 s recording, at 20 Hz.
  EXPECT_GE(imported.windows, 4u * 30);
  for (const auto& r : imported.recordings) EXPECT_EQ(r.sync.joint_missing_effort, 0u) << r.file;
  // The labels come from the straight walks alone.
  for (const auto& [terrain, g] : report.grid.table.best) {
    EXPECT_EQ(imported.labels.best.at(terrain).step_height, g.step_height) << terrain;
    EXPECT_EQ(imported.labels.best.at(terrain).hip_splay, g.hip_splay) << terrain;
  }
  std::filesystem::remove_all(dir);
}

// A shard's errors, in one process (two shards at once are two processes: the simulator's
// OpenGL context is one per process; cli_test runs them).
TEST(SimCollect, AShardStopsWhenItsPeerNeverComesOrWalkedOtherTrials) {
  const auto root = std::filesystem::temp_directory_path() / ("crossgait_sim_shards_" + std::to_string(::getpid()));
  std::filesystem::remove_all(root);
  CollectOptions o;
  o.config.step_heights = {0.03};
  o.config.hip_splays = {0.05, 0.13};
  o.config.speeds = {0.5};
  o.config.settle_seconds = 1.0;
  // A shard whose peer never comes stops with an error naming the file it waited for.
  auto alone = o;
  alone.out = root;
  alone.terrains = {"hard"};
  alone.boundary_seconds = 0;
  alone.config.seconds_per_trial = 1.0;
  alone.shards = 2;
  alone.shard_wait_seconds = 1.0;
  try {
    collect(alone);
    FAIL() << "a shard went on without its peer";
  } catch (const SimError& e) {
    EXPECT_NE(std::string(e.what()).find((root / "outcomes.shard1of2.yaml").string()), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("--shard-wait"), std::string::npos) << e.what();
  }
  // A peer run with other options (another seed) is refused, not mixed in.
  auto other = alone;
  other.shard = 1;
  other.seed = 5;
  EXPECT_THROW(collect(other), SimError);  // it too waits in vain, but leaves its outcomes
  try {
    collect(alone);
    FAIL() << "a peer of another seed was mixed in";
  } catch (const SimError& e) {
    EXPECT_NE(std::string(e.what()).find("outcomes.shard1of2.yaml: walk 1"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("--seed"), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(root);
}

// A low step stalls in the vegetation: its recording is kept as vegetation data, marked as no
// gait-cost trial, so the label comes from the high step that got through; a terrain with only
// such recordings would have no label, which import refuses.
TEST(SimCollect, KeepsAStalledWalkAsDataButNeverAsALabel) {
  const auto dir = std::filesystem::temp_directory_path() / ("crossgait_sim_stall_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  CollectOptions o;
  o.out = dir;
  o.terrains = {"vegetation"};
  o.config.step_heights = {0.03, 0.21};
  o.config.hip_splays = {0.20};
  o.config.speeds = {0.5};
  o.config.settle_seconds = 1.0;
  o.config.seconds_per_trial = 5.0;
  const auto report = collect(o);
  ASSERT_EQ(report.written, 2u);
  EXPECT_EQ(report.stalled, 1u);
  EXPECT_EQ(report.skipped, 0u);
  const auto manifest = data::load_manifest(report.manifest);
  ASSERT_EQ(manifest.recordings.size(), 2u);
  EXPECT_EQ(manifest.recordings[0].gait.step_height, 0.03);
  EXPECT_FALSE(manifest.recordings[0].gait_cost);
  EXPECT_TRUE(manifest.recordings[1].gait_cost);
  auto config = load_preset("small");
  const auto imported = data::import_dataset(manifest, dir / "dataset.h5", {config, {}});
  ASSERT_EQ(imported.recordings.size(), 2u);
  EXPECT_GT(imported.recordings[0].windows, 0u) << "the stalled walk's windows are data";
  ASSERT_EQ(imported.labels.rows.size(), 1u);
  EXPECT_EQ(imported.labels.best.at("vegetation").step_height, 0.21);
  // Only the stalled walk: no label for the terrain, a clear error.
  std::ofstream(dir / "stalled_only.yaml") << "recordings:\n  - file: bags/" << manifest.recordings[0].file.filename().string()
                                            << "\n    terrain: vegetation\n    gait: {step_height: 0.03, hip_splay: 0.2}\n"
                                               "    gait_cost: false\n";
  try {
    data::import_dataset(data::load_manifest(dir / "stalled_only.yaml"), dir / "d2.h5", {config, {}});
    FAIL() << "a terrain without a gait-cost trial was imported";
  } catch (const data::RecordingError& e) {
    EXPECT_NE(std::string(e.what()).find("'vegetation' has no gait-cost trial"), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(dir);
}


// Hand-derived: vegetation (0.21, 0.17) outranks pebbles (0.03, 0.13) by its step, pebbles
// outranks hard ground (0.03, 0.05) by its splay, whichever of rear feet, torso or view holds it.
TEST(SimCollect, AStraddlingWindowBelongsToTheMostDemandingTerrainItTouches) {
  const std::map<std::string, gait::GaitParameters> labels{
      {"hard", {0.03, 0.05}}, {"pebbles", {0.03, 0.13}}, {"vegetation", {0.21, 0.17}}};
  EXPECT_EQ(demanding_terrain({0, "hard", "hard", "hard"}, labels), "hard");
  EXPECT_EQ(demanding_terrain({0, "hard", "vegetation", "hard"}, labels), "vegetation");  // seen ahead
  EXPECT_EQ(demanding_terrain({0, "hard", "hard", "vegetation"}, labels), "vegetation");  // rear feet in it
  EXPECT_EQ(demanding_terrain({0, "pebbles", "hard", "hard"}, labels), "pebbles");
  EXPECT_EQ(demanding_terrain({0, "concrete", "concrete", "concrete"}, labels), "hard");  // a look's name
  EXPECT_EQ(demanding_terrain({0, "sand", "sand", ""}, labels), "");                      // none labelled

  // Walking off vegetation onto hard ground at 0.5 m/s, asked every 0.5 s: the camera sees hard
  // ground from 2 s, the rear feet leave the vegetation at 4 s.
  std::vector<GaitQuery> path;
  for (int k = 0; k <= 16; ++k) {
    const double t = 0.5 * k;
    path.push_back({t, t < 3 ? "vegetation" : "hard", t < 2 ? "vegetation" : "hard", t < 4 ? "vegetation" : "hard"});
  }
  auto ranges = terrain_ranges(path, labels, 1.0, 0.5);
  ASSERT_EQ(ranges.size(), 2u);
  EXPECT_EQ(ranges[0].terrain, "vegetation");
  EXPECT_DOUBLE_EQ(ranges[0].begin, 1.0);  // nothing before `from`
  EXPECT_DOUBLE_EQ(ranges[0].end, 4.0);
  EXPECT_EQ(ranges[1].terrain, "hard");
  EXPECT_DOUBLE_EQ(ranges[1].begin, 4.0);
  EXPECT_DOUBLE_EQ(ranges[1].end, 8.0);
  // A stretch shorter than min_seconds is dropped.
  ranges = terrain_ranges(path, labels, 1.0, 3.5);
  ASSERT_EQ(ranges.size(), 1u);
  EXPECT_EQ(ranges[0].terrain, "hard");
}

TEST(SimCollect, AnUnwritableOutNamesTheFolder) {
  CollectOptions o;
  o.out = "/proc/crossgait_cannot_write_here";
  try {
    collect(o);
    FAIL();
  } catch (const SimError& e) {
    EXPECT_NE(std::string(e.what()).find("/proc/crossgait_cannot_write_here"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("writable --out"), std::string::npos);
  }
}

}  // namespace
}  // namespace crossgait::sim
