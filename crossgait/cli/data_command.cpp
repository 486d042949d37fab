// Data subcommands: import (manifest -> dataset), dataset info, label (gait-cost table + plots).
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iomanip>
#include <iostream>
#include <map>
#include <regex>
#include <set>
#include <string>
#include <vector>

#include "crossgait/cli/common.h"
#include "crossgait/data/dataset.h"
#include "crossgait/data/importer.h"
#include "crossgait/gait/gait_cost.h"
#include "crossgait/util/atomic_file.h"

namespace crossgait::cli {

namespace {

// One status line on a terminal (rewritten in place), a line per recording otherwise.
class ImportProgressBar {
 public:
  ImportProgressBar() : tty_(::isatty(STDERR_FILENO) != 0), start_(std::chrono::steady_clock::now()) {}

  // The file with its folder (terrain folders often hold files of the same names).
  static std::string shown_name(const std::string& file) {
    const std::filesystem::path f(file);
    const auto folder = f.parent_path().filename();
    return folder.empty() ? f.filename().string() : (folder / f.filename()).string();
  }

  void operator()(const data::ImportProgress& p) {
    const double seconds =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
    const double rate = seconds > 0 ? p.total_windows / seconds : 0;
    const bool recording_done = p.recording > last_recording_;
    if (!tty_ && !recording_done) return;
    const size_t shown = std::min(p.recording + (recording_done ? 0 : 1), p.recordings);
    const int width = 24;
    const int filled = static_cast<int>(width * static_cast<double>(p.recording) / p.recordings);
    std::fprintf(stderr, "%s[%s%s] recording %zu/%zu  %s  windows %llu  total %llu  %.0f windows/s%s",
                 tty_ ? "\r\033[K" : "", std::string(static_cast<size_t>(filled), '#').c_str(),
                 std::string(static_cast<size_t>(width - filled), '.').c_str(), shown, p.recordings,
                 shown_name(p.file).c_str(),
                 static_cast<unsigned long long>(p.windows),
                 static_cast<unsigned long long>(p.total_windows), rate, tty_ ? "" : "\n");
    if (recording_done && p.recording == p.recordings && tty_) std::fprintf(stderr, "\n");
    last_recording_ = p.recording;
  }

 private:
  bool tty_;
  std::chrono::steady_clock::time_point start_;
  size_t last_recording_ = 0;
};

void print_labels(const gait::LabelTable& table) {
  std::cout << "gait labels (lowest cost of eq. 6, alpha " << table.weights.alpha << ", beta "
            << table.weights.beta << ", gamma " << table.weights.gamma << "):\n";
  for (const auto& terrain : table.terrains) {
    const auto& g = table.best.at(terrain);
    std::cout << "  " << std::left << std::setw(20) << terrain << " step height " << g.step_height
              << " m, hip splay " << g.hip_splay << " m\n";
  }
}

void write_text(const std::filesystem::path& file, const std::string& text) {
  util::write_file_atomically(file, text);
}

void run_dataset_info(const std::string& file) {
  data::DatasetReader reader(file);
  const auto& info = reader.info();
  std::cout << file << ": "
            << (info.format_version ? "crossgait dataset format " + std::to_string(info.format_version)
                                    : std::string("authors' layout (no metadata)"))
            << "\n  windows: " << info.channels << " channels x " << info.window << " samples at "
            << info.sample_rate_hz << " Hz; "
            << (info.images ? "images " + std::to_string(data::kDatasetImageSize) + "x" +
                                  std::to_string(data::kDatasetImageSize) + " RGB"
                            : std::string("no images (no recording had a camera)"))
            << "\n";
  std::map<std::string, std::array<int64_t, 3>> per_split;
  std::map<std::string, std::pair<double, double>> stamps;
  for (const auto& r : info.recordings) per_split[r.terrain][static_cast<int>(r.split)] += r.windows;
  std::cout << "  " << std::left << std::setw(20) << "class" << std::right << std::setw(9) << "windows"
            << std::setw(8) << "train" << std::setw(8) << "val" << std::setw(8) << "test" << "\n";
  for (size_t c = 0; c < info.classes.size(); ++c) {
    const auto& s = per_split[info.classes[c]];
    std::cout << "  " << std::left << std::setw(20) << info.classes[c] << std::right << std::setw(9)
              << info.counts[c];
    if (info.recordings.empty()) {
      std::cout << "  (no split: the authors' layout has no recordings)\n";
    } else {
      std::cout << std::setw(8) << s[0] << std::setw(8) << s[1] << std::setw(8) << s[2] << "\n";
    }
  }
  if (!info.recordings.empty()) {
    std::cout << "  recordings:\n";
    for (const auto& r : info.recordings) {
      std::cout << "    " << std::left << std::setw(6) << data::split_name(r.split) << std::setw(14) << r.terrain;
      if (std::isfinite(r.gait.step_height)) {
        std::cout << " gait (" << r.gait.step_height << ", " << r.gait.hip_splay << ") m  ";
      } else {
        std::cout << " gait none  ";
      }
      std::cout << std::right << std::setw(6) << r.windows << " windows  " << (r.images ? "" : "(no camera)  ")
                << r.file << "\n";
    }
  }
  if (!info.mean.empty()) {
    std::cout << "  normalisation (training split), mean / std per channel:\n";
    for (size_t ch = 0; ch < info.mean.size(); ++ch) {
      std::cout << "    " << std::left << std::setw(24)
                << (ch < info.channel_names.size() ? info.channel_names[ch] : std::to_string(ch))
                << std::right << std::setw(12) << info.mean[ch] << std::setw(12) << info.std[ch] << "\n";
    }
  }
  if (info.labels) print_labels(*info.labels);
}

struct LabelOptions {
  ConfigChoice config;
  std::string dataset, out_dir;
  double alpha = -1, beta = -1, gamma = -1;  // < 0: the config's cost weights
};

void run_label(const LabelOptions& o) {
  auto config = resolve_config(o.config);
  if (o.alpha >= 0) config.cost.alpha = o.alpha;
  if (o.beta >= 0) config.cost.beta = o.beta;
  if (o.gamma >= 0) config.cost.gamma = o.gamma;
  const auto info = data::DatasetReader(o.dataset).info();  // closed again before writing
  if (info.recordings.empty()) {
    throw data::DatasetError(o.dataset + ": no recordings table (the authors' layout carries no "
                             "gait-cost terms): import the recordings with `crossgait import`");
  }
  std::vector<gait::TrialTerms> trials;
  for (const auto& r : info.recordings) trials.push_back(r.terms);
  if (std::none_of(trials.begin(), trials.end(), [](const gait::TrialTerms& t) { return t.samples > 0; })) {
    throw data::DatasetError(o.dataset + ": no recording is a gait trial (all 'gait: none' or gait_cost: false): "
                             "there is no gait to label; the encoders and Table I train without labels");
  }
  auto table = gait::compute_labels(trials, config.cost);
  data::write_labels(o.dataset, table);
  const std::filesystem::path dir = o.out_dir.empty() ? o.dataset + ".labels" : o.out_dir;
  std::filesystem::create_directories(dir);
  write_text(dir / "labels.csv", gait::label_table_csv(table));
  write_text(dir / "labels.yaml", gait::label_table_yaml(table));
  auto plots = gait::draw_cost_heatmaps(table, dir);
  print_labels(table);
  std::cout << "wrote the table into " << o.dataset << " and " << (dir / "labels.csv").string()
            << ", " << (dir / "labels.yaml").string() << ", " << plots.size() << " heat maps ("
            << plots.back().string() << ")\n";
}

// Shard manifests of sim collect (manifest.shard<K>of<N>.yaml) name how many there are: say
// which of a folder's are not given, as a dataset without them lacks their walks.
void warn_about_missing_shards(const std::vector<std::string>& files) {
  static const std::regex shard_name(R"(manifest\.shard(\d+)of(\d+)\.yaml)");
  std::map<std::pair<std::string, int>, std::set<int>> given;  // (folder, N) -> the K given
  for (const auto& f : files) {
    const std::filesystem::path p(f);
    std::smatch m;
    const std::string name = p.filename().string();
    if (!std::regex_match(name, m, shard_name)) continue;
    given[{std::filesystem::absolute(p).parent_path().string(), std::stoi(m[2])}].insert(std::stoi(m[1]));
  }
  for (const auto& [where, ks] : given) {
    for (int k = 0; k < where.second; ++k) {
      if (!ks.count(k)) {
        std::cerr << "warning: " << (std::filesystem::path(where.first) / ("manifest.shard" + std::to_string(k) + "of" +
                                                                            std::to_string(where.second) + ".yaml")).string()
                  << " is not given: the dataset lacks that shard's walks (add --manifest for it)\n";
      }
    }
  }
}

}  // namespace

void add_data_commands(CLI::App& app) {
  // import
  auto* import = app.add_subcommand("import", "Robot recordings (manifest) -> training dataset (HDF5)");
  auto import_config = std::make_shared<ConfigChoice>();
  auto manifests = std::make_shared<std::vector<std::string>>();
  auto out = std::make_shared<std::string>();
  add_config_options(*import, *import_config);
  import->add_option("--manifest", *manifests,
                     "Recording manifest (YAML); repeat it to import several as one (e.g. the shards of sim collect)")
      ->required()
      ->check(CLI::ExistingFile);
  import->add_option("--out", *out, "Dataset to write (.h5)")->required();
  import->callback([=] {
    auto config = resolve_config(*import_config);
    std::vector<data::Manifest> loaded;
    for (const auto& file : *manifests) loaded.push_back(data::load_manifest(file));
    warn_about_missing_shards(*manifests);
    auto m = data::merge_manifests(loaded);
    ImportProgressBar bar;
    auto report = data::import_dataset(m, *out, {config, std::ref(bar)});
    for (const auto& r : report.recordings) {
      std::cout << r.summary() << "\n";
      for (const auto& w : r.warnings) std::cerr << "warning: " << w << "\n";
    }
    for (const auto& w : report.warnings) std::cerr << "warning: " << w << "\n";
    std::cout << "wrote " << *out << ": " << report.windows << " windows from "
              << report.recordings.size() << " recordings in " << std::fixed << std::setprecision(1)
              << report.seconds << " s (" << report.windows / std::max(report.seconds, 1e-9)
              << " windows/s, " << report.bytes_read / 1e6 / std::max(report.seconds, 1e-9)
              << " MB/s)\n"
              << std::defaultfloat << std::setprecision(6);  // back to the stream defaults
    if (!report.labels.rows.empty()) print_labels(report.labels);
  });

  // dataset info
  auto* dataset = app.add_subcommand("dataset", "Inspect datasets");
  dataset->require_subcommand(1);
  auto* info = dataset->add_subcommand("info", "Classes, counts per split, recordings, label table");
  auto info_file = std::make_shared<std::string>();
  info->add_option("dataset", *info_file, "Dataset (.h5)")->required()->check(CLI::ExistingFile);
  info->callback([info_file] { run_dataset_info(*info_file); });

  // label
  auto* label = app.add_subcommand("label", "Gait-cost table (eq. 6), each terrain's best gait, heat maps");
  auto o = std::make_shared<LabelOptions>();
  add_config_options(*label, o->config);
  label->add_option("dataset", o->dataset, "Dataset (.h5) from crossgait import")->required()->check(CLI::ExistingFile);
  label->add_option("--alpha", o->alpha, "Angular-velocity weight (default: config cost.alpha)");
  label->add_option("--beta", o->beta, "Vertical-acceleration weight (default: cost.beta)");
  label->add_option("--gamma", o->gamma, "Joint-effort weight (default: cost.gamma)");
  label->add_option("--out-dir", o->out_dir, "Folder for labels.csv/.yaml and the heat maps (default: DATASET.labels/)");
  label->callback([o] { run_label(*o); });
}

}  // namespace crossgait::cli
