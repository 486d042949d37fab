#include "crossgait/runtime/caching_allocator.h"

#include <c10/core/Allocator.h>
#include <c10/core/CPUAllocator.h>
#include <c10/core/impl/alloc_cpu.h>

#include <malloc.h>

#include <atomic>
#include <mutex>
#include <unordered_map>
#include <vector>

namespace crossgait::runtime {

namespace {

// Each block starts with a header holding its size class; the data follows, 64-byte aligned
// as LibTorch's own allocator aligns it (the vectorised kernels rely on it).
constexpr size_t kHeader = 64;
constexpr size_t kGranule = 64;

class CachingCpuAllocator final : public c10::Allocator {
 public:
  c10::DataPtr allocate(size_t n) const override {
    if (n == 0) return {nullptr, nullptr, &free_block, c10::Device(c10::DeviceType::CPU)};
    allocations_.fetch_add(1, std::memory_order_relaxed);
    const size_t size = (n + kGranule - 1) / kGranule * kGranule;
    void* base = nullptr;
    if (enabled_.load(std::memory_order_relaxed) && size <= kMaxCachedBlock) {
      std::lock_guard<std::mutex> lock(mutex_);
      auto it = free_.find(size);
      if (it != free_.end() && !it->second.empty()) {
        base = it->second.back();
        it->second.pop_back();
        cached_bytes_ -= size;
      }
    }
    if (!base) {
      system_allocations_.fetch_add(1, std::memory_order_relaxed);
      base = c10::alloc_cpu(size + kHeader);
      *static_cast<size_t*>(base) = size;
    }
    void* data = static_cast<char*>(base) + kHeader;
    // Context = data, as raw_allocate (oneDNN's scratch buffers) requires.
    return {data, data, &free_block, c10::Device(c10::DeviceType::CPU)};
  }

  c10::DeleterFnPtr raw_deleter() const override { return &free_block; }

  CpuAllocatorStats stats() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return {allocations_.load(), system_allocations_.load(), cached_bytes_};
  }
  void set_enabled(bool enabled) { enabled_.store(enabled); }
  void release_cached() {
    std::unordered_map<size_t, std::vector<void*>> blocks;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      blocks.swap(free_);
      cached_bytes_ = 0;
    }
    for (auto& [size, list] : blocks) {
      for (void* base : list) c10::free_cpu(base);
    }
  }

 private:
  static void free_block(void* data);
  void release(void* base) {
    const size_t size = *static_cast<size_t*>(base);
    if (enabled_.load(std::memory_order_relaxed) && size <= kMaxCachedBlock) {
      std::lock_guard<std::mutex> lock(mutex_);
      if (cached_bytes_ + size <= kMaxCachedBytes) {
        free_[size].push_back(base);  // the list's capacity settles after warm-up
        cached_bytes_ += size;
        return;
      }
    }
    c10::free_cpu(base);
  }

  mutable std::mutex mutex_;
  mutable std::unordered_map<size_t, std::vector<void*>> free_;
  mutable uint64_t cached_bytes_ = 0;
  mutable std::atomic<uint64_t> allocations_{0}, system_allocations_{0};
  std::atomic<bool> enabled_{true};
};

// Never destroyed: tensors freed during static destruction still need it.
CachingCpuAllocator& instance() {
  static auto* allocator = new CachingCpuAllocator();
  return *allocator;
}

void CachingCpuAllocator::free_block(void* data) {
  if (data) instance().release(static_cast<char*>(data) - kHeader);
}

std::once_flag g_installed_once;
std::atomic<bool> g_installed{false};

}  // namespace

void install_caching_cpu_allocator() {
  std::call_once(g_installed_once, [] {
    // Priority above the default allocator's registration (0), so that it stays in place.
    c10::SetCPUAllocator(&instance(), /*priority=*/1);
    g_installed.store(true);
  });
}

bool caching_cpu_allocator_installed() { return g_installed.load(); }

CpuAllocatorStats caching_cpu_allocator_stats() {
  return g_installed.load() ? instance().stats() : CpuAllocatorStats{};
}

void set_caching_cpu_allocator_enabled(bool enabled) { instance().set_enabled(enabled); }

void release_cached_cpu_memory() {
  if (g_installed.load()) instance().release_cached();
  malloc_trim(0);
}

}  // namespace crossgait::runtime
