#include "crossgait/eval/embedding_report.h"


#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <set>
#include <sstream>
#include <stdexcept>

#include "crossgait/eval/confusion_plot.h"
#include "crossgait/eval/svc.h"
#include "crossgait/util/atomic_file.h"
#include "crossgait/util/line_plot.h"

namespace crossgait::eval {

namespace fs = std::filesystem;

namespace {

std::string label_of(const std::string& method) {
  const Method* m = find_method(method);
  return m && m->table_i_row > 0 ? m->table_i_label : method;
}

std::string format(const char* pattern, double a, double b) {
  char text[200];
  std::snprintf(text, sizeof text, pattern, a, b);
  return text;
}

// Terminal columns of UTF-8 text ("±" is two bytes, one column).
size_t columns(const std::string& s) {
  size_t n = 0;
  for (unsigned char ch : s) n += (ch & 0xC0) != 0x80;
  return n;
}

std::string pad(const std::string& s, size_t width) {
  return s + std::string(width > columns(s) ? width - columns(s) : 0, ' ');
}

const char* masking_name(bool masked) { return masked ? "paper" : "none"; }

}  // namespace

MeanStd mean_std(const std::vector<double>& values) {
  MeanStd r;
  if (values.empty()) return r;
  for (double v : values) r.mean += v;
  r.mean /= static_cast<double>(values.size());
  if (values.size() > 1) {
    double sq = 0;
    for (double v : values) sq += (v - r.mean) * (v - r.mean);
    r.std = std::sqrt(sq / static_cast<double>(values.size() - 1));
  }
  return r;
}

std::optional<MeanStd> over_trainings(const MethodRun& run, const std::function<double(const SeedRun&)>& value) {
  std::map<int, std::vector<double>> by_training;
  for (const auto& s : run.seeds) {
    const double v = value(s);
    if (std::isfinite(v)) by_training[s.training].push_back(v);
  }
  if (by_training.empty()) return std::nullopt;
  if (by_training.size() == 1) return mean_std(by_training.begin()->second);
  std::vector<double> means;
  for (const auto& [training, values] : by_training) means.push_back(mean_std(values).mean);
  return mean_std(means);
}

namespace {

size_t trainings_of(const MethodRun& run) {
  std::set<int> t;
  for (const auto& s : run.seeds) t.insert(s.training);
  return t.size();
}

}  // namespace

std::string format_table(const EmbeddingEvaluation& e, bool masked) {
  std::vector<std::vector<std::string>> rows = {{"Method", "Accuracy (%)", "Precision (%)", "Recall (%)",
                                                 "F1-Score (%)", "Val accuracy (%)", "CV accuracy (%)"}};
  const std::function<double(const SeedRun&)> figures[6] = {
      [](const SeedRun& s) { return 100 * s.metrics.accuracy; },
      [](const SeedRun& s) { return 100 * s.metrics.precision; },
      [](const SeedRun& s) { return 100 * s.metrics.recall; },
      [](const SeedRun& s) { return 100 * s.metrics.f1; },
      [](const SeedRun& s) { return 100 * s.val_accuracy; },
      [](const SeedRun& s) { return 100 * s.cv_accuracy; }};
  for (const auto& m : table_i_methods()) {
    for (const auto& run : e.runs) {
      if (run.method != m.key || run.masked != masked) continue;
      std::vector<std::string> row = {m.table_i_label};
      for (const auto& figure : figures) {
        const auto ms = over_trainings(run, figure);
        row.push_back(ms ? format("%.2f ± %.2f", ms->mean, ms->std) : "–");
      }
      rows.push_back(row);
    }
  }
  if (rows.size() == 1) return "";
  std::vector<size_t> width(rows.front().size(), 0);
  for (const auto& r : rows) {
    for (size_t i = 0; i < r.size(); ++i) width[i] = std::max(width[i], columns(r[i]));
  }
  std::ostringstream out;
  for (size_t i = 0; i < rows.size(); ++i) {
    out << "|";
    for (size_t c = 0; c < rows[i].size(); ++c) out << " " << pad(rows[i][c], width[c]) << " |";
    out << "\n";
    if (i == 0) {
      out << "|";
      // Numbers right-aligned, as in the paper.
      for (size_t c = 0; c < width.size(); ++c) out << " " << std::string(width[c] - (c ? 1 : 0), '-') << (c ? ": |" : " |");
      out << "\n";
    }
  }
  return out.str();
}

std::string format_report(const EmbeddingEvaluation& e) {
  size_t seeds = 0;
  int folds = 0;
  bool grouped = true;
  for (const auto& r : e.runs) {
    std::set<uint64_t> distinct;
    for (const auto& s : r.seeds) {
      distinct.insert(s.seed);
      folds = std::max(folds, s.folds), grouped = grouped && s.grouped_folds;
    }
    seeds = std::max(seeds, distinct.size());
  }
  const size_t trainings = std::max<size_t>(1, e.training_seeds.size());
  std::ostringstream out;
  out << "# Table I: terrain classification of the fused embeddings by an SVC\n\n"
      << "Model: " << e.model.string() << "  \nDataset: " << e.data.string() << " (" << e.classes.size()
      << " classes: ";
  for (size_t i = 0; i < e.classes.size(); ++i) out << (i ? ", " : "") << e.classes[i];
  out << ")  \nSVC (RBF kernel, standardised features, gamma 'scale', "
      << (folds > 0 ? "C by " + std::to_string(folds) + "-fold CV" +
                          (grouped ? " with folds grouped by recording, as scikit-learn's StratifiedGroupKFold"
                                   : " over windows (the dataset does not say which recording a window came from)")
                    : std::string("C = 1, too few recordings for CV"))
      << ") fitted on " << e.train_windows << " training windows, scored on " << e.val_windows
      << " validation and " << e.test.size() << " test windows.  \n";
  if (trainings > 1) {
    out << "Mean ± std over " << trainings << " trainings (train.seed";
    for (size_t i = 0; i < e.training_seeds.size(); ++i) out << (i ? ", " : " ") << e.training_seeds[i];
    out << "; the std is the spread between trainings, each training's figure its mean over " << seeds
        << " SVC seed" << (seeds == 1 ? "" : "s") << ").  \n";
  } else {
    out << "Mean ± std over " << seeds << " SVC seed" << (seeds == 1 ? "" : "s")
        << " (masking and CV folds) of one training: it says nothing of the spread between trainings, which "
           "needs several (`--model` once per training).  \n";
  }
  out << "Val accuracy: the SVC scored on the validation recordings, which no training stage fitted (the "
         "figure to select by). CV accuracy: on the training recordings, by recording; the encoders were "
         "trained on those recordings, so a CV far above the validation accuracy means a method fits the "
         "recordings it was trained on rather than the terrain.  \n"
      << "Vision encoder arithmetic: " << e.vision_precision
      << (e.vision_precision == "fp32" ? " (as trained)" : " (runtime.vision_precision)") << ".\n\n";
  for (bool masked : {true, false}) {
    const auto table = format_table(e, masked);
    if (table.empty()) continue;
    if (masked && !e.images) {
      out << "## No model here reads images (masking does not apply)\n\n";
    } else if (masked) {
      out << "## Masked at inference (the paper: " << std::lround(100 * e.mask_ratio)
          << " % of the image patches, seeded)\n\n";
    } else {
      out << "## Unmasked at inference (every image patch)\n\n";
    }
    out << table << "\n";
  }
  // Say plainly where a method's figures on its own recordings and on held-out ones part.
  std::ostringstream gaps;
  for (const auto& m : table_i_methods()) {
    for (const auto& run : e.runs) {
      if (run.method != m.key || !run.masked) continue;
      const auto cv = over_trainings(run, [](const SeedRun& s) { return 100 * s.cv_accuracy; });
      const auto val = over_trainings(run, [](const SeedRun& s) { return 100 * s.val_accuracy; });
      const auto test = over_trainings(run, [](const SeedRun& s) { return 100 * s.metrics.accuracy; });
      if (cv && val && cv->mean - val->mean > kMemorisationGapPoints) {
        gaps << "- " << m.table_i_label << ": " << format("%.1f %% on its own training recordings (CV), %.1f %%", cv->mean, val->mean)
             << " on the validation recordings: it fits the recordings it was trained on, not the terrain.\n";
      }
      if (val && test && std::abs(val->mean - test->mean) > kSelectionGapPoints) {
        gaps << "- " << m.table_i_label << ": " << format("validation %.1f %%, test %.1f %%", val->mean, test->mean)
             << ": the selection figure does not predict the test figure (too few validation recordings, or "
                "recordings unlike each other).\n";
      }
      if (test && trainings_of(run) > 1 && test->std > kTrainingSpreadPoints) {
        gaps << "- " << m.table_i_label << ": " << format("test accuracy %.1f ± %.1f %%", test->mean, test->std)
             << " over trainings: the result depends on the training's random numbers.\n";
      }
    }
  }
  if (!gaps.str().empty()) out << "Gaps (masked; thresholds in embedding_report.h):\n" << gaps.str() << "\n";
  if (!e.missing.empty()) {
    out << "Not trained in this run (so not in the table):\n";
    for (const auto& m : e.missing) out << "- " << m << "\n";
    out << "\n";
  }
  out << "The paper's Table I (its dataset, ViT-B/16), for comparison:\n\n"
         "| Method | Accuracy (%) | Precision (%) | Recall (%) | F1-Score (%) |\n"
         "| ------ | -----------: | ------------: | ---------: | -----------: |\n"
         "| STERLING | 94.21 | 96.59 | 97.15 | 96.86 |\n"
         "| CROSS-GAiT w/o Vision | 93.48 | 93.49 | 93.47 | 93.41 |\n"
         "| CROSS-GAiT w/o Prop. | 94.19 | 94.10 | 95.23 | 94.16 |\n"
         "| CROSS-GAiT w MLP | 95.27 | 95.41 | 95.38 | 95.44 |\n"
         "| CROSS-GAiT (ours) | 98.45 | 97.52 | 98.64 | 98.09 |\n";
  return out.str();
}

void write_text_atomic(const fs::path& file, const std::string& text) {
  try {
    util::write_file_atomically(file, text);
  } catch (const util::FileWriteError& e) {
    throw EvalError(e.what());
  }
}

std::vector<fs::path> write_embedding_report(const EmbeddingEvaluation& e, const fs::path& dir) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw EvalError(dir.string() + ": cannot create the output folder: " + ec.message());
  std::vector<fs::path> written;
  write_text_atomic(dir / "table.md", format_report(e));
  written.push_back(dir / "table.md");

  std::ostringstream results;
  results << "method,label,masking,seed,dim,c,gamma,cv_folds,cv_accuracy,support_vectors,train_windows,test_windows,"
             "accuracy,precision,recall,f1,cv_by_recording,val_windows,val_accuracy,training,train_seed\n";
  std::ostringstream predictions;
  predictions << "method,masking,seed,class,window,truth,predicted,training\n";
  char number[48];
  auto g = [&](double v) {
    std::snprintf(number, sizeof number, "%.10g", v);
    return std::string(number);
  };
  for (const auto& run : e.runs) {
    for (const auto& s : run.seeds) {
      results << run.method << ",\"" << label_of(run.method) << "\"," << masking_name(run.masked) << "," << s.seed
              << "," << run.dim << "," << g(s.c) << "," << g(s.gamma) << "," << s.folds << "," << g(s.cv_accuracy) << ","
              << s.support_vectors << "," << e.train_windows << "," << e.test.size() << "," << g(s.metrics.accuracy)
              << "," << g(s.metrics.precision) << "," << g(s.metrics.recall) << "," << g(s.metrics.f1) << "," << (s.grouped_folds ? 1 : 0)
              << "," << e.val_windows << "," << g(s.val_accuracy) << "," << s.training << ","
              << (static_cast<size_t>(s.training) < e.training_seeds.size() ? std::to_string(e.training_seeds[static_cast<size_t>(s.training)]) : std::string()) << "\n";
      for (size_t i = 0; i < e.test.size() && i < s.predicted.size(); ++i) {
        const auto& w = e.test[i];
        predictions << run.method << "," << masking_name(run.masked) << "," << s.seed << "," << w.cls << ","
                    << w.index << "," << e.classes[static_cast<size_t>(w.cls)] << ","
                    << e.classes[static_cast<size_t>(s.predicted[i])] << "," << s.training << "\n";
      }
    }
  }
  write_text_atomic(dir / "results.csv", results.str());
  written.push_back(dir / "results.csv");
  write_text_atomic(dir / "predictions.csv", predictions.str());
  written.push_back(dir / "predictions.csv");

  for (const auto& m : table_i_methods()) {
    std::vector<cv::Mat> panels;
    for (bool masked : {true, false}) {
      for (const auto& run : e.runs) {
        if (run.method != m.key || run.masked != masked || run.seeds.empty()) continue;
        const size_t k = e.classes.size();
        std::vector<std::vector<int64_t>> sum(k, std::vector<int64_t>(k, 0));
        std::vector<double> accuracy;
        for (const auto& s : run.seeds) {
          accuracy.push_back(100 * s.metrics.accuracy);
          for (size_t t = 0; t < k; ++t) {
            for (size_t p = 0; p < k; ++p) sum[t][p] += s.metrics.confusion[t][p];
          }
        }
        const auto ms = mean_std(accuracy);
        const std::string title = m.table_i_label + (masked ? ", masked at inference" : ", unmasked") + "\n" +
                                  std::to_string(run.seeds.size()) + " seed" + (run.seeds.size() == 1 ? "" : "s") +
                                  " summed, accuracy " + format("%.1f +/- %.1f %%", ms.mean, ms.std);
        panels.push_back(render_confusion_matrix(sum, e.classes, title));
      }
    }
    if (panels.empty()) continue;
    const auto png = dir / ("confusion_" + m.key + ".png");
    try {
      util::write_png_atomic(util::render_grid(panels, 2), png);
    } catch (const std::runtime_error& e) {  // a full disk, or an image OpenCV cannot encode
      throw EvalError(e.what());
    }
    written.push_back(png);
  }
  return written;
}

EmbeddingEvaluation merge_trainings(std::vector<EmbeddingEvaluation> evaluations) {
  if (evaluations.empty()) throw EvalError("no evaluation to merge");
  EmbeddingEvaluation merged = std::move(evaluations.front());
  for (size_t k = 1; k < evaluations.size(); ++k) {
    auto& other = evaluations[k];
    const bool same_windows = other.test.size() == merged.test.size() &&
                              std::equal(other.test.begin(), other.test.end(), merged.test.begin(),
                                         [](const WindowRef& a, const WindowRef& b) { return a.cls == b.cls && a.index == b.index; });
    if (other.data != merged.data || other.classes != merged.classes || !same_windows ||
        other.train_windows != merged.train_windows) {
      throw EvalError(other.model.string() + " was evaluated on other data or windows than " + merged.model.string() +
                      ": give models trained on the same dataset, evaluated with the same options");
    }
    const int offset = static_cast<int>(merged.training_seeds.size());
    merged.training_seeds.insert(merged.training_seeds.end(), other.training_seeds.begin(), other.training_seeds.end());
    for (auto& run : other.runs) {
      const Method* method = find_method(run.method);
      if (method && !method->learned()) continue;  // no training: the first evaluation's
      auto into = std::find_if(merged.runs.begin(), merged.runs.end(), [&](const MethodRun& r) {
        return r.method == run.method && r.masked == run.masked;
      });
      if (into == merged.runs.end()) {
        throw EvalError(other.model.string() + ": method " + run.method + " (" + (run.masked ? "masked" : "unmasked") +
                        ") was not evaluated for " + merged.model.string() + ": train the same variants in every run");
      }
      for (auto& s : run.seeds) {
        s.training += offset;
        into->seeds.push_back(std::move(s));
      }
    }
    merged.image_passes += other.image_passes;
  }
  return merged;
}

}  // namespace crossgait::eval
