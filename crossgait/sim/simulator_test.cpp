// The simulator: statics against a hand estimate, the accelerometer at rest, determinism per seed.
#include "crossgait/sim/simulator.h"

#include <gtest/gtest.h>

#include <array>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "crossgait/data/image_crop.h"
#include "crossgait/sim/collect.h"

namespace crossgait::sim {
namespace {

constexpr double kG = 9.81;

// Stands still (the trot never starts) and averages the sensor stream over the last second.
struct StandingAverages {
  RobotState state;
  std::array<double, 3> acc{}, gyro{};
  std::array<double, kJoints> effort{};
};
StandingAverages stand(double seconds) {
  SimulatorOptions o;
  o.camera = false;
  o.config.controller.stand_seconds = 1e9;
  Simulator sim(single_terrain_course("hard", -2, 4), o);
  StandingAverages a;
  int n_imu = 0, n_joint = 0;
  data::RecordingVisitor v;
  v.on_imu = [&](const data::ImuSample& s) {
    if (s.stamp < seconds - 1) return;
    for (int k = 0; k < 3; ++k) a.acc[k] += s.linear_acceleration[k], a.gyro[k] += s.angular_velocity[k];
    ++n_imu;
  };
  v.on_joints = [&](const data::JointStateSample& s) {
    if (s.stamp < seconds - 1) return;
    for (int j = 0; j < kJoints; ++j) a.effort[j] += s.effort[j];
    ++n_joint;
  };
  while (sim.time() < seconds) sim.step(v);
  for (int k = 0; k < 3; ++k) a.acc[k] /= n_imu, a.gyro[k] /= n_imu;
  for (auto& e : a.effort) e /= n_joint;
  a.state = sim.state();
  return a;
}

TEST(SimPhysics, StandingHeightAndKneeTorquesMatchAHandEstimate) {
  const auto a = stand(2.0);
  const RobotGeometry g;
  const ControllerConfig c;
  // PD with a gravity feed-forward: the torso stays at the commanded hip height.
  EXPECT_NEAR(a.state.position[2], c.stand_height, 0.015);
  // Hand estimate: each foot carries a quarter of the weight (symmetric robot); the knee sits
  // sqrt(l^2 - (L/2)^2) in front of the hip-foot line (equal segments, leg-plane length L), so
  // the knee holds F times that lever; the hip flexion joint, with the foot under it, almost
  // nothing.
  const double foot_load = g.total_mass() * kG / 4;
  const double depth = c.stand_height - g.foot_radius, splay = 0.05;
  const double plane = std::hypot(depth, splay);
  const double lever = std::sqrt(g.thigh_length * g.thigh_length - plane * plane / 4);
  const double knee = foot_load * lever;  // about 25 Nm
  for (int leg = 0; leg < kLegs; ++leg) {
    EXPECT_NEAR(std::abs(a.effort[3 * leg + 2]), knee, 0.12 * knee) << joint_names()[3 * leg + 2];
    EXPECT_LT(std::abs(a.effort[3 * leg + 1]), 0.15 * knee) << joint_names()[3 * leg + 1];
  }
}

TEST(SimPhysics, AccelerometerReadsGravityAtRest) {
  const auto a = stand(2.0);
  EXPECT_NEAR(a.acc[0], 0, 0.05);
  EXPECT_NEAR(a.acc[1], 0, 0.05);
  EXPECT_NEAR(a.acc[2], kG, 0.05);
  for (int k = 0; k < 3; ++k) EXPECT_NEAR(a.gyro[k], 0, 0.01);
}

TEST(SimDeterminism, SameSeedSameRecordingOtherSeedOtherRecording) {
  SimConfig c;
  c.settle_seconds = 0.5;
  c.seconds_per_trial = 0.5;
  struct Stream {
    std::vector<double> values;
    std::vector<cv::Mat> frames;
  };
  auto record = [&](unsigned seed) {
    Stream s;
    data::RecordingVisitor v;
    v.on_imu = [&](const data::ImuSample& x) {
      s.values.push_back(x.stamp);
      for (double a : x.linear_acceleration) s.values.push_back(a);
      for (double w : x.angular_velocity) s.values.push_back(w);
    };
    v.on_joints = [&](const data::JointStateSample& x) { s.values.insert(s.values.end(), x.effort.begin(), x.effort.end()); };
    v.on_camera = [&](data::CameraFrame&& f) { s.frames.push_back(f.rgb.clone()); };
    run_trial({"pebbles", {0.12, 0.09}, 0.5, seed, {}}, c, true, v);
    return s;
  };
  const auto a = record(3), b = record(3), other = record(4);
  ASSERT_EQ(a.values.size(), b.values.size());
  EXPECT_EQ(a.values, b.values);
  ASSERT_EQ(a.frames.size(), 20u);  // 1 s at 20 Hz
  ASSERT_EQ(a.frames.size(), b.frames.size());
  for (size_t i = 0; i < a.frames.size(); ++i) EXPECT_EQ(cv::norm(a.frames[i], b.frames[i], cv::NORM_INF), 0) << i;
  EXPECT_NE(a.values, other.values);
  EXPECT_EQ(a.frames[0].cols, c.camera_width);
  EXPECT_EQ(a.frames[0].rows, c.camera_height);
}

// The camera draws a model of its own (the physics' plus the ground tiles): the physics is the
// same with the camera as without it, and the camera's model stands where the physics' does.
TEST(SimCamera, TheCamerasModelIsPosedAsThePhysicsAndLeavesItUnchanged) {
  Course course;
  course.patches = {{"hard", -2, 3, 0}, {"pebbles", 3, 8, 0}};
  struct Walk {
    std::vector<double> values;
    cv::Mat last_frame;
  };
  auto walk = [&](bool camera, bool tiles) {
    SimulatorOptions o;
    o.seed = 5;
    o.lighting = 0;
    o.camera = camera;
    o.ground_tiles = tiles;
    o.config.ground_detail_distances = {};  // every tile at full detail: the full grid's geometry
    Simulator sim(course, o);
    sim.set_command({0.12, 0.09, 0.5, 0});
    Walk w;
    data::RecordingVisitor v;
    v.on_imu = [&](const data::ImuSample& x) {
      w.values.insert(w.values.end(), x.linear_acceleration.begin(), x.linear_acceleration.end());
      w.values.insert(w.values.end(), x.angular_velocity.begin(), x.angular_velocity.end());
    };
    v.on_joints = [&](const data::JointStateSample& x) { w.values.insert(w.values.end(), x.effort.begin(), x.effort.end()); };
    if (camera) v.on_camera = [&](data::CameraFrame&& f) { w.last_frame = f.rgb.clone(); };
    for (int i = 0; i < 400; ++i) sim.step(v);  // 0.8 s: the trot under way
    return w;
  };
  const Walk blind = walk(false, false), tiled = walk(true, true), full = walk(true, false);
  ASSERT_FALSE(blind.values.empty());
  EXPECT_EQ(tiled.values, blind.values);
  EXPECT_EQ(full.values, blind.values);
  // The lower quarter of the frame is the hard ground in front of the feet, which both models
  // draw alike: the same pixels if the camera's model stands where the physics' does (a pose one
  // 2 ms step off already moves the ground's texture).
  ASSERT_FALSE(tiled.last_frame.empty());
  const int rows = tiled.last_frame.rows;
  const cv::Range near(rows * 3 / 4, rows);
  cv::Mat d;
  cv::absdiff(tiled.last_frame.rowRange(near), full.last_frame.rowRange(near), d);
  double largest = 0;
  cv::minMaxLoc(d.reshape(1), nullptr, &largest);
  EXPECT_EQ(largest, 0) << "the camera's model is posed elsewhere than the physics";
}

// A camera that draws only the crop the engine reads: the whole frame's bottom-centre square, as
// the importer and the engine cut it (data::bottom_centre_crop), up to float rounding.
TEST(SimCamera, TheCropIsTheWholeFramesBottomCentreSquare) {
  Course course;
  course.patches = {{"hard", -2, 1, 0}, {"pebbles", 1, 8, 0}};  // tiles at every level in view
  auto frames = [&](int crop) {
    SimulatorOptions o;
    o.seed = 3;
    o.lighting = 1;
    o.camera_crop = crop;
    Simulator sim(course, o);
    sim.set_command({0.12, 0.09, 0.5, 0});
    std::vector<cv::Mat> out;
    data::RecordingVisitor v;
    v.on_camera = [&](data::CameraFrame&& f) { out.push_back(f.rgb.clone()); };
    for (int i = 0; i < 400; ++i) sim.step(v);
    return out;
  };
  const SimConfig defaults;
  const int crop = 224;
  const auto whole = frames(0), cropped = frames(crop);
  ASSERT_EQ(whole.size(), cropped.size());
  ASSERT_GE(whole.size(), 10u);
  long pixels = 0, off_by_more_than_2 = 0;
  double sum = 0;
  for (size_t k = 0; k < whole.size(); ++k) {
    ASSERT_EQ(whole[k].cols, defaults.camera_width);
    ASSERT_EQ(cropped[k].cols, crop);
    ASSERT_EQ(cropped[k].rows, crop);
    cv::Mat d, largest;
    cv::absdiff(data::bottom_centre_crop(whole[k], crop, "whole frame"), cropped[k], d);
    sum += cv::sum(d)[0] + cv::sum(d)[1] + cv::sum(d)[2];
    cv::Mat channels[3];
    cv::split(d, channels);
    cv::max(channels[0], channels[1], largest);
    cv::max(largest, channels[2], largest);
    off_by_more_than_2 += cv::countNonZero(largest > 2);
    pixels += d.rows * d.cols;
  }
  const double mean = sum / (3.0 * static_cast<double>(pixels));
  const double share = static_cast<double>(off_by_more_than_2) / static_cast<double>(pixels);
  std::printf("%zu frames: mean |difference| %.5f of 255, %.4f %% of pixels off by more than 2\n", whole.size(), mean,
              100 * share);
  // Measured: 0.07 % of pixels off by 1 (rounding in a different projection), about one pixel a
  // frame by more (a triangle's edge through a pixel centre). A pixel's shift is 6-20 on average.
  EXPECT_LT(mean, 0.02);
  EXPECT_LT(share, 1e-3);
}

TEST(SimCamera, ACropLargerThanTheFrameIsRefused) {
  SimulatorOptions o;
  o.camera_crop = 241;  // the frame is 320x240
  EXPECT_THROW(Simulator(single_terrain_course("hard", -2, 4), o), SimError);
  o.camera_crop = -1;
  EXPECT_THROW(Simulator(single_terrain_course("hard", -2, 4), o), SimError);
}

// The camera's ground tiles against the full height field they stand for, from the same place.
TEST(SimCamera, GroundTilesLookLikeTheFullHeightField) {
  auto view = [](bool tiles, std::vector<double> detail_distances) {
    SimulatorOptions o;
    o.seed = 11;
    o.lighting = 0;
    o.ground_tiles = tiles;
    o.config.ground_detail_distances = std::move(detail_distances);
    Simulator sim(single_terrain_course("pebbles", -2, 8), o);
    return sim.render_front();
  };
  const SimConfig defaults;
  const cv::Mat full = view(false, {}), level0 = view(true, {}), tiled = view(true, defaults.ground_detail_distances);
  ASSERT_EQ(tiled.size(), full.size());
  auto channel_mean = [](const cv::Mat& m) {
    const cv::Scalar s = cv::mean(m);
    return (s[0] + s[1] + s[2]) / 3;
  };
  auto mean_difference = [&](const cv::Mat& a, const cv::Mat& b, int first_row) {
    cv::Mat d;
    cv::absdiff(a.rowRange(first_row, a.rows), b.rowRange(first_row, b.rows), d);
    return channel_mean(d);
  };
  const int half = full.rows / 2;
  // 1. Tiles at full detail are the full grid, but each tile's texture is anchored at its own
  // centre (MuJoCo's texture coordinates), which shifts the texture's random marks from tile to
  // tile. What stays after a blur over the marks: colour, light, the stones' shapes and shading.
  cv::Mat full_blur, level0_blur;
  cv::GaussianBlur(full, full_blur, {0, 0}, 3.0);
  cv::GaussianBlur(level0, level0_blur, {0, 0}, 3.0);
  const double phase = mean_difference(level0_blur, full_blur, 0);
  // ... everywhere: a tile culled wrongly would leave a hole (the sky, or the floor's flat colour).
  double worst_block = 0;
  for (int by = 0; by < 8; ++by) {
    for (int bx = 0; bx < 8; ++bx) {
      const cv::Rect block(bx * full.cols / 8, by * full.rows / 8, full.cols / 8, full.rows / 8);
      cv::Mat d;
      cv::absdiff(level0_blur(block), full_blur(block), d);
      worst_block = std::max(worst_block, channel_mean(d));
    }
  }
  // 2. The distant tiles coarser, with the same textures: the near ground (the lower half, within
  // a metre, level 0) is the same picture, the rest close to it.
  const double near = mean_difference(tiled, level0, half), whole = mean_difference(tiled, level0, 0);
  std::printf("mean |difference| per channel (of 255): full-detail tiles against the full height field, blurred %.3f; "
              "(worst of 8 x 8 blocks %.3f); coarse distant tiles against full-detail tiles: lower half %.3f, whole image "
              "%.3f\n",
              phase, worst_block, near, whole);
  EXPECT_LT(phase, 3.0);
  EXPECT_LT(worst_block, 6.0);
  EXPECT_LT(near, 0.05);
  EXPECT_LT(whole, 3.0);
  EXPECT_GT(whole, 0.0) << "the distant tiles were not drawn coarser";
  cv::Scalar mean, spread;  // the full height field is textured and lit: not a flat colour
  cv::meanStdDev(full, mean, spread);
  EXPECT_GT(spread[0], 5.0);
}

}  // namespace
}  // namespace crossgait::sim
