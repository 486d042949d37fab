// Data-parallel training over torch.distributed's c10d (LibTorch's TCPStore and Gloo process
// group): N ranks, each with the whole model, train on their shares of every global batch and
// average their gradients, so that N ranks take the steps one process would take on the global
// batch. Ranks are found the way `torchrun` starts processes: RANK, WORLD_SIZE, LOCAL_RANK,
// MASTER_ADDR, MASTER_PORT.
//
// Gradients are averaged in buckets (about 25 MiB, the first 1 MiB, in the reverse order of the
// parameters, which is roughly the order backward produces them): a bucket's all-reduce starts
// on Gloo's threads as soon as its last gradient is computed, overlapping the rest of the
// backward pass. (LibTorch's own bucketing reducer, c10d::Reducer, cannot be built against
// Debian's LibTorch: its header needs the distributed-autograd headers the package leaves out.)
//
// A rank that dies or hangs stops the others: every collective waits at most the configured
// timeout, and the error then names the rank that stopped (a heartbeat each rank keeps in the
// store tells the dead from the slow).
#pragma once

#include <torch/torch.h>

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace crossgait::train {

// Where this process stands among the ranks (torchrun's environment variables).
struct RankEnvironment {
  int rank = 0;
  int world_size = 1;
  int local_rank = 0;
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;
};

// The ranks from the environment; nothing when WORLD_SIZE is unset. TrainingError naming the
// variable for a partial or malformed set (e.g. RANK >= WORLD_SIZE, no MASTER_PORT).
std::optional<RankEnvironment> rank_environment_from_env();

// One rank's membership of the group: the rendezvous store, the Gloo process group, the
// heartbeat. Every failure of the group (a peer gone, a timeout) is a TrainingError that names
// the rank that stopped and says the last complete epoch's checkpoint is kept.
class DataParallel {
 public:
  // Joins the group: rank 0 hosts the store at MASTER_ADDR:MASTER_PORT and waits for the others.
  // TrainingError if they do not all join within `timeout`.
  DataParallel(const RankEnvironment& environment, std::chrono::seconds timeout);
  ~DataParallel();
  DataParallel(const DataParallel&) = delete;
  DataParallel& operator=(const DataParallel&) = delete;

  int rank() const;
  int world_size() const;

  // What the rank is doing, for the error that names a stopped rank ("mae epoch 3 step 12").
  void set_activity(const std::string& activity);

  // Rank 0's values into every rank's tensors (in place).
  void broadcast(std::vector<torch::Tensor> tensors);
  // Sum over the ranks, in place.
  void all_reduce_sum(torch::Tensor tensor);
  double average(double value);
  // Every rank's `local` [n, ...] (the same shape on every rank), in rank order: [world * n, ...].
  torch::Tensor all_gather_rows(const torch::Tensor& local);
  void barrier();

  // Averages the gradients of `parameters` while backward runs (see the file comment).
  class GradientAverager {
   public:
    GradientAverager(DataParallel& group, const std::vector<torch::Tensor>& parameters);
    ~GradientAverager();
    // loss.backward(), then every parameter's .grad() holds the average over the ranks.
    void backward(const torch::Tensor& loss);
    // Bytes all-reduced per step (the gradients of every trainable parameter, float32).
    int64_t bytes_per_step() const;

   private:
    struct State;
    std::unique_ptr<State> state_;
  };

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace crossgait::train
