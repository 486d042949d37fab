// Terrains: unknown names are refused with the list of known ones.
#include "crossgait/sim/terrain.h"

#include <gtest/gtest.h>

#include <string>

namespace crossgait::sim {
namespace {

TEST(SimTerrain, UnknownTerrainsNameTheKnownOnes) {
  try {
    terrain("lava");
    FAIL();
  } catch (const SimError& e) {
    EXPECT_NE(std::string(e.what()).find("unknown terrain 'lava'"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("vegetation"), std::string::npos);
  }
}

}  // namespace
}  // namespace crossgait::sim
