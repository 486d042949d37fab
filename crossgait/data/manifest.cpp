#include "crossgait/data/manifest.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <random>
#include <set>
#include <sstream>

namespace crossgait::data {

const char* split_name(Split split) {
  switch (split) {
    case Split::kTrain: return "train";
    case Split::kVal: return "val";
    case Split::kTest: return "test";
  }
  return "?";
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
    if (node["camera"]) base.camera = node["camera"].as<std::string>();
    if (node["imu"]) base.imu = node["imu"].as<std::string>();
    if (node["joints"]) base.joints = node["joints"].as<std::string>();
    if (node["gait"]) base.gait = node["gait"].as<std::string>();
    return base;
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
    if (root["defaults"]) {
      only_keys(root["defaults"], {"topics"});
      default_topics = topics(root["defaults"]["topics"], default_topics);
    }
    const auto list = root["recordings"];
    if (!list || !list.IsSequence() || list.size() == 0) {
      throw RecordingError(file_.string() + ": 'recordings' must be a non-empty list");
    }
    const auto folder = std::filesystem::absolute(file_).parent_path();
    for (size_t i = 0; i < list.size(); ++i) {
      const auto& node = list[i];
      context_ = "recording " + std::to_string(i) + ": ";
      only_keys(node, {"file", "terrain", "gait", "time_range", "split", "gait_cost", "topics"});
      RecordingEntry r;
      if (!node["file"]) fail(node, "missing 'file'");
      r.file = node["file"].as<std::string>();
      context_ = "recording " + std::to_string(i) + " (" + r.file.string() + "): ";
      if (r.file.is_relative()) r.file = folder / r.file;
      std::error_code ec;  // a name too long or unreadable is "not there" too, not an exception
      if (!std::filesystem::exists(r.file, ec)) {
        fail(node["file"], "file does not exist: " + r.file.string() + (ec ? " (" + ec.message() + ")" : ""));
      }
      if (!node["terrain"]) fail(node, "missing 'terrain'");
      r.terrain = node["terrain"].as<std::string>();
      if (r.terrain.empty()) fail(node["terrain"], "'terrain' is empty");
      r.topics = topics(node["topics"], default_topics);
      if (const auto g = node["gait"]) {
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
             "missing 'gait' ({step_height, hip_splay} in metres), and no gait topic "
             "(topics: {gait: /topic}, geometry_msgs/Vector3Stamped) to read it from");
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
