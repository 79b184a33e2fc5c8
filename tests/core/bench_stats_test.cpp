// The benchmarks' median and /proc/self/status helpers.
#include <gtest/gtest.h>

#include "core/bench_stats.h"
#include "core/error.h"

namespace {

TEST(BenchStats, MedianOfOddAndEvenCounts) {
  EXPECT_DOUBLE_EQ(liftkit::core::median({3.0, 1.0, 2.0}), 2.0);
  EXPECT_DOUBLE_EQ(liftkit::core::median({4.0, 1.0, 3.0, 2.0}), 2.5);
  EXPECT_DOUBLE_EQ(liftkit::core::median({7.0}), 7.0);
  EXPECT_THROW(liftkit::core::median({}), liftkit::InternalError);
}

TEST(BenchStats, ReadsThisProcessMemory) {
  const double rss = liftkit::core::proc_status_mib("VmRSS");
  const double peak = liftkit::core::proc_status_mib("VmHWM");
  EXPECT_GT(rss, 0.5);     // a running test binary holds at least a few MiB
  EXPECT_GE(peak, rss - 1.0);  // the peak is never below the current figure (kB rounding aside)
  EXPECT_EQ(liftkit::core::proc_status_mib("NoSuchField"), 0.0);
}

}  // namespace
