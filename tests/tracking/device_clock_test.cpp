// Device clocks on host time: counters widened across wraps, and the offset-and-skew fit against
// a simulated device clock with a known offset and skew and a one-sided, exponentially
// distributed receive delay (the ground truth is the host instant of each device tick).
#include "tracking/device_clock.hpp"

#include <cmath>
#include <cstdint>
#include <random>
#include <string>

#include <gtest/gtest.h>

#include "config/reader.hpp"

namespace vset::tracking {
namespace {

// ---------------------------------------------------------------------------------------------
// CounterWidener

TEST(CounterWidener, SixteenBitsOverManyWrapsGiveTheTrueCount) {
    CounterWidener w(16);
    std::int64_t truth = 65000;  // starts near the top: the first wrap comes early
    EXPECT_EQ(w.widen(static_cast<std::uint64_t>(truth)), truth);
    for (int i = 0; i < 100000; ++i) {
        truth += 1000 + (i % 7) * 3000;  // steps up to 19000, all under half the range
        ASSERT_EQ(w.widen(static_cast<std::uint64_t>(truth) & 0xFFFF), truth) << i;
    }
    EXPECT_EQ(w.wraps(), static_cast<std::uint64_t>(truth / 65536));
    EXPECT_EQ(w.reversals(), 0u);
}

TEST(CounterWidener, ThirtyTwoAndEightBitWrapsAndOnlyTheLowBitsCount) {
    CounterWidener w32(32);
    std::int64_t truth = 0xFFFF'F000;
    w32.widen(static_cast<std::uint64_t>(truth));
    for (int i = 0; i < 50; ++i) {
        truth += 0x7000'0000;  // 1.75 G: just under half of 2^32
        ASSERT_EQ(w32.widen(static_cast<std::uint64_t>(truth) & 0xFFFF'FFFF), truth);
    }
    EXPECT_EQ(w32.wraps(), static_cast<std::uint64_t>(truth >> 32));
    CounterWidener w8(8);
    EXPECT_EQ(w8.widen(0xAB'FE), 0xFE);  // high bits ignored
    EXPECT_EQ(w8.widen(0x12'03), 0x103);
    EXPECT_EQ(w8.wraps(), 1u);
}

TEST(CounterWidener, SmallStepsBackAreReversalsNotWraps) {
    CounterWidener w(16);
    EXPECT_EQ(w.widen(100), 100);
    EXPECT_EQ(w.widen(105), 105);
    EXPECT_EQ(w.widen(103), 103);  // back by 2: not a wrap forward by 65534
    EXPECT_TRUE(w.last_reversed());
    EXPECT_EQ(w.widen(110), 110);
    EXPECT_FALSE(w.last_reversed());
    // Back across the wrap point: 65530 -> 2 is forward (a wrap), 2 -> 65534 is back by 4.
    CounterWidener v(16);
    v.widen(65530);
    EXPECT_EQ(v.widen(2), 65538);
    EXPECT_EQ(v.widen(65534), 65534);
    EXPECT_EQ(v.wraps(), 1u);
    EXPECT_EQ(v.reversals(), 1u);
    EXPECT_EQ(w.reversals(), 1u);
    EXPECT_EQ(w.wraps(), 0u);
}

TEST(CounterWidener, AForwardJumpOfMoreThanHalfTheRangeIsTakenAsAStepBack) {
    CounterWidener w(16);
    w.widen(0);
    EXPECT_EQ(w.widen(40000), 40000 - 65536);  // ambiguous: the nearer reading is 25536 back
    EXPECT_TRUE(w.last_reversed());
    CounterWidener half(16);
    half.widen(0);
    EXPECT_EQ(half.widen(32768), -32768);  // exactly half the range: also back
    EXPECT_TRUE(half.last_reversed());
}

TEST(CounterWidener, SixtyFourBitsWrapInTwosComplementAndRestartStartsOver) {
    CounterWidener w(64);
    EXPECT_EQ(w.widen(0xFFFF'FFFF'FFFF'FFF0ULL), -16);
    EXPECT_EQ(w.widen(0x10), 16);
    EXPECT_EQ(w.wraps(), 1u);
    w.restart();
    EXPECT_EQ(w.widen(5), 5);
    EXPECT_THROW(CounterWidener(7), std::invalid_argument);
    EXPECT_THROW(CounterWidener(65), std::invalid_argument);
}

// ---------------------------------------------------------------------------------------------
// DeviceClockMap against a simulated device

// A device clock: tick n happens at host instant host0 + (n - tick0) / rate / (1 + skew).
struct SimDevice {
    Rational rate{1'000'000'000, 1};
    double skew_ppm = 0.0;  // + : the device runs fast
    std::int64_t tick0 = 0;
    std::int64_t host0 = 100'000'000'000'000;  // about a day of uptime

    MonoInstant host_of(std::int64_t tick) const {
        const long double dev_ns = static_cast<long double>(tick - tick0) * 1e9L * static_cast<long double>(rate.den) /
                                   static_cast<long double>(rate.num);
        return MonoInstant{host0 + std::llround(dev_ns / (1.0L + static_cast<long double>(skew_ppm) * 1e-6L))};
    }
};

// One-sided receive delays: exponential with the given mean.
class Delays {
public:
    explicit Delays(double mean_ns, std::uint64_t seed = 1) : rng_(seed), exp_(1.0 / mean_ns) {}
    Duration next() { return Duration{std::llround(exp_(rng_))}; }

private:
    std::mt19937_64 rng_;
    std::exponential_distribution<double> exp_;
};

// Feeds one sample; checks the output is never after the receive time; returns the error
// against the truth (ns).
std::int64_t feed(DeviceClockMap& m, std::int64_t ticks, MonoInstant truth, MonoInstant received) {
    const MonoInstant got = m.map(ticks, received);
    EXPECT_LE(got.ns, received.ns);
    return got.ns - truth.ns;
}

constexpr std::int64_t kMs = 1'000'000;
constexpr std::int64_t kUs = 1'000;

// 100 Hz samples from a nanosecond device clock, 1 ms mean delay: after 10 s of warm-up the
// mapped instant is within 20 us of the truth and the skew within 2 ppm.
class Skewed : public ::testing::TestWithParam<double> {};

TEST_P(Skewed, MappedInstantsFollowTheTruthUnderOneSidedJitter) {
    SimDevice dev;
    dev.skew_ppm = GetParam();
    dev.tick0 = -123'456'789'012'345;  // any origin
    DeviceClockMap m{DeviceClockSettings{}};
    Delays delay(1.0 * kMs);
    std::int64_t worst = 0;
    for (std::int64_t k = 0; k < 6000; ++k) {
        const std::int64_t tick = dev.tick0 + k * 10 * kMs;
        const MonoInstant truth = dev.host_of(tick);
        const std::int64_t e = feed(m, tick, truth, truth + delay.next());
        if (k >= 1000) {
            worst = std::max(worst, std::abs(e));
        }
    }
    EXPECT_LT(worst, 20 * kUs);
    EXPECT_TRUE(m.fit().fitted);
    EXPECT_NEAR(m.fit().skew_ppm, dev.skew_ppm, 2.0);
    EXPECT_EQ(m.counters().resets(), 0u);
    EXPECT_EQ(m.counters().samples, 6000u);
    // The residual spread is the jitter: the 1 ms mean above the envelope (a 256-sample average:
    // sigma 63 us), with a peak of several times that.
    EXPECT_GT(m.fit().residual_mean.ns, 750 * kUs);
    EXPECT_LT(m.fit().residual_mean.ns, 1250 * kUs);
    EXPECT_GT(m.fit().residual_max.ns, 3 * kMs);
    EXPECT_LT(m.fit().residual_max.ns, 20 * kMs);
}

INSTANTIATE_TEST_SUITE_P(Ppm, Skewed, ::testing::Values(-100.0, 0.0, 37.5, 100.0));

TEST(DeviceClockMap, BeforeTheFitTheOffsetIsTheLeastDelaySeen) {
    SimDevice dev;
    DeviceClockMap m{DeviceClockSettings{}};
    // Delays 5, 3, 7 ms, 100 ms apart (each in its own slot): the offset follows the least so far.
    const auto at = [&](std::int64_t ms, std::int64_t delay_ms) {
        return m.map(ms * kMs, dev.host_of(ms * kMs) + Duration{delay_ms * kMs}) - dev.host_of(ms * kMs);
    };
    EXPECT_EQ(at(0, 5), Duration{5 * kMs});
    EXPECT_EQ(at(100, 3), Duration{3 * kMs});
    EXPECT_EQ(at(200, 7), Duration{3 * kMs});
    EXPECT_FALSE(m.fit().fitted);
    EXPECT_EQ(m.fit().points, 3u);
}

TEST(DeviceClockMap, ExactRationalTickRate) {
    // A field counter: 60000/1001 ticks per second, one sample per tick, -80 ppm.
    SimDevice dev;
    dev.rate = Rational{60000, 1001};
    dev.skew_ppm = -80.0;
    DeviceClockSettings s;
    s.ticks_per_second = dev.rate;
    DeviceClockMap m(s);
    Delays delay(1.0 * kMs, 7);
    std::int64_t worst = 0;
    for (std::int64_t k = 0; k < 3600; ++k) {
        const std::int64_t e = feed(m, k, dev.host_of(k), dev.host_of(k) + delay.next());
        if (k >= 900) {
            worst = std::max(worst, std::abs(e));
        }
    }
    EXPECT_LT(worst, 20 * kUs);
    EXPECT_NEAR(m.fit().skew_ppm, -80.0, 2.0);
}

// A counter of `bits` at `hz`, sampled every `every` ticks, through the widener.
struct WrapRun {
    std::int64_t worst_after_warmup = 0;
    std::uint64_t wraps = 0;
    std::uint64_t resets = 0;
};

WrapRun run_wrapping(unsigned bits, std::int64_t hz, std::int64_t every, std::int64_t samples, double skew_ppm) {
    SimDevice dev;
    dev.rate = Rational{hz, 1};
    dev.skew_ppm = skew_ppm;
    dev.tick0 = 0;
    DeviceClockSettings s;
    s.ticks_per_second = dev.rate;
    DeviceClockMap m(s);
    CounterWidener w(bits);
    Delays delay(1.0 * kMs, 3);
    const std::uint64_t mask = (std::uint64_t{1} << bits) - 1;
    const std::int64_t start = static_cast<std::int64_t>(mask) - 50 * every;  // first wrap early
    WrapRun r;
    for (std::int64_t k = 0; k < samples; ++k) {
        const std::int64_t tick = start + k * every;
        const MonoInstant truth = dev.host_of(tick);
        const std::int64_t widened = w.widen(static_cast<std::uint64_t>(tick) & mask);
        EXPECT_EQ(widened, tick);
        const std::int64_t e = feed(m, widened, truth, truth + delay.next());
        if (k >= 1000) {
            r.worst_after_warmup = std::max(r.worst_after_warmup, std::abs(e));
        }
    }
    r.wraps = w.wraps();
    r.resets = m.counters().resets();
    return r;
}

TEST(DeviceClockMap, SixteenBitCounterOverManyWrapsStaysBounded) {
    // 10 kHz, 16 bits: a wrap every 6.5 s; 100 Hz samples for 150 s.
    const WrapRun r = run_wrapping(16, 10'000, 100, 15'000, 90.0);
    EXPECT_GE(r.wraps, 22u);
    EXPECT_EQ(r.resets, 0u);
    EXPECT_LT(r.worst_after_warmup, 20 * kUs);
}

TEST(DeviceClockMap, ThirtyTwoBitNanosecondCounterOverManyWrapsStaysBounded) {
    // A 32-bit nanosecond counter wraps every 4.3 s; 100 Hz samples for 120 s.
    const WrapRun r = run_wrapping(32, 1'000'000'000, 10'000'000, 12'000, -100.0);
    EXPECT_GE(r.wraps, 27u);
    EXPECT_EQ(r.resets, 0u);
    EXPECT_LT(r.worst_after_warmup, 20 * kUs);
}

// Runs 100 Hz samples with 1 ms jitter, with the device's tick for sample k given by `tick_of`;
// returns the worst error over samples [from, to).
template <typename TickOf>
std::int64_t run(DeviceClockMap& m, const SimDevice& dev, std::int64_t n, TickOf tick_of, std::int64_t from,
                 std::int64_t to, std::uint64_t seed = 5) {
    Delays delay(1.0 * kMs, seed);
    std::int64_t worst = 0;
    for (std::int64_t k = 0; k < n; ++k) {
        // The truth is always the host clock: where the device's clock jumped, its host instant
        // is that of the undisturbed tick.
        const MonoInstant truth = dev.host_of(k * 10 * kMs);
        const std::int64_t e = feed(m, tick_of(k), truth, truth + delay.next());
        if (k >= from && k < to) {
            worst = std::max(worst, std::abs(e));
        }
    }
    return worst;
}

TEST(DeviceClockMap, ADeviceClockResetIsCountedAndTheFitRecovers) {
    SimDevice dev;
    dev.skew_ppm = 60.0;
    DeviceClockMap m{DeviceClockSettings{}};
    // At sample 3000 the device restarts its clock from 0: the host instant of tick t is then
    // dev.host_of(t) + 30 s of host time.
    const std::int64_t worst = run(
        m, dev, 7000, [](std::int64_t k) { return k < 3000 ? k * 10 * kMs : (k - 3000) * 10 * kMs; }, 4500, 7000);
    EXPECT_EQ(m.counters().resets_backwards, 1u);
    EXPECT_EQ(m.counters().resets(), 1u);
    EXPECT_LT(worst, 20 * kUs);  // recovered within 15 s
    EXPECT_NEAR(m.fit().skew_ppm, 60.0, 2.0);
}

TEST(DeviceClockMap, AForwardJumpIsCountedAndTheFitRecovers) {
    SimDevice dev;
    dev.skew_ppm = -40.0;
    DeviceClockMap m{DeviceClockSettings{}};
    // At sample 3000 the device clock leaps 5 s ahead (less than the window span: only the
    // departure below the line can tell).
    const std::int64_t jump = 5'000 * kMs;
    const std::int64_t worst = run(
        m, dev, 7000, [&](std::int64_t k) { return k * 10 * kMs + (k >= 3000 ? jump : 0); }, 4500, 7000);
    EXPECT_EQ(m.counters().resets_jump, 1u);
    EXPECT_EQ(m.counters().resets(), 1u);
    EXPECT_LT(worst, 20 * kUs);
}

TEST(DeviceClockMap, ASixteenBitCounterThatRestartsIsOneReset) {
    // The counter starts again at 0 mid-run; through the widener that is a forward or backward
    // step of up to half the range: either way one reset.
    SimDevice dev;
    dev.rate = Rational{10'000, 1};
    DeviceClockSettings s;
    s.ticks_per_second = dev.rate;
    DeviceClockMap m(s);
    CounterWidener w(16);
    Delays delay(1.0 * kMs, 9);
    std::int64_t worst = 0;
    for (std::int64_t k = 0; k < 5000; ++k) {
        const std::int64_t tick = k < 2017 ? k * 100 : (k - 2017) * 100;
        const MonoInstant truth = dev.host_of(k * 100);
        const std::int64_t e = feed(m, w.widen(static_cast<std::uint64_t>(tick) & 0xFFFF), truth, truth + delay.next());
        if (k >= 3500) {
            worst = std::max(worst, std::abs(e));
        }
    }
    EXPECT_EQ(m.counters().resets(), 1u);
    EXPECT_LT(worst, 20 * kUs);
}

TEST(DeviceClockMap, DuplicateDeviceTimestampsMapToTheSameInstant) {
    SimDevice dev;
    dev.skew_ppm = 25.0;
    DeviceClockMap m{DeviceClockSettings{}};
    Delays delay(1.0 * kMs, 11);
    std::int64_t worst = 0;
    for (std::int64_t k = 0; k < 4000; ++k) {
        const std::int64_t tick = k * 10 * kMs;
        const MonoInstant truth = dev.host_of(tick);
        const MonoInstant r1 = truth + delay.next();
        const MonoInstant first = m.map(tick, r1);
        // The same report again, later (a repeated datagram, a device that re-sends).
        const MonoInstant second = m.map(tick, r1 + delay.next());
        EXPECT_EQ(second, first) << k;
        if (k >= 1000) {
            worst = std::max(worst, std::abs(first.ns - truth.ns));
        }
    }
    EXPECT_LT(worst, 20 * kUs);
    EXPECT_EQ(m.counters().resets(), 0u);
    EXPECT_EQ(m.counters().reordered, 0u);
}

TEST(DeviceClockMap, ZeroIntervalsOnEitherClock) {
    SimDevice dev;
    DeviceClockMap m{DeviceClockSettings{}};
    Delays delay(1.0 * kMs, 13);
    std::int64_t worst = 0;
    for (std::int64_t k = 0; k < 4000; k += 2) {
        // Two reports read at one instant (host dt = 0): both stamped when the second arrived.
        const MonoInstant t0 = dev.host_of(k * 10 * kMs);
        const MonoInstant t1 = dev.host_of((k + 1) * 10 * kMs);
        const MonoInstant r = t1 + delay.next();
        const std::int64_t e0 = feed(m, k * 10 * kMs, t0, r);
        const std::int64_t e1 = feed(m, (k + 1) * 10 * kMs, t1, r);
        if (k >= 1000) {
            worst = std::max({worst, std::abs(e0), std::abs(e1)});
        }
    }
    EXPECT_LT(worst, 20 * kUs);
    // The very same pair again and again (device dt = 0 and host dt = 0): the same answer.
    const MonoInstant r = dev.host_of(4000 * 10 * kMs) + Duration{kMs};
    const MonoInstant once = m.map(4000 * 10 * kMs, r);
    for (int i = 0; i < 10; ++i) {
        EXPECT_EQ(m.map(4000 * 10 * kMs, r), once);
    }
    EXPECT_EQ(m.counters().resets(), 0u);
}

TEST(DeviceClockMap, AGapOfHoursResetsOnceAndTheFitIsValidAgain) {
    // A 16-bit 10 kHz counter aliases across a 3 h gap: the host side says it was a gap.
    SimDevice dev;
    dev.rate = Rational{10'000, 1};
    dev.skew_ppm = 100.0;
    DeviceClockSettings s;
    s.ticks_per_second = dev.rate;
    DeviceClockMap m(s);
    CounterWidener w(16);
    Delays delay(1.0 * kMs, 17);
    const std::int64_t gap_ticks = 3LL * 3600 * 10'000 + 1234;
    std::int64_t worst = 0;
    for (std::int64_t k = 0; k < 6000; ++k) {
        const std::int64_t tick = k * 100 + (k >= 3000 ? gap_ticks : 0);
        const MonoInstant truth = dev.host_of(tick);
        const std::int64_t e = feed(m, w.widen(static_cast<std::uint64_t>(tick) & 0xFFFF), truth, truth + delay.next());
        if (k >= 4500) {
            worst = std::max(worst, std::abs(e));
        }
    }
    EXPECT_EQ(m.counters().resets_gap, 1u);
    EXPECT_EQ(m.counters().resets(), 1u);
    EXPECT_TRUE(m.fit().fitted);
    EXPECT_TRUE(std::isfinite(m.fit().skew_ppm));
    EXPECT_NEAR(m.fit().skew_ppm, 100.0, 2.0);
    EXPECT_LT(worst, 20 * kUs);
}

TEST(DeviceClockMap, BurstsOfLateArrivalsLeaveTheFitAlone) {
    // Every 5 s the reader stalls for 300 ms: 30 samples arrive late, the first by 300 ms, the
    // last by 10 ms. Their device times still place them exactly.
    SimDevice dev;
    dev.skew_ppm = -70.0;
    DeviceClockMap m{DeviceClockSettings{}};
    Delays delay(1.0 * kMs, 19);
    std::int64_t worst = 0, worst_in_burst = 0;
    for (std::int64_t k = 0; k < 6000; ++k) {
        const std::int64_t tick = k * 10 * kMs;
        const MonoInstant truth = dev.host_of(tick);
        const std::int64_t in_burst = k % 500;  // 0..29: the stall
        const Duration stall{in_burst < 30 ? (30 - in_burst) * 10 * kMs : 0};
        const std::int64_t e = feed(m, tick, truth, truth + stall + delay.next());
        if (k >= 1000) {
            worst = std::max(worst, std::abs(e));
            if (in_burst < 30) {
                worst_in_burst = std::max(worst_in_burst, std::abs(e));
            }
        }
    }
    EXPECT_EQ(m.counters().resets(), 0u);
    EXPECT_LT(worst, 20 * kUs);
    EXPECT_LT(worst_in_burst, 20 * kUs);
}

TEST(DeviceClockMap, AStepInTheDelayFloorIsFollowedAfterPersist) {
    // From sample 3000 every arrival is 200 ms later than before (the path changed, or the
    // device's clock stepped back by less than a sample period): after `persist` the fit resets
    // and the map follows the new floor.
    SimDevice dev;
    DeviceClockMap m{DeviceClockSettings{}};
    Delays delay(1.0 * kMs, 23);
    std::int64_t worst = 0;
    for (std::int64_t k = 0; k < 6000; ++k) {
        const std::int64_t tick = k * 10 * kMs;
        const MonoInstant floor = dev.host_of(tick) + Duration{k >= 3000 ? 200 * kMs : 0};
        const std::int64_t e = feed(m, tick, floor, floor + delay.next());
        if (k >= 4500) {
            worst = std::max(worst, std::abs(e));
        }
    }
    EXPECT_EQ(m.counters().resets_jump, 1u);
    EXPECT_LT(worst, 20 * kUs);
}

TEST(DeviceClockMap, ASlightlyEarlierDeviceTimeIsReorderedNotAReset) {
    SimDevice dev;
    DeviceClockMap m{DeviceClockSettings{}};
    Delays delay(1.0 * kMs, 29);
    for (std::int64_t k = 0; k < 2000; ++k) {
        const std::int64_t tick = k * 10 * kMs;
        m.map(tick, dev.host_of(tick) + delay.next());
    }
    // A report 2 ms older than the newest arrives late.
    const std::int64_t old_tick = 1999 * 10 * kMs - 2 * kMs;
    const MonoInstant got = m.map(old_tick, dev.host_of(1999 * 10 * kMs) + Duration{5 * kMs});
    EXPECT_LT(std::abs(got.ns - dev.host_of(old_tick).ns), 20 * kUs);
    EXPECT_EQ(m.counters().reordered, 1u);
    EXPECT_EQ(m.counters().resets(), 0u);
}

TEST(DeviceClockMap, SkewBeyondTheBoundIsRejected) {
    // A device 3000 ppm fast against a 500 ppm bound: the fit never reports more than the bound,
    // says it was limited, and never maps into the future.
    SimDevice dev;
    dev.skew_ppm = 3000.0;
    DeviceClockMap m{DeviceClockSettings{}};
    Delays delay(1.0 * kMs, 31);
    for (std::int64_t k = 0; k < 4000; ++k) {
        const std::int64_t tick = k * 10 * kMs;
        feed(m, tick, dev.host_of(tick), dev.host_of(tick) + delay.next());
        ASSERT_LE(std::abs(m.fit().skew_ppm), 500.0 * 1.001);
    }
    EXPECT_GT(m.counters().skew_limited, 0u);
    // Slow by as much: the line falls behind until the points depart above it and it resets.
    dev.skew_ppm = -3000.0;
    DeviceClockMap slow{DeviceClockSettings{}};
    for (std::int64_t k = 0; k < 4000; ++k) {
        const std::int64_t tick = k * 10 * kMs;
        feed(slow, tick, dev.host_of(tick), dev.host_of(tick) + delay.next());
        ASSERT_LE(std::abs(slow.fit().skew_ppm), 500.0 * 1.001);
    }
    EXPECT_GT(slow.counters().skew_limited, 0u);
    EXPECT_GT(slow.counters().resets_jump, 0u);
    // Bounds outside what a crystal does are refused.
    DeviceClockSettings s;
    s.max_skew_ppm = 20000.0;
    EXPECT_THROW(DeviceClockMap{s}, std::invalid_argument);
    s.max_skew_ppm = 500.0;
    s.ticks_per_second = Rational{1, 1LL << 40};
    EXPECT_THROW(DeviceClockMap{s}, std::invalid_argument);
}

TEST(DeviceClockMap, ATighterBoundStillFollowsASkewInsideIt) {
    SimDevice dev;
    dev.skew_ppm = 40.0;
    DeviceClockSettings s;
    s.max_skew_ppm = 50.0;
    DeviceClockMap m(s);
    const std::int64_t worst = run(
        m, dev, 5000, [](std::int64_t k) { return k * 10 * kMs; }, 1000, 5000);
    EXPECT_LT(worst, 20 * kUs);
    EXPECT_NEAR(m.fit().skew_ppm, 40.0, 2.0);
}

TEST(DeviceClockMap, ExtremeDeviceTimesAreJumpsNotOverflows) {
    SimDevice dev;
    DeviceClockMap m{DeviceClockSettings{}};
    for (std::int64_t k = 0; k < 100; ++k) {
        m.map(k * 10 * kMs, dev.host_of(k * 10 * kMs));
    }
    const MonoInstant r = dev.host_of(100 * 10 * kMs);
    EXPECT_EQ(m.map(INT64_MAX, r), r);
    EXPECT_EQ(m.map(INT64_MIN, r + Duration{kMs}), r + Duration{kMs});
    EXPECT_EQ(m.counters().resets(), 2u);
    // A slow tick rate and the largest ticks: 128-bit conversion, no overflow.
    DeviceClockSettings s;
    s.ticks_per_second = Rational{1, 1LL << 31};
    DeviceClockMap slow(s);
    EXPECT_EQ(slow.map(INT64_MIN, r), r);
    EXPECT_EQ(slow.map(INT64_MAX, r + Duration{kMs}), r + Duration{kMs});
    EXPECT_EQ(slow.counters().resets(), 1u);
}

TEST(DeviceClockMap, RestartForgetsTheFitWithoutCountingAReset) {
    SimDevice dev;
    dev.skew_ppm = 50.0;
    DeviceClockMap m{DeviceClockSettings{}};
    run(
        m, dev, 2000, [](std::int64_t k) { return k * 10 * kMs; }, 0, 0);
    m.restart();
    const MonoInstant r = dev.host_of(0) + Duration{kMs};
    EXPECT_EQ(m.map(-777, r), r);  // a new run: its first sample is taken at its arrival
    EXPECT_EQ(m.counters().resets(), 0u);
    EXPECT_NEAR(m.fit().skew_ppm, 50.0, 2.0);  // kept as the prior
}

TEST(DeviceClockHealth, EventsByReasonAndTheSkew) {
    SimDevice dev;
    dev.skew_ppm = 30.0;
    DeviceClockMap m{DeviceClockSettings{}};
    run(
        m, dev, 3000, [](std::int64_t k) { return k < 1500 ? k * 10 * kMs : (k - 1500) * 10 * kMs; }, 0, 0);
    DeviceClockHealth h;
    h.store(m);
    std::map<std::string, std::uint64_t> ev;
    h.fill(ev);
    EXPECT_EQ(ev.at("device clock resets"), 1u);
    EXPECT_EQ(ev.at("device clock steps back"), 1u);
    EXPECT_EQ(ev.count("device clock jumps"), 0u);
    EXPECT_NEAR(h.skew_ppm(), 30.0, 2.0);
    EXPECT_TRUE(h.fitted());
}

TEST(DeviceClockConfig, LimitsAreReadAndChecked) {
    auto doc = config::Document::parse_string("max_skew_ppm = 200\njump_ms = 50\n", "c.toml");
    auto t = doc->root();
    DeviceClockSettings s;
    device_clock_limits_from(t, s);
    t.finish();
    EXPECT_EQ(s.max_skew_ppm, 200.0);
    EXPECT_EQ(s.jump_threshold, Duration{50 * kMs});
    auto bad = config::Document::parse_string("max_skew_ppm = 50000\n", "c.toml");
    auto b = bad->root();
    try {
        device_clock_limits_from(b, s);
        FAIL() << "accepted 50000 ppm";
    } catch (const config::ConfigError& e) {
        EXPECT_EQ(e.key, "max_skew_ppm");
    }
}

}  // namespace
}  // namespace vset::tracking
