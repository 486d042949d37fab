// keep_freed_memory_in_the_heap against the C library's own accounts (mallinfo2): a large
// block comes from the heap, not from a mapping of its own, and once freed it stays in the heap
// for the next allocation (by default it is mapped and unmapped each time).
#include "crossgait/util/heap_reuse.h"

#include <gtest/gtest.h>
#include <malloc.h>

#include <cstdlib>
#include <cstring>

namespace crossgait::util {
namespace {

TEST(HeapReuse, AFreedLargeBlockStaysInTheHeap) {
  ASSERT_TRUE(keep_freed_memory_in_the_heap());
  const size_t bytes = size_t{64} << 20;  // far above glibc's default mmap threshold (128 KiB-32 MiB)
  const auto before = mallinfo2();
  auto* block = static_cast<char*>(std::malloc(bytes));
  ASSERT_NE(block, nullptr);
  std::memset(block, 1, bytes);
  const auto held = mallinfo2();
  EXPECT_LT(held.hblkhd, before.hblkhd + bytes) << "the block was mapped on its own";
  EXPECT_GE(held.arena, before.arena + bytes - (size_t{1} << 20)) << "the heap did not grow by the block";
  std::free(block);
  const auto freed = mallinfo2();
  EXPECT_GE(freed.fordblks, bytes) << "the freed block left the heap";
  EXPECT_EQ(freed.arena, held.arena) << "the heap was trimmed";
}

}  // namespace
}  // namespace crossgait::util
