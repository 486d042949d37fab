// A support-vector classifier for Table I: libsvm's C-SVC with an RBF kernel, on standardised
// features, C chosen by stratified k-fold cross-validation on the training split.
//
// The choices, and why:
// - Features are standardised with the training split's mean and population standard deviation
//   (a constant feature keeps scale 1), as sklearn's StandardScaler: the RBF kernel is not
//   scale-invariant and the embeddings' dimensions differ in range.
// - gamma = 1 / (n_features * var(X)) over all entries of the standardised training matrix
//   (1 if that variance is 0): sklearn's gamma='scale', its SVC default.
// - C from {0.1, 1, 10, 100} by k-fold CV accuracy; the smallest C of the best mean
//   accuracy wins (sklearn's GridSearchCV keeps the first best of an ascending grid). The folds
//   reuse the training split's standardisation and gamma.
// - Folds are grouped when each row's group (its recording) is known: neighbouring windows of
//   one recording are nearly the same sample, so folds that split a recording score the SVC on
//   windows it has as good as seen. Groups are dealt to folds as sklearn's StratifiedGroupKFold
//   does (k = 5, or the fewest groups of any class if fewer); without groups, rows are dealt
//   stratified (k = 5, or the smallest class's size). With k < 2 there is no CV and C = 1
//   (sklearn's default).
// - Multi-class is libsvm's one-against-one voting. Rows are grouped by class in ascending order
//   before training, so libsvm's class order (first appearance) is sklearn's (sorted) and votes
//   tie the same way; tolerance 1e-3, shrinking on (both libraries' defaults).
#pragma once

#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace crossgait::eval {

class EvalError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A dense row-major matrix of doubles.
struct Matrix {
  int64_t rows = 0, cols = 0;
  std::vector<double> data;  // rows * cols
  double at(int64_t r, int64_t c) const { return data[static_cast<size_t>(r * cols + c)]; }
};

// Per-feature standardisation fitted on one matrix (population std; 0 -> 1).
struct Standardiser {
  std::vector<double> mean, scale;
  static Standardiser fit(const Matrix& x);
  Matrix transform(const Matrix& x) const;  // EvalError if the column count differs
};

// sklearn's gamma='scale' for a (standardised) matrix: 1 / (cols * var(all entries)), or 1.
double scale_gamma(const Matrix& x);

// One trained RBF C-SVC (owns libsvm's model and the training rows it points into).
class RbfSvc {
 public:
  // labels: class indices >= 0, one per row. EvalError for an empty or inconsistent problem.
  RbfSvc(const Matrix& x, const std::vector<int>& labels, double c, double gamma);
  ~RbfSvc();
  RbfSvc(RbfSvc&&) noexcept;
  RbfSvc& operator=(RbfSvc&&) noexcept;
  RbfSvc(const RbfSvc&) = delete;
  RbfSvc& operator=(const RbfSvc&) = delete;

  std::vector<int> predict(const Matrix& x) const;
  int support_vectors() const;
  double c() const { return c_; }
  double gamma() const { return gamma_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  double c_ = 1, gamma_ = 1;
  int64_t cols_ = 0;
};

struct SvcSearchOptions {
  std::vector<double> c_grid = {0.1, 1.0, 10.0, 100.0};
  int folds = 5;
  uint64_t seed = 0;  // the fold assignment
};

// The stratified fold (0..k-1) of each row: each class's rows shuffled with `seed`, then dealt
// round-robin, so every fold holds each class within one window of its share.
std::vector<int> stratified_folds(const std::vector<int>& labels, int folds, uint64_t seed);

// The fold (0..k-1) of each row such that every group lies in one fold and each fold's share of
// every class is as even as the groups allow: sklearn's StratifiedGroupKFold. Groups are taken
// in order of falling spread of their class counts (ties: in a seeded shuffle, or in ascending
// group id without `shuffle`, which is sklearn's shuffle=False) and each goes to the fold that
// minimises the mean over classes of the std of the folds' class shares (ties: the fold with fewer
// rows, then the lowest).
std::vector<int> stratified_group_folds(const std::vector<int>& labels, const std::vector<int>& groups,
                                        int folds, uint64_t seed, bool shuffle = true);

// The folds the search uses: min(options.folds, fewest groups of a class) grouped folds if
// `groups` is given, else min(options.folds, smallest class) stratified ones (0 when below 2).
int cv_fold_count(const std::vector<int>& labels, const std::vector<int>& groups, int folds);

// A classifier fitted on raw (unstandardised) training features, as the header describes.
struct FittedSvc {
  Standardiser standardiser;
  double gamma = 1, c = 1;
  int folds = 0;                    // 0: no cross-validation ran
  bool grouped = false;             // the folds kept each group (recording) whole
  std::vector<double> cv_accuracy;  // mean over folds, per c_grid entry (empty without CV)
  std::unique_ptr<RbfSvc> svc;
  // Standardises and predicts.
  std::vector<int> predict(const Matrix& raw) const;
};
// groups: one per row (e.g. the window's recording), or empty for window-level folds.
FittedSvc fit_svc(const Matrix& raw_train, const std::vector<int>& labels,
                  const SvcSearchOptions& options = {}, const std::vector<int>& groups = {});

}  // namespace crossgait::eval
