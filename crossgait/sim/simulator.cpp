#include "crossgait/sim/simulator.h"

#include "crossgait/sim/world_builder.h"
#include "crossgait/util/check.h"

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

// One EGL context for the process, made current once (the simulator renders on one thread).
void ensure_gl_context() {
  static std::once_flag once;
  static std::string error;
  std::call_once(once, [] {
    setenv("EGL_PLATFORM", "surfaceless", 0);  // no display here; keeps a user's choice
    // llvmpipe draws on the calling thread alone: the camera's small frames of many small
    // triangles were 10-15 % slower with its rasteriser threads, which also take the core that
    // a second shard runs on. A user's own LP_NUM_THREADS stays.
    setenv("LP_NUM_THREADS", "0", 0);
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
  std::string xml, camera_xml;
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
  // Rendering (only with the camera on), of the camera's own model when it has ground tiles
  // (else of m, d), posed as the physics was at its last forward pass.
  bool render = false;
  mjModel* camera_m = nullptr;
  mjData* camera_d = nullptr;
  std::vector<mjtNum> posed_qpos;  // d->qpos at the last forward pass (mj_step integrates after it)
  mjvScene scene;
  mjvOption vis_options;
  mjrContext context;
  std::vector<unsigned char> pixels;
  std::vector<const GroundTile*> tile_of_geom;  // geom id -> its ground tile or null; empty: no tiles

  Impl(const Course& course, const SimulatorOptions& o) : options(o), controller(geometry, o.config.controller) {}
  ~Impl() {
    if (render) {
      mjr_freeContext(&context);
      mjv_freeScene(&scene);
    }
    if (camera_d && camera_d != d) mj_deleteData(camera_d);
    if (camera_m && camera_m != m) mj_deleteModel(camera_m);
    if (d) mj_deleteData(d);
    if (m) mj_deleteModel(m);
  }

  // Whether the camera draws a model of its own (with ground tiles) rather than the physics'.
  bool camera_has_own_model() const { return camera_d != nullptr && camera_d != d; }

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
  // The camera's view at width x height px; with crop > 0 only the bottom-centre crop x crop
  // square of it, drawn through the part of the view's frustum that square covers.
  cv::Mat render_camera(const mjvCamera& camera, int width, int height, int crop = 0);
  // Drops from the scene every ground tile not at the level its distance from the eye asks for.
  void keep_ground_tiles_at_their_level(const mjrRect& viewport);
};

void Simulator::Impl::build(const Course& course) {
  World w = build_world(course, options, geometry);
  patches = std::move(w.patches);
  light = w.light;
  xml = std::move(w.xml);
  camera_xml = std::move(w.camera_xml);
  options_width_ = course.width;
}

namespace {

mjModel* compile_mjcf(const std::string& xml) {
  auto vfs = std::make_unique<mjVFS>();
  mj_defaultVFS(vfs.get());
  const char* name = "crossgait_world.xml";
  if (mj_makeEmptyFileVFS(vfs.get(), name, static_cast<int>(xml.size())) != 0) {
    throw std::runtime_error("MuJoCo: cannot create the in-memory MJCF file");
  }
  const int index = mj_findFileVFS(vfs.get(), name);
  std::memcpy(vfs->filedata[index], xml.data(), xml.size());
  char error[1000] = "";
  mjModel* m = mj_loadXML(name, vfs.get(), error, sizeof(error));
  mj_deleteVFS(vfs.get());
  if (!m) throw std::runtime_error(std::string("MuJoCo could not compile the world: ") + error);
  return m;
}

// The height fields' normalised elevations (the full grids, and the tiles where m has them).
void fill_height_fields(mjModel* m, const std::vector<WorldPatch>& patches) {
  auto fill = [m](const std::string& field, const std::vector<float>& h, double max_height) {
    const int id = mj_name2id(m, mjOBJ_HFIELD, field.c_str());
    if (id < 0) return false;
    float* data = m->hfield_data + m->hfield_adr[id];
    for (size_t k = 0; k < h.size(); ++k) data[k] = static_cast<float>(h[k] / max_height);
    return true;
  };
  for (const auto& p : patches) {
    if (!p.rough) continue;
    CROSSGAIT_DEMAND(fill(p.hfield_name, p.grid.h, p.grid.max_height), "a height field is missing from its MJCF");
    for (const auto& t : p.tiles) fill(t.hfield_name, t.h, p.grid.max_height);
  }
}

}  // namespace

void Simulator::Impl::compile() {
  m = compile_mjcf(xml);
  fill_height_fields(m, patches);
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
    if (camera_xml.empty()) {
      camera_m = m, camera_d = d;
    } else {
      camera_m = compile_mjcf(camera_xml);
      fill_height_fields(camera_m, patches);
      CROSSGAIT_DEMAND(camera_m->nq == m->nq && camera_m->nbody == m->nbody, "the camera's model has another robot");
      camera_d = mj_makeData(camera_m);
      front_camera = mj_name2id(camera_m, mjOBJ_CAMERA, "front");
      tile_of_geom.assign(static_cast<size_t>(camera_m->ngeom), nullptr);
      for (const auto& p : patches) {
        for (const auto& t : p.tiles) {
          tile_of_geom[static_cast<size_t>(mj_name2id(camera_m, mjOBJ_GEOM, t.hfield_name.c_str()))] = &t;
        }
      }
    }
    mjv_defaultScene(&scene);
    mjv_defaultOption(&vis_options);
    // The tiles or the full height fields (the physics'), never both.
    vis_options.geomgroup[kGroundTileGroup] = options.ground_tiles;
    vis_options.geomgroup[kPhysicsGroundGroup] = !options.ground_tiles;
    mjr_defaultContext(&context);
    mjv_makeScene(camera_m, &scene, camera_m->ngeom + 200);
    mjr_makeContext(camera_m, &context, mjFONTSCALE_100);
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
  posed_qpos.assign(d->qpos, d->qpos + m->nq);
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

void Simulator::Impl::keep_ground_tiles_at_their_level(const mjrRect& viewport) {
  if (tile_of_geom.empty()) return;
  // The view as mjr_render sets it up: the eye midway between the stereo cameras (one point
  // without stereo), the near plane's half-width from the viewport's aspect.
  const mjvGLCamera& a = scene.camera[0];
  const mjvGLCamera& b = scene.camera[1];
  ViewFrustum view;
  for (int k = 0; k < 3; ++k) {
    view.eye[k] = (a.pos[k] + b.pos[k]) / 2;
    view.forward[k] = a.forward[k];
    view.up[k] = a.up[k];
  }
  const double half_width = 0.5 * viewport.width / viewport.height * (a.frustum_top - a.frustum_bottom);
  view.left = a.frustum_center - half_width, view.right_edge = a.frustum_center + half_width;
  view.bottom = a.frustum_bottom, view.top = a.frustum_top, view.near = a.frustum_near;
  int kept = 0;
  for (int i = 0; i < scene.ngeom; ++i) {
    const mjvGeom& g = scene.geoms[i];
    if (g.objtype == mjOBJ_GEOM && g.objid >= 0 && g.objid < camera_m->ngeom) {
      if (const GroundTile* tile = tile_of_geom[static_cast<size_t>(g.objid)]) {
        const GroundTile& t = *tile;
        const double dx = std::max({t.x_begin - view.eye[0], 0.0, view.eye[0] - t.x_end});
        const double dy = std::max({t.y_begin - view.eye[1], 0.0, view.eye[1] - t.y_end});
        if (ground_tile_level(std::hypot(dx, dy), options.config.ground_detail_distances) != t.level) continue;
        // The height field's base reaches 0.05 m below z = 0 (its MJCF size).
        if (view.excludes({t.x_begin, t.y_begin, -0.05}, {t.x_end, t.y_end, t.top})) continue;
      }
    }
    if (kept != i) scene.geoms[kept] = g;
    ++kept;
  }
  scene.ngeom = kept;
}

cv::Mat Simulator::Impl::render_camera(const mjvCamera& camera, int width, int height, int crop) {
  CROSSGAIT_DEMAND(render, "rendering needs SimulatorOptions::camera = true");
  CROSSGAIT_DEMAND(crop <= std::min(width, height), "a camera crop larger than its frame");
  width = std::min(width, context.offWidth);
  height = std::min(height, context.offHeight);
  mjvCamera cam = camera;
  if (camera_has_own_model()) {
    // The pose the physics' own data holds (its last forward pass), in the camera's model.
    mju_copy(camera_d->qpos, posed_qpos.data(), m->nq);
    camera_d->time = d->time;
    mj_kinematics(camera_m, camera_d);
    mj_comPos(camera_m, camera_d);
    mj_camlight(camera_m, camera_d);
  }
  mjv_updateScene(camera_m, camera_d, &vis_options, nullptr, &cam, mjCAT_ALL, &scene);
  if (crop > 0) {
    // The frustum through the crop's pixels of the full view, as data::bottom_centre_crop places
    // them (columns from (width - crop) / 2, the bottom rows). The near plane's pixels are square
    // (mjr_render takes the half-width from the viewport's aspect), of side s.
    const int left_column = (width - crop) / 2;
    for (auto& eye : scene.camera) {
      const double s = (eye.frustum_top - eye.frustum_bottom) / height;
      eye.frustum_center += static_cast<float>((left_column + 0.5 * crop - 0.5 * width) * s);
      eye.frustum_top = static_cast<float>(eye.frustum_bottom + crop * s);
    }
    width = height = crop;
  }
  const mjrRect viewport{0, 0, width, height};
  keep_ground_tiles_at_their_level(viewport);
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
  const auto& c = options.config;
  if (options.camera_crop < 0 || options.camera_crop > std::min(c.camera_width, c.camera_height)) {
    throw SimError("camera crop of " + std::to_string(options.camera_crop) + " px for a " +
                   std::to_string(c.camera_width) + "x" + std::to_string(c.camera_height) +
                   " px camera: give 0 (the whole frame) or at most the frame's shorter side");
  }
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
  // mj_step's forward pass poses the bodies at the state before its integration.
  if (s.camera_has_own_model()) std::copy(s.d->qpos, s.d->qpos + s.m->nq, s.posed_qpos.begin());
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
  return impl_->render_camera(cam, c.camera_width, c.camera_height, impl_->options.camera_crop);
}

const std::string& Simulator::mjcf() const { return impl_->xml; }
const RobotGeometry& Simulator::geometry() const { return impl_->geometry; }

}  // namespace crossgait::sim
