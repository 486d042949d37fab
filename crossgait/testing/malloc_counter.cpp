// Interposes glibc's allocation functions in the test executable (symbols defined in the
// executable take precedence over libc's for every shared library) and forwards them to glibc's
// own entry points; only counts while counting is on.
#include "crossgait/testing/malloc_counter.h"

#include <atomic>
#include <cerrno>
#include <cstddef>
#include <cstdlib>

#if defined(__SANITIZE_ADDRESS__)
#define CROSSGAIT_NO_MALLOC_COUNTER 1
#endif

namespace {
std::atomic<bool> g_counting{false};
std::atomic<uint64_t> g_malloc{0}, g_aligned{0};
}  // namespace

#ifndef CROSSGAIT_NO_MALLOC_COUNTER
extern "C" {
void* __libc_malloc(size_t size);
void* __libc_calloc(size_t count, size_t size);
void* __libc_realloc(void* ptr, size_t size);
void* __libc_memalign(size_t alignment, size_t size);

void* malloc(size_t size) noexcept {
  if (g_counting.load(std::memory_order_relaxed)) g_malloc.fetch_add(1, std::memory_order_relaxed);
  return __libc_malloc(size);
}
void* calloc(size_t count, size_t size) noexcept {
  if (g_counting.load(std::memory_order_relaxed)) g_malloc.fetch_add(1, std::memory_order_relaxed);
  return __libc_calloc(count, size);
}
void* realloc(void* ptr, size_t size) noexcept {
  if (g_counting.load(std::memory_order_relaxed)) g_malloc.fetch_add(1, std::memory_order_relaxed);
  return __libc_realloc(ptr, size);
}
int posix_memalign(void** out, size_t alignment, size_t size) noexcept {
  if (g_counting.load(std::memory_order_relaxed)) g_aligned.fetch_add(1, std::memory_order_relaxed);
  void* p = __libc_memalign(alignment, size);
  if (!p) return ENOMEM;
  *out = p;
  return 0;
}
void* aligned_alloc(size_t alignment, size_t size) noexcept {
  if (g_counting.load(std::memory_order_relaxed)) g_aligned.fetch_add(1, std::memory_order_relaxed);
  return __libc_memalign(alignment, size);
}
void* memalign(size_t alignment, size_t size) noexcept {
  if (g_counting.load(std::memory_order_relaxed)) g_aligned.fetch_add(1, std::memory_order_relaxed);
  return __libc_memalign(alignment, size);
}
}  // extern "C"
#endif

namespace crossgait::testing {

bool malloc_counter_active() {
#ifdef CROSSGAIT_NO_MALLOC_COUNTER
  return false;
#else
  return true;
#endif
}

void start_counting_mallocs() {
  g_malloc.store(0);
  g_aligned.store(0);
  g_counting.store(true);
}

MallocCounts stop_counting_mallocs() {
  g_counting.store(false);
  return {g_malloc.load(), g_aligned.load()};
}

}  // namespace crossgait::testing
