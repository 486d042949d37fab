// Test helpers: untrained model bundles (tiny configs) for the tests of the engine and its
// clients (the ROS node, the engine as the simulator's gait source, the scenario evaluation). What they test is
// the plumbing, not what the model learned.
#pragma once

#include <opencv2/core.hpp>

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "crossgait/gait/gait_parameters.h"

namespace crossgait::testing {

// Saves a bundle for the simulator's images and joints (`joint_names`: sim::joint_names()) to
// `dir`/model and returns that folder.
std::filesystem::path save_untrained_simulator_bundle(const std::filesystem::path& dir,
                                                      const std::vector<std::string>& joint_names,
                                                      const std::map<std::string, gait::GaitParameters>& labels);

// The engine tests' config: a tiny model, short timeouts, a safe gait of (0.12, 0.13) m.
extern const char* const kTinyEngineConfig;

// kTinyEngineConfig's bundle for joints `joint_names` (18 channels), fresh weights with the
// regressor's bias set so that the model's gait sits inside the bounds, away from the safe gait.
// Saved to `dir`/model, which it returns.
std::filesystem::path save_tiny_engine_bundle(const std::filesystem::path& dir,
                                              const std::vector<std::string>& joint_names);

// Camera frame k of the engine's and the node's tests: 96x80 RGB, a different gradient per k, so
// that frames can be told apart after encoding.
cv::Mat test_picture(int k);

}  // namespace crossgait::testing
