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
  // Bilinear height at node coordinates u = column, v = row (in [0, cols - 1] and [0, rows - 1]):
  // exact at every node, the last ones included.
  double at_node(double u, double v) const;
};

// A visual-only piece of a patch's height field, drawn by the camera in place of the full grid
// at a level of detail that depends on its distance (Simulator): level l has about 1/2^l of the
// grid's nodes along each axis, sampled from it (HeightGrid::at). Level 0 has the grid's own
// nodes. The physics collides with the full grid, which no camera draws.
struct GroundTile {
  int level = 0;
  double x_begin = 0, x_end = 0, y_begin = 0, y_end = 0;  // m, the tile's extent
  int rows = 0, cols = 0;                                  // nodes, rows along y
  std::vector<float> h;                                    // m, row-major
  double top = 0;                                          // m, the highest of h
  std::string hfield_name;                                 // its MJCF asset and geom
};

// Square tiles of about `tile_length` m (a whole number of the grid's cells; the last along each
// axis shorter), each at levels 0 .. levels - 1, covering the grid's extent exactly.
std::vector<GroundTile> ground_tiles(const HeightGrid& grid, double tile_length, int levels);

// A camera's view as OpenGL draws it (MuJoCo's mjvGLCamera, the viewport's aspect): the eye, unit
// forward and up vectors, and the near plane's extent (left < right, bottom < top) and distance.
struct ViewFrustum {
  std::array<double, 3> eye{}, forward{}, up{};
  double left = 0, right_edge = 0, bottom = 0, top = 0, near = 0;
  // True if no point of the axis-aligned box [lo, hi] is in view (conservative: a box it keeps may
  // still be out of view).
  bool excludes(const std::array<double, 3>& lo, const std::array<double, 3>& hi) const;
};

// The level a tile at `distance` m from the camera is drawn at: how many of the (increasing)
// detail distances it is at or beyond.
int ground_tile_level(double distance, const std::vector<double>& detail_distances);

struct WorldPatch {
  Patch patch;
  const Terrain* terrain = nullptr;
  const TerrainLook* look = nullptr;
  bool rough = false;
  HeightGrid grid;
  std::string hfield_name;        // the full grid (physics; geom group kPhysicsGroundGroup)
  std::vector<GroundTile> tiles;  // what the camera draws of it (group kGroundTileGroup)
};

// Geom groups: the camera shows the tiles and hides the full height fields (Simulator).
constexpr int kGroundTileGroup = 2;
constexpr int kPhysicsGroundGroup = 3;
constexpr double kGroundTileLength = 1.0;  // m along x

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
  std::string xml;                  // the MJCF the physics steps
  // The MJCF the camera draws when it has ground tiles (empty otherwise: it draws `xml`): `xml`
  // plus the tiles, with a small constraint arena (its data only holds a pose). The tiles stay
  // out of the physics, whose every step would pass their geoms (a fifth of a height-field
  // terrain's physics time).
  std::string camera_xml;
};

// SimError if the course is empty, its patches are not contiguous or a terrain is unknown.
// Stones, plants, looks and (with options.lighting < 0) the lighting are drawn from options.seed.
World build_world(const Course& course, const SimulatorOptions& options, const RobotGeometry& geometry);

}  // namespace crossgait::sim
