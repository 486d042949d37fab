// Scenarios: the vibration measure by hand, and the oracle crossing where a low fixed gait stalls.
#include "crossgait/sim/scenario.h"

#include <gtest/gtest.h>

#include <set>
#include <string>

#include "crossgait/sim/gait_source.h"
#include "crossgait/sim/robot.h"

namespace crossgait::sim {
namespace {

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


// A source that reads more of a frame than the simulated camera has: an error naming the source
// and the fix, before any walking.
TEST(SimScenario, ASourceCroppingMoreThanTheFrameIsRefused) {
  class WideEyed : public FixedGait {
   public:
    WideEyed() : FixedGait({0.12, 0.09}) {}
    std::string name() const override { return "wide-eyed"; }
    bool needs_camera() const override { return true; }
    int camera_crop() const override { return 256; }
  } source;
  try {
    run_scenario(scenario(2), source, RunOptions{});
    FAIL() << "no error";
  } catch (const SimError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("wide-eyed reads a 256 px square"), std::string::npos) << m;
    EXPECT_NE(m.find("vision.crop at most 240"), std::string::npos) << m;
  }
}

TEST(SimScenario, UnknownScenariosAreRefused) {
  EXPECT_THROW(scenario(7), SimError);
}

}  // namespace
}  // namespace crossgait::sim
