// What the runtime's oneDNN primitives share: the CPU engine, and per-thread streams and
// scratchpads. Debian's oneDNN is built for concurrent execution, so a primitive's own
// scratchpad would be allocated (large ones mmapped and page-faulted) on every call: the
// primitives here are made with user_scratchpad() and run with a buffer that is reused.
#pragma once

#include <cstddef>
#include <dnnl.hpp>
#include <memory>
#include <unordered_map>

namespace crossgait::runtime {

const dnnl::engine& cpu_engine();

// A 64-byte aligned buffer that only grows.
class ScratchBuffer {
 public:
  void* get(size_t bytes);

 private:
  struct Free {
    void operator()(void* p) const;
  };
  std::unique_ptr<void, Free> data_;
  size_t size_ = 0;
};

// What every primitive call on one thread reuses.
struct ThreadScratch {
  dnnl::stream stream{cpu_engine()};
  ScratchBuffer scratchpad;
  ScratchBuffer quantized;  // int8 inputs of the Linear being run
};
ThreadScratch& thread_scratch();

// attr with the user scratchpad mode set.
dnnl::primitive_attr user_scratchpad(dnnl::primitive_attr attr = {});

// Runs a primitive made with user_scratchpad() on this thread's stream and scratchpad, and waits.
void execute(const dnnl::primitive& primitive, const dnnl::memory::desc& scratchpad,
             std::unordered_map<int, dnnl::memory> args);

}  // namespace crossgait::runtime
