// The metrics against scikit-learn (accuracy_score, precision_recall_fscore_support with
// average='macro', confusion_matrix) on the same predictions, run by /usr/bin/python3.
#include "crossgait/eval/metrics.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <random>
#include <sstream>
#include <utility>
#include <vector>

#include "crossgait/testing/test_support.h"

namespace crossgait::eval {
namespace {

struct Case {
  int k;
  std::vector<int> truth, predicted;
};

std::string json_list(const std::vector<int>& v) {
  std::string s = "[";
  for (size_t i = 0; i < v.size(); ++i) s += (i ? "," : "") + std::to_string(v[i]);
  return s + "]";
}

TEST(EvalMetrics, EqualScikitLearnIncludingAClassNeverPredictedOrNeverTrue) {
  std::mt19937 rng(3);
  std::vector<Case> cases;
  // 1. Four classes, mostly right, class 3 never predicted (its windows go to class 1).
  {
    Case c{4, {}, {}};
    for (int i = 0; i < 60; ++i) {
      const int t = i % 4;
      int p = rng() % 5 == 0 ? static_cast<int>(rng() % 3) : t;
      if (p == 3 || t == 3) p = t == 3 ? 1 : p;
      c.truth.push_back(t);
      c.predicted.push_back(p);
    }
    cases.push_back(c);
  }
  // 2. Five classes: class 4 is predicted but never true, class 2 absent from both.
  {
    Case c{5, {}, {}};
    for (int i = 0; i < 40; ++i) {
      const int t = std::vector<int>{0, 1, 3}[i % 3];
      const int p = i % 7 == 0 ? 4 : i % 5 == 0 ? 0 : t;
      c.truth.push_back(t);
      c.predicted.push_back(p);
    }
    cases.push_back(c);
  }
  // 3. Random labels over six classes (poor classifier).
  {
    Case c{6, {}, {}};
    for (int i = 0; i < 200; ++i) {
      c.truth.push_back(static_cast<int>(rng() % 6));
      c.predicted.push_back(static_cast<int>(rng() % 5));  // class 5 never predicted
    }
    cases.push_back(c);
  }
  // 4. Perfect.
  cases.push_back({3, {0, 1, 2, 2, 1, 0}, {0, 1, 2, 2, 1, 0}});

  const auto dir = testing::make_temp_dir("eval_metrics");
  {
    std::ofstream json(dir / "cases.json");
    json << "[";
    for (size_t i = 0; i < cases.size(); ++i) {
      json << (i ? "," : "") << "{\"k\":" << cases[i].k << ",\"truth\":" << json_list(cases[i].truth)
           << ",\"pred\":" << json_list(cases[i].predicted) << "}";
    }
    json << "]";
  }
  std::ofstream(dir / "reference.py") <<
      "import json, sys, warnings\n"
      "warnings.filterwarnings('ignore')  # zero division: the default 'warn' gives 0 and warns\n"
      "from sklearn.metrics import accuracy_score, precision_recall_fscore_support, confusion_matrix\n"
      "for c in json.load(open(sys.argv[1])):\n"
      "    t, p = c['truth'], c['pred']\n"
      "    pr, rc, f1, _ = precision_recall_fscore_support(t, p, average='macro')\n"
      "    print(repr(accuracy_score(t, p)), repr(float(pr)), repr(float(rc)), repr(float(f1)))\n"
      "    print(' '.join(str(v) for v in confusion_matrix(t, p, labels=list(range(c['k']))).ravel()))\n";
  std::istringstream out(testing::run_python(dir / "reference.py", {(dir / "cases.json").string()}));
  for (size_t i = 0; i < cases.size(); ++i) {
    const auto m = classification_metrics(cases[i].truth, cases[i].predicted, cases[i].k);
    double accuracy = 0, precision = 0, recall = 0, f1 = 0;
    ASSERT_TRUE(out >> accuracy >> precision >> recall >> f1) << "case " << i;
    EXPECT_NEAR(m.accuracy, accuracy, 1e-12) << "case " << i;
    EXPECT_NEAR(m.precision, precision, 1e-12) << "case " << i;
    EXPECT_NEAR(m.recall, recall, 1e-12) << "case " << i;
    EXPECT_NEAR(m.f1, f1, 1e-12) << "case " << i;
    for (int t = 0; t < cases[i].k; ++t) {
      for (int p = 0; p < cases[i].k; ++p) {
        int64_t n = -1;
        ASSERT_TRUE(out >> n);
        EXPECT_EQ(m.confusion[static_cast<size_t>(t)][static_cast<size_t>(p)], n) << "case " << i << " " << t << "," << p;
      }
    }
  }
  // The cases really exercise zero division: case 1's class 3 and case 3's class 5 are never predicted.
  EXPECT_EQ(classification_metrics(cases[0].truth, cases[0].predicted, 4).class_precision[3], 0.0);
  EXPECT_EQ(classification_metrics(cases[0].truth, cases[0].predicted, 4).class_recall[3], 0.0);
}

// Wilson's interval: its ends are the rates p at which the normal test of k/n is at its bound,
// |k/n - p| = z sqrt(p (1 - p) / n); at 0/n and n/n that gives z^2 / (n + z^2) by hand.
TEST(EvalMetrics, WilsonIntervalEndsSolveTheNormalTest) {
  const double z = 1.959963984540054, z2 = z * z;
  const auto none = wilson_interval(0, 10), all = wilson_interval(10, 10);
  EXPECT_NEAR(none.low, 0.0, 1e-12);
  EXPECT_NEAR(none.high, z2 / (10 + z2), 1e-12);  // 0.2775
  EXPECT_NEAR(all.low, 10 / (10 + z2), 1e-12);    // 0.7225
  EXPECT_NEAR(all.high, 1.0, 1e-12);
  for (const auto& [k, n] : std::vector<std::pair<int, int>>{{1, 10}, {5, 10}, {7, 10}, {9, 10}, {3, 6}, {17, 40}}) {
    const auto ci = wilson_interval(k, n);
    const double rate = static_cast<double>(k) / n;
    EXPECT_LT(ci.low, rate);
    EXPECT_GT(ci.high, rate);
    for (double p : {ci.low, ci.high}) {
      EXPECT_NEAR(std::abs(rate - p), z * std::sqrt(p * (1 - p) / n), 1e-12) << k << "/" << n;
    }
  }
  EXPECT_NEAR(wilson_interval(5, 10).low, 0.2366, 1e-4);  // the textbook value for 5/10
  EXPECT_THROW(wilson_interval(3, 2), std::invalid_argument);
  EXPECT_THROW(wilson_interval(0, 0), std::invalid_argument);
}

TEST(EvalMetrics, RejectsMismatchedOrOutOfRangeLabels) {
  EXPECT_THROW(classification_metrics({0, 1}, {0}, 2), std::invalid_argument);
  EXPECT_THROW(classification_metrics({}, {}, 2), std::invalid_argument);
  EXPECT_THROW(classification_metrics({0, 2}, {0, 1}, 2), std::invalid_argument);
}

}  // namespace
}  // namespace crossgait::eval
