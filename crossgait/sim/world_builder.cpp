#include "crossgait/sim/world_builder.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <random>
#include <sstream>
#include <string>

namespace crossgait::sim {

double HeightGrid::at(double x, double y) const {
  return at_node(std::clamp((x - x0) / spacing, 0.0, cols - 1.001), std::clamp((y - y0) / spacing, 0.0, rows - 1.001));
}

double HeightGrid::at_node(double u, double v) const {
  const int c = std::min(static_cast<int>(u), cols - 2), r = std::min(static_cast<int>(v), rows - 2);
  const double fu = u - c, fv = v - r;
  auto H = [&](int rr, int cc) { return static_cast<double>(h[static_cast<size_t>(rr) * cols + cc]); };
  return (1 - fv) * ((1 - fu) * H(r, c) + fu * H(r, c + 1)) + fv * ((1 - fu) * H(r + 1, c) + fu * H(r + 1, c + 1));
}

HeightGrid make_relief(const Patch& p, const TerrainPhysics& t, double width, std::mt19937_64& rng) {
  HeightGrid g;
  // Coarse enough to render fast on a CPU (llvmpipe draws every cell), fine enough for 3 cm stones.
  g.spacing = std::clamp(t.bump_radius_min / 1.2, 0.03, 0.05);
  g.x0 = p.x_begin;
  g.y0 = -width / 2;
  g.cols = static_cast<int>(std::ceil((p.x_end - p.x_begin) / g.spacing)) + 1;
  g.rows = static_cast<int>(std::ceil(width / g.spacing)) + 1;
  g.h.assign(static_cast<size_t>(g.rows) * g.cols, 0.f);
  std::uniform_real_distribution<double> ux(p.x_begin, p.x_end), uy(-width / 2, width / 2),
      uh(t.bump_height_min, t.bump_height_max), ur(t.bump_radius_min, t.bump_radius_max);
  const auto count = static_cast<long>(t.bumps_per_m2 * (p.x_end - p.x_begin) * width);
  for (long b = 0; b < count; ++b) {
    const double cx = ux(rng), cy = uy(rng), height = uh(rng), radius = ur(rng);
    const int c0 = std::max(0, static_cast<int>((cx - radius - g.x0) / g.spacing));
    const int c1 = std::min(g.cols - 1, static_cast<int>((cx + radius - g.x0) / g.spacing) + 1);
    const int r0 = std::max(0, static_cast<int>((cy - radius - g.y0) / g.spacing));
    const int r1 = std::min(g.rows - 1, static_cast<int>((cy + radius - g.y0) / g.spacing) + 1);
    for (int r = r0; r <= r1; ++r) {
      for (int c = c0; c <= c1; ++c) {
        const double dx = g.x0 + c * g.spacing - cx, dy = g.y0 + r * g.spacing - cy;
        const double q = 1 - (dx * dx + dy * dy) / (radius * radius);
        if (q <= 0) continue;
        auto& cell = g.h[static_cast<size_t>(r) * g.cols + c];
        cell = std::max(cell, static_cast<float>(height * q));
      }
    }
  }
  const double fade = 0.3;
  for (int c = 0; c < g.cols; ++c) {
    const double x = g.x0 + c * g.spacing;
    const double k = std::clamp(std::min(x - p.x_begin, p.x_end - x) / fade, 0.0, 1.0);
    for (int r = 0; r < g.rows; ++r) g.h[static_cast<size_t>(r) * g.cols + c] *= static_cast<float>(k);
  }
  for (float v : g.h) g.max_height = std::max(g.max_height, static_cast<double>(v));
  return g;
}

bool ViewFrustum::excludes(const std::array<double, 3>& lo, const std::array<double, 3>& hi) const {
  const std::array<double, 3> right{forward[1] * up[2] - forward[2] * up[1], forward[2] * up[0] - forward[0] * up[2],
                                    forward[0] * up[1] - forward[1] * up[0]};
  // Each corner in the camera's frame: x right, y up, z along the view.
  std::array<std::array<double, 3>, 8> corner{};
  for (int c = 0; c < 8; ++c) {
    const std::array<double, 3> p{(c & 1 ? hi : lo)[0] - eye[0], (c & 2 ? hi : lo)[1] - eye[1],
                                  (c & 4 ? hi : lo)[2] - eye[2]};
    auto dot = [&](const std::array<double, 3>& a) { return a[0] * p[0] + a[1] * p[1] + a[2] * p[2]; };
    corner[static_cast<size_t>(c)] = {dot(right), dot(up), dot(forward)};
  }
  // Outside if every corner is beyond one plane: the near plane or a side through the eye.
  auto all_beyond = [&](auto beyond) {
    for (const auto& q : corner) {
      if (!beyond(q)) return false;
    }
    return true;
  };
  return all_beyond([&](const auto& q) { return q[2] < near; }) ||
         all_beyond([&](const auto& q) { return q[0] * near < left * q[2]; }) ||
         all_beyond([&](const auto& q) { return q[0] * near > right_edge * q[2]; }) ||
         all_beyond([&](const auto& q) { return q[1] * near < bottom * q[2]; }) ||
         all_beyond([&](const auto& q) { return q[1] * near > top * q[2]; });
}

int ground_tile_level(double distance, const std::vector<double>& detail_distances) {
  int level = 0;
  for (double d : detail_distances) level += distance >= d;
  return level;
}

std::vector<GroundTile> ground_tiles(const HeightGrid& g, double tile_length, int levels) {
  if (g.rows < 2 || g.cols < 2 || levels < 1 || !(tile_length > 0)) {
    throw SimError("ground tiles need a grid of 2 x 2 nodes or more, a level or more and a positive length");
  }
  const int cells_x = g.cols - 1, cells_y = g.rows - 1;
  // Near-equal pieces of about tile_length along each axis, in whole cells.
  auto bounds = [&](int cells) {
    const long pieces = std::max(1L, std::lround(cells * g.spacing / tile_length));
    std::vector<int> b;
    for (long k = 0; k <= pieces; ++k) b.push_back(static_cast<int>(cells * k / pieces));
    return b;
  };
  const auto xs = bounds(cells_x), ys = bounds(cells_y);
  std::vector<GroundTile> tiles;
  for (size_t i = 0; i + 1 < xs.size(); ++i) {
    const int c0 = xs[i], c1 = xs[i + 1];
    for (size_t j = 0; j + 1 < ys.size(); ++j) {
      const int r0 = ys[j], r1 = ys[j + 1];
      for (int level = 0; level < levels; ++level) {
        const int f = 1 << level;
        GroundTile t;
        t.level = level;
        t.x_begin = g.x0 + c0 * g.spacing, t.x_end = g.x0 + c1 * g.spacing;
        t.y_begin = g.y0 + r0 * g.spacing, t.y_end = g.y0 + r1 * g.spacing;
        t.cols = (c1 - c0 + f - 1) / f + 1;
        t.rows = (r1 - r0 + f - 1) / f + 1;
        t.h.resize(static_cast<size_t>(t.rows) * t.cols);
        for (int r = 0; r < t.rows; ++r) {
          const double v = r0 + static_cast<double>(r1 - r0) * r / (t.rows - 1);
          for (int c = 0; c < t.cols; ++c) {
            const double u = c0 + static_cast<double>(c1 - c0) * c / (t.cols - 1);
            t.h[static_cast<size_t>(r) * t.cols + c] = static_cast<float>(g.at_node(u, v));
          }
        }
        t.top = *std::max_element(t.h.begin(), t.h.end());
        tiles.push_back(std::move(t));
      }
    }
  }
  return tiles;
}

namespace {

std::string rgb(const std::array<double, 3>& c, double alpha = -1) {
  std::ostringstream s;
  s << c[0] << " " << c[1] << " " << c[2];
  if (alpha >= 0) s << " " << alpha;
  return s.str();
}

// The plants of every patch as a few meshes (one per patch and shade), so that the renderer draws
// a handful of geoms instead of two boxes a plant: llvmpipe's cost is per draw call.
struct PlantMeshes {
  std::string assets, geoms;
};

constexpr int kPlantShades = 4;

PlantMeshes plant_meshes(const std::vector<WorldPatch>& patches, double half_width, std::mt19937_64& rng) {
  PlantMeshes out;
  for (size_t i = 0; i < patches.size(); ++i) {
    const auto& p = patches[i];
    const auto& t = p.terrain->physics;
    if (t.stems_per_m2 <= 0) continue;
    // Only in the strip the robot and its camera see (drawing every plant costs camera time).
    const double strip = std::min(1.0, half_width);
    const auto n = static_cast<long>(t.stems_per_m2 * (p.patch.x_end - p.patch.x_begin) * 2 * strip);
    std::uniform_real_distribution<double> ux(p.patch.x_begin, p.patch.x_end), uy(-strip, strip),
        uh(t.stem_height_min, t.stem_height_max), tilt(-0.25, 0.25), shade(0.75, 1.15), yaw(0, 2 * M_PI);
    std::array<std::ostringstream, kPlantShades> vertex, normal, face;
    std::array<int, kPlantShades> vertices{};
    auto add_box = [&](int s, const std::array<double, 3>& centre, const std::array<double, 3>& half,
                       const std::array<double, 3>& euler) {
      const auto corners = box_corners(centre, half, euler);
      // Each face its own four vertices with the face's normal: flat shading, as a box geom.
      for (int axis = 0; axis < 3; ++axis) {
        for (int side = 0; side < 2; ++side) {
          const int bit = 1 << axis;
          std::array<int, 4> ids{};
          int k = 0;
          for (int c = 0; c < 8; ++c) {
            if (((c & bit) != 0) == (side == 1)) ids[static_cast<size_t>(k++)] = c;
          }
          std::swap(ids[2], ids[3]);  // corners 0 1 3 2 of the face go round it
          const auto& a = corners[static_cast<size_t>(ids[0])];
          const auto& b = corners[static_cast<size_t>(ids[1])];
          const auto& c = corners[static_cast<size_t>(ids[2])];
          std::array<double, 3> u{b[0] - a[0], b[1] - a[1], b[2] - a[2]}, v{c[0] - a[0], c[1] - a[1], c[2] - a[2]};
          std::array<double, 3> nrm{u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]};
          const double len = std::sqrt(nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]);
          // Outward: from the box's centre towards the face.
          const double out_dot =
              nrm[0] * (a[0] - centre[0]) + nrm[1] * (a[1] - centre[1]) + nrm[2] * (a[2] - centre[2]);
          const bool flip = out_dot < 0;
          const size_t si = static_cast<size_t>(s);
          for (int q = 0; q < 4; ++q) {
            const auto& corner = corners[static_cast<size_t>(ids[static_cast<size_t>(q)])];
            vertex[si] << corner[0] << " " << corner[1] << " " << corner[2] << " ";
            const double sign = flip ? -1 : 1;
            normal[si] << sign * nrm[0] / len << " " << sign * nrm[1] / len << " " << sign * nrm[2] / len << " ";
          }
          const int base = vertices[si];
          if (flip) {
            face[si] << base << " " << base + 2 << " " << base + 1 << " " << base << " " << base + 3 << " "
                     << base + 2 << " ";
          } else {
            face[si] << base << " " << base + 1 << " " << base + 2 << " " << base << " " << base + 2 << " "
                     << base + 3 << " ";
          }
          vertices[si] += 4;
        }
      }
    };
    for (long s = 0; s < n; ++s) {
      const double sx = ux(rng), sy = uy(rng), h = uh(rng), k = shade(rng);
      const double ax = tilt(rng), ay = tilt(rng), az = yaw(rng);
      // The shade's bucket: kPlantShades levels over [0.75, 1.15).
      const int bucket = std::clamp(static_cast<int>((k - 0.75) / 0.4 * kPlantShades), 0, kPlantShades - 1);
      // A stem and a flat leaf at three quarters of its height. Small tilts: the stem's centre and
      // leaf follow the rotated axis to first order.
      add_box(bucket, {sx + ay * h / 2, sy - ax * h / 2, h / 2}, {0.006, 0.006, h / 2}, {ax, ay, az});
      add_box(bucket,
              {sx + ay * 0.75 * h + 0.03 * std::cos(az), sy - ax * 0.75 * h + 0.03 * std::sin(az), 0.75 * h},
              {0.07, 0.03, 0.003}, {ax, ay, az});
    }
    for (int s = 0; s < kPlantShades; ++s) {
      const size_t si = static_cast<size_t>(s);
      if (vertices[si] == 0) continue;
      const double k = 0.75 + (s + 0.5) * 0.4 / kPlantShades;
      const std::array<double, 3> col{std::min(1.0, p.look->stem_rgb[0] * k), std::min(1.0, p.look->stem_rgb[1] * k),
                                      std::min(1.0, p.look->stem_rgb[2] * k)};
      const std::string name = "plants" + std::to_string(i) + "_" + std::to_string(s);
      out.assets += "  <mesh name=\"" + name + "\" vertex=\"" + vertex[si].str() + "\" normal=\"" +
                    normal[si].str() + "\" face=\"" + face[si].str() + "\"/>\n";
      // A world geom, not bodies: hundreds of static bodies would slow MuJoCo's broad phase.
      out.geoms += "  <geom type=\"mesh\" mesh=\"" + name +
                   "\" contype=\"0\" conaffinity=\"0\" group=\"1\" rgba=\"" + rgb(col, 1) + "\"/>\n";
    }
  }
  return out;
}

}  // namespace

std::array<std::array<double, 3>, 8> box_corners(const std::array<double, 3>& centre,
                                                 const std::array<double, 3>& half,
                                                 const std::array<double, 3>& euler) {
  // MJCF's default eulerseq "xyz": intrinsic rotations about x, then the new y, then the new z,
  // R = Rx Ry Rz.
  const double cx = std::cos(euler[0]), sx = std::sin(euler[0]), cy = std::cos(euler[1]), sy = std::sin(euler[1]),
               cz = std::cos(euler[2]), sz = std::sin(euler[2]);
  const double rx[3][3] = {{1, 0, 0}, {0, cx, -sx}, {0, sx, cx}};
  const double ry[3][3] = {{cy, 0, sy}, {0, 1, 0}, {-sy, 0, cy}};
  const double rz[3][3] = {{cz, -sz, 0}, {sz, cz, 0}, {0, 0, 1}};
  double rxy[3][3], r[3][3];
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b < 3; ++b) {
      rxy[a][b] = 0;
      for (int k = 0; k < 3; ++k) rxy[a][b] += rx[a][k] * ry[k][b];
    }
  }
  for (int a = 0; a < 3; ++a) {
    for (int b = 0; b < 3; ++b) {
      r[a][b] = 0;
      for (int k = 0; k < 3; ++k) r[a][b] += rxy[a][k] * rz[k][b];
    }
  }
  std::array<std::array<double, 3>, 8> corners{};
  for (int c = 0; c < 8; ++c) {
    const double local[3] = {(c & 1 ? 1 : -1) * half[0], (c & 2 ? 1 : -1) * half[1], (c & 4 ? 1 : -1) * half[2]};
    for (int a = 0; a < 3; ++a) {
      corners[static_cast<size_t>(c)][static_cast<size_t>(a)] =
          centre[static_cast<size_t>(a)] + r[a][0] * local[0] + r[a][1] * local[1] + r[a][2] * local[2];
    }
  }
  return corners;
}

World build_world(const Course& course, const SimulatorOptions& options, const RobotGeometry& geometry) {
  World world;
  auto& patches = world.patches;
  auto& light = world.light;
  if (course.patches.empty()) throw SimError("course has no patches: give at least one terrain patch");
  std::mt19937_64 rng(options.seed * 0x9E3779B97F4A7C15ull + 12345);
  light = options.lighting >= 0 ? static_cast<Lighting>(options.lighting % 3)
                                : static_cast<Lighting>(std::uniform_int_distribution<int>(0, 2)(rng));
  double previous_end = course.patches.front().x_begin;
  for (size_t i = 0; i < course.patches.size(); ++i) {
    const auto& p = course.patches[i];
    if (!(p.x_end > p.x_begin) || std::abs(p.x_begin - previous_end) > 1e-9) {
      throw SimError("course patch " + std::to_string(i) + " (" + p.terrain +
                     "): patches must be contiguous with x_end > x_begin");
    }
    previous_end = p.x_end;
    WorldPatch w;
    w.patch = p;
    w.terrain = &terrain(p.terrain);
    const auto& looks = w.terrain->looks;
    int look = p.look;
    for (size_t k = 0; k < looks.size() && look < 0; ++k) {
      if (looks[k].name == p.terrain) look = static_cast<int>(k);  // an alias names its look
    }
    if (look < 0) look = std::uniform_int_distribution<int>(0, static_cast<int>(looks.size()) - 1)(rng);
    w.look = &looks[static_cast<size_t>(look) % looks.size()];
    if (w.terrain->physics.relief == Relief::kBumps) {
      w.grid = make_relief(p, w.terrain->physics, course.width, rng);
      w.rough = w.grid.max_height > 1e-4;
      w.hfield_name = "relief" + std::to_string(i);
      if (options.camera && options.ground_tiles && w.rough) {
        w.tiles = ground_tiles(w.grid, kGroundTileLength,
                               static_cast<int>(options.config.ground_detail_distances.size()) + 1);
        for (size_t k = 0; k < w.tiles.size(); ++k) {
          w.tiles[k].hfield_name = w.hfield_name + "_tile" + std::to_string(k);
        }
      }
    }
    patches.push_back(std::move(w));
  }

  const PlantMeshes plants = plant_meshes(patches, course.width / 2, rng);
  // The MJCF: lights, per-patch ground (box or height field) with its own contact parameters,
  // visual-only plants, then the robot; with_tiles adds the camera's ground tiles.
  const std::vector<GroundTile> no_tiles;
  auto write_mjcf = [&](bool with_tiles) {
    std::ostringstream x;
    const auto& c = options.config;
    x << "<mujoco model=\"crossgait_world\">\n<compiler angle=\"radian\"/>\n"
      << "<option timestep=\"" << c.dt << "\"/>\n"
      // The camera's data only ever holds a pose (no contacts, no constraints): a small arena,
      // where the physics' 1500 constraint rows would take tens of MB to allocate and clear.
      << (with_tiles ? "<size njmax=\"10\" nconmax=\"10\"/>\n" : "<size njmax=\"1500\" nconmax=\"400\"/>\n")
      << "<visual>\n  <global offwidth=\"" << std::max(c.camera_width, 960) << "\" offheight=\""
      << std::max(c.camera_height, 540) << "\"/>\n  <quality shadowsize=\"0\" offsamples=\"0\" numslices=\"12\" numstacks=\"6\"/>\n"
      // Near clipping scales with the model's extent (tens of metres with the run-out): keep it
      // well under the 0.4 m from the front camera to the ground it looks at.
      << "  <map znear=\"0.002\"/>\n";
    const char* headlight = light == Lighting::kSun        ? "ambient=\"0.35 0.35 0.35\" diffuse=\"0.25 0.25 0.25\""
                            : light == Lighting::kOvercast ? "ambient=\"0.55 0.55 0.57\" diffuse=\"0.25 0.25 0.26\""
                                                           : "ambient=\"0.22 0.24 0.28\" diffuse=\"0.15 0.16 0.2\"";
    x << "  <headlight " << headlight << " specular=\"0 0 0\"/>\n</visual>\n"
      // Robot geoms collide with the ground only (terrain geoms: contype 0, conaffinity 1).
      << "<default><geom contype=\"1\" conaffinity=\"0\"/><site group=\"4\"/>"
      << "<joint armature=\"0.02\" damping=\"0.3\"/></default>\n<asset>\n";
    const char* sky = light == Lighting::kSun ? "0.45 0.65 0.95" : light == Lighting::kOvercast ? "0.7 0.72 0.75" : "0.35 0.42 0.5";
    x << "  <texture name=\"sky\" type=\"skybox\" builtin=\"gradient\" rgb1=\"" << sky
      << "\" rgb2=\"0.9 0.9 0.9\" width=\"64\" height=\"64\"/>\n";
    for (size_t i = 0; i < patches.size(); ++i) {
      const auto& p = patches[i];
      const auto& l = *p.look;
      x << "  <texture name=\"tex" << i << "\" type=\"2d\" builtin=\"" << l.builtin << "\" rgb1=\"" << rgb(l.rgb1)
        << "\" rgb2=\"" << rgb(l.rgb2) << "\" mark=\"random\" random=\"" << l.random << "\" markrgb=\""
        << rgb(l.mark) << "\" width=\"256\" height=\"256\"/>\n"
        << "  <material name=\"mat" << i << "\" texture=\"tex" << i << "\" texuniform=\"true\" texrepeat=\""
        << 1.0 / l.texture_size << " " << 1.0 / l.texture_size << "\"/>\n";
      if (p.rough) {
        x << "  <hfield name=\"" << p.hfield_name << "\" nrow=\"" << p.grid.rows << "\" ncol=\"" << p.grid.cols
          << "\" size=\"" << (p.grid.cols - 1) * p.grid.spacing / 2 << " " << (p.grid.rows - 1) * p.grid.spacing / 2
          << " " << p.grid.max_height << " 0.05\"/>\n";
        for (const auto& t : with_tiles ? p.tiles : no_tiles) {
          x << "  <hfield name=\"" << t.hfield_name << "\" nrow=\"" << t.rows << "\" ncol=\"" << t.cols << "\" size=\""
            << (t.x_end - t.x_begin) / 2 << " " << (t.y_end - t.y_begin) / 2 << " " << p.grid.max_height
            << " 0.05\"/>\n";
        }
      }
    }
    x << plants.assets << "  <material name=\"runout\" rgba=\"0.5 0.5 0.5 1\"/>\n</asset>\n<worldbody>\n";
    const char* sun = light == Lighting::kSun ? "0.85 0.82 0.75" : light == Lighting::kOvercast ? "0.35 0.35 0.36" : "0.12 0.13 0.16";
    x << "  <light directional=\"true\" pos=\"0 0 10\" dir=\"-0.3 0.2 -1\" diffuse=\"" << sun
      << "\" specular=\"0.1 0.1 0.1\" castshadow=\"false\"/>\n";
    auto contact = [](const TerrainPhysics& t) {
      std::ostringstream s;
      s << " contype=\"0\" conaffinity=\"1\" priority=\"1\" friction=\"" << t.friction << " 0.005 0.0001\" solref=\""
        << t.solref[0] << " " << t.solref[1] << "\" solimp=\"" << t.solimp[0] << " " << t.solimp[1] << " "
        << t.solimp[2] << "\"";
      return s.str();
    };
    const double half_width = course.width / 2;
    for (size_t i = 0; i < patches.size(); ++i) {
      const auto& p = patches[i];
      const double cx = (p.patch.x_begin + p.patch.x_end) / 2, hx = (p.patch.x_end - p.patch.x_begin) / 2;
      if (p.rough) {
        x << "  <geom name=\"ground" << i << "\" type=\"hfield\" hfield=\"" << p.hfield_name << "\" pos=\""
          << p.grid.x0 + (p.grid.cols - 1) * p.grid.spacing / 2 << " " << p.grid.y0 + (p.grid.rows - 1) * p.grid.spacing / 2
          << " 0\" material=\"mat" << i << "\" group=\"" << kPhysicsGroundGroup << "\"" << contact(p.terrain->physics)
          << "/>\n";
        for (const auto& t : with_tiles ? p.tiles : no_tiles) {
          x << "  <geom name=\"" << t.hfield_name << "\" type=\"hfield\" hfield=\"" << t.hfield_name << "\" pos=\""
            << (t.x_begin + t.x_end) / 2 << " " << (t.y_begin + t.y_end) / 2 << " 0\" material=\"mat" << i
            << "\" contype=\"0\" conaffinity=\"0\" group=\"" << kGroundTileGroup << "\"/>\n";
        }
        // A flat floor under the height field where it has no stones.
      }
      x << "  <geom name=\"floor" << i << "\" type=\"box\" pos=\"" << cx << " 0 -0.25\" size=\"" << hx << " "
        << half_width << " 0.25\" material=\"mat" << i << "\""
        // Under a height field the camera draws the field (or its tiles) and not the floor: the two
        // meet at z = 0, where the floor's top would fight the field for the same pixels.
        << (p.rough ? " group=\"" + std::to_string(kPhysicsGroundGroup) + "\"" : std::string()) << contact(p.terrain->physics)
        << "/>\n";
    }
    // Hard run-out beyond the ends and along the sides (top at z = 0, not under the course, so
    // soft patches stay soft), so a robot that strays does not fall off the world.
    const double x0 = patches.front().patch.x_begin, x1 = patches.back().patch.x_end;
    const double side = 20, mid = (x0 + x1) / 2, half = (x1 - x0) / 2;
    const TerrainPhysics hard;
    auto box = [&](const char* name, double px, double py, double sx, double sy) {
      x << "  <geom name=\"" << name << "\" type=\"box\" pos=\"" << px << " " << py << " -0.05\" size=\"" << sx
        << " " << sy << " 0.05\" material=\"runout\"" << contact(hard) << "/>\n";
    };
    box("runout_back", x0 - side / 2, 0, side / 2, half_width + side);
    box("runout_front", x1 + side / 2, 0, side / 2, half_width + side);
    box("runout_left", mid, half_width + side / 2, half, side / 2);
    box("runout_right", mid, -half_width - side / 2, half, side / 2);
    // Plants: thin stems with a flat leaf, visual only (the canopy forces act on the legs).
    x << plants.geoms;
    x << robot_body_mjcf(geometry, geometry.thigh_length + geometry.shank_length) << "</worldbody>\n"
      << robot_actuator_mjcf() << robot_sensor_mjcf() << "</mujoco>\n";
    return x.str();
  };
  world.xml = write_mjcf(false);
  if (std::any_of(patches.begin(), patches.end(), [](const WorldPatch& p) { return !p.tiles.empty(); })) {
    world.camera_xml = write_mjcf(true);
  }
  return world;
}

}  // namespace crossgait::sim
