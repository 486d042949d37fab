// The tests' tiny training set-up, shared by the trainer and evaluation tests: a generated
// 3-terrain dataset whose terrains differ in image colour and stripe direction and in the
// frequency and amplitude of the proprioception, and a tiny config of the same code that trains
// on it in seconds.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "crossgait/config/config.h"
#include "crossgait/gait/gait_parameters.h"

namespace crossgait::testing {

extern const std::vector<std::string> kTinyTerrains;          // smooth, rough, soft
constexpr int kTinyMaxTerrains = 6;
extern const gait::GaitParameters kTinyBestGait[kTinyMaxTerrains];  // each terrain's labelled gait
constexpr int kTinyRecordingsPerTerrain = 5;                   // 3 train, 1 val, 1 test
constexpr int kTinyWindowsPerRecording = 16;

// 32 px images in 8 px patches, 2-block ViT, shallow CNN; MAE 2 epochs, CNN 3, fusion 6.
extern const char* const kTinyConfigYaml;
Config tiny_config();

struct TinyDatasetOptions {
  std::vector<std::string> terrains = kTinyTerrains;  // 2 to kTinyMaxTerrains names
  int channels = 18;
};
// Writes the dataset (HDF5, with recordings, normalisation and a label table) to `file`.
void write_tiny_dataset(const std::filesystem::path& file, const TinyDatasetOptions& options = {});

}  // namespace crossgait::testing
