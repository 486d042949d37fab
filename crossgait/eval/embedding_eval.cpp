#include "crossgait/eval/embedding_eval.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <sstream>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "crossgait/bundle/model_bundle.h"
#include "crossgait/eval/window_features.h"
#include "crossgait/runtime/vision_inference.h"
#include "crossgait/train/embeddings.h"
#include "crossgait/train/trainer.h"
#include "crossgait/train/training_data.h"

namespace crossgait::eval {

namespace fs = std::filesystem;

namespace {

std::string join(const std::vector<std::string>& names) {
  std::string out;
  for (size_t i = 0; i < names.size(); ++i) out += (i ? ", " : "") + names[i];
  return out;
}

fs::path without_trailing_slash(fs::path p) {
  p = p.lexically_normal();
  if (p.filename().empty() && p.has_parent_path()) p = p.parent_path();
  return p;
}

Matrix to_matrix(const torch::Tensor& z) {
  const auto d = z.to(torch::kDouble).contiguous();
  Matrix m{d.size(0), d.size(1), {}};
  m.data.assign(d.data_ptr<double>(), d.data_ptr<double>() + d.numel());
  return m;
}

double seconds_since(std::chrono::steady_clock::time_point start) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// The dataset must be the one the model reads: same classes in the same order, same channels.
void check_dataset(const bundle::ModelBundle& bundle, const fs::path& model, const train::TrainingData& data) {
  const auto& info = data.info();
  if (info.classes != bundle.classes) {
    throw EvalError(data.file().string() + ": its classes are [" + join(info.classes) + "] but the model " +
                    model.string() + " was trained on [" + join(bundle.classes) +
                    "]: evaluate on a dataset with the model's classes, in the same order (the one it was "
                    "trained on)");
  }
  if (info.channels != bundle.config.ts.input_channels || info.window != bundle.config.ts.window) {
    throw EvalError(data.file().string() + ": windows are " + std::to_string(info.channels) + " channels x " +
                    std::to_string(info.window) + " samples, the model " + model.string() + " reads " +
                    std::to_string(bundle.config.ts.input_channels) + " x " + std::to_string(bundle.config.ts.window));
  }
  if (!info.channel_names.empty() && !bundle.channel_names.empty() && info.channel_names != bundle.channel_names) {
    throw EvalError(data.file().string() + ": its channels are [" + join(info.channel_names) + "] but the model " +
                    model.string() + " was trained on [" + join(bundle.channel_names) +
                    "]: import the data with the model's channel order");
  }
}

bool same_normalisation(const bundle::ModelBundle& bundle, const train::TrainingData& data) {
  if (bundle.mean.size() != data.mean().size() || bundle.std.size() != data.std().size()) return false;
  for (size_t i = 0; i < bundle.mean.size(); ++i) {
    const double tolerance = 1e-4 * std::max(1.0, std::abs(static_cast<double>(bundle.std[i])));
    if (std::abs(bundle.mean[i] - data.mean()[i]) > tolerance || std::abs(bundle.std[i] - data.std()[i]) > tolerance) {
      return false;
    }
  }
  return true;
}

}  // namespace

std::vector<size_t> spread_subset(const std::vector<int>& classes, int num_classes, int64_t max_windows) {
  std::vector<size_t> keep;
  if (max_windows <= 0 || static_cast<int64_t>(classes.size()) <= max_windows) {
    for (size_t i = 0; i < classes.size(); ++i) keep.push_back(i);
    return keep;
  }
  std::vector<std::vector<size_t>> by_class(static_cast<size_t>(num_classes));
  for (size_t i = 0; i < classes.size(); ++i) by_class.at(static_cast<size_t>(classes[i])).push_back(i);
  const double total = static_cast<double>(classes.size());
  for (const auto& rows : by_class) {
    if (rows.empty()) continue;
    const auto share = static_cast<size_t>(static_cast<double>(max_windows) * static_cast<double>(rows.size()) / total);
    const size_t n = std::clamp<size_t>(share, 1, rows.size());
    for (size_t j = 0; j < n; ++j) keep.push_back(rows[j * rows.size() / n]);
  }
  std::sort(keep.begin(), keep.end());
  return keep;
}

namespace {

// Whether two MAEs hold the same encoder weights (the decoder, unused here, is not compared).
bool same_vision_encoder(const models::MaskedAutoencoderViT& a, const models::MaskedAutoencoderViT& b) {
  if (a.ptr() == b.ptr()) return true;
  const auto pa = a->named_parameters(), pb = b->named_parameters();
  if (pa.size() != pb.size()) return false;
  torch::NoGradGuard no_grad;
  for (const auto& item : pa) {
    if (item.key().rfind("decoder", 0) == 0 || item.key() == "mask_token") continue;
    const auto* other = pb.find(item.key());
    if (!other || !item.value().sizes().equals(other->sizes()) || !torch::equal(item.value(), *other)) return false;
  }
  return true;
}

struct EmbeddedSplit {
  const std::vector<train::SampleRef>* refs;
  const Matrix* z;
  const char* split;
};

// One row per window: recording, terrain, split, end_time_s, z0..z{d-1} (pandas.read_csv and
// numpy.genfromtxt(names=True) read it as it is).
void write_embeddings_csv(const fs::path& file, const train::TrainingData& data, const std::vector<EmbeddedSplit>& splits) {
  std::error_code ec;
  fs::create_directories(file.parent_path(), ec);
  if (ec) throw EvalError(file.parent_path().string() + ": cannot create the embeddings folder: " + ec.message());
  int64_t dim = 0;
  for (const auto& sp : splits) dim = std::max(dim, sp.z->cols);
  std::ostringstream out;
  out << "recording,terrain,split,end_time_s";
  for (int64_t j = 0; j < dim; ++j) out << ",z" << j;
  out << "\n";
  const auto& info = data.info();
  char number[32];
  for (const auto& sp : splits) {
    for (size_t i = 0; i < sp.refs->size() && static_cast<int64_t>(i) < sp.z->rows; ++i) {
      const auto& ref = (*sp.refs)[i];
      const int rec = data.recording_of(ref);
      std::string name = rec >= 0 && static_cast<size_t>(rec) < info.recordings.size()
                             ? info.recordings[static_cast<size_t>(rec)].file
                             : std::string();
      if (name.find_first_of(",\"\n") != std::string::npos) {
        std::string quoted = "\"";
        for (char ch : name) quoted += ch == '"' ? std::string("\"\"") : std::string(1, ch);
        name = quoted + "\"";
      }
      std::snprintf(number, sizeof number, "%.6f", data.stamp_of(ref));
      out << name << "," << info.classes[static_cast<size_t>(ref.cls)] << "," << sp.split << "," << number;
      for (int64_t j = 0; j < sp.z->cols; ++j) {
        std::snprintf(number, sizeof number, ",%.7g", sp.z->at(static_cast<int64_t>(i), j));
        out << number;
      }
      out << "\n";
    }
  }
  write_text_atomic(file, out.str());
}

}  // namespace

fs::path resolve_model_dir(const fs::path& model) {
  const auto m = without_trailing_slash(model);
  if (fs::exists(m / "bundle.yaml")) return m;
  if (fs::exists(m / "model" / "bundle.yaml")) return m / "model";
  // RUN/model of a run that trained only variants (e.g. `--variant no_vision` on logs without a
  // camera): name the variants' bundles.
  const fs::path run = m.filename() == "model" ? m.parent_path() : m;
  std::string trained;
  for (const auto& method : learned_methods()) {
    const auto dir = train::model_dir(run, method.key);
    if (method.key != kCrossGait && fs::exists(dir / "bundle.yaml")) trained += (trained.empty() ? "" : ", ") + dir.string();
  }
  if (!trained.empty()) {
    throw EvalError(model.string() + ": no CROSS-GAiT bundle here, this run trained only variants: pass one of " +
                    trained + " (the run's other variants are found beside it)");
  }
  throw EvalError(model.string() + (fs::exists(m) ? ": not a model bundle (no bundle.yaml in it or in model/)"
                                                   : ": no such model folder") +
                  ": pass RUN/model of a run that `crossgait train` completed");
}

EmbeddingEvaluation evaluate_embeddings(const EmbeddingEvalOptions& o) {
  if (o.seeds < 1) throw EvalError("--seeds must be at least 1");
  if (!o.masked && !o.unmasked) throw EvalError("nothing to evaluate: neither masked nor unmasked inference");
  const auto given = resolve_model_dir(o.model);
  if (!fs::exists(o.data)) {
    throw EvalError(o.data.string() + ": no such dataset: pass the HDF5 file of `crossgait import` or `crossgait sim collect`");
  }
  auto message = [&](const std::string& m) {
    if (o.on_message) o.on_message(m);
  };
  auto load = [](const fs::path& dir) {
    try {
      return bundle::load_model_bundle(dir);
    } catch (const bundle::BundleError& e) {
      throw EvalError(e.what());
    }
  };

  // Which variant the given bundle is, and where the run's other variants are.
  auto first = load(given);
  const Method* given_as = method_of_fusion(first.config.fusion.variant);
  const std::string given_method = given_as ? given_as->key : std::string(kCrossGait);
  fs::path run = given.parent_path();
  if (given_method != kCrossGait && run.parent_path().filename() == "variants") run = run.parent_path().parent_path();

  std::unique_ptr<train::TrainingData> data;
  try {
    data = std::make_unique<train::TrainingData>(o.data, first.config);
  } catch (const train::TrainingError& e) {
    throw EvalError(std::string(e.what()) + " (model " + given.string() + ")");
  }
  check_dataset(first, given, *data);
  if (!same_normalisation(first, *data)) {
    message("warning: " + o.data.string() + " normalises the time series differently from the model (another "
            "dataset?): its windows are normalised with the dataset's statistics");
  }

  auto refs_of = [&](data::Split split, const char* name) {
    const auto& all = data->split(split);
    std::vector<int> classes;
    for (const auto& r : all) classes.push_back(r.cls);
    std::vector<train::SampleRef> refs;
    for (size_t i : spread_subset(classes, data->num_classes(), o.max_windows)) refs.push_back(all[i]);
    if (refs.empty()) {
      throw EvalError(o.data.string() + ": the " + name + " split holds no window: Table I needs both a training and "
                      "a test split (see the dataset's recordings table)");
    }
    return refs;
  };
  const auto train_refs = refs_of(data::Split::kTrain, "training");
  const auto test_refs = refs_of(data::Split::kTest, "test");
  std::vector<train::SampleRef> val_refs;
  if (!data->split(data::Split::kVal).empty()) val_refs = refs_of(data::Split::kVal, "validation");
  if (val_refs.empty()) {
    message("warning: " + o.data.string() + " has no validation recordings: Table I has no selection figure (Val "
            "accuracy); give some recordings 'split: val' in the manifest, or leave split unset so that import "
            "assigns them");
  }
  std::vector<int> y_train, y_val, y_test, recording_train;
  for (const auto& r : val_refs) y_val.push_back(r.cls);
  for (const auto& r : train_refs) y_train.push_back(r.cls);
  // The CV folds keep each recording whole (its windows are near copies of each other); the
  // authors' layout records no recordings, so its folds are window-level.
  for (const auto& r : train_refs) recording_train.push_back(data->recording_of(r));
  if (std::find(recording_train.begin(), recording_train.end(), -1) != recording_train.end()) {
    message("warning: " + o.data.string() + " does not record which recording each window came from: the SVC's "
            "CV folds split recordings, so its CV accuracy is optimistic");
    recording_train.clear();
  }
  for (const auto& r : test_refs) y_test.push_back(r.cls);

  EmbeddingEvaluation e;
  e.model = given;
  e.data = o.data;
  e.classes = data->info().classes;
  e.mask_ratio = first.config.vision.mask_ratio;
  e.vision_precision = o.vision_precision;
  runtime::VisionPrecision precision;
  try {
    precision = runtime::parse_vision_precision(o.vision_precision);
  } catch (const std::invalid_argument& err) {
    throw EvalError(std::string("--vision-precision: ") + err.what());
  }
  if (const auto why = runtime::vision_precision_unavailable(precision); !why.empty()) {
    throw EvalError("--vision-precision " + o.vision_precision + " cannot run here: " + why);
  }
  e.train_windows = static_cast<int64_t>(train_refs.size());
  e.val_windows = static_cast<int64_t>(val_refs.size());
  e.training_seeds = {first.config.train.seed};
  for (const auto& r : test_refs) e.test.push_back({r.cls, r.index});
  torch::set_num_threads(o.threads > 0 ? o.threads : std::max(1, first.config.train.threads));

  // Every trained variant, loaded once. Those whose vision encoder is the CROSS-GAiT bundle's
  // (the run's variants share the MAE) share one encoder, so that each image is encoded once per
  // masking and seed for all of them.
  struct Variant {
    const Method* method;
    bundle::ModelBundle bundle;
    bool images = false;
    int encoder = -1;  // index into `encoders`
  };
  struct SharedEncoder {
    models::MaskedAutoencoderViT vision{nullptr};
    std::unique_ptr<runtime::VisionEncoder> prepared;  // a runtime precision, else the module itself
    int users = 0;  // variants that read its tokens (1: nothing to keep for another)
  };
  std::vector<Variant> variants;
  std::vector<SharedEncoder> encoders;
  for (const auto& method : table_i_methods()) {
    if (!method.learned()) continue;  // the hand-made features: below
    const fs::path dir = method.key == given_method ? given : train::model_dir(run, method.key);
    if (!fs::exists(dir / "bundle.yaml")) {
      e.missing.push_back(method.key + " (" + dir.string() + ")");
      message(method.key + ": not trained in this run (no " + (dir / "bundle.yaml").string() + "), left out");
      continue;
    }
    Variant v{&method, method.key == given_method ? std::move(first) : load(dir)};
    check_dataset(v.bundle, dir, *data);
    v.images = v.bundle.fusion->uses_image();
    if (v.images) {
      for (size_t k = 0; o.share_image_passes && k < encoders.size() && v.encoder < 0; ++k) {
        if (same_vision_encoder(encoders[k].vision, v.bundle.vision)) v.encoder = static_cast<int>(k);
      }
      if (v.encoder < 0) {
        v.encoder = static_cast<int>(encoders.size());
        encoders.push_back({v.bundle.vision, precision != runtime::VisionPrecision::kFp32
                                                 ? std::make_unique<runtime::VisionEncoder>(v.bundle.vision, precision)
                                                 : nullptr});
      } else {
        v.bundle.vision = encoders[static_cast<size_t>(v.encoder)].vision;  // one copy in memory
      }
      ++encoders[static_cast<size_t>(v.encoder)].users;
    }
    variants.push_back(std::move(v));
  }

  // Masking changes only what the vision encoder sees: without a variant that reads images the
  // unmasked rows would be the masked ones again.
  const bool any_images = std::any_of(variants.begin(), variants.end(), [](const Variant& v) { return v.images; });
  e.images = any_images;
  bool unmasked = o.unmasked;
  if (unmasked && o.masked && !any_images) {
    message("unmasked: left out, no model here reads images (masking changes nothing for them)");
    unmasked = false;
  }
  const auto wanted = [&](bool masked) { return masked ? o.masked : unmasked; };
  std::vector<MethodRun> results;  // per variant and masking, in the report's order
  for (const auto& v : variants) {
    for (bool masked : {true, false}) {
      if (wanted(masked)) results.push_back({v.method->key, masked, 0, {}});
    }
  }
  const auto result_of = [&](const std::string& method, bool masked) -> MethodRun& {
    return *std::find_if(results.begin(), results.end(),
                         [&](const MethodRun& m) { return m.method == method && m.masked == masked; });
  };
  // The SVC fitted on the training split's rows, scored on the validation and test splits'.
  const auto score = [&](const std::string& method, bool masked, uint64_t seed, const Matrix& z_train,
                         const Matrix& z_val, const Matrix& z_test, double embed_s) {
    if (o.on_progress) o.on_progress({method, masked, seed, "svc", 0, 0});
    const auto t1 = std::chrono::steady_clock::now();
    auto svc_options = o.svc;
    svc_options.seed = seed;
    const auto fitted = fit_svc(z_train, y_train, svc_options, recording_train);
    SeedRun r;
    r.seed = seed;
    r.c = fitted.c;
    r.gamma = fitted.gamma;
    r.folds = fitted.folds;
    r.grouped_folds = fitted.grouped;
    r.cv_accuracy = std::numeric_limits<double>::quiet_NaN();
    for (size_t k = 0; k < fitted.cv_accuracy.size(); ++k) {
      if (o.svc.c_grid[k] == fitted.c) r.cv_accuracy = fitted.cv_accuracy[k];
    }
    r.support_vectors = fitted.svc->support_vectors();
    r.predicted = fitted.predict(z_test);
    r.metrics = classification_metrics(y_test, r.predicted, data->num_classes());
    r.val_accuracy = z_val.rows > 0 ? classification_metrics(y_val, fitted.predict(z_val), data->num_classes()).accuracy
                                    : std::numeric_limits<double>::quiet_NaN();
    char line[360];
    std::snprintf(line, sizeof line,
                  "%-10s %-8s seed %d: SVC C=%g gamma=%.3g (%d-fold CV%s accuracy %.1f %%), val accuracy %.1f %%, "
                  "test accuracy %.1f %%, macro F1 %.1f %%  [embed %.1f s, SVC %.1f s]",
                  method.c_str(), masked ? "masked" : "unmasked", static_cast<int>(seed), r.c, r.gamma, fitted.folds,
                  fitted.grouped ? " by recording" : "", 100 * r.cv_accuracy, 100 * r.val_accuracy,
                  100 * r.metrics.accuracy, 100 * r.metrics.f1, embed_s, seconds_since(t1));
    message(line);
    auto& result = result_of(method, masked);
    result.dim = z_train.cols;
    result.seeds.push_back(std::move(r));
  };

  // The classical row: hand-made features of the normalised windows, the same for every masking
  // and seed (only the CV folds would change with the seed): fitted once, with the first seed,
  // and shown in each table. Its SVC is the slowest of the table (its features are the least
  // separable), so once is what a run can afford.
  if (o.features) {
    const auto t0 = std::chrono::steady_clock::now();
    const auto features_of = [&](const std::vector<train::SampleRef>& refs, const char* split) {
      Matrix m{static_cast<int64_t>(refs.size()), 0, {}};
      int64_t done = 0;
      for (const auto& batch : train::in_order_batches(refs, train::kEncodeBatch)) {
        const auto series = data->load(batch, {false, true}).series.contiguous();
        const auto f = window_features(series.data_ptr<float>(), series.size(0), static_cast<int>(series.size(1)),
                                       static_cast<int>(series.size(2)), data->info().sample_rate_hz);
        m.data.insert(m.data.end(), f.begin(), f.end());
        done += static_cast<int64_t>(batch.size());
        if (o.on_progress) o.on_progress({"features", true, 1, split, done, m.rows});
      }
      m.cols = m.rows ? static_cast<int64_t>(m.data.size()) / m.rows : 0;
      return m;
    };
    const Matrix f_train = features_of(train_refs, "train"), f_val = features_of(val_refs, "val"),
                 f_test = features_of(test_refs, "test");
    const double embed_s = seconds_since(t0);
    const bool first_masking = o.masked;
    for (bool masked : {true, false}) {
      if (wanted(masked)) results.push_back({"features", masked, f_train.cols, {}});
    }
    score("features", first_masking, 1, f_train, f_val, f_test, embed_s);
    if (o.masked && unmasked) result_of("features", false).seeds.push_back(result_of("features", true).seeds.back());
  }

  struct Embedded {
    Matrix train, val, test;
  };
  std::vector<Embedded> embedded(variants.size());  // the latest of each variant
  for (bool masked : {true, false}) {
    if (!wanted(masked)) continue;
    for (int s = 1; s <= o.seeds; ++s) {
      const auto seed = static_cast<uint64_t>(s);
      // An encoder's tokens per split, batch by batch, for the variants after the first.
      std::vector<std::map<std::string, std::vector<torch::Tensor>>> tokens(encoders.size());
      for (size_t i = 0; i < variants.size(); ++i) {
        auto& v = variants[i];
        v.bundle.config.vision.mask_at_inference = masked ? "paper" : "none";
        // Without masking (or without images) the embeddings do not depend on the seed.
        const bool seeded = masked && v.images;
        const auto t0 = std::chrono::steady_clock::now();
        if (seeded || s == 1) {
          auto embed = [&](const std::vector<train::SampleRef>& refs, const char* split) {
            train::ImageEncoder encode_images;
            train::CachedTokens cached_tokens;
            if (v.images) {
              auto* shared = &encoders[static_cast<size_t>(v.encoder)];
              // Batches and noise follow from the refs, the seed and the ratio alone.
              const double ratio = masked ? v.bundle.config.vision.mask_ratio : 0.0;
              auto* cached = &tokens[static_cast<size_t>(v.encoder)][std::string(split) + " " + std::to_string(ratio)];
              if (!cached->empty()) {  // another variant's pass: the images are not read again
                cached_tokens = [cached](size_t batch) { return cached->at(batch); };
              } else {
                ++e.image_passes;
                const bool keep = shared->users > 1;
                encode_images = [shared, cached, keep](const torch::Tensor& x, double r, const torch::Tensor& noise) {
                  auto z = shared->prepared ? shared->prepared->encode(x, r, noise)
                                            : shared->vision->encode(x, r, noise).tokens;
                  if (keep) cached->push_back(z);
                  return z;
                };
              }
            }
            return to_matrix(train::fused_embeddings(
                v.bundle, *data, refs, seed,
                [&](int64_t done, int64_t total) {
                  if (o.on_progress) o.on_progress({v.method->key, masked, seed, split, done, total});
                },
                encode_images, cached_tokens));
          };
          embedded[i] = {embed(train_refs, "train"), val_refs.empty() ? Matrix{} : embed(val_refs, "val"),
                         embed(test_refs, "test")};
          if (!o.embeddings_out.empty() && s == 1) {
            const auto file = o.embeddings_out / (v.method->key + (masked ? "_masked" : "_unmasked") + ".csv");
            write_embeddings_csv(file, *data, {{&train_refs, &embedded[i].train, "train"},
                                               {&val_refs, &embedded[i].val, "val"},
                                               {&test_refs, &embedded[i].test, "test"}});
            message("embeddings: " + file.string());
          }
        }
        const double embed_s = seconds_since(t0);
        score(v.method->key, masked, seed, embedded[i].train, embedded[i].val, embedded[i].test, embed_s);
      }
    }
  }
  e.runs = std::move(results);
  message("vision encoder: " + std::to_string(e.image_passes) + " passes over a split's images for " +
          std::to_string(std::count_if(variants.begin(), variants.end(), [](const Variant& v) { return v.images; })) +
          " variants with images (" + std::to_string(encoders.size()) + " distinct encoder" +
          (encoders.size() == 1 ? "" : "s") + ")");
  return e;
}

EmbeddingEvaluation evaluate_embeddings_over_trainings(const EmbeddingEvalOptions& options,
                                                       const std::vector<fs::path>& models) {
  if (models.empty()) throw EvalError("--model: give at least one model");
  std::vector<EmbeddingEvaluation> each;
  for (size_t k = 0; k < models.size(); ++k) {
    EmbeddingEvalOptions o = options;
    o.model = models[k];
    o.features = options.features && k == 0;  // no training: the same for every model
    if (!options.embeddings_out.empty() && models.size() > 1) {
      o.embeddings_out = options.embeddings_out / ("training_" + std::to_string(k + 1));
    }
    if (o.on_message && models.size() > 1) {
      o.on_message("training " + std::to_string(k + 1) + " of " + std::to_string(models.size()) + ": " + models[k].string());
    }
    each.push_back(evaluate_embeddings(o));
  }
  if (each.size() > 1) {
    std::set<int> seeds(each.front().training_seeds.begin(), each.front().training_seeds.end());
    for (size_t k = 1; k < each.size(); ++k) {
      for (int t : each[k].training_seeds) {
        if (!seeds.insert(t).second && options.on_message) {
          options.on_message("warning: " + models[k].string() + " was trained with train.seed " + std::to_string(t) +
                             " as an earlier model was: the spread over trainings needs different seeds");
        }
      }
    }
  }
  return merge_trainings(std::move(each));
}

}  // namespace crossgait::eval
