// Reading and writing PyTorch checkpoints (torch.save zip archives) from C++.
//
// The public MAE checkpoints hold {'model': OrderedDict(name -> tensor)}. LibTorch's
// torch::pickle_load turns every collections.OrderedDict into None, so we unpickle data.pkl
// ourselves (crossgait/checkpoint/pickle_reader.h) and read the storages through LibTorch's
// caffe2::serialize::PyTorchStreamReader.
#pragma once

#include <torch/torch.h>

#include <filesystem>
#include <memory>
#include <stdexcept>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "crossgait/checkpoint/pickle_reader.h"

namespace crossgait::checkpoint {

// An ordered list of named tensors, as in a PyTorch state_dict().
using StateDict = std::vector<std::pair<std::string, torch::Tensor>>;

// Bad checkpoint input: the message names the file and says how to fix it.
class CheckpointError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Reads the tensors stored under the top-level key `entry` of a torch.save zip archive
// ("model" for MAE checkpoints; "" reads a file whose top level is itself a state dict).
// Nested dicts are flattened with '.' as in state_dict(). Non-tensor values (epoch numbers,
// argparse.Namespace, optimiser state) elsewhere in the file are skipped, not errors.
StateDict read_state_dict(const std::filesystem::path& file, std::string_view entry = "model");

// The tensors of a torch.save zip archive read one at a time: opening it reads data.pkl alone
// (every tensor's name, dtype and shape), and load() reads one tensor's storage when asked. A
// caller that converts each tensor and drops it (the runtime packing its vision encoder) never
// holds the whole file. Errors as read_state_dict's, naming the file. Thread-safe.
class LazyStateDict {
 public:
  explicit LazyStateDict(const std::filesystem::path& file, std::string_view entry = "model");
  ~LazyStateDict();
  LazyStateDict(const LazyStateDict&) = delete;
  LazyStateDict& operator=(const LazyStateDict&) = delete;

  // Every tensor in the file's order, as meta tensors: name, dtype, shape, no data.
  const StateDict& entries() const;
  // The meta tensor of `name`, or nullptr if the file has none.
  const torch::Tensor* find(const std::string& name) const;
  // `name` read from the file now, into a CPU tensor of its own; CheckpointError naming the file
  // for a name it lacks or a record it cannot read.
  torch::Tensor load(const std::string& name) const;
  const std::filesystem::path& file() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// The whole unpickled content of a torch.save zip archive (for tools that want the epoch, the
// training arguments, ...). Throws CheckpointError naming the file.
PickleValuePtr read_checkpoint(const std::filesystem::path& file);

// The top-level keys of a checkpoint whose top level is a dict (for error messages and tools).
std::vector<std::string> read_checkpoint_keys(const std::filesystem::path& file);

// Writes {entry: OrderedDict(state_dict)} as a torch.save zip archive that Python's
// torch.load reads; the file is written to a temporary name and renamed (atomic).
void write_state_dict(const std::filesystem::path& file, const StateDict& state_dict,
                      std::string_view entry = "model");

// The parameters and buffers of a module in PyTorch's state_dict() order and naming.
StateDict module_state_dict(const torch::nn::Module& module);

struct LoadOptions {
  std::string prefix;            // only keys starting with this (stripped) are used
  bool allow_missing = false;    // module tensors absent from the file keep their values
  bool allow_unexpected = true;  // file tensors the module lacks are ignored
};

struct LoadReport {
  std::vector<std::string> loaded;
  std::vector<std::string> missing;     // in the module, not in the file
  std::vector<std::string> unexpected;  // in the file, not in the module
};

// CheckpointError unless `tensor` (undefined: absent from the file) can be copied into a
// tensor of `shape` and `dtype`: the message names `source` and the key `name`.
void check_loadable(const torch::Tensor& tensor, const std::string& name, torch::IntArrayRef shape,
                    c10::ScalarType dtype, const std::string& source);

// Copies tensors into the module's parameters and buffers by name. A shape mismatch is always
// an error naming the key and both shapes; missing/unexpected keys follow `options`.
// `source` names the file in messages.
LoadReport load_state_dict(torch::nn::Module& module, const StateDict& state_dict,
                           const std::string& source, const LoadOptions& options = {});

}  // namespace crossgait::checkpoint
