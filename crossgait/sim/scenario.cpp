#include "crossgait/sim/scenario.h"

#include <unistd.h>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <map>
#include <optional>

#include "crossgait/sim/simulator.h"
#include "crossgait/util/atomic_file.h"
#include "crossgait/util/line_plot.h"

namespace crossgait::sim {

namespace {

Scenario make(int id, std::string name, std::string description,
              std::vector<std::pair<std::string, double>> stretches, double speed_margin) {
  Scenario s;
  s.id = id;
  s.name = std::move(name);
  s.description = std::move(description);
  double x = -2;
  for (const auto& [terrain_name, length] : stretches) {
    s.course.patches.push_back({terrain_name, x, x + length, -1});
    x += length;
  }
  s.start_x = 0;
  s.goal_x = x - 1.5;
  // At 0.5 m/s the course takes (goal - start) / 0.5 s; the limit leaves a margin.
  s.time_limit = (s.goal_x - s.start_x) / 0.5 * speed_margin;
  return s;
}

}  // namespace

const std::vector<Scenario>& scenarios() {
  static const std::vector<Scenario> all = {
      make(1, "concrete-mulch-pebbles-vegetation", "concrete, mulch, pebbles and dense vegetation",
           {{"concrete", 5}, {"mulch", 4}, {"pebbles", 4}, {"vegetation", 5}, {"concrete", 3}}, 2.0),
      make(2, "concrete-rocks", "concrete and irregularly shaped rocks",
           {{"concrete", 5}, {"rocks", 7}, {"concrete", 3}}, 2.0),
      make(3, "sand-pebbles", "sand and pebbles", {{"sand", 8}, {"pebbles", 7}, {"hard", 2}}, 2.0),
      make(4, "concrete-mulch-gravel-vegetation", "concrete, mulch, gravel, tall and dense vegetation",
           {{"concrete", 4}, {"mulch", 4}, {"gravel", 4}, {"vegetation", 6}, {"concrete", 3}}, 2.0),
  };
  return all;
}

const Scenario& scenario(int id) {
  for (const auto& s : scenarios()) {
    if (s.id == id) return s;
  }
  throw SimError("unknown scenario " + std::to_string(id) + ": use 1, 2, 3 or 4 (the paper's section V-D)");
}

GaitQuery terrain_query(const Simulator& sim) {
  const auto s = sim.state();
  const double yaw = s.roll_pitch_yaw[2];
  return GaitQuery{s.time, s.terrain, sim.terrain_at(s.position[0] + 0.6 * std::cos(yaw)),
                   sim.terrain_at(s.position[0] - 0.4 * std::cos(yaw))};
}

double heading_command(const RobotState& state) {
  return std::clamp(-1.5 * state.roll_pitch_yaw[2] - 1.0 * state.position[1], -0.6, 0.6);
}

RunMetrics run_scenario(const Scenario& scenario, GaitSource& source, const RunOptions& options) {
  const auto wall_start = std::chrono::steady_clock::now();
  SimulatorOptions so;
  so.config = options.config;
  so.seed = options.seed;
  so.start_x = scenario.start_x;
  const bool video = !options.video.empty();
  so.camera = source.needs_camera() || options.camera || video;
  if (source.needs_camera()) {
    so.camera_crop = source.camera_crop();
    const auto& c = options.config;
    if (so.camera_crop > std::min(c.camera_width, c.camera_height)) {
      throw SimError(source.name() + " reads a " + std::to_string(so.camera_crop) + " px square of the camera frame " +
                     "(a bundle's vision.crop), more than the simulated camera's " + std::to_string(c.camera_width) +
                     "x" + std::to_string(c.camera_height) + " px: train with vision.crop at most " +
                     std::to_string(std::min(c.camera_width, c.camera_height)));
    }
  }
  Simulator sim(scenario.course, so);
  source.reset();

  RunMetrics r;
  r.scenario = scenario.name;
  r.source = source.name();
  const auto& c = options.config;
  double energy_sum = 0;
  uint64_t imu_samples = 0;
  data::RecordingVisitor sink;
  sink.on_imu = [&](const data::ImuSample& s) {
    energy_sum += imu_energy_density(s);
    ++imu_samples;
    source.on_imu(s);
  };
  sink.on_joints = [&](const data::JointStateSample& s) {
    double sum = 0;
    for (double e : s.effort) sum += std::abs(e);
    r.cumulative_joint_effort += sum / c.joint_rate_hz;
    source.on_joints(s);
  };
  std::optional<cv::VideoWriter> writer;
  std::filesystem::path video_tmp;
  if (video) {
    if (options.video.has_parent_path()) std::filesystem::create_directories(options.video.parent_path());
    video_tmp = options.video;
    video_tmp.replace_filename(options.video.stem().string() + ".tmp-" + std::to_string(::getpid()) +
                               options.video.extension().string());
    writer.emplace(video_tmp.string(), cv::VideoWriter::fourcc('m', 'p', '4', 'v'), c.camera_rate_hz,
                   cv::Size(options.video_width, options.video_height));
    if (!writer->isOpened()) {
      throw SimError(options.video.string() + ": OpenCV cannot write this video (use a .mp4 file in a "
                     "writable folder)");
    }
  }
  sink.on_camera = [&](data::CameraFrame&& frame) {
    if (writer) {
      cv::Mat view = sim.render_chase(options.video_width, options.video_height);
      cv::Mat inset;
      // The frame as the source gets it (the whole frame or its crop), a quarter of the width.
      const int inset_width = options.video_width / 4;
      cv::resize(frame.rgb, inset, cv::Size(inset_width, inset_width * frame.rgb.rows / frame.rgb.cols));
      inset.copyTo(view(cv::Rect(view.cols - inset.cols - 8, 8, inset.cols, inset.rows)));
      const auto g = sim.command();
      const std::string text = "t " + std::to_string(frame.stamp).substr(0, 5) + " s  step " +
                               std::to_string(g.step_height).substr(0, 4) + " m  splay " +
                               std::to_string(g.hip_splay).substr(0, 4) + " m  " + sim.state().terrain;
      cv::putText(view, text, {10, view.rows - 12}, cv::FONT_HERSHEY_SIMPLEX, 0.55, {255, 255, 255}, 1, cv::LINE_AA);
      cv::Mat bgr;
      cv::cvtColor(view, bgr, cv::COLOR_RGB2BGR);
      writer->write(bgr);
    }
    if (source.needs_camera()) source.on_camera(frame);
  };

  const int gait_every = std::max(1, static_cast<int>(std::lround(1.0 / (c.gait_rate_hz * c.dt))));
  gait::GaitParameters current = source.gait(terrain_query(sim));
  ProgressWatch progress(scenario.start_x, options.stuck_distance);
  for (long step = 0;; ++step) {
    const auto state = sim.state();
    if (step % gait_every == 0) {
      current = source.gait(terrain_query(sim));
      r.trace.push_back({state.time, state.position[0], state.position[1], state.position[2], current, state.terrain});
    }
    sim.set_command({current.step_height, current.hip_splay, options.forward_speed, heading_command(state)});
    sim.step(sink);
    const auto now = sim.state();
    progress.update(now.position[0], now.time);
    if (now.position[0] >= scenario.goal_x) {
      r.success = true;
      break;
    }
    if (sim.fallen()) {
      r.failure_reason = "fell";
      break;
    }
    if (progress.seconds_without_progress(now.time) > options.stuck_seconds) {
      r.failure_reason = "stuck";
      break;
    }
    if (now.time >= scenario.time_limit) {
      r.failure_reason = "time limit";
      break;
    }
  }
  const auto end = sim.state();
  r.trace.push_back({end.time, end.position[0], end.position[1], end.position[2], current, end.terrain});
  r.time_to_goal = end.time;
  r.sim_seconds = end.time;
  r.distance = end.position[0] - scenario.start_x;
  r.rms_imu_energy_density = imu_samples ? std::sqrt(energy_sum / static_cast<double>(imu_samples)) : 0;
  if (writer) {
    writer->release();
    util::commit_file(video_tmp, options.video);
  }
  r.wall_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall_start).count();
  return r;
}

void plot_trajectory(const Scenario& scenario, const RunMetrics& metrics, const std::filesystem::path& png) {
  const auto& patches = scenario.course.patches;
  const double x0 = patches.front().x_begin, x1 = patches.back().x_end, half = scenario.course.width / 2;
  const double scale = 50;  // px per m
  const int margin = 30;
  const int width = static_cast<int>((x1 - x0) * scale) + 2 * margin;
  const int height = static_cast<int>(2 * half * scale) + 2 * margin + 40;
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  auto px = [&](double x, double y) {
    return cv::Point(margin + static_cast<int>((x - x0) * scale), margin + static_cast<int>((half - y) * scale));
  };
  for (const auto& p : patches) {
    const auto& look = terrain(p.terrain).looks.front();
    const cv::Scalar colour(look.rgb1[2] * 255, look.rgb1[1] * 255, look.rgb1[0] * 255);  // BGR
    cv::rectangle(img, px(p.x_begin, half), px(p.x_end, -half), colour, cv::FILLED);
    cv::putText(img, p.terrain, px(p.x_begin + 0.1, half - 0.3), cv::FONT_HERSHEY_SIMPLEX, 0.45, {255, 255, 255}, 1,
                cv::LINE_AA);
  }
  // Path coloured by step height: blue (0.03 m) to red (0.30 m).
  for (size_t i = 1; i < metrics.trace.size(); ++i) {
    const auto& a = metrics.trace[i - 1];
    const auto& b = metrics.trace[i];
    const double u = std::clamp((b.gait.step_height - 0.03) / 0.27, 0.0, 1.0);
    cv::line(img, px(a.x, a.y), px(b.x, b.y), cv::Scalar(255 * (1 - u), 40, 255 * u), 3, cv::LINE_AA);
  }
  cv::circle(img, px(scenario.start_x, 0), 7, {0, 200, 0}, cv::FILLED);
  cv::drawMarker(img, px(scenario.goal_x, 0), {0, 0, 0}, cv::MARKER_STAR, 18, 2);
  if (!metrics.trace.empty() && !metrics.success) {
    cv::drawMarker(img, px(metrics.trace.back().x, metrics.trace.back().y), {0, 0, 255}, cv::MARKER_TILTED_CROSS, 16, 3);
  }
  const std::string caption = "scenario " + std::to_string(scenario.id) + " (" + scenario.name + "), " +
                              metrics.source + ": " + (metrics.success ? "success" : metrics.failure_reason) +
                              " after " + std::to_string(metrics.time_to_goal).substr(0, 5) +
                              " s; path colour = step height (blue 0.03 m, red 0.30 m)";
  cv::putText(img, caption, {margin, height - 15}, cv::FONT_HERSHEY_SIMPLEX, 0.45, {0, 0, 0}, 1, cv::LINE_AA);
  if (png.has_parent_path()) std::filesystem::create_directories(png.parent_path());
  try {
    util::write_png_atomic(img, png);  // encoded in memory: a failed write leaves no temporary
  } catch (const std::exception& e) {
    throw SimError(std::string(e.what()) + " (is the folder writable, is there room?)");
  }
}

double imu_energy_density(const data::ImuSample& sample) {
  const auto& a = sample.linear_acceleration;
  const auto& w = sample.angular_velocity;
  return a[0] * a[0] + a[1] * a[1] + (a[2] - 9.81) * (a[2] - 9.81) + w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
}

}  // namespace crossgait::sim
