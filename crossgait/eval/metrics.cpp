#include "crossgait/eval/metrics.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace crossgait::eval {

ClassificationMetrics classification_metrics(const std::vector<int>& truth, const std::vector<int>& predicted,
                                             int num_classes) {
  if (truth.size() != predicted.size() || truth.empty()) {
    throw std::invalid_argument("classification_metrics: " + std::to_string(truth.size()) + " true and " +
                                std::to_string(predicted.size()) + " predicted labels");
  }
  const auto k = static_cast<size_t>(num_classes);
  ClassificationMetrics m;
  m.confusion.assign(k, std::vector<int64_t>(k, 0));
  int64_t correct = 0;
  for (size_t i = 0; i < truth.size(); ++i) {
    if (truth[i] < 0 || truth[i] >= num_classes || predicted[i] < 0 || predicted[i] >= num_classes) {
      throw std::invalid_argument("classification_metrics: label outside 0.." + std::to_string(num_classes - 1));
    }
    ++m.confusion[static_cast<size_t>(truth[i])][static_cast<size_t>(predicted[i])];
    correct += truth[i] == predicted[i];
  }
  m.accuracy = static_cast<double>(correct) / static_cast<double>(truth.size());
  m.class_precision.assign(k, 0);
  m.class_recall.assign(k, 0);
  m.class_f1.assign(k, 0);
  m.support.assign(k, 0);
  int present = 0;
  for (size_t c = 0; c < k; ++c) {
    int64_t predicted_c = 0;
    for (size_t t = 0; t < k; ++t) predicted_c += m.confusion[t][c], m.support[c] += m.confusion[c][t];
    const auto tp = static_cast<double>(m.confusion[c][c]);
    if (m.support[c] == 0 && predicted_c == 0) continue;  // not a label of this evaluation
    ++present;
    const double p = predicted_c > 0 ? tp / static_cast<double>(predicted_c) : 0.0;
    const double r = m.support[c] > 0 ? tp / static_cast<double>(m.support[c]) : 0.0;
    m.class_precision[c] = p;
    m.class_recall[c] = r;
    m.class_f1[c] = p + r > 0 ? 2 * p * r / (p + r) : 0.0;
    m.precision += p;
    m.recall += r;
    m.f1 += m.class_f1[c];
  }
  m.precision /= present;
  m.recall /= present;
  m.f1 /= present;
  return m;
}

Interval wilson_interval(int64_t successes, int64_t trials, double z) {
  if (trials < 1 || successes < 0 || successes > trials) {
    throw std::invalid_argument("wilson_interval: " + std::to_string(successes) + " successes of " +
                                std::to_string(trials) + " trials");
  }
  const double n = static_cast<double>(trials), p = static_cast<double>(successes) / n, z2 = z * z;
  const double centre = (p + z2 / (2 * n)) / (1 + z2 / n);
  const double half = z / (1 + z2 / n) * std::sqrt(p * (1 - p) / n + z2 / (4 * n * n));
  return {std::max(0.0, centre - half), std::min(1.0, centre + half)};
}

}  // namespace crossgait::eval
