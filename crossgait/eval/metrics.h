// Classification metrics as scikit-learn computes them (accuracy_score, confusion_matrix,
// precision_recall_fscore_support(average='macro')), so Table I means what the paper's does.
#pragma once

#include <cstdint>
#include <vector>

namespace crossgait::eval {

struct ClassificationMetrics {
  double accuracy = 0;
  // Macro averages over the classes that occur in the truth or the predictions (sklearn's
  // labels=None): a class absent from both does not count. Zero division gives 0, as sklearn's
  // default zero_division="warn" does: precision of a class never predicted, recall of a class
  // never true. F1 is the mean of the per-class F1, not the F1 of the macro P and R.
  double precision = 0, recall = 0, f1 = 0;
  std::vector<double> class_precision, class_recall, class_f1;  // per class index
  std::vector<int64_t> support;                                   // true windows per class
  std::vector<std::vector<int64_t>> confusion;  // [true][predicted], every class 0..K-1
};

// std::invalid_argument for different lengths, no windows, or a class outside 0..num_classes-1.
ClassificationMetrics classification_metrics(const std::vector<int>& truth, const std::vector<int>& predicted,
                                             int num_classes);

// The Wilson score interval of a success rate (Wilson 1927): the rates p whose normal test
// |k/n - p| <= z sqrt(p (1 - p) / n) does not reject, z = 1.96 for 95 %. Unlike k/n +- the
// normal error it stays inside [0, 1] and is not empty at 0/n or n/n, which 10 trials often give.
struct Interval {
  double low = 0, high = 1;
};
// std::invalid_argument unless 0 <= successes <= trials and trials >= 1.
Interval wilson_interval(int64_t successes, int64_t trials, double z = 1.959963984540054);

}  // namespace crossgait::eval
