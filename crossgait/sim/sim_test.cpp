// Simulator tests: kinematics against MuJoCo's own forward kinematics, statics against a hand
// estimate, the gait parameters' visible effect, the terrain effect on the gait cost,
// determinism, collection through `import`, and the error messages.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <filesystem>
#include <numeric>
#include <set>

#include "crossgait/config/config.h"
#include "crossgait/data/importer.h"
#include "crossgait/data/manifest.h"
#include "crossgait/sim/collect.h"
#include "crossgait/sim/gait_source.h"
#include "crossgait/sim/scenario.h"
#include "crossgait/sim/simulator.h"

namespace crossgait::sim {
namespace {

constexpr double kG = 9.81;

SimulatorOptions no_camera() {
  SimulatorOptions o;
  o.camera = false;
  return o;
}

TEST(SimKinematics, InverseKinematicsRoundTripsThroughForwardKinematics) {
  RobotGeometry g;
  for (const std::array<double, 3> p : {std::array<double, 3>{0.1, 0.05, -0.4}, {-0.15, 0.2, -0.3},
                                        {0.0, -0.1, -0.5}, {0.2, 0.0, -0.25}}) {
    const auto f = leg_forward_kinematics(g, leg_inverse_kinematics(g, p));
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(f[k], p[k], 1e-9) << "component " << k;
  }
}

TEST(SimKinematics, StandingPoseFeetAreWhereMuJoCoPutsThem) {
  // The initial pose comes from our IK; MuJoCo's forward kinematics must put each foot under its
  // hip, splayed outwards by the initial hip splay (0.05 m), stand height below the torso.
  Simulator sim(single_terrain_course("hard", -2, 4), no_camera());
  const auto s = sim.state();
  const RobotGeometry& g = sim.geometry();
  const ControllerConfig c;
  for (int leg = 0; leg < kLegs; ++leg) {
    EXPECT_NEAR(s.feet[leg][0] - s.position[0], leg_front(leg) * g.hip_x, 1e-6) << leg_names()[leg];
    EXPECT_NEAR(s.feet[leg][1] - s.position[1], leg_side(leg) * (g.hip_y + 0.05), 1e-6) << leg_names()[leg];
    EXPECT_NEAR(s.position[2] - s.feet[leg][2], c.stand_height - g.foot_radius, 1e-6) << leg_names()[leg];
  }
}

// Stands still (the trot never starts) and averages the sensor stream over the last second.
struct StandingAverages {
  RobotState state;
  std::array<double, 3> acc{}, gyro{};
  std::array<double, kJoints> effort{};
};
StandingAverages stand(double seconds) {
  auto o = no_camera();
  o.config.controller.stand_seconds = 1e9;
  Simulator sim(single_terrain_course("hard", -2, 4), o);
  StandingAverages a;
  int n_imu = 0, n_joint = 0;
  data::RecordingVisitor v;
  v.on_imu = [&](const data::ImuSample& s) {
    if (s.stamp < seconds - 1) return;
    for (int k = 0; k < 3; ++k) a.acc[k] += s.linear_acceleration[k], a.gyro[k] += s.angular_velocity[k];
    ++n_imu;
  };
  v.on_joints = [&](const data::JointStateSample& s) {
    if (s.stamp < seconds - 1) return;
    for (int j = 0; j < kJoints; ++j) a.effort[j] += s.effort[j];
    ++n_joint;
  };
  while (sim.time() < seconds) sim.step(v);
  for (int k = 0; k < 3; ++k) a.acc[k] /= n_imu, a.gyro[k] /= n_imu;
  for (auto& e : a.effort) e /= n_joint;
  a.state = sim.state();
  return a;
}

TEST(SimPhysics, StandingHeightAndKneeTorquesMatchAHandEstimate) {
  const auto a = stand(2.0);
  const RobotGeometry g;
  const ControllerConfig c;
  // PD with a gravity feed-forward: the torso stays at the commanded hip height.
  EXPECT_NEAR(a.state.position[2], c.stand_height, 0.015);
  // Hand estimate: each foot carries a quarter of the weight (symmetric robot); the knee sits
  // sqrt(l^2 - (L/2)^2) in front of the hip-foot line (equal segments, leg-plane length L), so
  // the knee holds F times that lever; the hip flexion joint, with the foot under it, almost
  // nothing.
  const double foot_load = g.total_mass() * kG / 4;
  const double depth = c.stand_height - g.foot_radius, splay = 0.05;
  const double plane = std::hypot(depth, splay);
  const double lever = std::sqrt(g.thigh_length * g.thigh_length - plane * plane / 4);
  const double knee = foot_load * lever;  // about 25 Nm
  for (int leg = 0; leg < kLegs; ++leg) {
    EXPECT_NEAR(std::abs(a.effort[3 * leg + 2]), knee, 0.12 * knee) << joint_names()[3 * leg + 2];
    EXPECT_LT(std::abs(a.effort[3 * leg + 1]), 0.15 * knee) << joint_names()[3 * leg + 1];
  }
}

TEST(SimPhysics, AccelerometerReadsGravityAtRest) {
  const auto a = stand(2.0);
  EXPECT_NEAR(a.acc[0], 0, 0.05);
  EXPECT_NEAR(a.acc[1], 0, 0.05);
  EXPECT_NEAR(a.acc[2], kG, 0.05);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(a.gyro[k], 0, 0.01);
}

// Trots on hard ground and reports the feet's peak heights and the stance width.
struct TrotStats {
  double clearance = 0;      // mean over feet of the highest foot bottom above the ground, m
  double stance_width = 0;   // mean lateral distance between left and right feet in stance, m
  double speed = 0;
};
TrotStats trot(double step_height, double hip_splay) {
  auto o = no_camera();
  Simulator sim(single_terrain_course("hard", -2, 6), o);
  data::RecordingVisitor none;
  std::array<double, kLegs> peak{};
  double width_sum = 0;
  long width_n = 0;
  double x0 = 0;
  while (sim.time() < 4.0) {
    const auto s = sim.state();
    sim.set_command({step_height, hip_splay, 0.4, heading_command(s)});
    sim.step(none);
    if (s.time < 1.5) {
      x0 = s.position[0];
      continue;
    }
    for (int leg = 0; leg < kLegs; ++leg) peak[leg] = std::max(peak[leg], s.feet[leg][2] - sim.geometry().foot_radius);
    // Lateral distance across the torso (its frame), left minus right, front and rear pairs.
    const double yaw = s.roll_pitch_yaw[2];
    auto lateral = [&](int leg) { return -std::sin(yaw) * s.feet[leg][0] + std::cos(yaw) * s.feet[leg][1]; };
    width_sum += (lateral(0) - lateral(1) + lateral(2) - lateral(3)) / 2;
    ++width_n;
  }
  TrotStats t;
  t.clearance = std::accumulate(peak.begin(), peak.end(), 0.0) / kLegs;
  t.stance_width = width_sum / width_n;
  t.speed = (sim.state().position[0] - x0) / (sim.time() - 1.5);
  return t;
}

// The energy density by hand: gravity leaves the z axis, every other axis counts squared.
TEST(SimMetrics, ImuEnergyDensityIsTheSquaredMotionLessGravity) {
  data::ImuSample s;
  s.linear_acceleration = {1.0, -2.0, 9.81 + 3.0};
  s.angular_velocity = {0.5, 0.0, -1.0};
  EXPECT_NEAR(imu_energy_density(s), 1 + 4 + 9 + 0.25 + 1, 1e-12);
  s.linear_acceleration = {0.0, 0.0, 9.81};
  s.angular_velocity = {};
  EXPECT_NEAR(imu_energy_density(s), 0.0, 1e-12);  // at rest
}

TEST(SimGait, HigherStepHeightRaisesFootClearance) {
  const auto low = trot(0.05, 0.09), high = trot(0.20, 0.09);
  // Commanded difference 0.15 m; tracking lag and body motion keep most of it.
  EXPECT_GT(high.clearance - low.clearance, 0.10) << "low " << low.clearance << " high " << high.clearance;
  EXPECT_GT(low.clearance, 0.02);
}

TEST(SimGait, WiderHipSplayWidensTheStance) {
  const auto narrow = trot(0.12, 0.05), wide = trot(0.12, 0.17);
  const RobotGeometry g;
  // Feet sit splay outside hips 2 * hip_y apart: widths 2 (hip_y + splay).
  EXPECT_NEAR(narrow.stance_width, 2 * (g.hip_y + 0.05), 0.05);
  EXPECT_NEAR(wide.stance_width - narrow.stance_width, 2 * (0.17 - 0.05), 0.06);
  EXPECT_GT(narrow.speed, 0.25);
}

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
  EXPECT_GE(distinct.size(), 3u);
  EXPECT_GT(r.table.best.at("vegetation").step_height, highest_elsewhere);
  EXPECT_EQ(r.table.best.at("hard").step_height, 0.03);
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

TEST(SimDeterminism, SameSeedSameRecordingOtherSeedOtherRecording) {
  SimConfig c;
  c.settle_seconds = 0.5;
  c.seconds_per_trial = 0.5;
  struct Stream {
    std::vector<double> values;
    std::vector<cv::Mat> frames;
  };
  auto record = [&](unsigned seed) {
    Stream s;
    data::RecordingVisitor v;
    v.on_imu = [&](const data::ImuSample& x) {
      s.values.push_back(x.stamp);
      for (double a : x.linear_acceleration) s.values.push_back(a);
      for (double w : x.angular_velocity) s.values.push_back(w);
    };
    v.on_joints = [&](const data::JointStateSample& x) { s.values.insert(s.values.end(), x.effort.begin(), x.effort.end()); };
    v.on_camera = [&](data::CameraFrame&& f) { s.frames.push_back(f.rgb.clone()); };
    run_trial({"pebbles", {0.12, 0.09}, 0.5, seed}, c, true, v);
    return s;
  };
  const auto a = record(3), b = record(3), other = record(4);
  ASSERT_EQ(a.values.size(), b.values.size());
  EXPECT_EQ(a.values, b.values);
  ASSERT_EQ(a.frames.size(), 20u);  // 1 s at 20 Hz
  ASSERT_EQ(a.frames.size(), b.frames.size());
  for (size_t i = 0; i < a.frames.size(); ++i) EXPECT_EQ(cv::norm(a.frames[i], b.frames[i], cv::NORM_INF), 0) << i;
  EXPECT_NE(a.values, other.values);
  EXPECT_EQ(a.frames[0].cols, c.camera_width);
  EXPECT_EQ(a.frames[0].rows, c.camera_height);
}

// Wraps a source and checks the stream it is fed: rates, stamp order, no images unless asked.
class StreamCheckingSource : public GaitSource {
 public:
  explicit StreamCheckingSource(GaitSource& inner) : inner_(inner) {}
  std::string name() const override { return inner_.name(); }
  void on_camera(const data::CameraFrame&) override { ++frames; }
  void on_imu(const data::ImuSample& s) override {
    in_order = in_order && s.stamp > last_imu;
    last_imu = s.stamp;
    ++imu;
  }
  void on_joints(const data::JointStateSample& s) override {
    in_order = in_order && s.stamp > last_joints && s.names == joint_names() && s.effort.size() == 12u;
    last_joints = s.stamp;
    ++joints;
  }
  gait::GaitParameters gait(const GaitQuery& q) override { return inner_.gait(q); }
  GaitSource& inner_;
  long imu = 0, joints = 0, frames = 0;
  double last_imu = -1, last_joints = -1;
  bool in_order = true;
};

TEST(SimGaitSources, ScriptedIsPiecewiseConstantAndTheOracleCoversBoundaries) {
  ScriptedGait script({{0, {0.03, 0.05}}, {2, {0.21, 0.09}}, {5, {0.12, 0.2}}});
  EXPECT_EQ(script.gait({1.99, "hard", "", ""}).step_height, 0.03);
  EXPECT_EQ(script.gait({2.0, "hard", "", ""}).step_height, 0.21);
  EXPECT_EQ(script.gait({100, "hard", "", ""}).hip_splay, 0.2);
  EXPECT_THROW(ScriptedGait({{2, {0.03, 0.05}}, {1, {0.03, 0.05}}}), std::invalid_argument);
  TerrainOracleGait oracle({{"hard", {0.03, 0.09}}, {"vegetation", {0.21, 0.05}}}, {0.12, 0.13});
  const auto both = oracle.gait({0, "hard", "vegetation", "hard"});  // vegetation ahead
  EXPECT_EQ(both.step_height, 0.21);
  EXPECT_EQ(both.hip_splay, 0.09);
  EXPECT_EQ(oracle.gait({0, "concrete", "concrete", "concrete"}).hip_splay, 0.09);  // alias
  EXPECT_EQ(oracle.gait({0, "sand", "sand", "sand"}).hip_splay, 0.13);              // fallback
}

TEST(SimScenario, OracleCrossesTheVegetationWhereLowFixedStepsGetStuck) {
  const auto& s = scenario(1);
  RunOptions o;
  TerrainOracleGait inner_oracle(default_oracle_table(), {0.12, 0.09});
  StreamCheckingSource oracle(inner_oracle);
  FixedGait low({0.03, 0.05});
  const auto good = run_scenario(s, oracle, o);
  const auto bad = run_scenario(s, low, o);
  EXPECT_TRUE(good.success) << good.failure_reason << " at x " << good.distance;
  EXPECT_FALSE(bad.success);
  EXPECT_EQ(bad.failure_reason, "stuck");
  // It got stuck in the vegetation.
  EXPECT_EQ(bad.trace.back().terrain, "vegetation");
  EXPECT_GT(good.cumulative_joint_effort, 0);
  EXPECT_GT(good.rms_imu_energy_density, 0);
  // The oracle switched gaits with the terrain under the robot.
  std::set<double> heights;
  for (const auto& p : good.trace) heights.insert(p.gait.step_height);
  EXPECT_GE(heights.size(), 2u);
  // The source saw the bags' stream: IMU 250 Hz, joint states 125 Hz, in stamp order, no
  // camera (the oracle does not ask for it, so nothing was rendered).
  EXPECT_TRUE(oracle.in_order);
  EXPECT_NEAR(oracle.imu / good.sim_seconds, 250, 1);
  EXPECT_NEAR(oracle.joints / good.sim_seconds, 125, 1);
  EXPECT_EQ(oracle.frames, 0);
  // Same seed, same run.
  TerrainOracleGait again(default_oracle_table(), {0.12, 0.09});
  const auto repeat = run_scenario(s, again, o);
  EXPECT_EQ(repeat.time_to_goal, good.time_to_goal);
  EXPECT_EQ(repeat.cumulative_joint_effort, good.cumulative_joint_effort);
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
  ASSERT_EQ(manifest.recordings.size(), 4u);
  EXPECT_EQ(manifest.terrains(), (std::vector<std::string>{"hard", "grass"}));
  auto config = load_preset("small");
  const auto imported = data::import_dataset(manifest, dir / "dataset.h5", {config, {}});
  // Windows need 4 s of history: frames from 4 s to 6 s of each 6 s recording, at 20 Hz.
  EXPECT_GE(imported.windows, 4u * 30);
  for (const auto& r : imported.recordings) EXPECT_EQ(r.sync.joint_missing_effort, 0u) << r.file;
  std::filesystem::remove_all(dir);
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

TEST(SimErrors, BadInputNamesTheThingAndTheFix) {
  try {
    terrain("lava");
    FAIL();
  } catch (const SimError& e) {
    EXPECT_NE(std::string(e.what()).find("unknown terrain 'lava'"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("vegetation"), std::string::npos);
  }
  for (const char* bad : {"0.2", "0.2,", "a,b", "0.2;0.1", "0.2,0.1,0.3", "-1,0.1"}) {
    try {
      parse_gait(bad);
      FAIL() << bad;
    } catch (const SimError& e) {
      EXPECT_NE(std::string(e.what()).find(std::string("bad gait '") + bad + "'"), std::string::npos);
      EXPECT_NE(std::string(e.what()).find("0.21,0.05"), std::string::npos);
    }
  }
  EXPECT_EQ(parse_gait("0.21,0.05").step_height, 0.21);
  EXPECT_THROW(scenario(7), SimError);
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
