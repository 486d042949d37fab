#include "crossgait/util/heap_reuse.h"

#include <malloc.h>

#include <climits>

namespace crossgait::util {

bool keep_freed_memory_in_the_heap() {
  const bool mmap = mallopt(M_MMAP_THRESHOLD, 1 << 30) == 1;
  const bool trim = mallopt(M_TRIM_THRESHOLD, INT_MAX) == 1;
  return mmap && trim;
}

}  // namespace crossgait::util
