// Table II's machinery: the baselines' features against hand-derived values, their switching,
// the table's arithmetic, and an evaluation that runs, writes its files and continues after an
// interruption.
#include "crossgait/eval/scenario_eval.h"

#include <gtest/gtest.h>

#include <fstream>
#include <sstream>

#include <opencv2/imgcodecs.hpp>

#include "crossgait/testing/test_support.h"
#include "crossgait/testing/test_bundle.h"
#include "crossgait/sim/robot.h"
#include "crossgait/testing/full_disk.h"

namespace crossgait::eval {
namespace {

data::ImuSample imu(double t, double az, double wz = 0) { return {t, {0, 0, az}, {0, 0, wz}}; }
data::JointStateSample joints(double t, std::vector<double> effort) { return {t, {"a", "b", "c"}, std::move(effort)}; }

TEST(ProprioceptiveWindow, AveragesEffortAndImuEnergyOverTheLastSecond) {
  ProprioceptiveWindow w(1.0);
  for (int i = 0; i <= 200; ++i) {
    const double t = i * 0.01;
    // 1 m/s^2 above gravity and 2 rad/s yaw: energy 1 + 4, vibration sqrt(5); older samples differ.
    w.on_imu(t < 0.9 ? imu(t, 30.0) : imu(t, 9.81 + 1.0, 2.0));
    if (i % 2 == 0) w.on_joints(joints(t, t < 0.9 ? std::vector<double>{50, 50, 50} : std::vector<double>{1, -2, 3}));
  }
  ASSERT_TRUE(w.ready(2.0));
  EXPECT_NEAR(w.vibration(), std::sqrt(5.0), 1e-9);
  EXPECT_NEAR(w.effort(), 6.0, 1e-9);  // |1| + |-2| + |3|
  EXPECT_FALSE(ProprioceptiveWindow(1.0).ready(2.0));
}

TEST(GroundAppearance, GreennessAndLaplacianTextureMatchHandValues) {
  // Lower two thirds green, upper third red: greenness 1 over the ground part; a flat image has
  // no texture.
  cv::Mat rgb(90, 60, CV_8UC3, cv::Scalar(200, 0, 0));
  rgb(cv::Rect(0, 30, 60, 60)).setTo(cv::Scalar(20, 180, 20));
  auto g = ground_appearance(rgb);
  EXPECT_DOUBLE_EQ(g.greenness, 1.0);
  EXPECT_DOUBLE_EQ(g.texture, 0.0);
  // A one-pixel checkerboard of 0/255: the 4-neighbour Laplacian is +-4 * 255 everywhere
  // (reflected borders keep the pattern), so the mean |Laplacian| is 1020; nothing is green.
  cv::Mat board(90, 60, CV_8UC3);
  for (int y = 0; y < board.rows; ++y) {
    for (int x = 0; x < board.cols; ++x) board.at<cv::Vec3b>(y, x) = (x + y) % 2 ? cv::Vec3b(255, 255, 255) : cv::Vec3b(0, 0, 0);
  }
  g = ground_appearance(board);
  EXPECT_DOUBLE_EQ(g.greenness, 0.0);
  EXPECT_NEAR(g.texture, 1020.0, 1e-6);
}

TEST(ProNavLikeGait, SwitchesByTheCostRelativeToTheGaitsOwnReferenceAndHoldsForTheDwellTime) {
  BaselineCalibration c;
  c.effort = {10, 20, 30, 40};
  c.vibration = {1, 1, 1, 1};
  PredefinedGaits gaits;
  ProNavLikeGait g(c, gaits);
  g.reset();
  double t = 0;
  auto feed = [&](double seconds, double effort, double vibration) {
    gait::GaitParameters out{};
    for (const double end = t + seconds; t < end; t += 0.004) {
      g.on_imu(imu(t, 9.81 + vibration));
      if (std::fmod(t, 0.008) < 0.004) g.on_joints(joints(t, {effort, 0, 0}));
      out = g.gait({t, "", "", ""});
    }
    return out;
  };
  // Before a full window: the built-in gait.
  auto out = feed(0.5, 100, 1);
  EXPECT_DOUBLE_EQ(out.step_height, gaits.normal.step_height);
  // Effort 2.5x the built-in gait's reference (20 N m): cost 2.5 > 1.6 -> high step (at t = 1 s).
  out = feed(0.6, 50, 1);
  EXPECT_DOUBLE_EQ(out.step_height, gaits.high_step.step_height);
  EXPECT_DOUBLE_EQ(out.hip_splay, gaits.high_step.hip_splay);
  // Now judged against the high-step reference (40 N m): 40 N m is a cost of 1 -> efficient, but
  // only once the new gait has a full window of its own (t = 2 s).
  out = feed(0.8, 40, 1);
  EXPECT_DOUBLE_EQ(out.step_height, gaits.high_step.step_height);
  out = feed(0.6, 40, 1);
  EXPECT_DOUBLE_EQ(out.step_height, gaits.efficient.step_height);
  EXPECT_DOUBLE_EQ(out.hip_splay, gaits.efficient.hip_splay);
}

TEST(AmcoLikeGait, LiftsItsFeetWhenPlantsAreAhead) {
  BaselineCalibration c;
  c.effort = {10, 10, 10, 10};
  c.vibration = {1, 1, 1, 1};
  c.texture = 5;
  AmcoLikeGait g(c);
  g.reset();
  EXPECT_TRUE(g.needs_camera());
  cv::Mat green(90, 60, CV_8UC3, cv::Scalar(20, 180, 20));
  g.on_camera({0.0, green});
  const auto out = g.gait({0.0, "", "", ""});
  EXPECT_DOUBLE_EQ(out.step_height, PredefinedGaits{}.high_step.step_height);
}

TEST(TableII, SuccessRateOverAllTrialsAndMeansOverTheSuccessfulOnes) {
  std::vector<TrialResult> t;
  auto add = [&](int scenario, const std::string& method, bool ok, double effort, double time) {
    TrialResult r;
    r.scenario = scenario;
    r.method = method;
    r.success = ok;
    r.cumulative_joint_effort = effort;
    r.rms_imu_energy_density = 0.5;
    r.time_to_goal = time;
    t.push_back(r);
  };
  add(1, "fixed", true, 1000, 30);
  add(1, "fixed", true, 2000, 40);
  add(1, "fixed", false, 50, 5);  // a failure: counts in the rate, not in the means
  add(2, "fixed", false, 10, 3);
  const auto md = table_ii_markdown(t, {1, 2}, {"fixed"});
  EXPECT_NE(md.find("| fixed built-in gait | 67 (2/3; 21–94) | 0 (0/1; 0–79) |"), std::string::npos) << md;
  // mean 1500, sample std sqrt(((500)^2 * 2) / 1) = 707.1
  EXPECT_NE(md.find("| 1500 ± 707 | – |"), std::string::npos) << md;
  EXPECT_NE(md.find("| 35.0 ± 7.1 | – |"), std::string::npos) << md;
}

std::filesystem::path tiny_bundle(const std::filesystem::path& run) {
  return testing::save_untrained_simulator_bundle(run, sim::joint_names(), {{"hard", {0.03, 0.09}}, {"pebbles", {0.03, 0.13}}});
}

int count_lines(const std::filesystem::path& file) {
  std::ifstream in(file);
  int n = 0;
  for (std::string line; std::getline(in, line);) ++n;
  return n;
}

TEST(EvaluateScenarios, WritesTheTableTracesAndPlotsAndContinuesWhereItStopped) {
  const auto run = testing::make_temp_dir("scenario_eval");
  ScenarioEvalOptions o;
  o.model = tiny_bundle(run);
  o.out = run / "eval";
  o.scenarios = {2};
  o.trials = 2;
  o.methods = {"fixed", "cross_gait"};
  o.time_limit_s = 6;  // s: a short walk onto concrete; every trial ends at the time limit
  std::vector<std::string> messages;
  o.on_message = [&](const std::string& s) { messages.push_back(s); };
  // The first run is cut short after one method (as if interrupted); the second completes it.
  auto first = o;
  first.methods = {"fixed"};
  auto r = evaluate_scenarios(first);
  ASSERT_EQ(r.trials.size(), 2u);
  EXPECT_EQ(count_lines(o.out / "results.csv"), 3);
  r = evaluate_scenarios(o);
  ASSERT_EQ(r.trials.size(), 4u);
  EXPECT_EQ(count_lines(o.out / "results.csv"), 5) << "the fixed-gait trials ran twice";
  bool continued = false;
  for (const auto& m : messages) continued |= m.find("continuing: 2 of 4") != std::string::npos;
  EXPECT_TRUE(continued);
  for (const auto& t : r.trials) {
    EXPECT_FALSE(t.success);
    EXPECT_EQ(t.failure_reason, "time limit");
    EXPECT_NEAR(t.time_to_goal, 6.0, 0.01);
    EXPECT_GT(t.distance, 1.5);  // about 0.5 m/s once walking
    EXPECT_GT(t.cumulative_joint_effort, 0);
  }
  // Other settings (a retrained model, another fixed gait) are refused in the same folder.
  auto other = o;
  other.fixed_gait = {0.21, 0.20};
  try {
    evaluate_scenarios(other);
    FAIL() << "other settings were accepted";
  } catch (const ScenarioEvalError& e) {
    EXPECT_NE(std::string(e.what()).find("fixed_gait"), std::string::npos) << e.what();
  }
  // Same seed, same fixed gait, another folder: the simulation is deterministic.
  auto again = first;
  again.out = run / "again";
  again.trials = 1;
  const double effort = r.trials[0].cumulative_joint_effort;
  EXPECT_NEAR(evaluate_scenarios(again).trials[0].cumulative_joint_effort, effort, 1e-8 * effort);
  EXPECT_NE(r.table_markdown.find("| CROSS-GAiT | 0 (0/2; 0–66) |"), std::string::npos) << r.table_markdown;
  // --first-seed 1: the one trial is seed 1, the same walk as seed 1 of the first folder.
  auto shifted = first;
  shifted.out = run / "shifted";
  shifted.trials = 1;
  shifted.first_seed = 1;
  const auto s = evaluate_scenarios(shifted);
  ASSERT_EQ(s.trials.size(), 1u);
  EXPECT_EQ(s.trials[0].seed, 1u);
  ASSERT_EQ(r.trials[1].method, "fixed");
  ASSERT_EQ(r.trials[1].seed, 1u);
  EXPECT_NEAR(s.trials[0].cumulative_joint_effort, r.trials[1].cumulative_joint_effort,
              1e-8 * r.trials[1].cumulative_joint_effort);
  EXPECT_NE(testing::read_text(shifted.out / "table.md").find("seeds 1-1"), std::string::npos);
  EXPECT_FALSE(std::filesystem::exists(shifted.out / "traces" / "scenario2_fixed_seed0.csv"));
  const cv::Mat gaits = cv::imread((o.out / "gaits_scenario2.png").string());
  ASSERT_FALSE(gaits.empty());
  EXPECT_GT(gaits.rows, 600);
  cv::Scalar mean, sd;
  cv::meanStdDev(gaits, mean, sd);
  EXPECT_GT(sd[0], 10) << "the plot is blank";
  EXPECT_TRUE(std::filesystem::exists(o.out / "trajectories" / "scenario2_cross_gait.png"));
  EXPECT_TRUE(std::filesystem::exists(o.out / "gait_over_time_scenario2.png"));
  EXPECT_TRUE(std::filesystem::exists(o.out / "traces" / "scenario2_cross_gait_seed1.csv"));
  // The learned model's gaits are reported per terrain, concrete (hard) was seen in training.
  EXPECT_NE(r.unseen_markdown.find("| CROSS-GAiT | hard | yes |"), std::string::npos) << r.unseen_markdown;
}

// Two shards into one folder split the trials between them; the first to finish writes no table,
// the last writes the one a single run writes.
TEST(EvaluateScenarios, ShardsSplitTheTrialsAndTheLastOneWritesTheTableOfASingleRun) {
  const auto run = testing::make_temp_dir("scenario_shards");
  ScenarioEvalOptions o;
  o.out = run / "whole";
  o.scenarios = {2};
  o.trials = 2;
  o.methods = {"fixed", "oracle"};
  o.time_limit_s = 4;
  const auto whole = evaluate_scenarios(o);
  ASSERT_EQ(whole.trials.size(), 4u);

  auto shard = o;
  shard.out = run / "sharded";
  shard.shards = 2;
  std::vector<std::string> messages;
  shard.on_message = [&](const std::string& m) { messages.push_back(m); };
  const auto first = evaluate_scenarios(shard);
  EXPECT_FALSE(first.complete);
  EXPECT_FALSE(std::filesystem::exists(shard.out / "table.md"));
  EXPECT_EQ(count_lines(shard.out / "results.shard0of2.csv"), 3);  // header + trials 0 and 2 of 4
  bool said = false;
  for (const auto& m : messages) said |= m.find("2 of 4 trials are in") != std::string::npos;
  EXPECT_TRUE(said);
  shard.shard = 1;
  const auto last = evaluate_scenarios(shard);
  ASSERT_TRUE(last.complete);
  EXPECT_EQ(count_lines(shard.out / "results.shard1of2.csv"), 3);
  ASSERT_EQ(last.trials.size(), 4u);
  EXPECT_EQ(last.table_markdown, whole.table_markdown);
  EXPECT_TRUE(std::filesystem::exists(shard.out / "table.md"));
  // A run without --shard finds every trial done and runs none.
  messages.clear();
  auto plain = o;
  plain.out = shard.out;
  plain.on_message = shard.on_message;
  EXPECT_EQ(evaluate_scenarios(plain).table_markdown, whole.table_markdown);
  for (const auto& m : messages) EXPECT_EQ(m.find("] scenario"), std::string::npos) << "ran a trial again: " << m;
  auto bad = shard;
  bad.shard = 2;
  EXPECT_THROW(evaluate_scenarios(bad), ScenarioEvalError);
}

// Shards on one machine share its cores: each learned method's encoder gets the cores over the
// shards, at least one; --threads wins; one process keeps the bundle's own threads (0).
TEST(EvaluateScenarios, ShardsTakeTheirShareOfTheCoresForTheEncoder) {
  ScenarioEvalOptions o;
  EXPECT_EQ(engine_threads(o, 2), 0);
  o.shards = 2;
  EXPECT_EQ(engine_threads(o, 2), 1);
  EXPECT_EQ(engine_threads(o, 16), 8);
  o.shards = 3;
  EXPECT_EQ(engine_threads(o, 2), 1);
  o.threads = 4;
  EXPECT_EQ(engine_threads(o, 2), 4);
}

// A disk that fills up during an evaluation: the error names the file, what was written is whole
// (the table, the results, the trace) and no temporary is left; the same command with room
// continues and gives what a fresh folder gets. A results row cut short (a crash, a full disk)
// is ignored and its trial runs again, without swallowing the next row.
TEST(EvaluateScenarios, AFullDiskNamesTheFileKeepsWhatWasWrittenAndARerunFinishes) {
  const auto run = testing::make_temp_dir("scenario_eval_full_disk");
  ScenarioEvalOptions o;
  o.scenarios = {2};
  o.trials = 1;
  o.methods = {"fixed"};
  o.time_limit_s = 3;
  auto fresh = o;
  fresh.out = run / "fresh";
  evaluate_scenarios(fresh);
  const std::string fresh_table = testing::read_text(fresh.out / "table.md");
  ASSERT_FALSE(fresh_table.empty());

  o.out = run / "full";
  // Room for the text files (results, trace, settings, table: a few kB each) but not for a plot.
  const std::string error = testing::with_full_disk(12000, [&] { evaluate_scenarios(o); });
  ASSERT_FALSE(error.empty()) << "a full disk went unnoticed";
  EXPECT_NE(error.find(o.out.string()), std::string::npos) << error;
  EXPECT_NE(error.find(".png"), std::string::npos) << error;
  EXPECT_EQ(testing::read_text(o.out / "table.md"), fresh_table);
  for (const auto& entry : std::filesystem::recursive_directory_iterator(o.out)) {
    EXPECT_EQ(entry.path().filename().string().find(".tmp"), std::string::npos) << entry.path();
  }
  std::vector<std::string> messages;
  o.on_message = [&](const std::string& m) { messages.push_back(m); };
  const auto r = evaluate_scenarios(o);
  ASSERT_EQ(r.trials.size(), 1u);
  bool continued = false;
  for (const auto& m : messages) continued |= m.find("continuing: 1 of 1") != std::string::npos;
  EXPECT_TRUE(continued) << "the trial ran again";
  EXPECT_EQ(testing::read_text(o.out / "table.md"), fresh_table);
  EXPECT_TRUE(std::filesystem::exists(o.out / "gaits_scenario2.png"));

  // A torn last row: the next row starts on a line of its own.
  auto torn = o;
  torn.out = run / "torn";
  torn.trials = 2;
  evaluate_scenarios(torn);
  const std::string csv = testing::read_text(torn.out / "results.csv");
  const size_t last_row = csv.rfind('\n', csv.size() - 2) + 1;
  std::ofstream(torn.out / "results.csv", std::ios::trunc) << csv.substr(0, last_row + 5);  // cut inside
  torn.on_message = nullptr;
  const auto again = evaluate_scenarios(torn);
  ASSERT_EQ(again.trials.size(), 2u);
  EXPECT_EQ(read_results(torn.out / "results.csv").size(), 2u);
}

TEST(EvaluateScenarios, AMissingVariantOrAnUnknownMethodIsAClearError) {
  const auto run = testing::make_temp_dir("scenario_eval_errors");
  ScenarioEvalOptions o;
  o.model = tiny_bundle(run);
  o.out = run / "eval";
  o.methods = {"no_vision"};
  try {
    evaluate_scenarios(o);
    FAIL() << "no error";
  } catch (const ScenarioEvalError& e) {
    EXPECT_NE(std::string(e.what()).find("--variant no_vision"), std::string::npos) << e.what();
  }
  o.methods = {"pronavv"};
  EXPECT_THROW(evaluate_scenarios(o), ScenarioEvalError);
  // Without a model the learned rows cannot run: said before any trial.
  o.model.clear();
  o.methods = {"oracle", std::string(kCrossGait)};
  try {
    evaluate_scenarios(o);
    FAIL() << "a learned method ran without a model";
  } catch (const ScenarioEvalError& e) {
    EXPECT_NE(std::string(e.what()).find("--model"), std::string::npos) << e.what();
  }
  // Without a model and without --methods, the learned rows are left out, and it says so (the
  // first message stops the run: no trial is needed to see it).
  o.methods.clear();
  struct Stop {};
  std::vector<std::string> said;
  o.on_message = [&](const std::string& m) {
    said.push_back(m);
    throw Stop{};
  };
  EXPECT_THROW(evaluate_scenarios(o), Stop);
  ASSERT_EQ(said.size(), 1u);
  EXPECT_NE(said[0].find("skipping CROSS-GAiT"), std::string::npos) << said[0];
  EXPECT_NE(said[0].find("needs --model"), std::string::npos) << said[0];
}

}  // namespace
}  // namespace crossgait::eval
