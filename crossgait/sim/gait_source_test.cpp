// Gait sources: the scripted gait, the terrain oracle, and the gait parser's errors.
#include "crossgait/sim/gait_source.h"

#include <gtest/gtest.h>

#include <string>

#include "crossgait/sim/terrain.h"

namespace crossgait::sim {
namespace {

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


TEST(SimGaitSources, ABadGaitNamesItselfAndTheFormat) {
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
}

}  // namespace
}  // namespace crossgait::sim
