// The caching CPU allocator, through LibTorch's allocator interface as tensors use it: a freed
// block of a size comes back for the next request of that size (the same address, no new
// system allocation), other sizes and oversized blocks go to the system, and memory is 64-byte
// aligned and usable.
#include "crossgait/runtime/caching_allocator.h"

#include <c10/core/CPUAllocator.h>
#include <gtest/gtest.h>

#include <cstdint>
#include <cstring>

namespace crossgait::runtime {
namespace {

c10::Allocator& cpu() {
  install_caching_cpu_allocator();
  return *c10::GetCPUAllocator();
}

TEST(CachingAllocator, InstallingReplacesLibTorchsCpuAllocatorOnce) {
  install_caching_cpu_allocator();
  install_caching_cpu_allocator();
  EXPECT_TRUE(caching_cpu_allocator_installed());
  const auto before = caching_cpu_allocator_stats().allocations;
  auto block = c10::GetCPUAllocator()->allocate(1000);
  EXPECT_EQ(caching_cpu_allocator_stats().allocations, before + 1);  // it came through ours
}

TEST(CachingAllocator, AFreedBlockIsReusedForTheSameSize) {
  auto& a = cpu();
  const size_t n = 12345;
  void* first_address = nullptr;
  {
    auto block = a.allocate(n);
    first_address = block.get();
    std::memset(block.get(), 0xAB, n);
  }
  const auto before = caching_cpu_allocator_stats();
  EXPECT_GE(before.cached_bytes, n);
  auto again = a.allocate(n);
  const auto after = caching_cpu_allocator_stats();
  EXPECT_EQ(again.get(), first_address);
  EXPECT_EQ(after.system_allocations, before.system_allocations);
  EXPECT_EQ(after.allocations, before.allocations + 1);
  EXPECT_EQ(after.cached_bytes + (n + 63) / 64 * 64, before.cached_bytes);
  // A size of another 64-byte class is a new block.
  auto other = a.allocate(n + 64);
  EXPECT_NE(other.get(), first_address);
  EXPECT_EQ(caching_cpu_allocator_stats().system_allocations, before.system_allocations + 1);
}

TEST(CachingAllocator, BlocksAreAlignedAndDoNotOverlap) {
  auto& a = cpu();
  auto x = a.allocate(100), y = a.allocate(100);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(x.get()) % 64, 0u);
  EXPECT_EQ(reinterpret_cast<uintptr_t>(y.get()) % 64, 0u);
  std::memset(x.get(), 1, 100);
  std::memset(y.get(), 2, 100);
  EXPECT_EQ(static_cast<unsigned char*>(x.get())[99], 1);
  EXPECT_EQ(static_cast<unsigned char*>(y.get())[0], 2);
}

TEST(CachingAllocator, OversizedBlocksAndTheBypassGoToTheSystem) {
  auto& a = cpu();
  const auto cached = caching_cpu_allocator_stats().cached_bytes;
  { auto big = a.allocate(kMaxCachedBlock + 1); }
  EXPECT_EQ(caching_cpu_allocator_stats().cached_bytes, cached);  // not kept
  set_caching_cpu_allocator_enabled(false);
  const auto before = caching_cpu_allocator_stats();
  { auto block = a.allocate(4096); }
  { auto block = a.allocate(4096); }
  const auto after = caching_cpu_allocator_stats();
  set_caching_cpu_allocator_enabled(true);
  EXPECT_EQ(after.system_allocations, before.system_allocations + 2);
  EXPECT_EQ(after.cached_bytes, before.cached_bytes);
}

TEST(CachingAllocator, AZeroByteRequestAllocatesNothing) {
  auto& a = cpu();
  const auto before = caching_cpu_allocator_stats();
  auto empty = a.allocate(0);
  EXPECT_EQ(empty.get(), nullptr);
  EXPECT_EQ(caching_cpu_allocator_stats().allocations, before.allocations);
}

}  // namespace
}  // namespace crossgait::runtime
