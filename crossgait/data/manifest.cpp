#include "crossgait/data/manifest.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <random>
#include <set>
#include <sstream>

#include "crossgait/util/check.h"

namespace crossgait::data {

const char* split_name(Split split) {
  switch (split) {
    case Split::kTrain: return "train";
    case Split::kVal: return "val";
    case Split::kTest: return "test";
  }
  return "?";
}

std::string RecordingEntry::name() const {
  if (!csv) return file.string();
  return csv->imu.file.string() + " + " + csv->proprio.file.string();
}

std::string RecordingEntry::where() const {
  return listed_in.string() + ": recording " + std::to_string(listed_at) + " (" + name() + ")";
}

std::vector<std::string> Manifest::terrains() const {
  std::vector<std::string> names;
  for (const auto& r : recordings) {
    if (std::find(names.begin(), names.end(), r.terrain) == names.end()) names.push_back(r.terrain);
  }
  return names;
}

namespace {

class ManifestParser {
 public:
  explicit ManifestParser(std::filesystem::path file) : file_(std::move(file)) {}

  [[noreturn]] void fail(const YAML::Node& node, const std::string& what) const {
    std::string where = file_.string();
    if (node.Mark().line >= 0) where += ":" + std::to_string(node.Mark().line + 1);
    throw RecordingError(where + ": " + context_ + what);
  }

  void only_keys(const YAML::Node& map, const std::set<std::string>& allowed) const {
    if (!map.IsMap()) fail(map, "expected a map");
    for (const auto& item : map) {
      auto key = item.first.as<std::string>();
      if (!allowed.count(key)) {
        std::string list;
        for (const auto& k : allowed) list += (list.empty() ? "" : ", ") + k;
        fail(item.first, "unknown key '" + key + "' (known: " + list + ")");
      }
    }
  }

  double number(const YAML::Node& node, const std::string& field) const {
    try {
      double x = node.as<double>();
      if (!std::isfinite(x)) fail(node, "'" + field + "' must be finite");
      return x;
    } catch (const YAML::Exception&) {
      fail(node, "'" + field + "' must be a number");
    }
  }

  TopicNames topics(const YAML::Node& node, TopicNames base) const {
    if (!node) return base;
    only_keys(node, {"camera", "imu", "joints", "gait"});
    if (node["camera"]) {
      base.camera = node["camera"].as<std::string>();
      if (base.camera == "none") base.camera.clear();  // a recording without a camera
    }
    if (node["imu"]) base.imu = node["imu"].as<std::string>();
    if (node["joints"]) base.joints = node["joints"].as<std::string>();
    if (node["gait"]) base.gait = node["gait"].as<std::string>();
    return base;
  }

  std::vector<std::string> names(const YAML::Node& node, const std::string& field) const {
    if (!node.IsSequence() || node.size() == 0) fail(node, "'" + field + "' must be a non-empty list of column names");
    std::vector<std::string> out;
    for (const auto& n : node) {
      if (!n.IsScalar() || n.as<std::string>().empty()) fail(n, "'" + field + "' holds column names");
      out.push_back(n.as<std::string>());
    }
    return out;
  }

  // A CSV stream's keys, the recording's over the defaults' (which hold no file).
  CsvStream csv_stream(const YAML::Node& node, const YAML::Node& defaults, bool imu,
                       const std::filesystem::path& folder) const {
    const std::string kind = imu ? "imu" : "proprio";
    const std::set<std::string> keys =
        imu ? std::set<std::string>{"file", "time", "acc", "gyro", "delimiter"}
            : std::set<std::string>{"file", "time", "channels", "delimiter"};
    const bool has_defaults = defaults && !defaults.IsNull();  // no defaults: a null node
    if (has_defaults) {
      only_keys(defaults, keys);
      if (defaults["file"]) fail(defaults["file"], "defaults." + kind + " holds the column mapping; each recording names its own 'file'");
    }
    only_keys(node, keys);
    // The recording's value, else the defaults'; nothing when neither gives the key.
    const auto get = [&](const std::string& key) -> std::optional<YAML::Node> {
      if (node[key]) return node[key];
      if (has_defaults && defaults[key]) return defaults[key];
      return std::nullopt;
    };
    CsvStream s;
    if (!node["file"]) fail(node, "'" + kind + "' needs 'file' (a CSV file, relative to the manifest)");
    s.file = node["file"].as<std::string>();
    if (s.file.is_relative()) s.file = (folder / s.file).lexically_normal();
    std::error_code ec;
    if (!std::filesystem::exists(s.file, ec)) fail(node["file"], "file does not exist: " + s.file.string());
    if (const auto t = get("time")) s.time = t->as<std::string>();
    if (const auto d = get("delimiter")) {
      const auto text = d->as<std::string>();
      // "\t" in double quotes is a tab; unquoted \t is the two characters
      if (text != "," && text != ";" && text != "\t" && text != "\\t" && text != " ") {
        fail(*d, "'delimiter' must be \",\", \";\", \"\\t\" or \" \"");
      }
      s.delimiter = text == "\\t" ? '\t' : text[0];
    }
    if (imu) {
      const auto acc = get("acc"), gyro = get("gyro");
      if (!acc || !gyro) fail(node, "'imu' needs 'acc' and 'gyro': three column names each (m/s^2, rad/s)");
      s.columns = names(*acc, "imu.acc");
      const auto g = names(*gyro, "imu.gyro");
      if (s.columns.size() != 3 || g.size() != 3) fail(node, "'imu.acc' and 'imu.gyro' name three columns each (x, y, z)");
      s.columns.insert(s.columns.end(), g.begin(), g.end());
    } else {
      const auto channels = get("channels");
      if (!channels) fail(node, "'proprio' needs 'channels': the column names of its channels");
      s.columns = names(*channels, "proprio.channels");
      std::set<std::string> unique(s.columns.begin(), s.columns.end());
      if (unique.size() != s.columns.size()) fail(*channels, "'proprio.channels' names a column twice");
    }
    return s;
  }

  double window_every(const YAML::Node& node, double fallback) const {
    if (!node) return fallback;
    const double x = number(node, "window_every");
    if (!(x > 0) || x > 60) fail(node, "'window_every' is seconds between windows, in (0, 60]");
    return x;
  }

  Manifest parse() {
    Manifest m;
    m.source = file_;
    std::ifstream in(file_);
    if (!in) throw RecordingError(file_.string() + ": cannot open manifest");
    std::stringstream text;
    text << in.rdbuf();
    m.text = text.str();
    YAML::Node root;
    try {
      root = YAML::Load(m.text);
    } catch (const YAML::Exception& e) {
      throw RecordingError(file_.string() + ":" + std::to_string(e.mark.line + 1) +
                           ": invalid YAML: " + e.msg);
    }
    if (!root.IsMap()) throw RecordingError(file_.string() + ": expected a map with 'recordings'");
    only_keys(root, {"defaults", "recordings"});
    TopicNames default_topics;
    YAML::Node default_imu, default_proprio;
    double default_window_every = kDefaultWindowEvery;
    if (root["defaults"]) {
      only_keys(root["defaults"], {"topics", "imu", "proprio", "window_every"});
      default_topics = topics(root["defaults"]["topics"], default_topics);
      default_imu = root["defaults"]["imu"];
      default_proprio = root["defaults"]["proprio"];
      default_window_every = window_every(root["defaults"]["window_every"], default_window_every);
    }
    const auto list = root["recordings"];
    if (!list || !list.IsSequence() || list.size() == 0) {
      throw RecordingError(file_.string() + ": 'recordings' must be a non-empty list");
    }
    const auto folder = std::filesystem::absolute(file_).parent_path();
    for (size_t i = 0; i < list.size(); ++i) {
      const auto& node = list[i];
      context_ = "recording " + std::to_string(i) + ": ";
      only_keys(node, {"file", "imu", "proprio", "terrain", "gait", "time_range", "split", "gait_cost", "topics",
                       "window_every"});
      RecordingEntry r;
      r.listed_in = file_;
      r.listed_at = i;
      if (node["imu"] || node["proprio"]) {  // a CSV recording
        if (node["file"]) fail(node, "give either 'file' (a bag) or 'imu' and 'proprio' (CSV files), not both");
        if (!node["imu"] || !node["proprio"]) fail(node, "a CSV recording needs both 'imu' and 'proprio'");
        if (node["topics"]) fail(node["topics"], "'topics' are for bags; a CSV recording names columns");
        CsvRecording csv;
        csv.imu = csv_stream(node["imu"], default_imu, true, folder);
        csv.proprio = csv_stream(node["proprio"], default_proprio, false, folder);
        r.file = csv.imu.file;
        r.csv = std::move(csv);
        context_ = "recording " + std::to_string(i) + " (" + r.name() + "): ";
      } else {
        if (!node["file"]) fail(node, "missing 'file' (a bag), or 'imu' and 'proprio' (CSV files)");
        r.file = node["file"].as<std::string>();
        context_ = "recording " + std::to_string(i) + " (" + r.file.string() + "): ";
        if (r.file.is_relative()) r.file = (folder / r.file).lexically_normal();
        std::error_code ec;  // a name too long or unreadable is "not there" too, not an exception
        if (!std::filesystem::exists(r.file, ec)) {
          fail(node["file"], "file does not exist: " + r.file.string() + (ec ? " (" + ec.message() + ")" : ""));
        }
      }
      r.window_every = window_every(node["window_every"], default_window_every);
      if (!node["terrain"]) fail(node, "missing 'terrain'");
      r.terrain = node["terrain"].as<std::string>();
      if (r.terrain.empty()) fail(node["terrain"], "'terrain' is empty");
      r.topics = topics(node["topics"], default_topics);
      if (r.csv) r.topics.gait.clear();  // CSV recordings have no gait topic
      if (const auto g = node["gait"]; g && g.IsScalar() && g.as<std::string>() == "none") {
        r.has_gait = false;
        r.gait_cost = false;
        r.gait = {std::nan(""), std::nan("")};
        r.topics.gait.clear();
      } else if (g) {
        only_keys(g, {"step_height", "hip_splay"});
        if (!g["step_height"] || !g["hip_splay"]) fail(g, "'gait' needs step_height and hip_splay");
        r.gait = {number(g["step_height"], "gait.step_height"), number(g["hip_splay"], "gait.hip_splay")};
        if (r.gait.step_height < 0 || r.gait.step_height > 1 || r.gait.hip_splay < 0 ||
            r.gait.hip_splay > 1) {
          fail(g, "gait values are metres in [0, 1]");
        }
        r.topics.gait.clear();  // fixed values win over a gait topic from the defaults
      } else if (r.topics.gait.empty()) {
        fail(node,
             "missing 'gait' ({step_height, hip_splay} in metres, or 'none' for a recording without gait "
             "parameters), and no gait topic (topics: {gait: /topic}, geometry_msgs/Vector3Stamped) to read it from");
      }
      if (const auto t = node["time_range"]) {
        if (!t.IsSequence() || t.size() != 2) fail(t, "'time_range' must be [start, end] in s");
        r.time_range = {number(t[0], "time_range[0]"), number(t[1], "time_range[1]")};
        if (r.time_range->second <= r.time_range->first) fail(t, "'time_range' end must be after start");
      }
      if (const auto s = node["split"]) {
        auto name = s.as<std::string>();
        if (name == "train") r.split = Split::kTrain;
        else if (name == "val") r.split = Split::kVal;
        else if (name == "test") r.split = Split::kTest;
        else fail(s, "'split' must be train, val or test");
      }
      if (const auto g = node["gait_cost"]) {
        bool value = true;
        if (!YAML::convert<bool>::decode(g, value)) fail(g, "'gait_cost' must be true or false");
        if (value && !r.has_gait) fail(g, "'gait_cost: true' needs a gait, and this recording has 'gait: none'");
        r.gait_cost = value;
      }
      m.recordings.push_back(std::move(r));
    }
    return m;
  }

 private:
  std::filesystem::path file_;
  std::string context_;
};

}  // namespace

Manifest load_manifest(const std::filesystem::path& file) {
  try {
    return ManifestParser(file).parse();
  } catch (const YAML::Exception& e) {
    // A node of another kind than the field needs (a list or map where a name belongs, a
    // complex key): yaml-cpp's conversions throw; the checks above name the usual mistakes.
    throw RecordingError(file.string() + ":" + std::to_string(e.mark.line + 1) +
                         ": unexpected YAML here (" + e.msg + "); see docs/data.md for the manifest's layout");
  }
}

Manifest merge_manifests(const std::vector<Manifest>& manifests) {
  CROSSGAIT_DEMAND(!manifests.empty(), "merge_manifests needs at least one manifest");
  if (manifests.size() == 1) return manifests.front();
  Manifest merged;
  std::string sources;
  // (file, time range) -> the manifest that listed it first
  std::map<std::pair<std::string, std::pair<double, double>>, std::filesystem::path> seen;
  for (const auto& m : manifests) {
    sources += (sources.empty() ? "" : " + ") + m.source.string();
    merged.text += "# --- " + m.source.string() + " ---\n" + m.text + (m.text.empty() || m.text.back() == '\n' ? "" : "\n");
    for (const auto& r : m.recordings) {
      const auto range = r.time_range.value_or(std::pair<double, double>{-1, -1});
      std::error_code ec;  // one file by two spellings (../one/a.bag) is one recording
      const auto canonical = std::filesystem::weakly_canonical(r.file, ec);
      const std::string key = r.csv || ec ? r.name() : canonical.string();
      const auto [it, fresh] = seen.emplace(std::make_pair(key, range), m.source);
      if (!fresh) {
        throw RecordingError(r.where() + ": also listed in " + it->second.string() +
                             ": give each manifest once (a recording must not be imported twice)");
      }
      merged.recordings.push_back(r);
    }
  }
  merged.source = sources;
  return merged;
}

std::vector<Split> assign_splits(const Manifest& manifest, unsigned seed) {
  std::vector<Split> splits(manifest.recordings.size(), Split::kTrain);
  std::map<std::string, std::vector<size_t>> unassigned;
  for (size_t i = 0; i < manifest.recordings.size(); ++i) {
    const auto& r = manifest.recordings[i];
    if (r.split) {
      splits[i] = *r.split;
    } else {
      unassigned[r.terrain].push_back(i);
    }
  }
  std::mt19937 rng(seed);
  for (auto& [terrain, indices] : unassigned) {
    std::shuffle(indices.begin(), indices.end(), rng);
    const size_t n = indices.size();
    size_t n_val = n >= 3 ? std::max<size_t>(1, static_cast<size_t>(std::lround(0.15 * n))) : 0;
    size_t n_test = n >= 3 ? std::max<size_t>(1, static_cast<size_t>(std::lround(0.15 * n))) : 0;
    for (size_t k = 0; k < n; ++k) {
      splits[indices[k]] = k < n_val ? Split::kVal : k < n_val + n_test ? Split::kTest : Split::kTrain;
    }
  }
  return splits;
}

}  // namespace crossgait::data
