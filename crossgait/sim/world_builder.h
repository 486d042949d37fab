// The MJCF world of a course: per-patch ground (a box, or a height field of stones, ridges or tufts)
// with the terrain's contact parameters, the patch's look, visual-only plants, the run-out
// around the course, lights, and the robot. The simulator compiles what this builds.
#pragma once

#include <array>
#include <random>
#include <string>
#include <vector>

#include "crossgait/sim/robot.h"
#include "crossgait/sim/simulator.h"
#include "crossgait/sim/terrain.h"

namespace crossgait::sim {

// A height grid over one patch (m above z = 0), row-major with rows along y.
struct HeightGrid {
  double x0 = 0, y0 = 0, spacing = 0.04;
  int rows = 0, cols = 0;
  std::vector<float> h;
  double max_height = 0;
  // Bilinear height at (x, y), clamped to the grid.
  double at(double x, double y) const;
};

struct WorldPatch {
  Patch patch;
  const Terrain* terrain = nullptr;
  const TerrainLook* look = nullptr;
  bool rough = false;
  HeightGrid grid;
  std::string hfield_name;
};

// Stones, ridges or tufts: domes h (1 - (r/R)^2) of the terrain's heights and radii, overlapping by
// max, faded out over the last 0.3 m at the patch ends so patches join without a step.
HeightGrid make_relief(const Patch& patch, const TerrainPhysics& terrain, double width, std::mt19937_64& rng);

// The eight corners of a box (corner c has +half[a] on axis a where bit a of c is set), placed
// as MJCF places a geom with `pos` = centre, `size` = half and `euler` (radians, eulerseq xyz).
std::array<std::array<double, 3>, 8> box_corners(const std::array<double, 3>& centre,
                                                 const std::array<double, 3>& half,
                                                 const std::array<double, 3>& euler);

struct World {
  std::vector<WorldPatch> patches;  // the course's, in order
  Lighting light = Lighting::kSun;
  std::string xml;                  // the MJCF
};

// SimError if the course is empty, its patches are not contiguous or a terrain is unknown.
// Stones, plants, looks and (with options.lighting < 0) the lighting are drawn from options.seed.
World build_world(const Course& course, const SimulatorOptions& options, const RobotGeometry& geometry);

}  // namespace crossgait::sim
