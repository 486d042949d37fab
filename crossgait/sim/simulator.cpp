#include "crossgait/sim/simulator.h"

#include <EGL/egl.h>
#include <mujoco/mujoco.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <mutex>
#include <random>
#include <sstream>
#include <stdexcept>

namespace crossgait::sim {

namespace {

// A height grid over one patch (m above z = 0), row-major with rows along y.
struct HeightGrid {
  double x0 = 0, y0 = 0, spacing = 0.04;
  int rows = 0, cols = 0;
  std::vector<float> h;
  double max_height = 0;
  double at(double x, double y) const {
    const double u = std::clamp((x - x0) / spacing, 0.0, cols - 1.001);
    const double v = std::clamp((y - y0) / spacing, 0.0, rows - 1.001);
    const int c = static_cast<int>(u), r = static_cast<int>(v);
    const double fu = u - c, fv = v - r;
    auto H = [&](int rr, int cc) { return static_cast<double>(h[static_cast<size_t>(rr) * cols + cc]); };
    return (1 - fv) * ((1 - fu) * H(r, c) + fu * H(r, c + 1)) + fv * ((1 - fu) * H(r + 1, c) + fu * H(r + 1, c + 1));
  }
};

struct WorldPatch {
  Patch patch;
  const Terrain* terrain = nullptr;
  const TerrainLook* look = nullptr;
  bool rough = false;
  HeightGrid grid;
  std::string hfield_name;
};

// Stones or dunes: domes h (1 - (r/R)^2), overlapping by max, faded out near the patch ends so
// patches join without a step.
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

std::string rgb(const std::array<double, 3>& c, double alpha = -1) {
  std::ostringstream s;
  s << c[0] << " " << c[1] << " " << c[2];
  if (alpha >= 0) s << " " << alpha;
  return s.str();
}

// One EGL context for the process, made current once (the simulator renders on one thread).
void ensure_gl_context() {
  static std::once_flag once;
  static std::string error;
  std::call_once(once, [] {
    setenv("EGL_PLATFORM", "surfaceless", 0);  // no display here; keeps a user's choice
    EGLDisplay display = eglGetDisplay(EGL_DEFAULT_DISPLAY);
    EGLint major = 0, minor = 0;
    if (display == EGL_NO_DISPLAY || !eglInitialize(display, &major, &minor)) {
      error = "EGL: no display could be initialised (install libegl-mesa0 libgl1-mesa-dri, or set EGL_PLATFORM)";
      return;
    }
    // Surfaceless Mesa offers pbuffer configs only (the default surface type is a window).
    const EGLint attributes[] = {EGL_SURFACE_TYPE, EGL_PBUFFER_BIT, EGL_RED_SIZE, 8, EGL_GREEN_SIZE, 8,
                                 EGL_BLUE_SIZE, 8, EGL_ALPHA_SIZE, 8, EGL_DEPTH_SIZE, 24, EGL_STENCIL_SIZE, 8,
                                 EGL_RENDERABLE_TYPE, EGL_OPENGL_BIT, EGL_NONE};
    EGLConfig config;
    EGLint count = 0;
    if (!eglChooseConfig(display, attributes, &config, 1, &count) || count < 1) {
      error = "EGL: no RGBA8 + depth OpenGL pbuffer config (Mesa's libegl-mesa0 and libgl1-mesa-dri provide one)";
      return;
    }
    eglBindAPI(EGL_OPENGL_API);
    EGLContext context = eglCreateContext(display, config, EGL_NO_CONTEXT, nullptr);
    if (context == EGL_NO_CONTEXT || !eglMakeCurrent(display, EGL_NO_SURFACE, EGL_NO_SURFACE, context)) {
      error = "EGL: cannot create or bind an OpenGL context";
    }
  });
  if (!error.empty()) throw std::runtime_error(error);
}

int steps_between(double rate_hz, double dt) {
  return std::max(1, static_cast<int>(std::lround(1.0 / (rate_hz * dt))));
}

}  // namespace

struct Simulator::Impl {
  SimulatorOptions options;
  RobotGeometry geometry;
  std::vector<WorldPatch> patches;
  std::string xml;
  Lighting light = Lighting::kSun;
  mjModel* m = nullptr;
  mjData* d = nullptr;
  GaitController controller;
  GaitCommand command;
  std::mt19937_64 noise_rng;
  std::normal_distribution<double> normal{0.0, 1.0};
  long step_index = 0;
  int imu_every = 1, joints_every = 1, camera_every = 1;
  std::array<int, kJoints> qpos_adr{}, dof_adr{}, actuator{};
  std::array<int, kLegs> foot_site{}, knee_site{}, shank_body{};
  int torso_body = 0, acc_adr = 0, gyro_adr = 0, front_camera = 0;
  std::array<bool, kLegs> tethered{};
  std::array<std::array<double, 3>, kLegs> anchor{};
  std::vector<mjtNum> jacobian;
  // Rendering (only with the camera on).
  bool render = false;
  mjvScene scene;
  mjvOption vis_options;
  mjrContext context;
  std::vector<unsigned char> pixels;

  Impl(const Course& course, const SimulatorOptions& o) : options(o), controller(geometry, o.config.controller) {}
  ~Impl() {
    if (render) {
      mjr_freeContext(&context);
      mjv_freeScene(&scene);
    }
    if (d) mj_deleteData(d);
    if (m) mj_deleteModel(m);
  }

  const WorldPatch* patch_at(double x) const {
    for (const auto& p : patches) {
      if (x < p.patch.x_end) return &p;
    }
    return &patches.back();
  }
  double ground(double x, double y) const {
    const auto* p = patch_at(x);
    if (!p->rough || x < p->patch.x_begin || x > p->patch.x_end) return 0;
    if (std::abs(y) > options_width() / 2) return 0;
    return p->grid.at(x, y);
  }
  double options_width_ = 4;
  double options_width() const { return options_width_; }

  void build(const Course& course);
  void compile();
  void set_initial_pose();
  void apply_terrain_forces();
  ControllerInput controller_input();
  cv::Mat render_camera(const mjvCamera& camera, int width, int height);
};

void Simulator::Impl::build(const Course& course) {
  if (course.patches.empty()) throw SimError("course has no patches: give at least one terrain patch");
  std::mt19937_64 rng(options.seed * 0x9E3779B97F4A7C15ull + 12345);
  options_width_ = course.width;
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
  xml = x.str();
}

void Simulator::Impl::compile() {
  auto vfs = std::make_unique<mjVFS>();
  mj_defaultVFS(vfs.get());
  const char* name = "crossgait_world.xml";
  if (mj_makeEmptyFileVFS(vfs.get(), name, static_cast<int>(xml.size())) != 0) {
    throw std::runtime_error("MuJoCo: cannot create the in-memory MJCF file");
  }
  const int index = mj_findFileVFS(vfs.get(), name);
  std::memcpy(vfs->filedata[index], xml.data(), xml.size());
  char error[1000] = "";
  m = mj_loadXML(name, vfs.get(), error, sizeof(error));
  mj_deleteVFS(vfs.get());
  if (!m) throw std::runtime_error(std::string("MuJoCo could not compile the world: ") + error);
  // Height fields: normalised elevations.
  for (const auto& p : patches) {
    if (!p.rough) continue;
    const int id = mj_name2id(m, mjOBJ_HFIELD, p.hfield_name.c_str());
    float* data = m->hfield_data + m->hfield_adr[id];
    for (size_t k = 0; k < p.grid.h.size(); ++k) data[k] = static_cast<float>(p.grid.h[k] / p.grid.max_height);
  }
  d = mj_makeData(m);
  const auto& names = joint_names();
  for (int j = 0; j < kJoints; ++j) {
    const int id = mj_name2id(m, mjOBJ_JOINT, names[j].c_str());
    qpos_adr[j] = m->jnt_qposadr[id];
    dof_adr[j] = m->jnt_dofadr[id];
    actuator[j] = mj_name2id(m, mjOBJ_ACTUATOR, names[j].c_str());
  }
  for (int leg = 0; leg < kLegs; ++leg) {
    const std::string n = leg_names()[leg];
    foot_site[leg] = mj_name2id(m, mjOBJ_SITE, (n + "_foot").c_str());
    knee_site[leg] = mj_name2id(m, mjOBJ_SITE, (n + "_knee").c_str());
    shank_body[leg] = mj_name2id(m, mjOBJ_BODY, (n + "_shank").c_str());
  }
  torso_body = mj_name2id(m, mjOBJ_BODY, "torso");
  acc_adr = m->sensor_adr[mj_name2id(m, mjOBJ_SENSOR, "accelerometer")];
  gyro_adr = m->sensor_adr[mj_name2id(m, mjOBJ_SENSOR, "gyro")];
  front_camera = mj_name2id(m, mjOBJ_CAMERA, "front");
  jacobian.assign(static_cast<size_t>(3 * m->nv), 0);
  const auto& c = options.config;
  imu_every = steps_between(c.imu_rate_hz, c.dt);
  joints_every = steps_between(c.joint_rate_hz, c.dt);
  camera_every = steps_between(c.camera_rate_hz, c.dt);
  if (options.camera) {
    ensure_gl_context();
    mjv_defaultScene(&scene);
    mjv_defaultOption(&vis_options);
    mjr_defaultContext(&context);
    mjv_makeScene(m, &scene, m->ngeom + 200);
    mjr_makeContext(m, &context, mjFONTSCALE_100);
    mjr_setBuffer(mjFB_OFFSCREEN, &context);
    render = true;
  }
}

void Simulator::Impl::set_initial_pose() {
  mj_resetData(m, d);
  double highest = 0;
  for (double dx : {-geometry.hip_x, geometry.hip_x}) {
    for (double dy : {-0.3, 0.0, 0.3}) highest = std::max(highest, ground(options.start_x + dx, options.start_y + dy));
  }
  d->qpos[0] = options.start_x;
  d->qpos[1] = options.start_y;
  d->qpos[2] = options.config.controller.stand_height + highest + 0.01;
  d->qpos[3] = 1, d->qpos[4] = d->qpos[5] = d->qpos[6] = 0;
  const auto q = controller.standing_pose(command.hip_splay);
  for (int j = 0; j < kJoints; ++j) d->qpos[qpos_adr[j]] = q[j];
  mj_forward(m, d);
}

ControllerInput Simulator::Impl::controller_input() {
  ControllerInput in;
  in.time = d->time;
  for (int k = 0; k < 3; ++k) in.position[k] = d->qpos[k];
  for (int k = 0; k < 9; ++k) in.rotation[k] = d->xmat[9 * torso_body + k];
  for (int k = 0; k < 3; ++k) in.velocity[k] = d->qvel[k];
  // The free joint's angular velocity is in the torso frame: rotate to world.
  for (int r = 0; r < 3; ++r) {
    in.angular_velocity[r] = 0;
    for (int k = 0; k < 3; ++k) in.angular_velocity[r] += in.rotation[3 * r + k] * d->qvel[3 + k];
  }
  for (int j = 0; j < kJoints; ++j) {
    in.q[j] = d->qpos[qpos_adr[j]];
    in.qd[j] = d->qvel[dof_adr[j]];
  }
  for (int leg = 0; leg < kLegs; ++leg) {
    mj_jacSite(m, d, jacobian.data(), nullptr, foot_site[leg]);
    for (int r = 0; r < 3; ++r) {
      for (int k = 0; k < 3; ++k) in.foot_jacobian[leg][3 * r + k] = jacobian[static_cast<size_t>(r * m->nv + dof_adr[3 * leg + k])];
    }
  }
  return in;
}

void Simulator::Impl::apply_terrain_forces() {
  mju_zero(d->qfrc_applied, m->nv);
  const double r = geometry.foot_radius;
  for (int leg = 0; leg < kLegs; ++leg) {
    const mjtNum* pf = d->site_xpos + 3 * foot_site[leg];
    const mjtNum* pk = d->site_xpos + 3 * knee_site[leg];
    mjtNum vf6[6], vk6[6];
    mj_objectVelocity(m, d, mjOBJ_SITE, foot_site[leg], vf6, 0);
    mj_objectVelocity(m, d, mjOBJ_SITE, knee_site[leg], vk6, 0);
    const auto& t = patch_at(pf[0])->terrain->physics;
    const double g = ground(pf[0], pf[1]);
    mjtNum zero[3] = {0, 0, 0};
    auto density = [&](double height) {
      if (t.canopy_height <= 0 || height >= t.canopy_height) return 0.0;
      const double u = 1 - std::max(height, 0.0) / t.canopy_height;
      return u * u;
    };
    // Canopy drag on the shank, sampled at four points between knee and foot.
    if (t.canopy_height > 0 && (t.canopy_drag_linear > 0 || t.canopy_drag_quadratic > 0)) {
      const double segment = geometry.shank_length / 4;
      for (int s = 0; s < 4; ++s) {
        const double u = (s + 0.5) / 4;
        mjtNum point[3], force[3] = {0, 0, 0};
        double v[2];
        for (int k = 0; k < 3; ++k) point[k] = pk[k] + (pf[k] - pk[k]) * u;
        for (int k = 0; k < 2; ++k) v[k] = vk6[3 + k] + (vf6[3 + k] - vk6[3 + k]) * u;
        const double rho = density(point[2] - g);
        if (rho <= 0) continue;
        const double speed = std::hypot(v[0], v[1]);
        for (int k = 0; k < 2; ++k) {
          force[k] = -(t.canopy_drag_linear + t.canopy_drag_quadratic * speed) * v[k] * rho * segment;
        }
        mj_applyFT(m, d, force, zero, point, shank_body[leg], d->qfrc_applied);
      }
    }
    // Entangling stems: an elastic-plastic tether from where the foot entered the canopy.
    if (t.tether_stiffness > 0) {
      const double height = pf[2] - r - g;
      if (height < t.canopy_height) {
        if (!tethered[leg]) {
          tethered[leg] = true;
          for (int k = 0; k < 3; ++k) anchor[leg][k] = pf[k];
        }
        double delta[3], norm = 0;
        for (int k = 0; k < 3; ++k) {
          delta[k] = pf[k] - anchor[leg][k];
          norm += delta[k] * delta[k];
        }
        norm = std::sqrt(norm);
        if (t.tether_stiffness * norm > t.tether_yield) {
          const double keep = t.tether_yield / (t.tether_stiffness * norm);
          for (int k = 0; k < 3; ++k) {
            delta[k] *= keep;
            anchor[leg][k] = pf[k] - delta[k];
          }
        }
        const double rho = density(height);
        mjtNum force[3], point[3] = {pf[0], pf[1], pf[2]};
        for (int k = 0; k < 3; ++k) force[k] = -t.tether_stiffness * delta[k] * rho;
        mj_applyFT(m, d, force, zero, point, shank_body[leg], d->qfrc_applied);
      } else {
        tethered[leg] = false;
      }
    }
    // A sunk foot plows: horizontal resistance growing with depth, plus drag.
    if (t.plow_stiffness > 0 || t.sink_drag > 0) {
      const double depth = g - (pf[2] - r);
      if (depth > 0) {
        const double vx = vf6[3], vy = vf6[4], speed = std::hypot(vx, vy);
        mjtNum force[3] = {0, 0, 0}, point[3] = {pf[0], pf[1], pf[2]};
        // Applied explicitly, so the damping coefficient stays below what a step of the light
        // lower leg can integrate stably (c dt / m < 1).
        const double coefficient = std::min(t.plow_stiffness * depth / (speed + 0.3) + t.sink_drag * depth, 150.0);
        force[0] = -coefficient * vx;
        force[1] = -coefficient * vy;
        mj_applyFT(m, d, force, zero, point, shank_body[leg], d->qfrc_applied);
      }
    }
  }
}

cv::Mat Simulator::Impl::render_camera(const mjvCamera& camera, int width, int height) {
  if (!render) throw std::logic_error("Simulator: rendering needs SimulatorOptions::camera = true");
  width = std::min(width, context.offWidth);
  height = std::min(height, context.offHeight);
  mjrRect viewport{0, 0, width, height};
  mjvCamera cam = camera;
  mjv_updateScene(m, d, &vis_options, nullptr, &cam, mjCAT_ALL, &scene);
  mjr_render(viewport, &scene, &context);
  pixels.resize(static_cast<size_t>(width) * height * 3);
  mjr_readPixels(pixels.data(), nullptr, viewport, &context);
  cv::Mat image(height, width, CV_8UC3);
  // OpenGL rows start at the bottom.
  for (int row = 0; row < height; ++row) {
    std::memcpy(image.ptr(row), pixels.data() + static_cast<size_t>(height - 1 - row) * width * 3,
                static_cast<size_t>(width) * 3);
  }
  return image;
}

Simulator::Simulator(const Course& course, const SimulatorOptions& options)
    : impl_(std::make_unique<Impl>(course, options)) {
  impl_->noise_rng.seed(options.seed * 7919ull + 17);
  impl_->build(course);
  impl_->compile();
  impl_->set_initial_pose();
}

Simulator::~Simulator() = default;

void Simulator::set_command(const GaitCommand& command) { impl_->command = command; }
const GaitCommand& Simulator::command() const { return impl_->command; }

void Simulator::step(const data::RecordingVisitor& sink) {
  auto& s = *impl_;
  const auto tau = s.controller.update(s.controller_input(), s.command, s.options.config.dt);
  for (int j = 0; j < kJoints; ++j) s.d->ctrl[s.actuator[j]] = tau[j];
  s.apply_terrain_forces();
  mj_step(s.m, s.d);
  ++s.step_index;
  const auto& c = s.options.config;
  const double stamp = s.d->time;
  // Sensors read at mj_step's forward pass (the state before integration), published now.
  if (s.step_index % s.imu_every == 0 && sink.on_imu) {
    data::ImuSample imu;
    imu.stamp = stamp;
    for (int k = 0; k < 3; ++k) {
      imu.linear_acceleration[k] = s.d->sensordata[s.acc_adr + k] + c.imu_accel_noise * s.normal(s.noise_rng);
      imu.angular_velocity[k] = s.d->sensordata[s.gyro_adr + k] + c.imu_gyro_noise * s.normal(s.noise_rng);
    }
    sink.on_imu(imu);
  }
  if (s.step_index % s.joints_every == 0 && sink.on_joints) {
    data::JointStateSample joints;
    joints.stamp = stamp;
    joints.names = joint_names();
    joints.effort.resize(kJoints);
    for (int j = 0; j < kJoints; ++j) {
      joints.effort[j] = s.d->actuator_force[s.actuator[j]] + c.effort_noise * s.normal(s.noise_rng);
    }
    sink.on_joints(joints);
  }
  if (s.render && s.step_index % s.camera_every == 0 && sink.on_camera) {
    data::CameraFrame frame;
    frame.stamp = stamp;
    frame.rgb = render_front();
    sink.on_camera(std::move(frame));
  }
}

double Simulator::time() const { return impl_->d->time; }

RobotState Simulator::state() const {
  const auto& s = *impl_;
  RobotState r;
  r.time = s.d->time;
  for (int k = 0; k < 3; ++k) r.position[k] = s.d->qpos[k];
  for (int k = 0; k < 3; ++k) r.velocity[k] = s.d->qvel[k];
  const mjtNum* R = s.d->xmat + 9 * s.torso_body;
  r.roll_pitch_yaw = {std::atan2(R[7], R[8]), std::asin(std::clamp(-R[6], -1.0, 1.0)), std::atan2(R[3], R[0])};
  for (int leg = 0; leg < kLegs; ++leg) {
    for (int k = 0; k < 3; ++k) r.feet[leg][k] = s.d->site_xpos[3 * s.foot_site[leg] + k];
  }
  r.ground_height = s.ground(r.position[0], r.position[1]);
  r.terrain = s.patch_at(r.position[0])->patch.terrain;
  return r;
}

bool Simulator::fallen() const {
  const auto r = state();
  const auto& c = impl_->options.config;
  return r.position[2] - r.ground_height < c.fall_height || std::abs(r.roll_pitch_yaw[0]) > c.fall_tilt ||
         std::abs(r.roll_pitch_yaw[1]) > c.fall_tilt;
}

Lighting Simulator::lighting() const { return impl_->light; }

std::array<double, kJoints> Simulator::joint_torques() const {
  std::array<double, kJoints> t{};
  for (int j = 0; j < kJoints; ++j) t[j] = impl_->d->actuator_force[impl_->actuator[j]];
  return t;
}

double Simulator::ground_height(double x, double y) const { return impl_->ground(x, y); }
const std::string& Simulator::terrain_at(double x) const { return impl_->patch_at(x)->patch.terrain; }

cv::Mat Simulator::render_chase(int width, int height) {
  mjvCamera cam;
  mjv_defaultCamera(&cam);
  cam.type = mjCAMERA_TRACKING;
  cam.trackbodyid = impl_->torso_body;
  cam.distance = 3.0;
  cam.azimuth = 215;
  cam.elevation = -22;
  return impl_->render_camera(cam, width, height);
}

cv::Mat Simulator::render_front() {
  mjvCamera cam;
  mjv_defaultCamera(&cam);
  cam.type = mjCAMERA_FIXED;
  cam.fixedcamid = impl_->front_camera;
  const auto& c = impl_->options.config;
  return impl_->render_camera(cam, c.camera_width, c.camera_height);
}

const std::string& Simulator::mjcf() const { return impl_->xml; }
const RobotGeometry& Simulator::geometry() const { return impl_->geometry; }

}  // namespace crossgait::sim
