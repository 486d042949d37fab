// The libsvm SVC against scikit-learn's SVC (which wraps its own copy of libsvm): the same
// standardisation as StandardScaler, the same gamma as gamma='scale', the same predictions for
// each C of the grid, and the same cross-validation scores as GridSearchCV on our folds.
#include "crossgait/eval/svc.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <map>
#include <random>
#include <set>
#include <sstream>

#include "crossgait/testing/test_support.h"

namespace crossgait::eval {
namespace {

// Three overlapping Gaussian classes in 7 features: one constant, one on a 1000x scale.
void make_blobs(int n, std::mt19937_64& rng, Matrix& x, std::vector<int>& y) {
  std::normal_distribution<double> noise(0, 1);
  const double centres[3][5] = {{0, 0, 0, 0, 0}, {1.2, 0.5, -0.8, 0, 0.3}, {-0.6, 1.1, 0.4, 0.9, -0.5}};
  x = {n, 7, {}};
  y.clear();
  for (int i = 0; i < n; ++i) {
    const int c = i % 3;
    y.push_back(c);
    for (int f = 0; f < 5; ++f) x.data.push_back(centres[c][f] + noise(rng));
    x.data.push_back(4.0);                                   // constant: its scale stays 1
    x.data.push_back(1000.0 * (0.7 * c + noise(rng)));       // large: standardisation matters
  }
}

void write_csv(const std::filesystem::path& file, const Matrix& x) {
  std::ofstream out(file);
  char number[32];
  for (int64_t r = 0; r < x.rows; ++r) {
    for (int64_t c = 0; c < x.cols; ++c) {
      std::snprintf(number, sizeof number, "%.17g", x.at(r, c));
      out << (c ? "," : "") << number;
    }
    out << "\n";
  }
}

void write_ints(const std::filesystem::path& file, const std::vector<int>& v) {
  std::ofstream out(file);
  for (int i : v) out << i << "\n";
}

TEST(EvalSvc, AgreesWithScikitLearn) {
  std::mt19937_64 rng(11);
  Matrix raw_train, raw_test;
  std::vector<int> y_train, y_test;
  make_blobs(150, rng, raw_train, y_train);
  make_blobs(300, rng, raw_test, y_test);
  const auto standardiser = Standardiser::fit(raw_train);
  const auto x_train = standardiser.transform(raw_train), x_test = standardiser.transform(raw_test);
  const double gamma = scale_gamma(x_train);
  const SvcSearchOptions search;
  const auto folds = stratified_folds(y_train, 5, 4);
  // Stratified: every fold holds 30 rows, 10 of each class.
  std::map<std::pair<int, int>, int> per_fold_class;
  for (size_t i = 0; i < folds.size(); ++i) ++per_fold_class[{folds[i], y_train[i]}];
  for (const auto& [key, n] : per_fold_class) EXPECT_EQ(n, 10) << "fold " << key.first << " class " << key.second;

  const auto dir = testing::make_temp_dir("eval_svc");
  write_csv(dir / "raw_train.csv", raw_train);
  write_csv(dir / "train.csv", x_train);
  write_csv(dir / "test.csv", x_test);
  write_ints(dir / "y_train.txt", y_train);
  write_ints(dir / "folds.txt", folds);
  std::ofstream(dir / "reference.py") <<
      "import sys, numpy as np\n"
      "from sklearn.preprocessing import StandardScaler\n"
      "from sklearn.svm import SVC\n"
      "from sklearn.model_selection import GridSearchCV, PredefinedSplit\n"
      "d = sys.argv[1]\n"
      "raw = np.loadtxt(d + '/raw_train.csv', delimiter=',')\n"
      "xtr = np.loadtxt(d + '/train.csv', delimiter=',')\n"
      "xte = np.loadtxt(d + '/test.csv', delimiter=',')\n"
      "y = np.loadtxt(d + '/y_train.txt', dtype=int)\n"
      "folds = np.loadtxt(d + '/folds.txt', dtype=int)\n"
      "print('scaler', repr(float(np.abs(StandardScaler().fit_transform(raw) - xtr).max())))\n"
      "print('gamma', repr(1.0 / (xtr.shape[1] * xtr.var())))\n"
      "gamma = float(sys.argv[2])\n"
      "for c in [0.1, 1.0, 10.0, 100.0]:\n"
      "    m = SVC(kernel='rbf', C=c, gamma=gamma).fit(xtr, y)\n"
      "    print('C', c, int(m.n_support_.sum()), ' '.join(str(v) for v in m.predict(xte)))\n"
      "g = GridSearchCV(SVC(kernel='rbf', gamma=gamma), {'C': [0.1, 1.0, 10.0, 100.0]}, cv=PredefinedSplit(folds))\n"
      "g.fit(xtr, y)\n"
      "print('cv', ' '.join(repr(float(s)) for s in g.cv_results_['mean_test_score']), g.best_params_['C'])\n";
  char gamma_text[32];
  std::snprintf(gamma_text, sizeof gamma_text, "%.17g", gamma);
  std::istringstream out(testing::run_python(dir / "reference.py", {dir.string(), gamma_text}));
  std::string word;
  double scaler_error = 1, sk_gamma = 0;
  out >> word >> scaler_error >> word >> sk_gamma;
  EXPECT_LT(scaler_error, 1e-12);
  EXPECT_NEAR(gamma, sk_gamma, 1e-12 * sk_gamma);
  EXPECT_EQ(standardiser.scale[5], 1.0);  // the constant feature

  int64_t agree = 0, total = 0;
  for (double c : search.c_grid) {
    double sk_c = 0;
    int sk_sv = 0;
    out >> word >> sk_c >> sk_sv;
    ASSERT_EQ(word, "C");
    ASSERT_EQ(sk_c, c);
    const RbfSvc svc(x_train, y_train, c, gamma);
    const auto predicted = svc.predict(x_test);
    int64_t same = 0;
    for (int64_t i = 0; i < x_test.rows; ++i) {
      int p = -1;
      out >> p;
      same += p == predicted[static_cast<size_t>(i)];
    }
    std::printf("[ sklearn  ] C=%g: %lld of %lld test predictions agree, support vectors %d (sklearn %d)\n", c,
                static_cast<long long>(same), static_cast<long long>(x_test.rows), svc.support_vectors(), sk_sv);
    EXPECT_GE(same, x_test.rows - 1) << "C=" << c;
    EXPECT_NEAR(svc.support_vectors(), sk_sv, 1) << "C=" << c;
    agree += same, total += x_test.rows;
  }
  RecordProperty("sklearn_agreement", std::to_string(agree) + "/" + std::to_string(total));

  // The cross-validation scores and the chosen C, on the same folds.
  SvcSearchOptions options;
  options.seed = 4;
  const auto fitted = fit_svc(raw_train, y_train, options);
  ASSERT_EQ(fitted.cv_accuracy.size(), 4u);
  out >> word;
  ASSERT_EQ(word, "cv");
  for (size_t i = 0; i < 4; ++i) {
    double score = -1;
    out >> score;
    EXPECT_NEAR(fitted.cv_accuracy[i], score, 1e-9) << "C=" << options.c_grid[i];
  }
  double best_c = 0;
  out >> best_c;
  EXPECT_EQ(fitted.c, best_c);
  EXPECT_EQ(fitted.folds, 5);
  EXPECT_NEAR(fitted.gamma, gamma, 1e-15);
  // Far better than chance (1/3) on this overlapping problem.
  const auto predicted = fitted.predict(raw_test);
  int correct = 0;
  for (size_t i = 0; i < predicted.size(); ++i) correct += predicted[i] == y_test[i];
  EXPECT_GT(correct, 180) << correct << " of 300";
}

// Recordings as groups: 3 classes, 23 groups of 3-20 rows, one of them holding two classes.
TEST(EvalSvc, GroupedFoldsEqualScikitLearnsStratifiedGroupKFold) {
  std::mt19937_64 rng(5);
  std::uniform_int_distribution<int> size(3, 20), cls(0, 2);
  std::vector<int> labels, groups;
  for (int g = 0; g < 23; ++g) {
    const int n = size(rng), c = cls(rng);
    for (int i = 0; i < n; ++i) {
      labels.push_back(g == 7 && i % 2 ? (c + 1) % 3 : c);
      groups.push_back(100 + 3 * g % 23);  // ids not in row order
    }
  }
  const auto folds = stratified_group_folds(labels, groups, 5, 0, /*shuffle=*/false);
  const auto dir = testing::make_temp_dir("eval_svc_groups");
  write_ints(dir / "labels.txt", labels);
  write_ints(dir / "groups.txt", groups);
  std::ofstream(dir / "reference.py") <<
      "import sys, numpy as np\n"
      "from sklearn.model_selection import StratifiedGroupKFold\n"
      "d = sys.argv[1]\n"
      "y = np.loadtxt(d + '/labels.txt', dtype=int)\n"
      "g = np.loadtxt(d + '/groups.txt', dtype=int)\n"
      "fold = np.full(len(y), -1)\n"
      "for i, (_, test) in enumerate(StratifiedGroupKFold(n_splits=5).split(np.zeros((len(y), 1)), y, g)):\n"
      "    fold[test] = i\n"
      "print(' '.join(str(f) for f in fold))\n";
  std::istringstream out(testing::run_python(dir / "reference.py", {dir.string()}));
  for (size_t i = 0; i < labels.size(); ++i) {
    int expected = -2;
    out >> expected;
    ASSERT_EQ(folds[i], expected) << "row " << i << " (group " << groups[i] << ")";
  }

  // Shuffled (the evaluation's setting): still every group in one fold, every fold used, and
  // each class's rows spread over the folds, not piled into one.
  const auto shuffled = stratified_group_folds(labels, groups, 5, 9);
  std::map<int, std::set<int>> folds_of_group;
  std::map<std::pair<int, int>, int> per_fold_class;
  std::map<int, int> per_class;
  for (size_t i = 0; i < labels.size(); ++i) {
    folds_of_group[groups[i]].insert(shuffled[i]);
    ++per_fold_class[{shuffled[i], labels[i]}];
    ++per_class[labels[i]];
  }
  for (const auto& [g, f] : folds_of_group) EXPECT_EQ(f.size(), 1u) << "group " << g;
  for (const auto& [c, n] : per_class) {
    for (int f = 0; f < 5; ++f) EXPECT_LT((per_fold_class[{f, c}]), n / 2) << "fold " << f << " class " << c;
  }
  EXPECT_EQ(cv_fold_count(labels, groups, 5), 5);
  EXPECT_EQ(cv_fold_count({0, 0, 1, 1}, {1, 1, 2, 3}, 5), 0);  // class 0 is one recording
  EXPECT_EQ(cv_fold_count({0, 0, 1, 1}, {}, 5), 2);
}

// Windows cut from one recording are near copies: window-level folds score the SVC on rows it
// has as good as seen, grouped folds do not. Each recording here is a random point of its
// class's noisy cloud, each window that point plus a tiny jitter: only grouped CV sees that the
// classes overlap.
TEST(EvalSvc, GroupedCrossValidationDoesNotLeakAcrossWindowsOfARecording) {
  std::mt19937_64 rng(3);
  std::normal_distribution<double> wide(0, 1), jitter(0, 0.01);
  Matrix x{0, 4, {}};
  std::vector<int> labels, groups;
  for (int g = 0; g < 40; ++g) {
    const int c = g % 2;
    double centre[4];
    for (double& v : centre) v = 0.4 * c + wide(rng);
    for (int w = 0; w < 12; ++w) {
      for (double v : centre) x.data.push_back(v + jitter(rng));
      labels.push_back(c);
      groups.push_back(g);
      ++x.rows;
    }
  }
  SvcSearchOptions options;
  options.seed = 1;
  const auto windows = fit_svc(x, labels, options);
  const auto grouped = fit_svc(x, labels, options, groups);
  EXPECT_FALSE(windows.grouped);
  EXPECT_TRUE(grouped.grouped);
  const double window_best = *std::max_element(windows.cv_accuracy.begin(), windows.cv_accuracy.end());
  const double grouped_best = *std::max_element(grouped.cv_accuracy.begin(), grouped.cv_accuracy.end());
  std::printf("[ leak     ] best CV accuracy: window folds %.3f, recording folds %.3f\n", window_best, grouped_best);
  EXPECT_GT(window_best, 0.95);   // memorised neighbours
  EXPECT_LT(grouped_best, 0.80);  // two overlapping clouds: far from perfect
}

TEST(EvalSvc, SmallClassesSkipCrossValidationAndBadInputIsAnError) {
  Matrix x{4, 2, {0, 0, 1, 1, 0, 1, 5, 5}};
  const auto fitted = fit_svc(x, {0, 0, 0, 1});  // class 1 has one window: no 2-fold CV
  EXPECT_EQ(fitted.folds, 0);
  EXPECT_EQ(fitted.c, 1.0);
  EXPECT_EQ(fitted.predict(x).size(), 4u);
  EXPECT_THROW(RbfSvc(x, {0, 1}, 1.0, 1.0), EvalError);
  EXPECT_THROW(fitted.predict(Matrix{1, 3, {0, 0, 0}}), EvalError);
}

}  // namespace
}  // namespace crossgait::eval
