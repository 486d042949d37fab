#include "crossgait/sim/world_builder.h"

#include <algorithm>
#include <cmath>
#include <random>
#include <sstream>
#include <string>

namespace crossgait::sim {

double HeightGrid::at(double x, double y) const {
  const double u = std::clamp((x - x0) / spacing, 0.0, cols - 1.001);
  const double v = std::clamp((y - y0) / spacing, 0.0, rows - 1.001);
  const int c = static_cast<int>(u), r = static_cast<int>(v);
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

namespace {

std::string rgb(const std::array<double, 3>& c, double alpha = -1) {
  std::ostringstream s;
  s << c[0] << " " << c[1] << " " << c[2];
  if (alpha >= 0) s << " " << alpha;
  return s.str();
}

}  // namespace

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
    }
    patches.push_back(std::move(w));
  }

  // The MJCF: lights, per-patch ground (box or height field) with its own contact parameters,
  // visual-only plants, then the robot.
  std::ostringstream x;
  const auto& c = options.config;
  x << "<mujoco model=\"crossgait_world\">\n<compiler angle=\"radian\"/>\n"
    << "<option timestep=\"" << c.dt << "\"/>\n"
    << "<size njmax=\"1500\" nconmax=\"400\"/>\n"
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
    }
  }
  x << "  <material name=\"runout\" rgba=\"0.5 0.5 0.5 1\"/>\n</asset>\n<worldbody>\n";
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
        << " 0\" material=\"mat" << i << "\"" << contact(p.terrain->physics) << "/>\n";
      // A flat floor under the height field where it has no stones.
    }
    x << "  <geom name=\"floor" << i << "\" type=\"box\" pos=\"" << cx << " 0 -0.25\" size=\"" << hx << " "
      << half_width << " 0.25\" material=\"mat" << i << "\"" << contact(p.terrain->physics) << "/>\n";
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
  // Plants: thin stems with a flat leaf (boxes: cheap to draw), visual only (the canopy forces act on the legs).
  for (const auto& p : patches) {
    const auto& t = p.terrain->physics;
    if (t.stems_per_m2 <= 0) continue;
    // Only in the strip the robot and its camera see (drawing every plant costs camera time).
    const double strip = std::min(1.0, half_width);
    const auto n = static_cast<long>(t.stems_per_m2 * (p.patch.x_end - p.patch.x_begin) * 2 * strip);
    std::uniform_real_distribution<double> ux(p.patch.x_begin, p.patch.x_end), uy(-strip, strip),
        uh(t.stem_height_min, t.stem_height_max), tilt(-0.25, 0.25), shade(0.75, 1.15), yaw(0, 2 * M_PI);
    for (long s = 0; s < n; ++s) {
      const double sx = ux(rng), sy = uy(rng), h = uh(rng), k = shade(rng);
      const std::array<double, 3> col{std::min(1.0, p.look->stem_rgb[0] * k), std::min(1.0, p.look->stem_rgb[1] * k),
                                      std::min(1.0, p.look->stem_rgb[2] * k)};
      const double ax = tilt(rng), ay = tilt(rng), az = yaw(rng);
      // World geoms, not bodies: hundreds of static bodies would slow MuJoCo's broad phase.
      // Small tilts: the stem's centre and leaf follow the rotated axis to first order.
      const std::string euler = std::to_string(ax) + " " + std::to_string(ay) + " " + std::to_string(az);
      x << "  <geom type=\"box\" size=\"0.006 0.006 " << h / 2 << "\" pos=\"" << sx + ay * h / 2 << " "
        << sy - ax * h / 2 << " " << h / 2 << "\" euler=\"" << euler
        << "\" contype=\"0\" conaffinity=\"0\" group=\"1\" rgba=\"" << rgb(col, 1) << "\"/>"
        << "<geom type=\"box\" size=\"0.07 0.03 0.003\" pos=\"" << sx + ay * 0.75 * h + 0.03 * std::cos(az) << " "
        << sy - ax * 0.75 * h + 0.03 * std::sin(az) << " " << 0.75 * h << "\" euler=\"" << euler
        << "\" contype=\"0\" conaffinity=\"0\" group=\"1\" rgba=\"" << rgb(col, 1) << "\"/>\n";
    }
  }
  x << robot_body_mjcf(geometry, geometry.thigh_length + geometry.shank_length) << "</worldbody>\n"
    << robot_actuator_mjcf() << robot_sensor_mjcf() << "</mujoco>\n";
  world.xml = x.str();
  return world;
}

}  // namespace crossgait::sim
