// The world builder: the height grid's interpolation by hand, stones within the terrain's
// heights and faded to zero at the patch ends, the MJCF's grounds, and bad courses refused.
#include "crossgait/sim/world_builder.h"

#include <gtest/gtest.h>
#include <mujoco/mujoco.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>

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

TEST(WorldBuilder, GroundTilesCoverTheGridAndSampleItsHeights) {
  const Patch patch{"pebbles", 0.0, 2.3, 0};
  std::mt19937_64 rng(5);
  const HeightGrid g = make_relief(patch, terrain("pebbles").physics, 1.6, rng);
  const auto tiles = ground_tiles(g, 1.0, 3);
  // Near-equal pieces of about a metre, in whole cells.
  auto pieces = [&](int cells) { return std::max(1L, std::lround(cells * g.spacing / 1.0)); };
  ASSERT_EQ(tiles.size(), static_cast<size_t>(pieces(g.cols - 1) * pieces(g.rows - 1)) * 3);
  std::array<double, 3> area{};
  for (size_t k = 0; k < tiles.size(); ++k) {
    const auto& t = tiles[k];
    EXPECT_EQ(t.level, static_cast<int>(k % 3));
    area[static_cast<size_t>(t.level)] += (t.x_end - t.x_begin) * (t.y_end - t.y_begin);
    for (double side : {t.x_end - t.x_begin, t.y_end - t.y_begin}) {
      EXPECT_GT(side, 0.6);
      EXPECT_LT(side, 1.5);
    }
    ASSERT_EQ(t.h.size(), static_cast<size_t>(t.rows) * t.cols);
    EXPECT_FLOAT_EQ(t.top, *std::max_element(t.h.begin(), t.h.end()));
    const double dx = (t.x_end - t.x_begin) / (t.cols - 1), dy = (t.y_end - t.y_begin) / (t.rows - 1);
    if (t.level == 0) {
      // The grid's own nodes, bit for bit.
      const int c0 = static_cast<int>(std::lround((t.x_begin - g.x0) / g.spacing));
      const int r0 = static_cast<int>(std::lround((t.y_begin - g.y0) / g.spacing));
      EXPECT_NEAR(dx, g.spacing, 1e-12);
      EXPECT_NEAR(dy, g.spacing, 1e-12);
      for (int r = 0; r < t.rows; ++r) {
        for (int c = 0; c < t.cols; ++c) {
          ASSERT_EQ(t.h[static_cast<size_t>(r) * t.cols + c], g.h[static_cast<size_t>(r0 + r) * g.cols + c0 + c]);
        }
      }
    } else {
      // About 1/2^level of the nodes along each axis, each the grid's height at its place.
      const int f = 1 << t.level;
      EXPECT_NEAR(dx, f * g.spacing, f * g.spacing / 2);
      for (int r = 0; r < t.rows; ++r) {
        for (int c = 0; c < t.cols; ++c) {
          ASSERT_NEAR(t.h[static_cast<size_t>(r) * t.cols + c], g.at(t.x_begin + c * dx, t.y_begin + r * dy), 2e-4)
              << "tile " << k << " node " << r << ", " << c;
        }
      }
    }
  }
  // Every level covers the grid's extent, with no overlap.
  const double grid_area = (g.cols - 1) * g.spacing * (g.rows - 1) * g.spacing;
  for (double a : area) EXPECT_NEAR(a, grid_area, 1e-9);
  EXPECT_THROW(ground_tiles(g, 0.0, 3), SimError);
}

TEST(WorldBuilder, AViewFrustumExcludesBoxesBehindBesideAndBeforeItsNearPlane) {
  ViewFrustum v;  // at the origin looking along +x, up +z, 90 degrees each way
  v.forward = {1, 0, 0}, v.up = {0, 0, 1};
  v.left = -0.1, v.right_edge = 0.1, v.bottom = -0.1, v.top = 0.1, v.near = 0.1;
  EXPECT_FALSE(v.excludes({1, -0.5, -0.5}, {2, 0.5, 0.5}));   // ahead
  EXPECT_TRUE(v.excludes({-2, -0.5, -0.5}, {-1, 0.5, 0.5}));  // behind
  EXPECT_TRUE(v.excludes({1, 2.5, -0.5}, {2, 3, 0.5}));       // to the left (+y), beyond 45 degrees
  EXPECT_TRUE(v.excludes({1, -3, -0.5}, {2, -2.5, 0.5}));     // to the right
  EXPECT_TRUE(v.excludes({1, -0.5, 2.5}, {2, 0.5, 3}));       // above
  EXPECT_FALSE(v.excludes({1, 1.5, -0.5}, {2, 2.5, 0.5}));    // its near corner within 45 degrees
  EXPECT_FALSE(v.excludes({-1, -1, -1}, {1, 1, 1}));          // around the eye
  EXPECT_TRUE(v.excludes({0.01, -0.001, -0.001}, {0.05, 0.001, 0.001}));  // before the near plane
  // An off-centre frustum (as MuJoCo's frustum_center shifts it): the right side reaches further.
  v.left = -0.05, v.right_edge = 0.2;
  EXPECT_FALSE(v.excludes({1, -1.9, -0.1}, {1.1, -1.8, 0.1}));  // 1.8 m right at 1.1 m: within 63 degrees
  EXPECT_TRUE(v.excludes({1, 0.8, -0.1}, {1.1, 0.9, 0.1}));     // 0.8 m left at 1.1 m: beyond 27 degrees
}

TEST(WorldBuilder, AGroundTilesLevelIsTheDetailDistancesItIsBeyond) {
  const std::vector<double> d = {2.0, 4.0};  // any increasing distances
  EXPECT_EQ(ground_tile_level(0.0, d), 0);
  EXPECT_EQ(ground_tile_level(1.99, d), 0);
  EXPECT_EQ(ground_tile_level(2.0, d), 1);
  EXPECT_EQ(ground_tile_level(3.9, d), 1);
  EXPECT_EQ(ground_tile_level(40.0, d), 2);
  EXPECT_EQ(ground_tile_level(40.0, {}), 0);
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

// MuJoCo compiles an MJCF string (from an in-memory file); the test owns the model.
mjModel* compile(const std::string& xml) {
  mjVFS vfs;
  mj_defaultVFS(&vfs);
  EXPECT_EQ(mj_makeEmptyFileVFS(&vfs, "world.xml", static_cast<int>(xml.size())), 0);
  const int file = mj_findFileVFS(&vfs, "world.xml");
  std::memcpy(vfs.filedata[file], xml.data(), xml.size());
  char error[1000] = "";
  mjModel* m = mj_loadXML("world.xml", &vfs, error, sizeof(error));
  mj_deleteVFS(&vfs);
  EXPECT_TRUE(m) << error;
  return m;
}

// The plants' meshes are built from box corners: those must be where MuJoCo itself puts the
// corners of a box geom with the same pos, size and euler.
TEST(WorldBuilder, BoxCornersAreWhereMujocoPlacesABoxGeom) {
  const std::array<double, 3> centre{0.3, -0.2, 0.25}, half{0.07, 0.03, 0.003}, euler{0.21, -0.17, 2.5};
  std::ostringstream xml;
  xml << "<mujoco><compiler angle=\"radian\"/><worldbody><geom type=\"box\" pos=\"0.3 -0.2 0.25\" "
         "size=\"0.07 0.03 0.003\" euler=\"0.21 -0.17 2.5\"/></worldbody></mujoco>";
  mjModel* m = compile(xml.str());
  ASSERT_TRUE(m);
  mjData* d = mj_makeData(m);
  mj_forward(m, d);
  const auto corners = box_corners(centre, half, euler);
  for (int c = 0; c < 8; ++c) {
    const double local[3] = {(c & 1 ? 1 : -1) * m->geom_size[0], (c & 2 ? 1 : -1) * m->geom_size[1],
                             (c & 4 ? 1 : -1) * m->geom_size[2]};
    for (int a = 0; a < 3; ++a) {
      const double world = d->geom_xpos[a] + d->geom_xmat[3 * a] * local[0] + d->geom_xmat[3 * a + 1] * local[1] +
                           d->geom_xmat[3 * a + 2] * local[2];
      EXPECT_NEAR(corners[static_cast<size_t>(c)][static_cast<size_t>(a)], world, 1e-9) << "corner " << c;
    }
  }
  mj_deleteData(d);
  mj_deleteModel(m);
}

// Vegetation's plants: a few meshes (one per shade), two boxes of 24 vertices a plant, every
// vertex in the strip the camera sees and below the tallest stem, each mesh enclosing a positive
// volume (MuJoCo recentres a mesh at its centroid, which it computes from outward faces).
TEST(WorldBuilder, PlantsAreAFewMeshesOfTwoBoxesAPlant) {
  Course c;
  c.patches = {{"hard", -2, 1, 0}, {"vegetation", 1, 4, 0}};
  SimulatorOptions o;
  o.camera = false;
  const World w = build_world(c, o, RobotGeometry{});
  mjModel* m = compile(w.xml);
  ASSERT_TRUE(m);
  const auto& t = terrain("vegetation").physics;
  const double strip = std::min(1.0, c.width / 2);
  const auto plants = static_cast<long>(t.stems_per_m2 * 3.0 * 2 * strip);
  ASSERT_GT(plants, 50);
  EXPECT_GE(m->nmesh, 1);
  EXPECT_LE(m->nmesh, 4);
  EXPECT_EQ(m->nmeshvert, plants * 2 * 24);
  EXPECT_EQ(m->nmeshface, plants * 2 * 12);
  mjData* d = mj_makeData(m);
  mj_forward(m, d);
  int meshes = 0;
  for (int g = 0; g < m->ngeom; ++g) {
    if (m->geom_type[g] != mjGEOM_MESH) continue;
    ++meshes;
    EXPECT_EQ(m->geom_contype[g], 0);
    EXPECT_EQ(m->geom_conaffinity[g], 0);
    const int mesh = m->geom_dataid[g];
    for (int v = 0; v < m->mesh_vertnum[mesh]; ++v) {
      const float* local = m->mesh_vert + 3 * (m->mesh_vertadr[mesh] + v);
      double world[3];
      for (int a = 0; a < 3; ++a) {
        world[a] = d->geom_xpos[3 * g + a] + d->geom_xmat[9 * g + 3 * a] * local[0] +
                   d->geom_xmat[9 * g + 3 * a + 1] * local[1] + d->geom_xmat[9 * g + 3 * a + 2] * local[2];
      }
      ASSERT_GT(world[0], 1.0 - 0.3);
      ASSERT_LT(world[0], 4.0 + 0.3);
      ASSERT_LT(std::abs(world[1]), strip + 0.3);
      ASSERT_GT(world[2], -0.05);
      ASSERT_LT(world[2], t.stem_height_max + 0.05);
    }
  }
  EXPECT_EQ(meshes, m->nmesh);
  mj_deleteData(d);
  mj_deleteModel(m);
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

TEST(WorldBuilder, TheCameraDrawsTilesAndThePhysicsCollidesWithTheFullGrid) {
  Course c;
  c.patches = {{"hard", -2, 2, 0}, {"pebbles", 2, 5, 0}};
  SimulatorOptions o;
  const World w = build_world(c, o, RobotGeometry{});
  ASSERT_FALSE(w.patches[1].tiles.empty());
  EXPECT_NE(w.xml.find("type=\"hfield\" hfield=\"relief1\""), std::string::npos);
  EXPECT_NE(w.camera_xml.find("type=\"hfield\" hfield=\"relief1\""), std::string::npos);
  for (const auto& t : w.patches[1].tiles) {
    EXPECT_NE(w.camera_xml.find("<geom name=\"" + t.hfield_name + "\" type=\"hfield\""), std::string::npos)
        << t.hfield_name;
    // The physics' model has no tiles (their geoms would cost it every step).
    EXPECT_EQ(w.xml.find(t.hfield_name), std::string::npos) << t.hfield_name;
  }
  mjModel* physics_model = compile(w.xml);
  ASSERT_NE(physics_model, nullptr);
  mjModel* m = compile(w.camera_xml);
  ASSERT_NE(m, nullptr);
  // The same robot, so the physics' pose is the camera's.
  EXPECT_EQ(m->nq, physics_model->nq);
  EXPECT_EQ(m->nbody, physics_model->nbody);
  EXPECT_EQ(m->ngeom, physics_model->ngeom + static_cast<int>(w.patches[1].tiles.size()));
  mj_deleteModel(physics_model);
  const int physics = mj_name2id(m, mjOBJ_GEOM, "ground1");
  EXPECT_EQ(m->geom_group[physics], kPhysicsGroundGroup);
  EXPECT_EQ(m->geom_conaffinity[physics], 1);
  for (const auto& t : w.patches[1].tiles) {
    const int id = mj_name2id(m, mjOBJ_GEOM, t.hfield_name.c_str());
    ASSERT_GE(id, 0) << t.hfield_name;
    EXPECT_EQ(m->geom_group[id], kGroundTileGroup);
    EXPECT_EQ(m->geom_contype[id], 0);
    EXPECT_EQ(m->geom_conaffinity[id], 0);
    const int field = m->geom_dataid[id];
    EXPECT_EQ(m->hfield_nrow[field], t.rows);
    EXPECT_EQ(m->hfield_ncol[field], t.cols);
    EXPECT_NEAR(m->geom_pos[3 * id], (t.x_begin + t.x_end) / 2, 1e-9);
    EXPECT_NEAR(m->hfield_size[4 * field], (t.x_end - t.x_begin) / 2, 1e-9);
  }
  mj_deleteModel(m);
  o.camera = false;  // no camera: no tiles, and the camera's model is the physics'
  EXPECT_TRUE(build_world(c, o, RobotGeometry{}).patches[1].tiles.empty());
  EXPECT_TRUE(build_world(c, o, RobotGeometry{}).camera_xml.empty());
  o.camera = true, o.ground_tiles = false;
  EXPECT_TRUE(build_world(c, o, RobotGeometry{}).patches[1].tiles.empty());
  EXPECT_TRUE(build_world(c, o, RobotGeometry{}).camera_xml.empty());
}

}  // namespace
}  // namespace crossgait::sim
