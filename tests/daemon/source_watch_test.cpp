// The field loop's per-source health (daemon/source_watch.hpp), driven field by field with
// instants chosen by hand: each transition at the field the rule says, stamped with it.
#include "daemon/source_watch.hpp"

#include <gtest/gtest.h>

namespace vset::daemon {
namespace {

constexpr std::int64_t kPeriodNs = 16'683'333;  // 59.94 Hz

MonoInstant wake(std::int64_t field) {
    return MonoInstant{1'000'000'000 + field * kPeriodNs};
}

// A source that sends one sample per field, received 2 ms before the field wakes, for the
// fields in [from, to).
void feed(SourceHealthWatch& w, std::int64_t from, std::int64_t to) {
    for (std::int64_t f = from; f < to; ++f) {
        w.sample(wake(f) - Duration::from_ms(2), f);
        w.evaluate(f, wake(f));
    }
}

TEST(SourceHealthWatch, WaitsForTheFirstSampleThenIsOkWithoutARecovery) {
    SourceHealthWatch w(Duration::from_ms(100));
    for (std::int64_t f = 0; f < 30; ++f) {
        EXPECT_FALSE(w.evaluate(f, wake(f)));  // no sample: never degraded, still waiting
    }
    EXPECT_EQ(w.health().state, FieldHealthState::waiting);
    w.sample(wake(30) - Duration::from_ms(1), 30);
    EXPECT_TRUE(w.evaluate(30, wake(30)));
    EXPECT_EQ(w.health().state, FieldHealthState::ok);
    EXPECT_EQ(w.health().since_field, 30);
    EXPECT_EQ(w.health().recoveries, 0u);
    EXPECT_EQ(w.health().degradations, 0u);
}

TEST(SourceHealthWatch, DegradedAtTheFirstFieldPastTheThresholdAndRecoveredAtTheFirstFreshSample) {
    SourceHealthWatch w(Duration::from_ms(100));
    feed(w, 0, 10);  // the last sample comes by field 9, received at wake(9) - 2 ms
    // Field 14 is 5 periods + 2 ms = 85.4 ms after it, field 15 102.1 ms: degraded at 15.
    for (std::int64_t f = 10; f < 15; ++f) {
        EXPECT_FALSE(w.evaluate(f, wake(f))) << f;
    }
    EXPECT_TRUE(w.evaluate(15, wake(15)));
    const FieldHealth& h = w.health();
    EXPECT_EQ(h.state, FieldHealthState::degraded);
    EXPECT_EQ(h.last_degraded.field, 15);
    EXPECT_EQ(h.last_degraded.newest_sample_field, 9);
    EXPECT_EQ(h.last_degraded.at.ns, wake(15).ns);
    EXPECT_EQ(h.last_degraded.newest_sample.ns, (wake(9) - Duration::from_ms(2)).ns);
    EXPECT_EQ(h.degradations, 1u);
    for (std::int64_t f = 16; f < 70; ++f) {
        EXPECT_FALSE(w.evaluate(f, wake(f)));  // stays degraded, counted once
    }
    feed(w, 70, 71);
    EXPECT_EQ(h.state, FieldHealthState::ok);
    EXPECT_EQ(h.last_recovered.field, 70);
    EXPECT_EQ(h.last_recovered.newest_sample_field, 70);
    EXPECT_EQ(h.recoveries, 1u);
    EXPECT_EQ(h.longest_outage_fields, 70 - 15);
    EXPECT_EQ(h.since_field, 70);
}

TEST(SourceHealthWatch, ASampleExactlyAtTheThresholdIsStillFresh) {
    SourceHealthWatch w(Duration::from_ms(100));
    w.sample(MonoInstant{1'000'000'000}, 0);
    w.evaluate(0, MonoInstant{1'000'000'000});
    EXPECT_FALSE(w.evaluate(1, MonoInstant{1'100'000'000}));  // 100 ms old: not older than 100 ms
    EXPECT_EQ(w.health().state, FieldHealthState::ok);
    EXPECT_TRUE(w.evaluate(2, MonoInstant{1'100'000'001}));
    EXPECT_EQ(w.health().state, FieldHealthState::degraded);
}

TEST(SourceHealthWatch, AnOlderStampDoesNotMoveTheNewestBack) {
    SourceHealthWatch w(Duration::from_ms(100));
    w.sample(MonoInstant{2'000'000'000}, 5);
    w.sample(MonoInstant{1'500'000'000}, 6);  // a kernel stamp older than the user-space one before it
    EXPECT_EQ(w.health().newest_sample.ns, 2'000'000'000);
    EXPECT_EQ(w.health().newest_sample_field, 5);
}

TEST(SourceHealthWatch, RepeatedOutagesKeepTheLastStampsAndTheLongest) {
    SourceHealthWatch w(Duration::from_ms(50));
    feed(w, 0, 5);
    for (std::int64_t f = 5; f < 40; ++f) {  // a long outage
        w.evaluate(f, wake(f));
    }
    feed(w, 40, 45);
    for (std::int64_t f = 45; f < 55; ++f) {  // a short one
        w.evaluate(f, wake(f));
    }
    feed(w, 55, 60);
    const FieldHealth& h = w.health();
    EXPECT_EQ(h.degradations, 2u);
    EXPECT_EQ(h.recoveries, 2u);
    EXPECT_EQ(h.last_recovered.field, 55);
    EXPECT_EQ(h.last_degraded.newest_sample_field, 44);
    // 50 ms past a sample received 2 ms before field 4's wake: field 7 (52 ms); 44 -> 47.
    EXPECT_EQ(h.last_degraded.field, 47);
    EXPECT_EQ(h.longest_outage_fields, 40 - 7);
}

}  // namespace
}  // namespace vset::daemon
