// The world builder: the height grid's interpolation by hand, stones within the terrain's
// heights and faded to zero at the patch ends, the MJCF's grounds, and bad courses refused.
#include "crossgait/sim/world_builder.h"

#include <gtest/gtest.h>

#include <random>
#include <sstream>
#include <string>

namespace crossgait::sim {
namespace {

TEST(WorldBuilder, HeightGridInterpolatesBilinearly) {
  HeightGrid g;
  g.x0 = 1.0, g.y0 = -1.0, g.spacing = 0.5;
  g.rows = 2, g.cols = 2;
  g.h = {0.0f, 1.0f,   // row y = -1: x = 1, 1.5
         2.0f, 4.0f};  // row y = -0.5
  EXPECT_DOUBLE_EQ(g.at(1.0, -1.0), 0.0);
  EXPECT_NEAR(g.at(1.25, -1.0), 0.5, 1e-6);
  EXPECT_NEAR(g.at(1.0, -0.75), 1.0, 1e-6);
  // The centre: the mean of the four corners.
  EXPECT_NEAR(g.at(1.25, -0.75), (0 + 1 + 2 + 4) / 4.0, 1e-6);
  // Outside the grid: clamped to its edge.
  EXPECT_NEAR(g.at(0.0, -1.0), 0.0, 1e-6);
}

TEST(WorldBuilder, StonesStayWithinTheTerrainsHeightsAndFadeAtThePatchEnds) {
  const Patch patch{"pebbles", 0.0, 3.0, 0};
  const TerrainPhysics& t = terrain("pebbles").physics;
  std::mt19937_64 rng(7);
  const HeightGrid g = make_relief(patch, t, 2.0, rng);
  ASSERT_GT(g.cols, 10);
  ASSERT_EQ(static_cast<size_t>(g.rows) * g.cols, g.h.size());
  double highest = 0;
  long raised = 0;
  for (float v : g.h) {
    EXPECT_GE(v, 0.0f);
    EXPECT_LE(v, t.bump_height_max + 1e-6);
    highest = std::max(highest, static_cast<double>(v));
    raised += v > 0;
  }
  EXPECT_DOUBLE_EQ(g.max_height, highest);
  // 60 stones per square metre over 6 m^2: the tallest is well above the lowest height drawn.
  EXPECT_GT(highest, t.bump_height_min);
  EXPECT_GT(raised, static_cast<long>(g.h.size() / 10));
  for (int r = 0; r < g.rows; ++r) {
    EXPECT_EQ(g.h[static_cast<size_t>(r) * g.cols], 0.0f) << "row " << r << " at x_begin";
    EXPECT_EQ(g.h[static_cast<size_t>(r) * g.cols + g.cols - 1], 0.0f) << "row " << r << " at x_end";
  }
}

TEST(WorldBuilder, EachPatchHasItsGroundAndTheTerrainsFriction) {
  Course c;
  c.patches = {{"hard", -2, 2, 0}, {"pebbles", 2, 5, 0}, {"sand", 5, 8, 0}};
  SimulatorOptions o;
  o.camera = false;
  const World w = build_world(c, o, RobotGeometry{});
  ASSERT_EQ(w.patches.size(), 3u);
  EXPECT_FALSE(w.patches[0].rough);
  EXPECT_TRUE(w.patches[1].rough);
  EXPECT_NE(w.xml.find("<hfield name=\"relief1\""), std::string::npos);
  EXPECT_EQ(w.xml.find("<hfield name=\"relief0\""), std::string::npos);
  for (const char* terrain_name : {"hard", "pebbles", "sand"}) {
    std::ostringstream friction;  // as MJCF reads it: sliding, torsional, rolling
    friction << "friction=\"" << terrain(terrain_name).physics.friction << " 0.005 0.0001\"";
    EXPECT_NE(w.xml.find(friction.str()), std::string::npos) << terrain_name << ": " << friction.str();
  }
  EXPECT_NE(w.xml.find("<body name=\"torso\""), std::string::npos);
}

TEST(WorldBuilder, RefusesAnEmptyCourseAndPatchesThatDoNotJoin) {
  SimulatorOptions o;
  EXPECT_THROW(build_world(Course{}, o, RobotGeometry{}), SimError);
  Course gap;
  gap.patches = {{"hard", 0, 2, 0}, {"sand", 2.5, 4, 0}};
  try {
    build_world(gap, o, RobotGeometry{});
    FAIL() << "a gap between patches was accepted";
  } catch (const SimError& e) {
    EXPECT_NE(std::string(e.what()).find("course patch 1 (sand)"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace crossgait::sim
