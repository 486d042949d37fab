#include "crossgait/sim/terrain.h"

#include <algorithm>

namespace crossgait::sim {

namespace {

std::vector<Terrain> make_terrains() {
  std::vector<Terrain> t;

  // Hard ground: rigid, high friction, three looks.
  {
    Terrain x{"hard", "asphalt / concrete / brick: rigid, friction 1.0", true, {}, {}};
    x.physics.friction = 1.0;
    x.looks = {
        {"asphalt", "flat", {0.22, 0.22, 0.23}, {0.2, 0.2, 0.2}, {0.45, 0.45, 0.45}, 0.08, 1.0, {}},
        {"concrete", "flat", {0.62, 0.61, 0.58}, {0.6, 0.6, 0.6}, {0.5, 0.5, 0.48}, 0.05, 1.0, {}},
        {"brick", "checker", {0.55, 0.25, 0.18}, {0.45, 0.2, 0.15}, {0.3, 0.3, 0.3}, 0.0, 0.4, {}},
    };
    t.push_back(x);
  }
  // Grass: slightly compliant, light drag on the shanks in the blades.
  {
    Terrain x{"grass", "lawn: friction 0.8, slightly compliant, 1-2 cm uneven soil, light blade drag below 8 cm",
              true, {}, {}};
    x.physics.friction = 0.8;
    x.physics.solref = {0.04, 1.0};
    x.physics.canopy_height = 0.08;
    x.physics.canopy_drag_linear = 10;
    // The soil under turf is not a floor: tufts and dips of 1-2 cm, 8-20 cm across.
    x.physics.relief = Relief::kBumps;
    x.physics.bump_height_min = 0.01;
    x.physics.bump_height_max = 0.02;
    x.physics.bump_radius_min = 0.08;
    x.physics.bump_radius_max = 0.2;
    x.physics.bumps_per_m2 = 10;
    x.looks = {
        {"lawn", "flat", {0.25, 0.5, 0.18}, {0.2, 0.45, 0.15}, {0.35, 0.62, 0.25}, 0.3, 1.0, {}},
        {"field", "flat", {0.3, 0.55, 0.2}, {0.25, 0.5, 0.2}, {0.45, 0.5, 0.25}, 0.25, 1.0, {}},
    };
    t.push_back(x);
  }
  // Dense vegetation: tall plants occlude the camera; stems drag on the shanks and entangle
  // feet below the 0.25 m canopy, so low steps stall.
  {
    Terrain x{"vegetation", "dense vegetation: 0.25 m canopy, shank drag, entangling stems", true, {}, {}};
    x.physics.friction = 0.8;
    x.physics.solref = {0.03, 1.0};
    x.physics.canopy_height = 0.25;
    x.physics.canopy_drag_linear = 80;
    x.physics.canopy_drag_quadratic = 40;
    x.physics.tether_stiffness = 3000;
    x.physics.tether_yield = 120;
    x.physics.stem_height_min = 0.25;
    x.physics.stem_height_max = 0.6;
    x.physics.stems_per_m2 = 20;
    x.looks = {
        {"bushes", "flat", {0.2, 0.3, 0.12}, {0.18, 0.25, 0.1}, {0.3, 0.25, 0.15}, 0.3, 1.0, {0.15, 0.45, 0.12}},
        {"tall grass", "flat", {0.3, 0.35, 0.15}, {0.25, 0.3, 0.12}, {0.4, 0.4, 0.2}, 0.3, 1.0, {0.45, 0.55, 0.2}},
    };
    t.push_back(x);
  }
  // Sand: soft and damped (feet sink), low friction, plowing resistance on sunk feet, trampled.
  {
    Terrain x{"sand", "sand: friction 0.5, soft (feet sink ~3 cm), plowing, trampled into 2-5 cm ridges", true,
              {}, {}};
    x.physics.friction = 0.5;
    x.physics.solref = {0.035, 1.0};
    x.physics.solimp = {0.8, 0.95, 0.01};
    // Loose sand that people and robots have walked on is footprints and the ridges between
    // them, 2-5 cm high and about a foot across: each foot lands at its own height.
    x.physics.relief = Relief::kBumps;
    x.physics.bump_height_min = 0.02;
    x.physics.bump_height_max = 0.05;
    x.physics.bump_radius_min = 0.06;
    x.physics.bump_radius_max = 0.12;
    x.physics.bumps_per_m2 = 30;
    x.physics.plow_stiffness = 5000;
    x.physics.sink_drag = 2000;
    x.looks = {
        {"beach", "flat", {0.85, 0.76, 0.55}, {0.8, 0.7, 0.5}, {0.7, 0.6, 0.42}, 0.2, 1.0, {}},
        {"wet sand", "flat", {0.65, 0.55, 0.4}, {0.6, 0.5, 0.36}, {0.5, 0.42, 0.3}, 0.2, 1.0, {}},
    };
    t.push_back(x);
  }
  // Pebbles: a rough height field of 2-5 cm stones, friction 0.6.
  {
    Terrain x{"pebbles", "pebbles / gravel: 2-5 cm stones, friction 0.6", true, {}, {}};
    x.physics.friction = 0.6;
    x.physics.relief = Relief::kBumps;
    x.physics.bump_height_min = 0.02;
    x.physics.bump_height_max = 0.05;
    x.physics.bump_radius_min = 0.03;
    x.physics.bump_radius_max = 0.08;
    x.physics.bumps_per_m2 = 60;
    x.looks = {
        {"pebbles", "flat", {0.55, 0.53, 0.5}, {0.45, 0.43, 0.4}, {0.75, 0.72, 0.68}, 0.5, 0.5, {}},
        {"gravel", "flat", {0.45, 0.42, 0.38}, {0.4, 0.38, 0.35}, {0.6, 0.57, 0.52}, 0.6, 0.5, {}},
    };
    t.push_back(x);
  }
  // Unseen: mulch (soft wood chips on a slightly uneven bed) and irregular rocks.
  {
    Terrain x{"mulch", "mulch (unseen): soft chips, friction 0.7, 1-3 cm unevenness", false, {}, {}};
    x.physics.friction = 0.7;
    x.physics.solref = {0.05, 1.2};
    x.physics.solimp = {0.7, 0.95, 0.015};
    x.physics.relief = Relief::kBumps;
    x.physics.bump_height_min = 0.01;
    x.physics.bump_height_max = 0.03;
    x.physics.bump_radius_min = 0.05;
    x.physics.bump_radius_max = 0.15;
    x.physics.bumps_per_m2 = 20;
    x.physics.plow_stiffness = 1500;
    x.looks = {{"mulch", "flat", {0.35, 0.2, 0.1}, {0.3, 0.17, 0.08}, {0.55, 0.35, 0.2}, 0.5, 0.5, {}}};
    t.push_back(x);
  }
  {
    Terrain x{"rocks", "irregular rocks (unseen): 3-7 cm stones 12-30 cm wide, friction 0.7", false, {}, {}};
    x.physics.friction = 0.7;
    x.physics.relief = Relief::kBumps;
    // The paper's robot crossed its rocks "without significantly raising step height", so they
    // are stones a low (3 cm) swing gets over. Stones up to 9 cm stalled even the terrain
    // oracle in 5 of 40 runs of scenario 2: a foot caught on a flank steeper than its
    // friction lets it slide up (docs/simulator.md).
    x.physics.bump_height_min = 0.03;
    x.physics.bump_height_max = 0.07;
    x.physics.bump_radius_min = 0.12;
    x.physics.bump_radius_max = 0.3;
    x.physics.bumps_per_m2 = 6;
    x.looks = {{"rocks", "flat", {0.5, 0.48, 0.45}, {0.35, 0.33, 0.3}, {0.7, 0.68, 0.62}, 0.3, 0.7, {}}};
    t.push_back(x);
  }
  return t;
}

}  // namespace

const std::vector<Terrain>& terrains() {
  static const std::vector<Terrain> all = make_terrains();
  return all;
}

const Terrain& terrain(const std::string& name) {
  std::string key = name;
  if (key == "concrete" || key == "asphalt" || key == "brick") key = "hard";
  if (key == "gravel") key = "pebbles";
  for (const auto& t : terrains()) {
    if (t.name == key) return t;
  }
  std::string names;
  for (const auto& t : terrains()) names += (names.empty() ? "" : ", ") + t.name;
  throw SimError("unknown terrain '" + name + "': use one of " + names +
                 " (aliases: concrete, asphalt, brick = hard; gravel = pebbles)");
}

std::vector<std::string> training_terrain_names() {
  std::vector<std::string> names;
  for (const auto& t : terrains()) {
    if (t.training) names.push_back(t.name);
  }
  return names;
}

std::vector<std::string> terrain_names() {
  std::vector<std::string> names;
  for (const auto& t : terrains()) names.push_back(t.name);
  return names;
}

const char* lighting_name(Lighting lighting) {
  switch (lighting) {
    case Lighting::kSun: return "sun";
    case Lighting::kOvercast: return "overcast";
    case Lighting::kShade: return "shade";
  }
  return "?";
}

Course single_terrain_course(const std::string& terrain_name, double x_begin, double x_end, int look) {
  terrain(terrain_name);  // validates the name
  Course c;
  c.patches.push_back({terrain_name, x_begin, x_end, look});
  return c;
}

}  // namespace crossgait::sim
