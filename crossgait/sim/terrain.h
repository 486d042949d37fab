// The simulator's terrains (physics + look), the lighting variants and the courses built from
// terrain patches. Plain data, no MuJoCo: the world builder (world.cpp) turns a Course into MJCF.
#pragma once

#include <array>
#include <stdexcept>
#include <string>
#include <vector>

namespace crossgait::sim {

// Bad simulator input (unknown terrain or scenario, bad gait string): names the thing and the fix.
class SimError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

enum class Relief { kFlat, kBumps };

// What makes a terrain physically different. Forces beyond MuJoCo's contact (canopy drag,
// entangling stems, sand plowing) are applied by the simulator each step.
struct TerrainPhysics {
  double friction = 1.0;                          // sliding friction coefficient
  std::array<double, 2> solref{0.02, 1.0};        // contact time constant s, damping ratio
  std::array<double, 3> solimp{0.9, 0.95, 0.001};  // impedance d0, dwidth, width m
  Relief relief = Relief::kFlat;
  double bump_height_min = 0, bump_height_max = 0;  // m, height of one bump
  double bump_radius_min = 0, bump_radius_max = 0;  // m
  double bumps_per_m2 = 0;
  double canopy_height = 0;      // m; 0: no canopy. Stem density (1 - z/canopy)^2 below it
  double canopy_drag_linear = 0;     // N s/m per m of shank, times stem density
  double canopy_drag_quadratic = 0;  // N s^2/m^2 per m of shank, times stem density
  double tether_stiffness = 0;   // N/m: stems hold a foot below the canopy (elastic) ...
  double tether_yield = 0;       // N  ... and give way (plastic) beyond this force
  double plow_stiffness = 0;     // N/m: horizontal resistance of a sunk foot, per m of depth
  double sink_drag = 0;          // N s/m per m of depth, on a sunk foot's velocity
  double stem_height_min = 0, stem_height_max = 0;  // m, visible plants (occlude the camera)
  double stems_per_m2 = 0;
};

// One way a terrain can look (several per terrain: asphalt, concrete and brick for hard ground).
struct TerrainLook {
  std::string name;
  std::string builtin = "flat";       // MuJoCo builtin texture: flat, checker, gradient
  std::array<double, 3> rgb1{0.5, 0.5, 0.5}, rgb2{0.4, 0.4, 0.4}, mark{0.3, 0.3, 0.3};
  double random = 0.1;                // fraction of random marks
  double texture_size = 1.0;          // m per texture repeat
  std::array<double, 3> stem_rgb{0.2, 0.5, 0.15};
};

struct Terrain {
  std::string name;
  std::string description;
  bool training = true;  // one of the five classes of the paper's dataset
  TerrainPhysics physics;
  std::vector<TerrainLook> looks;
};

// Every terrain: hard, grass, vegetation, sand, pebbles (training) and mulch, rocks (unseen).
const std::vector<Terrain>& terrains();
// The terrain of that name; SimError listing the names otherwise. "concrete", "asphalt" and
// "brick" are hard ground with that look; "gravel" is pebbles.
const Terrain& terrain(const std::string& name);
std::vector<std::string> training_terrain_names();
std::vector<std::string> terrain_names();

enum class Lighting { kSun, kOvercast, kShade };
const char* lighting_name(Lighting lighting);

// A stretch of the course: terrain from x_begin to x_end (m), across the whole width.
struct Patch {
  std::string terrain;  // a name terrain() accepts
  double x_begin = 0, x_end = 0;
  int look = -1;        // index into the terrain's looks; -1: chosen by the seed
};

struct Course {
  std::vector<Patch> patches;  // contiguous, increasing x
  double width = 4.0;          // m, centred on y = 0
};

// A course of one terrain from x_begin to x_end (collection trials).
Course single_terrain_course(const std::string& terrain_name, double x_begin, double x_end,
                             int look = -1);

}  // namespace crossgait::sim
