#include "crossgait/gait/gait_cost.h"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/imgcodecs.hpp>

#include "crossgait/testing/test_support.h"

namespace crossgait::gait {
namespace {

TEST(GaitCost, TermsOfKnownSignals) {
  // 100 samples: gyro (0, 0, 2) rad/s, acc_z = g + sin over whole periods, efforts 3 and -4 Nm.
  const int n = 100;
  std::vector<std::vector<double>> ch(8, std::vector<double>(n, 0.0));
  for (int k = 0; k < n; ++k) {
    ch[2][k] = 9.81 + std::sin(2 * M_PI * k / 25.0);
    ch[5][k] = 2.0;
    ch[6][k] = 3.0;
    ch[7][k] = -4.0;
  }
  auto t = trial_terms("grass", {0.1, 0.1}, ch);
  EXPECT_NEAR(t.angular_velocity_rms, 2.0, 1e-12);
  EXPECT_NEAR(t.vertical_acceleration_rms, 1 / std::sqrt(2.0), 1e-9);  // gravity (mean) removed
  EXPECT_NEAR(t.joint_effort_rms, std::sqrt((9.0 + 16.0) / 2), 1e-12);
  EXPECT_EQ(t.samples, 100u);
}

TEST(GaitCost, HandComputedTableAndArgmin) {
  // Terms (w, a, J) chosen so the means are (2, 1, 10): normalised terms are easy to check.
  std::vector<TrialTerms> trials = {
      {"sand", {0.03, 0.05}, 1.0, 1.5, 12.0, 10},
      {"sand", {0.03, 0.20}, 3.0, 0.5, 8.0, 10},
      {"hard", {0.03, 0.05}, 1.0, 0.5, 6.0, 10},
      {"hard", {0.30, 0.05}, 3.0, 1.5, 14.0, 10},
  };
  CostConfig weights{1.0, 2.0, 0.5};
  auto table = compute_labels(trials, weights);
  ASSERT_EQ(table.rows.size(), 4u);
  // Row 0: w~ = 0.5, a~ = 1.5, J~ = 1.2 -> exp(0.5 + 3.0 + 0.6)
  EXPECT_NEAR(table.rows[0].w, 0.5, 1e-12);
  EXPECT_NEAR(table.rows[0].a_z, 1.5, 1e-12);
  EXPECT_NEAR(table.rows[0].j, 1.2, 1e-12);
  EXPECT_NEAR(table.rows[0].cost, std::exp(4.1), 1e-9);
  EXPECT_NEAR(table.rows[1].cost, std::exp(1.5 + 1.0 + 0.4), 1e-9);
  EXPECT_NEAR(table.rows[2].cost, std::exp(0.5 + 1.0 + 0.3), 1e-9);
  EXPECT_NEAR(table.rows[3].cost, std::exp(1.5 + 3.0 + 0.7), 1e-9);
  EXPECT_DOUBLE_EQ(table.best.at("sand").hip_splay, 0.20);
  EXPECT_DOUBLE_EQ(table.best.at("hard").step_height, 0.03);
  EXPECT_TRUE(table.rows[1].chosen && table.rows[2].chosen);
  EXPECT_FALSE(table.rows[0].chosen || table.rows[3].chosen);
  EXPECT_NE(label_table_csv(table).find("sand,0.03,0.2,"), std::string::npos);
  EXPECT_NE(label_table_yaml(table).find("sand: {step_height: 0.03, hip_splay: 0.2}"),
            std::string::npos);
}

TEST(GaitCost, RepeatedTrialsArePooledBySamples) {
  std::vector<TrialTerms> trials = {{"grass", {0.1, 0.1}, 1.0, 1.0, 1.0, 30},
                                    {"grass", {0.1, 0.1}, 2.0, 2.0, 2.0, 10}};
  auto table = compute_labels(trials, CostConfig{});
  ASSERT_EQ(table.rows.size(), 1u);
  EXPECT_NEAR(table.rows[0].terms.angular_velocity_rms, std::sqrt((30 * 1.0 + 10 * 4.0) / 40), 1e-12);
  EXPECT_EQ(table.rows[0].terms.samples, 40u);
}

// Three seeds' tables by hand: on "soft" the lowest single cost belongs to a gait that fell in
// two seeds, so it is not best; on "bumpy" the best mean is within the seed spread.
TEST(GaitCost, SpreadOverSeedsNeedsAGaitInEverySeedAndSaysWhetherTheBestIsClear) {
  const GaitParameters low{0.03, 0.05}, wide{0.03, 0.20}, high{0.21, 0.05};
  std::vector<LabelTable> tables(3);
  const double soft_low[3] = {1.0, 1.1, 0.9}, soft_wide[3] = {1.5, 1.6, 1.4};
  const double bumpy_low[3] = {1.0, 2.0, 1.0}, bumpy_wide[3] = {1.2, 1.3, 1.1};
  for (int s = 0; s < 3; ++s) {
    auto& t = tables[static_cast<size_t>(s)];
    t.terrains = {"soft", "bumpy"};
    auto row = [&](const char* terrain, GaitParameters g, double cost) {
      CostRow r;
      r.terms.terrain = terrain;
      r.terms.gait = g;
      r.cost = cost;
      t.rows.push_back(r);
    };
    row("soft", low, soft_low[s]);
    row("soft", wide, soft_wide[s]);
    if (s == 0) row("soft", high, 0.5);
    row("bumpy", low, bumpy_low[s]);
    row("bumpy", wide, bumpy_wide[s]);
    t.best["soft"] = s == 0 ? high : low;
    t.best["bumpy"] = bumpy_low[s] < bumpy_wide[s] ? low : wide;
  }
  const auto spread = cost_spread(tables);
  ASSERT_EQ(spread.terrains.size(), 2u);
  ASSERT_EQ(spread.cells.size(), 5u);
  EXPECT_EQ(spread.cells[2].seeds, 1);  // soft, high: one seed
  EXPECT_NEAR(spread.cells[0].mean, 1.0, 1e-12);
  EXPECT_NEAR(spread.cells[0].std, 0.1, 1e-12);
  const auto& soft = spread.terrains[0];
  EXPECT_EQ(soft.best.hip_splay, 0.05);
  EXPECT_EQ(soft.best.step_height, 0.03);
  EXPECT_EQ(soft.runner_up.hip_splay, 0.20);
  EXPECT_NEAR(soft.margin, 0.5, 1e-12);
  EXPECT_NEAR(soft.spread, 0.1, 1e-12);
  EXPECT_NEAR(soft.margin_spread, 0.0, 1e-12);  // 0.5 in every seed
  EXPECT_TRUE(soft.clear);
  ASSERT_EQ(soft.per_seed_best.size(), 3u);
  EXPECT_EQ(soft.per_seed_best[0].step_height, 0.21);
  const auto& bumpy = spread.terrains[1];
  EXPECT_EQ(bumpy.best.hip_splay, 0.20);          // mean 1.2 against 4/3
  EXPECT_NEAR(bumpy.margin, 4.0 / 3 - 1.2, 1e-12);
  EXPECT_NEAR(bumpy.spread, std::sqrt(1.0 / 3), 1e-12);  // std of {1, 2, 1}
  // Differences 1 - 1.2, 2 - 1.3, 1 - 1.1 = -0.2, 0.7, -0.1: mean 2/15, sample std 0.493
  EXPECT_NEAR(bumpy.margin_spread, std::sqrt(((-0.2 - 2.0 / 15) * (-0.2 - 2.0 / 15) + (0.7 - 2.0 / 15) * (0.7 - 2.0 / 15) +
                                              (-0.1 - 2.0 / 15) * (-0.1 - 2.0 / 15)) / 2), 1e-12);
  EXPECT_FALSE(bumpy.clear);
  EXPECT_THROW(cost_spread({}), std::invalid_argument);
}

TEST(GaitCost, HeatMapsMarkTheChosenGait) {
  std::vector<TrialTerms> trials;
  for (double h : {0.03, 0.12, 0.21, 0.30}) {
    for (double s : {0.05, 0.09, 0.13, 0.17, 0.20}) {
      trials.push_back({"vegetation", {h, s}, 1 + std::abs(h - 0.21), 1.0, 1 + s, 10});
    }
  }
  auto table = compute_labels(trials, CostConfig{});
  EXPECT_DOUBLE_EQ(table.best.at("vegetation").step_height, 0.21);
  auto dir = testing::make_temp_dir("heatmap");
  auto files = draw_cost_heatmaps(table, dir);
  ASSERT_EQ(files.size(), 2u);
  auto img = cv::imread(files[0].string());
  ASSERT_FALSE(img.empty());
  int green = 0;  // the circle around the chosen cell is pure-ish green (0, 200, 0 BGR)
  for (int y = 0; y < img.rows; ++y) {
    for (int x = 0; x < img.cols; ++x) {
      auto p = img.at<cv::Vec3b>(y, x);
      if (p[1] > 150 && p[0] < 60 && p[2] < 60) ++green;
    }
  }
  EXPECT_GT(green, 50);
}

}  // namespace
}  // namespace crossgait::gait
