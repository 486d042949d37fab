#include "crossgait/config/config.h"
#include "crossgait/util/atomic_file.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <map>
#include <optional>
#include <set>
#include <sstream>

namespace crossgait {
namespace detail {
const std::map<std::string, std::string>& embedded_presets();
}

namespace {

size_t edit_distance(const std::string& a, const std::string& b) {
  std::vector<size_t> row(b.size() + 1);
  for (size_t j = 0; j <= b.size(); ++j) row[j] = j;
  for (size_t i = 1; i <= a.size(); ++i) {
    size_t diagonal = row[0];
    row[0] = i;
    for (size_t j = 1; j <= b.size(); ++j) {
      size_t up = row[j];
      row[j] = std::min({row[j] + 1, row[j - 1] + 1, diagonal + (a[i - 1] != b[j - 1] ? 1 : 0)});
      diagonal = up;
    }
  }
  return row[b.size()];
}

std::string where(const std::string& source, const YAML::Node& node) {
  auto mark = node.Mark();
  if (mark.line < 0) return source;
  return source + ":" + std::to_string(mark.line + 1);
}

std::string format_number(double x) {
  std::ostringstream out;
  out << x;
  return out.str();
}

// Reads the fields a struct visits from a YAML map; reports every unknown key.
class YamlReader {
 public:
  YamlReader(const YAML::Node& node, std::string source, std::string path)
      : node_(node), source_(std::move(source)), path_(std::move(path)) {
    if (node_ && !node_.IsNull() && !node_.IsMap()) {
      throw ConfigError(where(source_, node_) + ": '" + display(path_) +
                        "' must be a map of keys to values");
    }
  }

  template <class T>
  void operator()(const char* key, T& value, const char* what, Range range) {
    auto found = find(key);
    if (!found) return;
    const YAML::Node child = *found;
    T parsed{};
    try {
      parsed = child.template as<T>();
    } catch (const YAML::Exception&) {
      throw ConfigError(where(source_, child) + ": '" + full(key) + "' (" + what +
                        ") must be a number");
    }
    if (!std::isfinite(static_cast<double>(parsed)) || parsed < range.min || parsed > range.max) {
      throw ConfigError(where(source_, child) + ": '" + full(key) + "' = " +
                        child.template as<std::string>() + " is out of range [" +
                        format_number(range.min) + ", " + format_number(range.max) + "] (" + what +
                        ")");
    }
    value = parsed;
  }

  void operator()(const char* key, std::vector<int>& value, const char* what, Range range) {
    auto found = find(key);
    if (!found) return;
    const YAML::Node child = *found;
    if (!child.IsSequence()) {
      throw ConfigError(where(source_, child) + ": '" + full(key) + "' (" + what +
                        ") must be a list of integers");
    }
    std::vector<int> parsed;
    for (const auto& item : child) {
      int x = 0;
      try {
        x = item.as<int>();
      } catch (const YAML::Exception&) {
        throw ConfigError(where(source_, item) + ": '" + full(key) + "' must hold integers");
      }
      if (x < range.min || x > range.max) {
        throw ConfigError(where(source_, item) + ": '" + full(key) + "' entry " +
                          std::to_string(x) + " is out of range [" + format_number(range.min) +
                          ", " + format_number(range.max) + "]");
      }
      parsed.push_back(x);
    }
    value = parsed;
  }

  void operator()(const char* key, bool& value, const char* what) {
    auto found = find(key);
    if (!found) return;
    const YAML::Node child = *found;
    try {
      value = child.as<bool>();
    } catch (const YAML::Exception&) {
      throw ConfigError(where(source_, child) + ": '" + full(key) + "' (" + what +
                        ") must be true or false");
    }
  }

  void operator()(const char* key, std::string& value, const char* what,
                  const std::vector<std::string>& choices) {
    auto found = find(key);
    if (!found) return;
    const YAML::Node child = *found;
    auto text = child.IsScalar() ? child.as<std::string>() : std::string("<not a string>");
    if (std::find(choices.begin(), choices.end(), text) == choices.end()) {
      std::string list;
      for (const auto& c : choices) list += (list.empty() ? "" : ", ") + c;
      throw ConfigError(where(source_, child) + ": '" + full(key) + "' = '" + text +
                        "' is not one of: " + list + " (" + what + ")");
    }
    value = text;
  }

  // A free-form string (a path).
  void operator()(const char* key, std::string& value, const char* what) {
    auto found = find(key);
    if (!found) return;
    const YAML::Node child = *found;
    if (!child.IsScalar()) {
      throw ConfigError(where(source_, child) + ": '" + full(key) + "' (" + what + ") must be a string");
    }
    value = child.as<std::string>();
  }

  template <class Struct>
  void operator()(const char* key, Struct& value) {
    auto found = find(key);
    if (!found) return;
    const YAML::Node child = *found;
    YamlReader nested(child, source_, full(key));
    value.visit(nested);
    nested.reject_unknown();
  }

  // Every key in the map that no field claimed is an error, with the nearest known key.
  void reject_unknown() const {
    if (!node_ || !node_.IsMap()) return;
    for (const auto& item : node_) {
      auto key = item.first.as<std::string>();
      if (known_.count(key)) continue;
      std::string best;
      size_t best_distance = 4;
      for (const auto& k : known_) {
        auto d = edit_distance(key, k);
        if (d < best_distance) {
          best_distance = d;
          best = k;
        }
      }
      std::string message = where(source_, item.first) + ": unknown key '" + full(key.c_str()) + "'";
      if (!best.empty()) message += " (did you mean '" + full(best.c_str()) + "'?)";
      throw ConfigError(message);
    }
  }

 private:
  // The value under `key`, or nothing when the key is absent or null (keep the default).
  std::optional<YAML::Node> find(const char* key) {
    known_.insert(key);
    if (!node_ || !node_.IsMap()) return std::nullopt;
    const YAML::Node& map = node_;  // const: operator[] on a mutable node inserts the key
    auto child = map[key];
    if (!child || child.IsNull()) return std::nullopt;
    return child;
  }
  std::string full(const char* key) const { return path_.empty() ? key : path_ + "." + key; }
  static std::string display(const std::string& path) { return path.empty() ? "<top level>" : path; }

  YAML::Node node_;
  std::string source_;
  std::string path_;
  std::set<std::string> known_;
};

// Writes the fields a struct visits into a YAML emitter, with descriptions as comments.
class YamlWriter {
 public:
  explicit YamlWriter(YAML::Emitter& out) : out_(out) {}

  template <class T>
  void operator()(const char* key, const T& value, const char* what, Range) {
    out_ << YAML::Key << key << YAML::Value << value << YAML::Comment(what);
  }
  void operator()(const char* key, const std::vector<int>& value, const char* what, Range) {
    out_ << YAML::Key << key << YAML::Value << YAML::Flow << value << YAML::Comment(what);
  }
  void operator()(const char* key, const bool& value, const char* what) {
    out_ << YAML::Key << key << YAML::Value << value << YAML::Comment(what);
  }
  void operator()(const char* key, const std::string& value, const char* what,
                  const std::vector<std::string>&) {
    out_ << YAML::Key << key << YAML::Value << value << YAML::Comment(what);
  }
  void operator()(const char* key, const std::string& value, const char* what) {
    out_ << YAML::Key << key << YAML::Value << YAML::DoubleQuoted << value << YAML::Comment(what);
  }
  template <class Struct>
  void operator()(const char* key, Struct& value) {
    out_ << YAML::Key << key << YAML::Value << YAML::BeginMap;
    value.visit(*this);
    out_ << YAML::EndMap;
  }

 private:
  YAML::Emitter& out_;
};

void require(bool ok, const std::string& source, const std::string& message) {
  if (!ok) throw ConfigError(source + ": " + message);
}

}  // namespace

std::vector<std::string> preset_names() {
  std::vector<std::string> names;
  for (const auto& [name, text] : detail::embedded_presets()) names.push_back(name);
  return names;
}

const std::string& preset_yaml(const std::string& name) {
  const auto& presets = detail::embedded_presets();
  auto it = presets.find(name);
  if (it == presets.end()) {
    std::string list;
    for (const auto& n : preset_names()) list += (list.empty() ? "" : ", ") + n;
    throw ConfigError("unknown preset '" + name + "' (available: " + list + ")");
  }
  return it->second;
}

Config parse_config(const std::string& yaml_text, const std::string& source) {
  YAML::Node root;
  try {
    root = YAML::Load(yaml_text);
  } catch (const YAML::Exception& e) {
    throw ConfigError(source + ":" + std::to_string(e.mark.line + 1) + ": invalid YAML: " + e.msg);
  }
  Config config;
  try {
    YamlReader reader(root, source, "");
    config.visit(reader);
    reader.reject_unknown();
  } catch (const YAML::Exception& e) {
    // A node of another kind than a key needs (a complex key, a list where a number belongs
    // and the reader did not catch it): yaml-cpp's conversions throw.
    throw ConfigError(source + ":" + std::to_string(e.mark.line + 1) + ": unexpected YAML here (" + e.msg +
                      "); `crossgait config show` prints a valid config");
  }
  validate(config, source);
  return config;
}

Config load_preset(const std::string& name) {
  return parse_config(preset_yaml(name), "preset '" + name + "'");
}

Config load_config(const std::filesystem::path& file) {
  std::ifstream in(file);
  if (!in) throw ConfigError(file.string() + ": cannot open config file");
  std::stringstream text;
  text << in.rdbuf();
  return parse_config(text.str(), file.string());
}

std::string to_yaml(const Config& config) {
  YAML::Emitter out;
  out.SetDoublePrecision(12);  // 1e-06, not 9.9999999999999995e-07
  out << YAML::BeginMap;
  YamlWriter writer(out);
  const_cast<Config&>(config).visit(writer);  // the writer only reads
  out << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

void save_config(const Config& config, const std::filesystem::path& file) {
  try {
    util::write_file_atomically(file, to_yaml(config));
  } catch (const util::FileWriteError& e) {
    throw ConfigError(std::string(e.what()) + " (config file)");
  }
}

void validate(const Config& c, const std::string& source) {
  const auto& v = c.vision;
  require(v.image_size % v.patch_size == 0, source,
          "vision.image_size (" + std::to_string(v.image_size) +
              ") must be a multiple of vision.patch_size (" + std::to_string(v.patch_size) + ")");
  require(v.crop >= v.image_size, source,
          "vision.crop must be at least vision.image_size (a crop is only ever shrunk)");
  require(v.embed_dim % v.num_heads == 0, source,
          "vision.embed_dim must be divisible by vision.num_heads");
  require(v.embed_dim % 4 == 0, source,
          "vision.embed_dim must be a multiple of 4 (2-D sin-cos position embedding)");
  require(v.decoder_embed_dim % v.decoder_num_heads == 0, source,
          "vision.decoder_embed_dim must be divisible by vision.decoder_num_heads");
  require(v.decoder_embed_dim % 4 == 0, source,
          "vision.decoder_embed_dim must be a multiple of 4 (2-D sin-cos position embedding)");
  require(static_cast<int>(v.num_patches() * (1.0 - v.mask_ratio)) >= 1, source,
          "vision.mask_ratio leaves no visible patch");
  const auto& w = c.window;
  require(w.step_height_min <= w.step_height_max, source,
          "window.step_height_min must not exceed window.step_height_max");
  require(w.hip_splay_min <= w.hip_splay_max, source,
          "window.hip_splay_min must not exceed window.hip_splay_max");
  require(!c.regressor.hidden.empty(), source, "regressor.hidden needs at least one layer");
}

}  // namespace crossgait
