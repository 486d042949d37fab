// A caching CPU allocator for LibTorch tensor storage: freed blocks go to a free list per size
// and the next allocation of that size takes one back, so a loop that runs the same ops on the
// same shapes (the engine's control tick) stops calling malloc for its tensors after warm-up.
//
// install_caching_cpu_allocator() replaces LibTorch's CPU allocator for the whole process
// (c10::SetCPUAllocator; LibTorch has one CPU allocator, not one per thread) and is never
// undone: every tensor allocated after it is freed through it. Blocks above kMaxCachedBlock and
// anything beyond kMaxCachedBytes in the cache go back to the system, so the cache stays bounded.
#pragma once

#include <cstddef>
#include <cstdint>

namespace crossgait::runtime {

struct CpuAllocatorStats {
  uint64_t allocations = 0;        // storage allocations asked of the allocator (size > 0)
  uint64_t system_allocations = 0;  // of those, the ones that had to allocate new memory
  uint64_t cached_bytes = 0;        // free blocks held for reuse now
};

constexpr size_t kMaxCachedBlock = size_t{32} << 20;  // larger blocks are not kept
constexpr size_t kMaxCachedBytes = size_t{256} << 20;  // cap on the free blocks held

// Installs the caching allocator as LibTorch's CPU allocator (idempotent, thread-safe).
void install_caching_cpu_allocator();
bool caching_cpu_allocator_installed();
// Counters since the process started (all zero before installation).
CpuAllocatorStats caching_cpu_allocator_stats();
// Frees the cached blocks and hands the C library's free pages back to the system
// (malloc_trim): after a setup whose temporaries passed through the cache (the engine's
// packing), so that they do not stay resident.
void release_cached_cpu_memory();
// false: every allocation goes to the system and every free back to it (the cache is bypassed;
// for tests that check the counters can see allocations). Default true.
void set_caching_cpu_allocator_enabled(bool enabled);

}  // namespace crossgait::runtime
