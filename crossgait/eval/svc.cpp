#include "crossgait/eval/svc.h"

#include <libsvm/svm.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <numeric>
#include <random>
#include <set>

namespace crossgait::eval {

namespace {

void quiet(const char*) {}  // libsvm prints its optimisation log to stdout otherwise

// One row as libsvm nodes (1-based indices, every feature, -1 terminated).
void append_row(const Matrix& x, int64_t r, std::vector<svm_node>& nodes) {
  for (int64_t c = 0; c < x.cols; ++c) nodes.push_back({static_cast<int>(c + 1), x.at(r, c)});
  nodes.push_back({-1, 0.0});
}

Matrix rows_of(const Matrix& x, const std::vector<int64_t>& rows) {
  Matrix out{static_cast<int64_t>(rows.size()), x.cols, {}};
  out.data.reserve(rows.size() * static_cast<size_t>(x.cols));
  for (int64_t r : rows) {
    out.data.insert(out.data.end(), x.data.begin() + r * x.cols, x.data.begin() + (r + 1) * x.cols);
  }
  return out;
}

}  // namespace

Standardiser Standardiser::fit(const Matrix& x) {
  Standardiser s;
  s.mean.assign(static_cast<size_t>(x.cols), 0.0);
  s.scale.assign(static_cast<size_t>(x.cols), 1.0);
  if (x.rows == 0) return s;
  for (int64_t c = 0; c < x.cols; ++c) {
    double sum = 0;
    for (int64_t r = 0; r < x.rows; ++r) sum += x.at(r, c);
    const double m = sum / static_cast<double>(x.rows);
    double sq = 0;
    for (int64_t r = 0; r < x.rows; ++r) sq += (x.at(r, c) - m) * (x.at(r, c) - m);
    const double sd = std::sqrt(sq / static_cast<double>(x.rows));
    s.mean[static_cast<size_t>(c)] = m;
    s.scale[static_cast<size_t>(c)] = sd > 0 ? sd : 1.0;
  }
  return s;
}

Matrix Standardiser::transform(const Matrix& x) const {
  if (static_cast<size_t>(x.cols) != mean.size()) {
    throw EvalError("features have " + std::to_string(x.cols) + " columns, the standardiser was fitted on " +
                    std::to_string(mean.size()));
  }
  Matrix out = x;
  for (int64_t r = 0; r < x.rows; ++r) {
    for (int64_t c = 0; c < x.cols; ++c) {
      auto& v = out.data[static_cast<size_t>(r * x.cols + c)];
      v = (v - mean[static_cast<size_t>(c)]) / scale[static_cast<size_t>(c)];
    }
  }
  return out;
}

double scale_gamma(const Matrix& x) {
  if (x.data.empty() || x.cols == 0) return 1.0;
  const double n = static_cast<double>(x.data.size());
  const double m = std::accumulate(x.data.begin(), x.data.end(), 0.0) / n;
  double sq = 0;
  for (double v : x.data) sq += (v - m) * (v - m);
  const double var = sq / n;
  return var != 0 ? 1.0 / (static_cast<double>(x.cols) * var) : 1.0;
}

struct RbfSvc::Impl {
  std::vector<svm_node> nodes;  // the training rows: libsvm's model points into them
  std::vector<svm_node*> rows;
  std::vector<double> y;
  svm_problem problem{};
  svm_parameter param{};
  svm_model* model = nullptr;
  ~Impl() {
    if (model) svm_free_and_destroy_model(&model);
  }
};

RbfSvc::RbfSvc(const Matrix& x, const std::vector<int>& labels, double c, double gamma)
    : impl_(std::make_unique<Impl>()), c_(c), gamma_(gamma), cols_(x.cols) {
  if (x.rows == 0 || static_cast<size_t>(x.rows) != labels.size() ||
      x.data.size() != static_cast<size_t>(x.rows * x.cols)) {
    throw EvalError("SVC: " + std::to_string(x.rows) + " training rows and " + std::to_string(labels.size()) +
                    " labels (need the same, non-zero number)");
  }
  // Grouped by ascending class, stable: libsvm then orders classes as sklearn does.
  std::vector<int64_t> order(static_cast<size_t>(x.rows));
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(),
                   [&](int64_t a, int64_t b) { return labels[static_cast<size_t>(a)] < labels[static_cast<size_t>(b)]; });
  auto& d = *impl_;
  d.nodes.reserve(static_cast<size_t>(x.rows * (x.cols + 1)));
  for (int64_t r : order) {
    if (labels[static_cast<size_t>(r)] < 0) throw EvalError("SVC: negative class label");
    append_row(x, r, d.nodes);
    d.y.push_back(labels[static_cast<size_t>(r)]);
  }
  for (int64_t i = 0; i < x.rows; ++i) d.rows.push_back(d.nodes.data() + i * (x.cols + 1));
  d.problem.l = static_cast<int>(x.rows);
  d.problem.y = d.y.data();
  d.problem.x = d.rows.data();
  d.param.svm_type = C_SVC;
  d.param.kernel_type = RBF;
  d.param.degree = 3;
  d.param.gamma = gamma;
  d.param.coef0 = 0;
  d.param.cache_size = 200;
  d.param.eps = 1e-3;
  d.param.C = c;
  d.param.nr_weight = 0;
  d.param.weight_label = nullptr;
  d.param.weight = nullptr;
  d.param.nu = 0.5;
  d.param.p = 0.1;
  d.param.shrinking = 1;
  d.param.probability = 0;
  if (const char* error = svm_check_parameter(&d.problem, &d.param)) throw EvalError(std::string("libsvm: ") + error);
  svm_set_print_string_function(&quiet);
  d.model = svm_train(&d.problem, &d.param);
  if (!d.model) throw EvalError("libsvm: training failed");
}

RbfSvc::~RbfSvc() = default;
RbfSvc::RbfSvc(RbfSvc&&) noexcept = default;
RbfSvc& RbfSvc::operator=(RbfSvc&&) noexcept = default;

std::vector<int> RbfSvc::predict(const Matrix& x) const {
  if (x.cols != cols_) {
    throw EvalError("SVC: features have " + std::to_string(x.cols) + " columns, trained on " + std::to_string(cols_));
  }
  std::vector<int> out;
  out.reserve(static_cast<size_t>(x.rows));
  std::vector<svm_node> row;
  for (int64_t r = 0; r < x.rows; ++r) {
    row.clear();
    append_row(x, r, row);
    out.push_back(static_cast<int>(std::lround(svm_predict(impl_->model, row.data()))));
  }
  return out;
}

int RbfSvc::support_vectors() const { return svm_get_nr_sv(impl_->model); }

std::vector<int> stratified_folds(const std::vector<int>& labels, int folds, uint64_t seed) {
  std::map<int, std::vector<size_t>> by_class;
  for (size_t i = 0; i < labels.size(); ++i) by_class[labels[i]].push_back(i);
  std::vector<int> fold(labels.size(), 0);
  std::mt19937_64 rng(seed);
  int next = 0;  // continue the deal across classes so small classes do not all start at fold 0
  for (auto& [cls, rows] : by_class) {
    std::shuffle(rows.begin(), rows.end(), rng);
    for (size_t i : rows) {
      fold[i] = next;
      next = (next + 1) % std::max(1, folds);
    }
  }
  return fold;
}

std::vector<int> stratified_group_folds(const std::vector<int>& labels, const std::vector<int>& groups,
                                        int folds, uint64_t seed, bool shuffle) {
  if (groups.size() != labels.size()) {
    throw EvalError("SVC: " + std::to_string(groups.size()) + " groups for " + std::to_string(labels.size()) + " rows");
  }
  if (folds < 1) throw EvalError("SVC: fold count must be at least 1");
  // Class and group indices in ascending order of their values (numpy.unique).
  std::map<int, size_t> class_index, group_index;
  for (int l : labels) class_index.emplace(l, 0);
  for (int g : groups) group_index.emplace(g, 0);
  size_t n = 0;
  for (auto& [value, index] : class_index) index = n++;
  n = 0;
  for (auto& [value, index] : group_index) index = n++;
  const size_t classes = class_index.size(), group_count = group_index.size();
  std::vector<double> class_total(classes, 0);
  std::vector<std::vector<double>> counts(group_count, std::vector<double>(classes, 0));
  for (size_t i = 0; i < labels.size(); ++i) {
    const size_t cls = class_index[labels[i]];
    counts[group_index[groups[i]]][cls] += 1;
    class_total[cls] += 1;
  }
  auto population_std = [](const std::vector<double>& v) {
    double mean = 0, sq = 0;
    for (double x : v) mean += x;
    mean /= static_cast<double>(v.size());
    for (double x : v) sq += (x - mean) * (x - mean);
    return std::sqrt(sq / static_cast<double>(v.size()));
  };
  std::vector<size_t> order(group_count);
  std::iota(order.begin(), order.end(), size_t{0});
  if (shuffle) {
    std::mt19937_64 rng(seed);
    std::shuffle(order.begin(), order.end(), rng);
  }
  std::vector<double> spread(group_count);
  for (size_t g = 0; g < group_count; ++g) spread[g] = population_std(counts[g]);
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return spread[a] > spread[b]; });

  const auto k = static_cast<size_t>(folds);
  std::vector<std::vector<double>> per_fold(k, std::vector<double>(classes, 0));
  std::vector<int> fold_of_group(group_count, 0);
  std::vector<double> shares(k);
  for (size_t g : order) {
    size_t best = 0;
    double best_eval = INFINITY, best_rows = INFINITY;
    for (size_t f = 0; f < k; ++f) {
      double eval = 0;
      for (size_t cls = 0; cls < classes; ++cls) {
        for (size_t h = 0; h < k; ++h) shares[h] = (per_fold[h][cls] + (h == f ? counts[g][cls] : 0)) / class_total[cls];
        eval += population_std(shares);
      }
      eval /= static_cast<double>(classes);
      double rows = 0;
      for (double v : per_fold[f]) rows += v;
      // numpy.isclose's default tolerances, as sklearn compares.
      const bool close = std::abs(eval - best_eval) <= 1e-8 + 1e-5 * std::abs(best_eval);
      if (eval < best_eval || (close && rows < best_rows)) best = f, best_eval = eval, best_rows = rows;
    }
    for (size_t cls = 0; cls < classes; ++cls) per_fold[best][cls] += counts[g][cls];
    fold_of_group[g] = static_cast<int>(best);
  }
  std::vector<int> fold(labels.size());
  for (size_t i = 0; i < labels.size(); ++i) fold[i] = fold_of_group[group_index[groups[i]]];
  return fold;
}

int cv_fold_count(const std::vector<int>& labels, const std::vector<int>& groups, int folds) {
  std::map<int, std::set<int>> groups_of_class;
  std::map<int, int64_t> rows_of_class;
  for (size_t i = 0; i < labels.size(); ++i) {
    ++rows_of_class[labels[i]];
    if (!groups.empty()) groups_of_class[labels[i]].insert(groups[i]);
  }
  if (rows_of_class.size() < 2) return 0;
  int64_t smallest = INT64_MAX;
  for (const auto& [cls, n] : rows_of_class) {
    smallest = std::min<int64_t>(smallest, groups.empty() ? n : static_cast<int64_t>(groups_of_class[cls].size()));
  }
  const int k = static_cast<int>(std::min<int64_t>(folds, smallest));
  return k >= 2 ? k : 0;
}

std::vector<int> FittedSvc::predict(const Matrix& raw) const { return svc->predict(standardiser.transform(raw)); }

FittedSvc fit_svc(const Matrix& raw_train, const std::vector<int>& labels, const SvcSearchOptions& options,
                  const std::vector<int>& groups) {
  if (!groups.empty() && groups.size() != labels.size()) {
    throw EvalError("SVC: " + std::to_string(groups.size()) + " groups for " + std::to_string(labels.size()) + " rows");
  }
  if (options.c_grid.empty()) throw EvalError("SVC: empty C grid");
  FittedSvc out;
  out.standardiser = Standardiser::fit(raw_train);
  const Matrix x = out.standardiser.transform(raw_train);
  out.gamma = scale_gamma(x);
  const int k = cv_fold_count(labels, groups, options.folds);
  out.c = 1.0;
  if (k >= 2) {
    out.folds = k;
    out.grouped = !groups.empty();
    const auto fold = out.grouped ? stratified_group_folds(labels, groups, k, options.seed)
                                  : stratified_folds(labels, k, options.seed);
    double best = -1;
    for (double c : options.c_grid) {
      double sum = 0;
      int scored = 0;  // folds with rows on both sides (grouped folds can leave one empty)
      for (int f = 0; f < k; ++f) {
        std::vector<int64_t> train_rows, test_rows;
        std::vector<int> train_labels;
        for (size_t i = 0; i < labels.size(); ++i) {
          if (fold[i] == f) {
            test_rows.push_back(static_cast<int64_t>(i));
          } else {
            train_rows.push_back(static_cast<int64_t>(i));
            train_labels.push_back(labels[i]);
          }
        }
        if (test_rows.empty() || train_rows.empty()) continue;
        ++scored;
        const RbfSvc svc(rows_of(x, train_rows), train_labels, c, out.gamma);
        const auto predicted = svc.predict(rows_of(x, test_rows));
        int correct = 0;
        for (size_t i = 0; i < test_rows.size(); ++i) correct += predicted[i] == labels[static_cast<size_t>(test_rows[i])];
        sum += static_cast<double>(correct) / static_cast<double>(test_rows.size());
      }
      const double accuracy = sum / std::max(1, scored);
      out.cv_accuracy.push_back(accuracy);
      if (accuracy > best) best = accuracy, out.c = c;  // strictly greater: the smallest C of a tie
    }
  }
  out.svc = std::make_unique<RbfSvc>(x, labels, out.c, out.gamma);
  return out;
}

}  // namespace crossgait::eval
