// Test-only: counts the calls to malloc and friends in the whole process while counting is on
// (malloc_counter.cpp interposes them in the test binary and forwards to glibc).
#pragma once

#include <cstdint>

namespace crossgait::testing {

struct MallocCounts {
  uint64_t malloc = 0;   // malloc, calloc, realloc (operator new goes through malloc)
  uint64_t aligned = 0;  // posix_memalign, aligned_alloc, memalign: LibTorch's tensor storage
};

// Whether the interposer is in this binary (not under AddressSanitizer, which has its own).
bool malloc_counter_active();
void start_counting_mallocs();
MallocCounts stop_counting_mallocs();  // the calls since start

}  // namespace crossgait::testing
