// `crossgait eval embeddings` end to end on the tiny trained run (CROSS-GAiT and every variant,
// the test fixture's tiny config): the table, the files, metrics that scikit-learn recomputes from
// the written predictions, a missing variant, and bad input.
#include "crossgait/eval/embedding_eval.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <random>
#include <set>
#include <opencv2/imgcodecs.hpp>
#include <regex>
#include <sstream>

#include "crossgait/bundle/model_bundle.h"
#include "crossgait/testing/test_support.h"
#include "crossgait/testing/test_fixture.h"
#include "crossgait/train/trainer.h"

namespace crossgait::eval {
namespace {

namespace fs = std::filesystem;

std::vector<std::vector<std::string>> read_csv(const fs::path& file) {
  std::vector<std::vector<std::string>> rows;
  std::ifstream in(file);
  std::string line;
  while (std::getline(in, line)) {
    std::vector<std::string> cells;
    std::string cell;
    bool quoted = false;
    for (char ch : line) {
      if (ch == '"') {
        quoted = !quoted;
      } else if (ch == ',' && !quoted) {
        cells.push_back(cell), cell.clear();
      } else {
        cell += ch;
      }
    }
    cells.push_back(cell);
    rows.push_back(cells);
  }
  return rows;
}

class EvalEmbeddings : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    const auto start = std::chrono::steady_clock::now();
    dir_ = new fs::path(testing::make_temp_dir("eval_embeddings"));
    testing::write_tiny_dataset(*dir_ / "data.h5");
    for (const auto& v : learned_methods()) {
      train::TrainOptions options;
      options.config = testing::tiny_config();
      options.data = *dir_ / "data.h5";
      options.out = *dir_ / "run";
      options.variant = v.key;
      ASSERT_TRUE(train::train(options).model.has_value()) << v.key;
    }
    std::printf("[ fixture  ] trained CROSS-GAiT and %zu variants in %.1f s\n", learned_methods().size() - 1,
                std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  }
  static void TearDownTestSuite() { delete dir_; }
  static std::string cli() { return testing::cli_path().string() + " eval embeddings"; }
  static fs::path* dir_;
};
fs::path* EvalEmbeddings::dir_ = nullptr;

TEST_F(EvalEmbeddings, WritesTableIForEveryMethodWithMetricsSklearnRecomputes) {
  const auto out = *dir_ / "eval";
  const auto start = std::chrono::steady_clock::now();
  auto r = testing::run_command(cli() + " --model " + (*dir_ / "run" / "model").string() + " --data " +
                                (*dir_ / "data.h5").string() + " --seeds 2 --out " + out.string());
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  ASSERT_EQ(r.exit_code, 0) << r.output;
  std::printf("[ command  ] eval embeddings (5 methods, 2 seeds, masked + unmasked) in %.1f s\n%s\n", seconds,
              testing::read_text(out / "table.md").c_str());
  EXPECT_NE(r.output.find("cross_gait masked   seed 2: SVC C="), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("3-fold CV by recording accuracy"), std::string::npos) << r.output;

  // table.md: both tables, a row of five "mean ± std" percentages for every method.
  const auto table = testing::read_text(out / "table.md");
  const auto unmasked_at = table.find("## Unmasked");
  ASSERT_NE(table.find("## Masked"), std::string::npos) << table;
  ASSERT_NE(unmasked_at, std::string::npos) << table;
  const std::regex number(R"((\d+\.\d\d) ± (\d+\.\d\d))");
  for (const auto& m : table_i_methods()) {
    for (const size_t from : {size_t{0}, unmasked_at}) {
      const auto at = table.find("| " + m.table_i_label + " ", from);
      ASSERT_NE(at, std::string::npos) << m.table_i_label << "\n" << table;
      const auto line = table.substr(at, table.find('\n', at) - at);
      int found = 0;
      for (auto it = std::sregex_iterator(line.begin(), line.end(), number); it != std::sregex_iterator(); ++it) {
        const double v = std::stod((*it)[1]);
        EXPECT_GE(v, 0.0);
        EXPECT_LE(v, 100.0);
        ++found;
      }
      EXPECT_EQ(found, 6) << line;  // the four metrics, the validation and the CV accuracy
    }
  }
  EXPECT_EQ(table.find("Not trained"), std::string::npos);

  // results.csv: 5 models x 2 maskings x 2 seeds and the hand-made features (fitted once, in
  // both tables), CROSS-GAiT far above chance (1/3), each scored on the validation recordings too.
  const auto results = read_csv(out / "results.csv");
  ASSERT_EQ(results.size(), 1u + 5 * 2 * 2 + 2);
  ASSERT_EQ(results[0][18], "val_accuracy");
  ASSERT_EQ(results[0][12], "accuracy");
  ASSERT_EQ(results[0][16], "cv_by_recording");
  double cross_gait_masked = 0;
  for (size_t i = 1; i < results.size(); ++i) {
    // CV folds: 3, one per training recording of each terrain (recordings are never split).
    EXPECT_EQ(results[i][7], "3");
    EXPECT_EQ(results[i][16], "1");    // cv_by_recording
    EXPECT_EQ(results[i][10], "144");  // training windows
    EXPECT_EQ(results[i][11], "48");   // test windows
    EXPECT_EQ(results[i][17], "48");   // validation windows: one recording of each class
    EXPECT_GE(std::stod(results[i][18]), 0.0);
    EXPECT_LE(std::stod(results[i][18]), 1.0);
    if (results[i][0] == "cross_gait" && results[i][2] == "paper") cross_gait_masked += std::stod(results[i][12]) / 2;
  }
  EXPECT_GT(cross_gait_masked, 0.75) << "chance is 1/3";

  // predictions.csv holds everything needed to recompute the metrics: scikit-learn agrees.
  std::ofstream(*dir_ / "recompute.py") <<
      "import csv, sys, warnings\n"
      "warnings.filterwarnings('ignore')\n"
      "from sklearn.metrics import accuracy_score, precision_recall_fscore_support\n"
      "groups = {}\n"
      "for row in csv.DictReader(open(sys.argv[1] + '/predictions.csv')):\n"
      "    g = groups.setdefault((row['method'], row['masking'], row['seed']), ([], []))\n"
      "    g[0].append(row['truth']); g[1].append(row['predicted'])\n"
      "worst = 0.0\n"
      "for row in csv.DictReader(open(sys.argv[1] + '/results.csv')):\n"
      "    t, p = groups[(row['method'], row['masking'], row['seed'])]\n"
      "    pr, rc, f1, _ = precision_recall_fscore_support(t, p, average='macro')\n"
      "    for ours, theirs in [('accuracy', accuracy_score(t, p)), ('precision', pr), ('recall', rc), ('f1', f1)]:\n"
      "        worst = max(worst, abs(float(row[ours]) - theirs))\n"
      "print(len(groups), repr(worst))\n";
  std::istringstream recomputed(testing::run_python(*dir_ / "recompute.py", {out.string()}));
  int groups = 0;
  double worst = 1;
  recomputed >> groups >> worst;
  EXPECT_EQ(groups, 22);
  EXPECT_LT(worst, 1e-9);

  // A confusion-matrix picture per method: blue cells, text, a sensible size.
  for (const auto& m : table_i_methods()) {
    const auto png = out / ("confusion_" + m.key + ".png");
    const cv::Mat image = cv::imread(png.string());
    ASSERT_FALSE(image.empty()) << png;
    EXPECT_GT(image.cols, 400) << png;  // masked and unmasked side by side
    EXPECT_GT(image.rows, 200) << png;
    int blue = 0, dark = 0;
    for (int y = 0; y < image.rows; ++y) {
      for (int x = 0; x < image.cols; ++x) {
        const auto p = image.at<cv::Vec3b>(y, x);
        blue += p[0] > p[2] + 60;
        dark += p[0] + p[1] + p[2] < 150;
      }
    }
    EXPECT_GT(blue, 2000) << png << ": no coloured cells";
    EXPECT_GT(dark, 200) << png << ": no text";
  }
  for (const auto& entry : fs::directory_iterator(out)) {
    EXPECT_EQ(entry.path().string().find(".tmp"), std::string::npos) << entry.path();
  }
}

// The run's variants share the MAE: each split's images are encoded once per masking and seed
// for all of them, and the embeddings, fits and predictions are exactly those of each variant
// encoding its own.
TEST_F(EvalEmbeddings, VariantsSharingTheMaeEncodeEachImageOncePerMaskingAndSeed) {
  EmbeddingEvalOptions o;
  o.model = *dir_ / "run" / "model";
  o.data = *dir_ / "data.h5";
  o.seeds = 2;
  std::vector<std::string> messages;
  o.on_message = [&](const std::string& m) { messages.push_back(m); };
  const auto shared = evaluate_embeddings(o);
  o.share_image_passes = false;
  const auto separate = evaluate_embeddings(o);
  int with_images = 0;
  for (const auto& m : learned_methods()) {
    auto b = bundle::load_model_bundle(m.key == "cross_gait" ? *dir_ / "run" / "model" : train::model_dir(*dir_ / "run", m.key));
    with_images += b.fusion->uses_image();
  }
  ASSERT_GE(with_images, 2) << "the test needs two variants with images";
  // Masked: 2 seeds x 3 splits (train, val, test); unmasked: 1 x 3 (the embeddings do not
  // depend on the seed).
  EXPECT_EQ(shared.image_passes, 9);
  EXPECT_EQ(separate.image_passes, 9 * with_images);
  EXPECT_NE(std::find(messages.begin(), messages.end(),
                      "vision encoder: 9 passes over a split's images for " + std::to_string(with_images) +
                          " variants with images (1 distinct encoder)"),
            messages.end());
  ASSERT_EQ(shared.runs.size(), separate.runs.size());
  for (size_t i = 0; i < shared.runs.size(); ++i) {
    const auto& a = shared.runs[i];
    const auto& b = separate.runs[i];
    EXPECT_EQ(a.method, b.method);
    EXPECT_EQ(a.masked, b.masked);
    ASSERT_EQ(a.seeds.size(), b.seeds.size());
    for (size_t s = 0; s < a.seeds.size(); ++s) {
      EXPECT_EQ(a.seeds[s].predicted, b.seeds[s].predicted) << a.method << " seed " << s;
      EXPECT_EQ(a.seeds[s].c, b.seeds[s].c);
      EXPECT_EQ(a.seeds[s].gamma, b.seeds[s].gamma);
      EXPECT_EQ(a.seeds[s].support_vectors, b.seeds[s].support_vectors);
    }
  }
}

// Table I over two trainings (the second with another train.seed), every window's embedding
// written out: the CSVs hold each split's windows with their recording, terrain and end time, and
// scikit-learn's SVC fitted on the CSV's training rows scores its test rows as results.csv says.
TEST_F(EvalEmbeddings, OverTrainingsWithEveryWindowsEmbeddingWrittenOut) {
  train::TrainOptions options;
  options.config = testing::tiny_config();
  options.config.train.seed = 1;
  options.data = *dir_ / "data.h5";
  options.out = *dir_ / "run_seed1";
  ASSERT_TRUE(train::train(options).model.has_value());
  const auto out = *dir_ / "over_trainings";
  auto r = testing::run_command(cli() + " --model " + (*dir_ / "run" / "model").string() + " --model " +
                                (options.out / "model").string() + " --data " + (*dir_ / "data.h5").string() +
                                " --seeds 1 --masking paper --write-embeddings --out " + out.string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  const auto table = testing::read_text(out / "table.md");
  EXPECT_NE(table.find("over 2 trainings (train.seed 0, 1"), std::string::npos) << table;
  std::map<std::string, std::set<std::string>> trainings;
  double accuracy_of_second = -1;
  std::string c_of_second, dim_of_second;
  for (const auto& row : read_csv(out / "results.csv")) {
    if (row[0] == "method") continue;
    trainings[row[0]].insert(row[19]);
    if (row[0] == "cross_gait" && row[19] == "1") {
      accuracy_of_second = std::stod(row[12]), c_of_second = row[5], dim_of_second = row[4];
    }
  }
  EXPECT_EQ(trainings["cross_gait"], (std::set<std::string>{"0", "1"}));
  EXPECT_EQ(trainings["features"], (std::set<std::string>{"0"}));  // no training: once
  EXPECT_EQ(trainings["mlp"], (std::set<std::string>{"0"}));       // not trained in the second run
  const auto csv = out / "embeddings" / "training_2" / "cross_gait_masked.csv";
  ASSERT_TRUE(fs::exists(csv)) << r.output;
  EXPECT_TRUE(fs::exists(out / "embeddings" / "training_1" / "mlp_masked.csv"));
  std::ofstream(*dir_ / "rescore.py") <<
      "import sys, warnings, numpy as np\n"
      "warnings.filterwarnings('ignore')\n"
      "from sklearn.preprocessing import StandardScaler\n"
      "from sklearn.svm import SVC\n"
      "t = np.genfromtxt(sys.argv[1], delimiter=',', names=True, dtype=None, encoding='utf-8')\n"
      "z = np.stack([t[n] for n in t.dtype.names if n.startswith('z')], axis=1).astype(float)\n"
      "split, terrain = t['split'], t['terrain']\n"
      "tr, te = split == 'train', split == 'test'\n"
      "s = StandardScaler().fit(z[tr])\n"
      "svc = SVC(C=float(sys.argv[2]), gamma='scale').fit(s.transform(z[tr]), terrain[tr])\n"
      "acc = (svc.predict(s.transform(z[te])) == terrain[te]).mean()\n"
      "print(tr.sum(), (split == 'val').sum(), te.sum(), z.shape[1], int(np.isfinite(t['end_time_s']).all()),\n"
      "      len(set(t['recording'])), repr(acc))\n";
  std::istringstream rescored(testing::run_python(*dir_ / "rescore.py", {csv.string(), c_of_second}));
  int n_train = 0, n_val = 0, n_test = 0, dim = 0, finite_times = 0, recordings = 0;
  double accuracy = -1;
  rescored >> n_train >> n_val >> n_test >> dim >> finite_times >> recordings >> accuracy;
  EXPECT_EQ(n_train, 144);
  EXPECT_EQ(n_val, 48);
  EXPECT_EQ(n_test, 48);
  EXPECT_EQ(std::to_string(dim), dim_of_second);
  EXPECT_EQ(finite_times, 1);
  EXPECT_EQ(recordings, 15);  // 5 recordings of each of 3 terrains
  // The CSV's 7 significant digits may move a window across the boundary, no more.
  EXPECT_NEAR(accuracy, accuracy_of_second, 1.0 / 48 + 1e-9);
}

TEST_F(EvalEmbeddings, AMissingVariantIsReportedAndMaxWindowsSubsamples) {
  const auto lonely = *dir_ / "lonely";
  fs::create_directories(lonely);
  fs::copy(*dir_ / "run" / "model", lonely / "model", fs::copy_options::recursive);
  auto r = testing::run_command(cli() + " --model " + lonely.string() + " --data " + (*dir_ / "data.h5").string() +
                                " --seeds 1 --max-windows 24 --masking paper");
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("no_vision: not trained in this run"), std::string::npos) << r.output;
  const auto out = lonely / "eval" / "embeddings";  // the default folder
  const auto table = testing::read_text(out / "table.md");
  EXPECT_NE(table.find("| CROSS-GAiT (ours) "), std::string::npos) << table;
  EXPECT_EQ(table.find("| STERLING  "), std::string::npos) << table;
  EXPECT_NE(table.find("Not trained in this run"), std::string::npos) << table;
  EXPECT_EQ(table.find("## Unmasked"), std::string::npos) << table;
  const auto results = read_csv(out / "results.csv");
  ASSERT_EQ(results.size(), 3u);  // CROSS-GAiT and the hand-made features
  EXPECT_EQ(results[2][0], "features");
  EXPECT_EQ(results[1][10], "24");  // 8 windows of each class, from each split
  EXPECT_EQ(results[1][11], "24");
  EXPECT_TRUE(fs::exists(out / "confusion_cross_gait.png"));
  EXPECT_FALSE(fs::exists(out / "confusion_mlp.png"));
}

// The runtime's faster vision arithmetic (runtime.vision_precision) through the same evaluation:
// its tokens are within a cosine of 0.9998 of fp32 (VisionInference tests), so the SVC should
// predict nearly every test window the same; an unknown precision is refused by the CLI.
TEST_F(EvalEmbeddings, AVisionPrecisionIsEvaluatedBesideFp32) {
  const auto model = (*dir_ / "run" / "model").string(), data = (*dir_ / "data.h5").string();
  std::map<std::string, std::vector<std::vector<std::string>>> predictions;
  std::map<std::string, double> accuracy;
  for (const std::string precision : {"fp32", "int8"}) {
    const auto out = *dir_ / ("precision_" + precision);
    auto r = testing::run_command(cli() + " --model " + model + " --data " + data + " --out " + out.string() +
                                  " --seeds 1 --max-windows 24 --masking paper --vision-precision " + precision);
    ASSERT_EQ(r.exit_code, 0) << r.output;
    const auto table = testing::read_text(out / "table.md");
    EXPECT_NE(table.find("Vision encoder arithmetic: " + precision), std::string::npos) << table;
    for (const auto& row : read_csv(out / "results.csv")) {
      if (row[0] == "cross_gait") accuracy[precision] = std::stod(row[12]);
    }
    for (const auto& row : read_csv(out / "predictions.csv")) {
      if (row[0] == "cross_gait") predictions[precision].push_back(row);
    }
  }
  ASSERT_EQ(predictions["fp32"].size(), predictions["int8"].size());
  ASSERT_GT(predictions["fp32"].size(), 0u);
  size_t same = 0;
  for (size_t i = 0; i < predictions["fp32"].size(); ++i) same += predictions["fp32"][i][6] == predictions["int8"][i][6];
  EXPECT_GE(same, predictions["fp32"].size() * 9 / 10) << same << " of " << predictions["fp32"].size();
  EXPECT_NEAR(accuracy["int8"], accuracy["fp32"], 0.1);
  auto r = testing::run_command(cli() + " --model " + model + " --data " + data + " --vision-precision fp16");
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("--vision-precision"), std::string::npos) << r.output;
}

TEST_F(EvalEmbeddings, BadInputIsAClearErrorAndWritesNothing) {
  const auto model = (*dir_ / "run" / "model").string(), data = (*dir_ / "data.h5").string();
  const auto out = *dir_ / "bad_out";
  const std::string to = " --out " + out.string();
  auto r = testing::run_command(cli() + " --model " + (*dir_ / "nowhere").string() + " --data " + data + to);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find((*dir_ / "nowhere").string() + ": no such model folder"), std::string::npos) << r.output;
  r = testing::run_command(cli() + " --model " + (*dir_ / "run" / "mae").string() + " --data " + data + to);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("not a model bundle"), std::string::npos) << r.output;
  r = testing::run_command(cli() + " --model " + model + " --data " + (*dir_ / "missing.h5").string() + to);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("missing.h5: no such dataset"), std::string::npos) << r.output;

  testing::TinyDatasetOptions other;
  other.terrains = {"smooth", "rough", "sand"};
  testing::write_tiny_dataset(*dir_ / "other_classes.h5", other);
  r = testing::run_command(cli() + " --model " + model + " --data " + (*dir_ / "other_classes.h5").string() + to);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("other_classes.h5: its classes are [smooth, rough, sand] but the model"), std::string::npos)
      << r.output;
  EXPECT_NE(r.output.find("trained on [smooth, rough, soft]"), std::string::npos) << r.output;

  testing::TinyDatasetOptions narrow;
  narrow.channels = 12;
  testing::write_tiny_dataset(*dir_ / "narrow.h5", narrow);
  r = testing::run_command(cli() + " --model " + model + " --data " + (*dir_ / "narrow.h5").string() + to);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("narrow.h5: windows are 12 x 100"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find(model), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(out));
}

// A wheeled robot's logs as a user brings them, through the commands the docs give: per-sensor
// CSV files (IMU at 100 Hz, four motor channels at 50 Hz), no camera, no gait. Import gives a
// 10-channel dataset; `train --variant no_vision` trains the time-series encoder and the
// fusion (the MAE and the regressor have nothing to learn and are skipped); Table I's
// w/o-vision row classifies the held-out recordings' terrains far above chance (1/3). The
// image variants are refused, naming the recordings without images.
TEST(EvalEmbeddingsWithoutCamera, CsvLogsOfAWheeledRobotGiveTheWithoutVisionRow) {
  const auto dir = testing::make_temp_dir("eval_csv_logs");
  std::mt19937 rng(11);
  std::normal_distribution<double> noise(0, 1);
  const std::vector<std::string> terrains = {"asphalt", "gravel", "grass"};
  std::ofstream manifest(dir / "manifest.yaml");
  manifest << "defaults:\n"
              "  imu: {time: stamp, acc: [ax, ay, az], gyro: [gx, gy, gz]}\n"
              "  proprio: {time: stamp, channels: [current_left, current_right, speed_left, speed_right]}\n"
              "  window_every: 0.25\n"
              "recordings:\n";
  for (size_t c = 0; c < terrains.size(); ++c) {
    // Each terrain shakes the body at its own frequency and loads the motors differently.
    const double shake_hz = 2.0 + 3.0 * static_cast<double>(c), shake = 0.8 + 0.6 * static_cast<double>(c);
    const double load = 1.0 + 0.8 * static_cast<double>(c);
    for (int r = 0; r < 5; ++r) {
      const std::string stem = terrains[c] + "_" + std::to_string(r);
      const double phase = 1.7 * r, t0 = 1000.0 + 100.0 * r;
      std::ofstream imu(dir / ("imu_" + stem + ".csv")), motors(dir / ("motors_" + stem + ".csv"));
      imu << "stamp,ax,ay,az,gx,gy,gz\n";
      motors << "stamp,current_left,current_right,speed_left,speed_right\n";
      char line[256];
      for (int k = 0; k <= 20 * 100; ++k) {
        const double t = k / 100.0, s = std::sin(2 * M_PI * shake_hz * t + phase);
        std::snprintf(line, sizeof line, "%.4f,%.5f,%.5f,%.5f,%.5f,%.5f,%.5f\n", t0 + t, 0.2 * noise(rng),
                      0.2 * noise(rng), 9.81 + shake * s + 0.3 * noise(rng), 0.1 * shake * s + 0.05 * noise(rng),
                      0.05 * noise(rng), 0.02 * noise(rng));
        imu << line;
      }
      for (int k = 0; k <= 20 * 50; ++k) {
        const double t = k / 50.0, s = std::sin(2 * M_PI * shake_hz * t + phase);
        std::snprintf(line, sizeof line, "%.4f,%.5f,%.5f,%.5f,%.5f\n", t0 + t, load + 0.3 * s + 0.2 * noise(rng),
                      load - 0.3 * s + 0.2 * noise(rng), 1.0 + 0.1 * noise(rng), 1.0 + 0.1 * noise(rng));
        motors << line;
      }
      manifest << "  - imu: {file: imu_" << stem << ".csv}\n    proprio: {file: motors_" << stem
               << ".csv}\n    terrain: " << terrains[c] << "\n    gait: none\n    split: "
               << (r < 3 ? "train" : r == 3 ? "val" : "test") << "\n";
    }
  }
  manifest.close();
  std::ofstream(dir / "tiny.yaml") << testing::kTinyConfigYaml;
  const std::string cli = testing::cli_path().string();
  const auto config = " --config " + (dir / "tiny.yaml").string();

  auto r = testing::run_command(cli + " import" + config + " --manifest " + (dir / "manifest.yaml").string() +
                                " --out " + (dir / "logs.h5").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("window ends (no camera)"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("no gait labels"), std::string::npos) << r.output;
  r = testing::run_command(cli + " dataset info " + (dir / "logs.h5").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("10 channels x 100 samples at 25 Hz; no images"), std::string::npos) << r.output;

  // An image variant is refused before any training, naming recordings without images.
  r = testing::run_command(cli + " train" + config + " --data " + (dir / "logs.h5").string() + " --out " +
                           (dir / "run").string());
  EXPECT_NE(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("reads camera images, but 15 recording(s) have none"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("imu_asphalt_0.csv"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("--variant no_vision"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir / "run" / "mae" / "checkpoint.pt"));

  r = testing::run_command(cli + " train" + config + " --variant no_vision --data " + (dir / "logs.h5").string() +
                           " --out " + (dir / "run").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("ts.input_channels: 10, the dataset's channels (the 18 of the config"),
            std::string::npos) << r.output;
  EXPECT_NE(r.output.find("stage mae: skipped"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("stage regressor: skipped"), std::string::npos) << r.output;
  const auto model = dir / "run" / "variants" / "no_vision" / "model";
  ASSERT_TRUE(fs::exists(model / "bundle.yaml")) << r.output;
  EXPECT_FALSE(fs::exists(dir / "run" / "mae" / "checkpoint.pt"));

  // RUN/model, as the docs write it, names the variant this run trained instead.
  r = testing::run_command(cli + " eval embeddings --model " + (dir / "run" / "model").string() + " --data " +
                           (dir / "logs.h5").string());
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.output.find("this run trained only variants: pass one of " + model.string()), std::string::npos) << r.output;

  // Without images the unmasked rows would repeat the masked ones: left out, saying so.
  r = testing::run_command(cli + " eval embeddings --model " + model.string() + " --data " +
                           (dir / "logs.h5").string() + " --seeds 1 --out " + (dir / "table").string());
  ASSERT_EQ(r.exit_code, 0) << r.output;
  EXPECT_NE(r.output.find("cross_gait: not trained in this run"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("unmasked: left out, no model here reads images"), std::string::npos) << r.output;
  const auto results = read_csv(dir / "table" / "results.csv");
  // header, w/o vision, the hand-made features
  ASSERT_EQ(results.size(), 3u) << testing::read_text(dir / "table" / "results.csv");
  EXPECT_EQ(results[1][0], "no_vision");
  EXPECT_EQ(results[2][0], "features");
  const double accuracy = std::stod(results[1][12]), features = std::stod(results[2][12]);
  std::printf("[ result   ] on CSV logs: w/o-vision row test accuracy %.1f %%, hand-made features %.1f %% (chance 33.3 %%)\n",
              100 * accuracy, 100 * features);
  EXPECT_GT(accuracy, 0.6) << testing::read_text(dir / "table" / "table.md");
  // Each terrain shakes at its own frequency: the band powers separate them.
  EXPECT_GT(features, 0.9) << testing::read_text(dir / "table" / "table.md");
  EXPECT_NE(testing::read_text(dir / "table" / "table.md").find("CROSS-GAiT w/o Vision"), std::string::npos);
}

TEST(EvalSpreadSubset, KeepsEachClassInProportionEvenlySpaced) {
  std::vector<int> classes(10, 0);
  classes.insert(classes.end(), 5, 1);
  classes.push_back(2);
  const auto keep = spread_subset(classes, 3, 8);
  // 8 * 10/16 = 5 of class 0 (every other), 8 * 5/16 = 2 of class 1, class 2 keeps its one.
  EXPECT_EQ(keep, (std::vector<size_t>{0, 2, 4, 6, 8, 10, 12, 15}));
  EXPECT_EQ(spread_subset(classes, 3, 0).size(), 16u);
}

}  // namespace
}  // namespace crossgait::eval
