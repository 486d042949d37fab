// Broken invariants against bad input (Drake's DRAKE_DEMAND against DRAKE_THROW_UNLESS).
//
// Bad input -- a file, a message, a config value, a caller's argument that came from outside --
// is an exception of the module's error type, which the caller can catch and report. A broken
// invariant is a bug in crossgait: state that cannot arise from any input. Catching it would hide
// the bug behind a fallback, so CROSSGAIT_DEMAND prints where it broke and aborts (a core dump
// for the report).
#pragma once

#include <cstdio>
#include <cstdlib>

namespace crossgait::util {

[[noreturn]] inline void invariant_broken(const char* condition, const char* detail, const char* file, int line) {
  std::fprintf(stderr, "%s:%d: crossgait: broken invariant: %s%s%s\nThis is a bug in crossgait; please report it "
               "with this message.\n", file, line, condition, detail[0] ? ": " : "", detail);
  std::fflush(stderr);
  std::abort();
}

}  // namespace crossgait::util

// Aborts with the file, the line, the condition and `detail` (a string literal) unless `condition`.
#define CROSSGAIT_DEMAND(condition, detail)                                          \
  do {                                                                               \
    if (!(condition)) ::crossgait::util::invariant_broken(#condition, detail, __FILE__, __LINE__); \
  } while (false)
