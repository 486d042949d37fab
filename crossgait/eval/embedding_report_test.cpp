// `eval embeddings`' outputs (table.md, results.csv, predictions.csv, confusion PNGs) on a disk
// that fills up: the error is an EvalError naming the file, every file of the previous report
// stays as it was with no temporary left beside it, and the same report written again once
// there is room is the one a fresh folder gets.
#include "crossgait/eval/embedding_report.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <map>
#include <stdexcept>
#include <string>

#include "crossgait/eval/svc.h"
#include "crossgait/testing/test_support.h"
#include "crossgait/testing/full_disk.h"

namespace crossgait::eval {
namespace {

namespace fs = std::filesystem;

// A report of two methods, masked and unmasked, two seeds each, on 12 test windows of 3 classes;
// `shift` changes how many predictions are wrong, so two reports differ in every file.
EmbeddingEvaluation evaluation(int shift) {
  EmbeddingEvaluation e;
  e.model = "run/model";
  e.data = "run/data.h5";
  e.classes = {"hard", "grass", "sand"};
  e.train_windows = 40;
  std::vector<int> truth;
  for (int i = 0; i < 12; ++i) {
    truth.push_back(i % 3);
    e.test.push_back({i % 3, i / 3});
  }
  for (size_t m = 0; m < 2; ++m) {
    for (bool masked : {true, false}) {
      MethodRun run{table_i_methods().at(m).key, masked, 32, {}};
      for (uint64_t seed : {1, 2}) {
        SeedRun s;
        s.seed = seed;
        s.c = 1;
        s.gamma = 0.1;
        s.folds = 3;
        s.cv_accuracy = 0.5;
        s.support_vectors = 10;
        for (int i = 0; i < 12; ++i) {
          const bool wrong = (i + static_cast<int>(seed + m)) % (3 + shift) == 0;
          s.predicted.push_back(wrong ? (truth[static_cast<size_t>(i)] + 1) % 3 : truth[static_cast<size_t>(i)]);
        }
        s.metrics = classification_metrics(truth, s.predicted, 3);
        run.seeds.push_back(s);
      }
      e.runs.push_back(run);
    }
  }
  return e;
}

std::map<std::string, std::string> contents(const fs::path& dir) {
  std::map<std::string, std::string> files;
  for (const auto& entry : fs::directory_iterator(dir)) {
    files[entry.path().filename().string()] = testing::read_text(entry.path());
  }
  return files;
}

// The names of the files whose contents differ between two folders' listings ("" if none).
std::string differing(const std::map<std::string, std::string>& a, const std::map<std::string, std::string>& b) {
  std::string names;
  for (const auto& [name, text] : a) {
    if (!b.count(name) || b.at(name) != text) names += name + " ";
  }
  for (const auto& [name, text] : b) {
    if (!a.count(name)) names += name + " (only in the second) ";
  }
  return names;
}

// What the child reports: "EvalError: <message>", or another exception's message as it is.
std::string write_on_full_disk(size_t limit_bytes, const EmbeddingEvaluation& e, const fs::path& dir) {
  return testing::with_full_disk(limit_bytes, [&] {
    try {
      write_embedding_report(e, dir);
    } catch (const EvalError& error) {
      throw std::runtime_error(std::string("EvalError: ") + error.what());
    }
  });
}

TEST(EmbeddingReport, AFullDiskNamesTheFileKeepsThePreviousReportAndARerunSucceeds) {
  const auto dir = testing::make_temp_dir("embedding_report_full_disk");
  const auto report = dir / "eval";
  const auto fresh = dir / "fresh";
  write_embedding_report(evaluation(0), report);
  const auto previous = contents(report);
  write_embedding_report(evaluation(1), fresh);
  const auto wanted = contents(fresh);
  ASSERT_EQ(previous.size(), 5u);  // table.md, two CSVs, a PNG per method
  ASSERT_EQ(wanted.size(), previous.size());
  for (const auto& [name, text] : wanted) ASSERT_TRUE(text != previous.at(name)) << name << " is the same in both reports";

  // No room for any file: the first, table.md, fails.
  std::string error = write_on_full_disk(16, evaluation(1), report);
  EXPECT_EQ(error.rfind("EvalError: ", 0), 0u) << error;
  EXPECT_NE(error.find((report / "table.md").string()), std::string::npos) << error;
  EXPECT_EQ(differing(contents(report), previous), "");  // every file as it was, no temporary beside them

  // Room for the text files, not for the PNGs: the first PNG fails, after the CSVs were replaced.
  size_t text_bytes = 0, png_bytes = SIZE_MAX;
  for (const auto& [name, text] : wanted) {
    if (name.ends_with(".png")) {
      png_bytes = std::min(png_bytes, text.size());
    } else {
      text_bytes = std::max(text_bytes, text.size());
    }
  }
  ASSERT_LT(text_bytes, png_bytes);
  error = write_on_full_disk(text_bytes + 1, evaluation(1), report);
  EXPECT_EQ(error.rfind("EvalError: ", 0), 0u) << error;
  EXPECT_NE(error.find((report / "confusion_").string()), std::string::npos) << error;
  EXPECT_NE(error.find(".png"), std::string::npos) << error;
  const auto partial = contents(report);
  ASSERT_EQ(partial.size(), previous.size()) << "a temporary was left behind";
  for (const auto& [name, text] : partial) {
    // Each file is whole: the new one or the previous one.
    EXPECT_TRUE(text == wanted.at(name) || text == previous.at(name)) << name;
    if (name.ends_with(".png")) {
      EXPECT_TRUE(text == previous.at(name)) << name << " is not the previous one";
    }
  }

  // With room again the same command completes the report.
  write_embedding_report(evaluation(1), report);
  EXPECT_EQ(differing(contents(report), wanted), "");
  fs::remove_all(dir);
}

// Table I over trainings: each training's mean over its seeds, then mean ± std over the
// trainings (hand-computed); merge_trainings renumbers the trainings and keeps the row without
// training from the first; the report names the gaps between own recordings, validation and test.
TEST(EmbeddingReport, OverTrainingsTheSpreadIsBetweenTrainingsAndGapsAreSaid) {
  auto one = evaluation(0), two = evaluation(1);
  one.training_seeds = {0};
  two.training_seeds = {7};
  const auto set = [](EmbeddingEvaluation& e, double cv, double val, const std::vector<double>& test) {
    for (auto& run : e.runs) {
      for (size_t k = 0; k < run.seeds.size(); ++k) {
        run.seeds[k].cv_accuracy = cv;
        run.seeds[k].val_accuracy = val;
        run.seeds[k].metrics.accuracy = test[k];
      }
    }
  };
  set(one, 0.95, 0.60, {0.50, 0.60});  // training 1: test mean 0.55
  set(two, 0.95, 0.60, {0.80, 0.90});  // training 2: test mean 0.85
  const auto merged = merge_trainings({one, two});
  EXPECT_EQ(merged.training_seeds, (std::vector<int>{0, 7}));
  ASSERT_EQ(merged.runs.size(), one.runs.size());
  ASSERT_EQ(merged.runs[0].seeds.size(), 4u);
  EXPECT_EQ(merged.runs[0].seeds[2].training, 1);
  const auto test = over_trainings(merged.runs[0], [](const SeedRun& s) { return 100 * s.metrics.accuracy; });
  ASSERT_TRUE(test.has_value());
  EXPECT_NEAR(test->mean, 70.0, 1e-9);
  EXPECT_NEAR(test->std, std::sqrt(2 * 15.0 * 15.0), 1e-9);  // two values 55 and 85: sample std 21.21
  // One training: the spread over its seeds.
  const auto seeds = over_trainings(one.runs[0], [](const SeedRun& s) { return 100 * s.metrics.accuracy; });
  EXPECT_NEAR(seeds->std, std::sqrt(50.0), 1e-9);

  const auto report = format_report(merged);
  EXPECT_NE(report.find("over 2 trainings (train.seed 0, 7"), std::string::npos) << report;
  const std::string label = table_i_methods().at(0).table_i_label;
  EXPECT_NE(report.find("- " + label + ": 95.0 % on its own training recordings (CV), 60.0 %"), std::string::npos) << report;
  EXPECT_NE(report.find("- " + label + ": test accuracy 70.0 ± 21.2 % over trainings"), std::string::npos) << report;
  EXPECT_NE(report.find("| " + label), std::string::npos) << report;
  EXPECT_NE(report.find("70.00 ± 21.21"), std::string::npos) << report;

  // Evaluations of other windows are not merged.
  auto other = evaluation(0);
  other.test.pop_back();
  EXPECT_THROW(merge_trainings({one, other}), EvalError);
}

}  // namespace
}  // namespace crossgait::eval
