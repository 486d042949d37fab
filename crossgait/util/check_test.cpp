// CROSSGAIT_DEMAND: a broken invariant aborts with the file, the line, the condition and the
// detail; a condition that holds does nothing (and is evaluated once).
#include "crossgait/util/check.h"

#include <gtest/gtest.h>

namespace crossgait::util {
namespace {

TEST(Check, ABrokenInvariantAbortsNamingTheFileLineAndCondition) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  const int tokens = 49;
  EXPECT_DEATH(CROSSGAIT_DEMAND(tokens == 50, "the cache holds the visible tokens"),
               "check_test\\.cpp:[0-9]+: crossgait: broken invariant: tokens == 50: the cache holds the visible "
               "tokens\nThis is a bug in crossgait");
}

TEST(Check, AnInvariantThatHoldsIsEvaluatedOnceAndPasses) {
  int evaluations = 0;
  CROSSGAIT_DEMAND(++evaluations == 1, "");
  EXPECT_EQ(evaluations, 1);
}

}  // namespace
}  // namespace crossgait::util
