#include "core/time.hpp"

#include <gtest/gtest.h>

#include <cstdint>

namespace vset {
namespace {

TEST(Rational, NormalisesAndPrints) {
    const Rational r = Rational::make(120000, 2002);
    EXPECT_EQ(r.num, 60000);
    EXPECT_EQ(r.den, 1001);
    EXPECT_EQ(r.str(), "60000/1001");
    EXPECT_EQ(Rational::make(50, 1).str(), "50");
    EXPECT_EQ(Rational::make(3, -6), (Rational{-1, 2}));
    EXPECT_THROW(Rational::make(1, 0), std::invalid_argument);
}

TEST(Rational, ParsesRatesExactly) {
    EXPECT_EQ(parse_rate("59.94"), (Rational{60000, 1001}));
    EXPECT_EQ(parse_rate("29.97"), (Rational{30000, 1001}));
    EXPECT_EQ(parse_rate("23.976"), (Rational{24000, 1001}));
    EXPECT_EQ(parse_rate("50"), (Rational{50, 1}));
    EXPECT_EQ(parse_rate("60000/1001"), (Rational{60000, 1001}));
    for (const char* bad : {"", "59.9", "abc", "0", "-50", "60000/0", "1/", "/2", "50x", "60000/1001/2"}) {
        EXPECT_THROW(parse_rate(bad), std::invalid_argument) << bad;
    }
}

TEST(TickClock, FieldInstantsAreExact) {
    const TickClock c(Rational{60000, 1001});
    EXPECT_EQ(c.instant_ns(0), 0);
    // 1001/60000 s = 16 683 333.33 ns, rounded down.
    EXPECT_EQ(c.instant_ns(1), 16'683'333);
    EXPECT_EQ(c.instant_ns(3), 50'050'000);  // 3 * 1001 / 60000 s = 0.05005 s exactly
    EXPECT_EQ(c.instant_ns(60000), 1001LL * 1'000'000'000);
    EXPECT_EQ(c.instant_ns(-1), -16'683'334);  // floor, also before the epoch
}

TEST(TickClock, AYearOfFieldsHasNoDrift) {
    const TickClock c(Rational{60000, 1001});
    // 365 days of fields at 59.94: the count is not whole, take the field at or after one year.
    const std::int64_t year_ns = 365LL * 86400 * 1'000'000'000;
    const std::int64_t n = c.first_tick_at_or_after(year_ns);
    // Exact: n * 1001 / 60000 s with integer maths must stay within one field of the year and
    // agree to the nanosecond with the closed form.
    const int128 exact = static_cast<int128>(n) * 1001 * 1'000'000'000 / 60000;
    EXPECT_EQ(c.instant_ns(n), static_cast<std::int64_t>(exact));
    EXPECT_GE(c.instant_ns(n), year_ns);
    EXPECT_LT(c.instant_ns(n - 1), year_ns);
    // Accumulating a rounded period drifts: int(1e9/59.94) ns per field is off by milliseconds.
    const std::int64_t accumulated = n * static_cast<std::int64_t>(1e9 / 59.94);
    EXPECT_GT(std::llabs(accumulated - c.instant_ns(n)), 1'000'000);
}

TEST(TickClock, TickSearchIsConsistentAroundBoundaries) {
    for (const Rational rate : {Rational{60000, 1001}, Rational{50, 1}, Rational{24000, 1001}, Rational{30000, 1001}}) {
        const TickClock c(rate);
        for (std::int64_t n : {0LL, 1LL, 2LL, 1000LL, 123456789LL, -5LL}) {
            const std::int64_t t = c.instant_ns(n);
            EXPECT_EQ(c.last_tick_at_or_before(t), n);
            EXPECT_EQ(c.first_tick_at_or_after(t), n);
            EXPECT_EQ(c.last_tick_at_or_before(t - 1), n - 1);
            EXPECT_EQ(c.first_tick_at_or_after(t + 1), n + 1);
        }
    }
}

TEST(TickClock, NominalPeriod) {
    EXPECT_EQ(TickClock(Rational{60000, 1001}).nominal_period().ns, 16'683'333);
    EXPECT_EQ(TickClock(Rational{50, 1}).nominal_period().ns, 20'000'000);
}

TEST(Instant, ArithmeticKeepsTheClock) {
    const MonoInstant a{1000};
    const MonoInstant b = a + Duration{500};
    EXPECT_EQ((b - a).ns, 500);
    EXPECT_LT(a, b);
    EXPECT_GT(now_monotonic().ns, 0);
}

}  // namespace
}  // namespace vset
