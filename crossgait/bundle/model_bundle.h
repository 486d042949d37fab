// The trained model as one folder, `run/model/`, that the runtime and the evaluation load with
// one call:
//
//   bundle.yaml   format, format_version, variant, classes, channel names, normalisation,
//                 the label table's gait per terrain
//   config.yaml   the exact config the model was trained with
//   weights.pth   every module's weights (prefixes vision., ts., fusion., regressor.) as a
//                 PyTorch zip archive {'model': OrderedDict}: torch.load reads it
//
// The folder is written beside its final name and renamed into place, so a bundle is complete
// or absent.
#pragma once

#include <torch/torch.h>

#include <filesystem>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "crossgait/config/config.h"
#include "crossgait/gait/gait_parameters.h"
#include "crossgait/models/causal_cnn.h"
#include "crossgait/models/fusion.h"
#include "crossgait/models/regressor.h"
#include "crossgait/checkpoint/state_dict_io.h"
#include "crossgait/models/vit_mae.h"

namespace crossgait::bundle {

// A bundle that cannot be read or written; the message names the file and what to do.
class BundleError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

constexpr int kModelBundleFormatVersion = 1;

struct ModelBundle {
  Config config;
  std::vector<std::string> classes;        // terrain names, class index order
  std::vector<std::string> channel_names;  // time-series channels: acc xyz, gyro xyz, joint efforts
  std::vector<float> mean, std;            // per-channel normalisation of the windows
  std::map<std::string, gait::GaitParameters> labels;  // each terrain's gait (the cost argmin)
  models::MaskedAutoencoderViT vision{nullptr};  // null in a BundleParts::kRuntime load
  // BundleParts::kRuntime: weights.pth kept open for the vision encoder's tensors (named
  // "vision." + models::encoder_tensor_shapes's names, checked against those shapes at load),
  // which the engine reads and packs one at a time. Null otherwise.
  std::shared_ptr<const checkpoint::LazyStateDict> vision_weights;
  models::CausalCnnEncoder ts{nullptr};
  std::shared_ptr<models::FusionModule> fusion;
  models::GaitRegressor regressor{nullptr};

  // Modules built from `config` with fresh weights.
  static ModelBundle with_fresh_modules(const Config& config);
  // All weights, with the bundle's prefixes.
  checkpoint::StateDict state_dict() const;
  // Puts every module (those present) in eval mode on `device`.
  void to(const torch::Device& device);
};

// BundleError naming the file it cannot write.
void save_model_bundle(const ModelBundle& bundle, const std::filesystem::path& dir);
// What load_model_bundle builds. kAll: every module with its weights. kRuntime (the engine's):
// no vision module, and the vision encoder's weights are left in the file (vision_weights), so
// that the fp32 encoder is never in memory whole (the MAE decoder is not read at all).
enum class BundleParts { kAll, kRuntime };

// BundleError naming the folder for a missing file, another format version or a bad
// bundle.yaml; checkpoint::CheckpointError for weights that do not fit the config.
ModelBundle load_model_bundle(const std::filesystem::path& dir, BundleParts parts = BundleParts::kAll);

// Writes the bundle's weights and normalisation (as tensors normalisation.mean/std) into one
// PyTorch-readable file, plus `<file>.yaml` with the config and labels.
void export_model_bundle(const ModelBundle& bundle, const std::filesystem::path& file);

}  // namespace crossgait::bundle
