// Helpers shared by the test suite: temporary folders, the Python reference, tensor comparison.
#pragma once

#include <torch/torch.h>

#include <filesystem>
#include <map>
#include <string>
#include <vector>

namespace crossgait::testing {

// The repository root (for reference scripts next to the tests).
std::filesystem::path source_dir();

// A fresh, empty folder under the system temp dir, unique per call.
std::filesystem::path make_temp_dir(const std::string& name);

// Runs the Python interpreter that has PyTorch (/usr/bin/python3) on `script` with `args`;
// returns stdout+stderr and throws std::runtime_error with that output if it fails.
std::string run_python(const std::filesystem::path& script, const std::vector<std::string>& args);

// dir/v<version>.h5: an HDF5 file that h5py marks as a crossgait dataset of another format
// version (what an older or newer crossgait would leave), for the readers' version checks.
std::filesystem::path write_dataset_of_version(const std::filesystem::path& dir, int version);

// A whole file's bytes.
std::string read_text(const std::filesystem::path& file);

// The command-line tool built with the tests.
std::filesystem::path cli_path();

// Runs a shell command, returning its exit code and combined output.
struct CommandResult {
  int exit_code = -1;
  std::string output;
};
CommandResult run_command(const std::string& command);
// The same with the two streams apart.
struct CommandStreams {
  int exit_code = -1;
  std::string out, err;
};
CommandStreams run_command_streams(const std::string& command);

// A float32 .npy file as a tensor.
torch::Tensor read_npy_tensor(const std::filesystem::path& file);

// ||actual - expected|| / ||expected|| (Frobenius), computed in double.
double relative_error(const torch::Tensor& actual, const torch::Tensor& expected);

}  // namespace crossgait::testing

#include "crossgait/checkpoint/state_dict_io.h"

namespace crossgait::testing {

// A reference case computed by crossgait/models/reference_modules.py in PyTorch.
struct Reference {
  checkpoint::StateDict model;                   // the weights, in state_dict order
  std::map<std::string, torch::Tensor> io;   // inputs, outputs, gradients
  std::filesystem::path file;
  const torch::Tensor& at(const std::string& key) const;
};

// Runs reference_modules.py `what` (vit, cnn, fusion, losses, encode) into a temp folder and
// reads the result back through our own checkpoint reader.
Reference make_reference(const std::string& what, const std::vector<std::string>& args = {});

}  // namespace crossgait::testing

namespace crossgait::testing {
// Asserts relative_error(actual, expected) <= tolerance, naming the tensor on failure.
#define EXPECT_TENSOR_NEAR(actual, expected, tolerance)                                          \
  do {                                                                                            \
    const auto& a_ = (actual);                                                                    \
    const auto& e_ = (expected);                                                                  \
    ASSERT_EQ(a_.sizes(), e_.sizes()) << #actual;                                                 \
    EXPECT_LE(::crossgait::testing::relative_error(a_, e_), (tolerance)) << #actual << " vs " << #expected; \
  } while (0)
}  // namespace crossgait::testing
