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
  models::MaskedAutoencoderViT vision{nullptr};
  models::CausalCnnEncoder ts{nullptr};
  std::shared_ptr<models::FusionModule> fusion;
  models::GaitRegressor regressor{nullptr};

  // Modules built from `config` with fresh weights.
  static ModelBundle with_fresh_modules(const Config& config);
  // All weights, with the bundle's prefixes.
  checkpoint::StateDict state_dict() const;
  // Puts every module in eval mode on `device`.
  void to(const torch::Device& device);
};

// BundleError naming the file it cannot write.
void save_model_bundle(const ModelBundle& bundle, const std::filesystem::path& dir);
// BundleError naming the folder for a missing file, another format version or a bad
// bundle.yaml; checkpoint::CheckpointError for weights that do not fit the config.
ModelBundle load_model_bundle(const std::filesystem::path& dir);

// Writes the bundle's weights and normalisation (as tensors normalisation.mean/std) into one
// PyTorch-readable file, plus `<file>.yaml` with the config and labels.
void export_model_bundle(const ModelBundle& bundle, const std::filesystem::path& file);

}  // namespace crossgait::bundle
