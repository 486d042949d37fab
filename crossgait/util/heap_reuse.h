// Large allocations kept in the C library's heap once freed, for reuse, instead of unmapped.
//
// By default glibc maps every allocation above its mmap threshold afresh and unmaps it when
// freed, so a training step's activations (tens of MiB, a new size each step for the causal CNN's
// random sub-series) page-fault and are zero-filled by the kernel on every step: a third of a
// paper-preset causal-CNN step on the 2-core machine (perf), the page-fault path both in C++ and
// in PyTorch. With this the heap keeps what a step freed, and the next step reuses it.
#pragma once

namespace crossgait::util {

// mallopt: mmap threshold 1 GiB, trim threshold 2 GiB. Process-wide, for processes that allocate
// and free large activations over and over: training, and `eval embeddings`, whose cached shared
// image tokens otherwise keep glibc's adaptive threshold down (their RSS then stays at a step's
// peak). Returns false if the C library refused either.
bool keep_freed_memory_in_the_heap();

}  // namespace crossgait::util
