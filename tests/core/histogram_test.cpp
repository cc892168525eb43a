#include "core/histogram.hpp"

#include <gtest/gtest.h>

#include "core/log.hpp"

namespace vset {
namespace {

TEST(DurationHistogram, PercentilesOfAKnownSet) {
    DurationHistogram h(Duration{1000}, Duration{1'000'000});
    for (int i = 1; i <= 100; ++i) {
        h.record(Duration{i * 1000 - 1});  // 999, 1999, ..., 99999 ns: one per bin
    }
    EXPECT_EQ(h.count(), 100u);
    EXPECT_EQ(h.percentile(50).ns, 50'000);
    EXPECT_EQ(h.percentile(99).ns, 99'000);
    EXPECT_EQ(h.percentile(100).ns, 99'999);  // capped by the true maximum
    EXPECT_EQ(h.max().ns, 99'999);
    EXPECT_EQ(h.mean().ns, 50'499);
}

TEST(DurationHistogram, OverflowAndEmpty) {
    DurationHistogram h(Duration{1000}, Duration{10'000});
    EXPECT_EQ(h.percentile(50).ns, 0);
    h.record(Duration{5'000'000});
    h.record(Duration{-5});  // a clock step backwards counts as zero, never as a wrapped index
    EXPECT_EQ(h.percentile(100).ns, 5'000'000);
    EXPECT_EQ(h.percentile(10).ns, 1000);
    h.clear();
    EXPECT_EQ(h.count(), 0u);
    EXPECT_THROW(DurationHistogram(Duration{0}, Duration{10}), std::invalid_argument);
}

TEST(RateLimit, AllowsOnePerIntervalAndCountsTheRest) {
    log::RateLimit limit(Duration::from_seconds(3600));
    std::uint64_t suppressed = 99;
    EXPECT_TRUE(limit.allow(suppressed));
    EXPECT_EQ(suppressed, 0u);
    for (int i = 0; i < 5; ++i) {
        EXPECT_FALSE(limit.allow(suppressed));
    }
    log::RateLimit open(Duration{0});
    EXPECT_TRUE(open.allow(suppressed));
    EXPECT_TRUE(open.allow(suppressed));
}

}  // namespace
}  // namespace vset
