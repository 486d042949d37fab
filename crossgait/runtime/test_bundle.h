// Test helper: an untrained model bundle of the simulator's 18 channels (tiny config), for the
// tests of the engine's clients (the simulator gait source, the scenario evaluation). What they
// test is the plumbing, not what the model learned.
#pragma once

#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include "crossgait/gait/dynamic_window.h"

namespace crossgait::testing {

// Saves the bundle to `dir`/model and returns that folder.
std::filesystem::path save_untrained_simulator_bundle(const std::filesystem::path& dir,
                                                      const std::map<std::string, gait::GaitParameters>& labels);

}  // namespace crossgait::testing
