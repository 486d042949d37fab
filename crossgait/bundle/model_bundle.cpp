#include "crossgait/bundle/model_bundle.h"

#include <yaml-cpp/yaml.h>
#include <unistd.h>

#include <fstream>
#include <sstream>

#include "crossgait/util/atomic_file.h"
#include "crossgait/version.h"

namespace crossgait::bundle {

namespace fs = std::filesystem;

namespace {

// Null for a bundle loaded without its vision module (ModuleHolder::ptr() throws when empty).
torch::nn::Module* vision_module(const models::MaskedAutoencoderViT& vision) {
  return vision.is_empty() ? nullptr : vision.ptr().get();
}

ModelBundle fresh_modules(const Config& config, bool with_vision) {
  ModelBundle b;
  b.config = config;
  if (with_vision) b.vision = models::MaskedAutoencoderViT(config.vision);
  b.ts = models::CausalCnnEncoder(config.ts);
  b.fusion = models::make_fusion(config);
  b.regressor = models::GaitRegressor(b.fusion->output_dim(), config.regressor);
  return b;
}

}  // namespace

ModelBundle ModelBundle::with_fresh_modules(const Config& config) { return fresh_modules(config, true); }

checkpoint::StateDict ModelBundle::state_dict() const {
  checkpoint::StateDict all;
  const std::pair<const char*, const torch::nn::Module*> parts[] = {
      {"vision.", vision_module(vision)}, {"ts.", ts.ptr().get()}, {"fusion.", fusion.get()},
      {"regressor.", regressor.ptr().get()}};
  for (const auto& [prefix, module] : parts) {
    if (!module) continue;
    for (auto& [name, tensor] : checkpoint::module_state_dict(*module)) {
      all.emplace_back(prefix + name, tensor.detach().to(torch::kCPU));
    }
  }
  return all;
}

void ModelBundle::to(const torch::Device& device) {
  for (torch::nn::Module* m : {vision_module(vision),
                               static_cast<torch::nn::Module*>(ts.ptr().get()),
                               static_cast<torch::nn::Module*>(fusion.get()),
                               static_cast<torch::nn::Module*>(regressor.ptr().get())}) {
    if (!m) continue;
    m->to(device);
    m->eval();
  }
}

namespace {

std::string bundle_yaml(const ModelBundle& b) {
  YAML::Emitter out;
  out << YAML::BeginMap;
  out << YAML::Key << "format" << YAML::Value << "crossgait-model";
  out << YAML::Key << "format_version" << YAML::Value << kModelBundleFormatVersion;
  out << YAML::Key << "crossgait_version" << YAML::Value << CROSSGAIT_VERSION;
  out << YAML::Key << "variant" << YAML::Value << b.config.fusion.variant;
  out << YAML::Key << "classes" << YAML::Value << YAML::Flow << b.classes;
  out << YAML::Key << "channel_names" << YAML::Value << YAML::Flow << b.channel_names;
  out << YAML::Key << "normalisation" << YAML::Value << YAML::BeginMap;
  out << YAML::Key << "mean" << YAML::Value << YAML::Flow << b.mean;
  out << YAML::Key << "std" << YAML::Value << YAML::Flow << b.std;
  out << YAML::EndMap;
  out << YAML::Key << "labels" << YAML::Comment("terrain: [step height, hip splay] (m)")
      << YAML::Value << YAML::BeginMap;
  for (const auto& [terrain, g] : b.labels) {
    out << YAML::Key << terrain << YAML::Value << YAML::Flow
        << std::vector<double>{g.step_height, g.hip_splay};
  }
  out << YAML::EndMap << YAML::EndMap;
  return std::string(out.c_str()) + "\n";
}

void write_text(const fs::path& file, const std::string& text) {
  try {
    util::write_file_atomically(file, text);
  } catch (const util::FileWriteError& e) {
    throw BundleError(e.what());
  }
}

[[noreturn]] void bad_bundle(const fs::path& dir, const std::string& what) {
  throw BundleError(dir.string() + ": " + what);
}

}  // namespace

void save_model_bundle(const ModelBundle& bundle, const fs::path& dir) {
  const fs::path target = fs::absolute(dir).lexically_normal();
  const fs::path tmp = target.string() + ".tmp-" + std::to_string(::getpid());
  fs::remove_all(tmp);
  fs::create_directories(tmp);
  try {
    write_text(tmp / "bundle.yaml", bundle_yaml(bundle));
    save_config(bundle.config, tmp / "config.yaml");
    checkpoint::write_state_dict(tmp / "weights.pth", bundle.state_dict());
  } catch (const std::exception& e) {
    // A full disk or a lost folder: the old bundle stays, and nothing half-written is left.
    std::error_code ignored;
    fs::remove_all(tmp, ignored);
    throw BundleError(target.string() + ": cannot write the model bundle (" + e.what() +
                      "); the previous bundle, if any, is unchanged");
  }
  // Swap in: the old bundle stays until the new one is complete.
  const fs::path old = target.string() + ".old-" + std::to_string(::getpid());
  if (fs::exists(target)) fs::rename(target, old);
  fs::rename(tmp, target);
  util::sync_folder_of(target);
  fs::remove_all(old);
}

ModelBundle load_model_bundle(const fs::path& dir, BundleParts what) {
  if (!fs::is_directory(dir)) {
    bad_bundle(dir, "no model bundle here (train one with `crossgait train`, it is written to RUN/model)");
  }
  for (const char* name : {"bundle.yaml", "config.yaml", "weights.pth"}) {
    if (!fs::exists(dir / name)) bad_bundle(dir, std::string("missing ") + name + ": not a complete model bundle");
  }
  YAML::Node meta;
  try {
    meta = YAML::LoadFile((dir / "bundle.yaml").string());
  } catch (const YAML::Exception& e) {
    bad_bundle(dir, "bundle.yaml is not valid YAML: " + e.msg);
  }
  const YAML::Node& m = meta;
  if (!m.IsMap() || !m["format"] || m["format"].as<std::string>() != "crossgait-model") {
    bad_bundle(dir, "bundle.yaml is not a crossgait model bundle");
  }
  const int version = m["format_version"] ? m["format_version"].as<int>() : -1;
  if (version != kModelBundleFormatVersion) {
    bad_bundle(dir, "model bundle format version " + std::to_string(version) + ", this crossgait (" +
                        CROSSGAIT_VERSION + ") reads version " +
                        std::to_string(kModelBundleFormatVersion) +
                        ": retrain the model, or use the crossgait that wrote it");
  }
  ModelBundle b;
  try {
    b = fresh_modules(load_config(dir / "config.yaml"), what == BundleParts::kAll);
    b.classes = m["classes"].as<std::vector<std::string>>();
    b.channel_names = m["channel_names"].as<std::vector<std::string>>();
    b.mean = m["normalisation"]["mean"].as<std::vector<float>>();
    b.std = m["normalisation"]["std"].as<std::vector<float>>();
    for (const auto& item : m["labels"]) {
      const auto v = item.second.as<std::vector<double>>();
      if (v.size() != 2) bad_bundle(dir, "bundle.yaml: a label must be [step height, hip splay]");
      b.labels[item.first.as<std::string>()] = {v[0], v[1]};
    }
  } catch (const YAML::Exception& e) {
    bad_bundle(dir, "bundle.yaml: " + e.msg);
  }
  if (b.mean.size() != static_cast<size_t>(b.config.ts.input_channels) || b.std.size() != b.mean.size()) {
    bad_bundle(dir, "bundle.yaml: normalisation has " + std::to_string(b.mean.size()) +
                        " channels, the config " + std::to_string(b.config.ts.input_channels));
  }
  const std::string source = (dir / "weights.pth").string();
  auto file = std::make_shared<const checkpoint::LazyStateDict>(dir / "weights.pth");
  // The modules' tensors read whole; in kRuntime the vision ones are only checked.
  checkpoint::StateDict weights;
  for (const auto& [name, meta] : file->entries()) {
    if (what == BundleParts::kAll || name.rfind("vision.", 0) != 0) weights.emplace_back(name, file->load(name));
  }
  if (what == BundleParts::kRuntime) {
    for (const auto& [name, shape] : models::encoder_tensor_shapes(b.config.vision)) {
      const torch::Tensor* meta = file->find("vision." + name);
      checkpoint::check_loadable(meta ? *meta : torch::Tensor(), "vision." + name, torch::IntArrayRef(shape),
                                 torch::kFloat, source);
    }
    b.vision_weights = std::move(file);
  }
  const std::pair<const char*, torch::nn::Module*> parts[] = {
      {"vision.", vision_module(b.vision)}, {"ts.", b.ts.ptr().get()}, {"fusion.", b.fusion.get()},
      {"regressor.", b.regressor.ptr().get()}};
  for (const auto& [prefix, module] : parts) {
    if (!module) continue;
    checkpoint::LoadOptions options;
    options.prefix = prefix;
    checkpoint::load_state_dict(*module, weights, source, options);
  }
  b.to(torch::kCPU);
  return b;
}

void export_model_bundle(const ModelBundle& bundle, const fs::path& file) {
  auto all = bundle.state_dict();
  all.emplace_back("normalisation.mean", torch::tensor(bundle.mean));
  all.emplace_back("normalisation.std", torch::tensor(bundle.std));
  checkpoint::write_state_dict(file, all);
  const fs::path meta = file.string() + ".yaml";
  std::string indented, line;
  std::istringstream config(to_yaml(bundle.config));
  while (std::getline(config, line)) indented += "  " + line + "\n";
  try {
    util::write_file_atomically(meta, bundle_yaml(bundle) + "config:\n" + indented);
  } catch (const util::FileWriteError& e) {
    throw BundleError(e.what());
  }
}

}  // namespace crossgait::bundle
