#include "crossgait/runtime/dnnl_support.h"

#include <cstdlib>
#include <new>

namespace crossgait::runtime {

const dnnl::engine& cpu_engine() {
  static const dnnl::engine engine(dnnl::engine::kind::cpu, 0);
  return engine;
}

void* ScratchBuffer::get(size_t bytes) {
  if (bytes > size_) {
    const size_t rounded = (bytes + 63) / 64 * 64;
    data_.reset(std::aligned_alloc(64, rounded));
    if (!data_) throw std::bad_alloc();
    size_ = rounded;
  }
  return data_.get();
}

void ScratchBuffer::Free::operator()(void* p) const { std::free(p); }

ThreadScratch& thread_scratch() {
  static thread_local ThreadScratch scratch;
  return scratch;
}

dnnl::primitive_attr user_scratchpad(dnnl::primitive_attr attr) {
  attr.set_scratchpad_mode(dnnl::scratchpad_mode::user);
  return attr;
}

void execute(const dnnl::primitive& primitive, const dnnl::memory::desc& scratchpad,
             std::unordered_map<int, dnnl::memory> args) {
  auto& scratch = thread_scratch();
  args.emplace(DNNL_ARG_SCRATCHPAD, dnnl::memory(scratchpad, cpu_engine(),
                                                 scratch.scratchpad.get(scratchpad.get_size())));
  primitive.execute(scratch.stream, args);
  scratch.stream.wait();
}

}  // namespace crossgait::runtime
