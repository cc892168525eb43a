#include "tracking/arrival_dejitter.hpp"

#include <gtest/gtest.h>

#include <random>

namespace vset::tracking {
namespace {

const Rational kRate{60000, 1001};
const TickClock kClock(kRate);

// A device sending sample k at its grid instant (plus a fixed phase); arrivals are late by a
// one-sided random delay, mostly small, now and then milliseconds.
struct Device {
    std::int64_t phase_ns = 3'210'000;
    double ppm = 0.0;  // device clock error
    std::mt19937_64 rng{7};
    std::int64_t instant(std::int64_t k) const {
        return phase_ns + static_cast<std::int64_t>(static_cast<double>(kClock.instant_ns(k)) * (1.0 + ppm * 1e-6));
    }
    std::int64_t delay() {
        std::exponential_distribution<double> small(1.0 / 150'000.0);
        std::uniform_real_distribution<double> u(0, 1);
        const double d = 40'000 + small(rng) + (u(rng) < 0.03 ? 8'000'000 * u(rng) : 0.0);
        return static_cast<std::int64_t>(d);
    }
};

TEST(ArrivalDejitter, LateArrivalsAreStampedOnTheDevicesGrid) {
    Device dev;
    ArrivalDejitter dj(kRate);
    double worst_raw = 0;
    double worst = 0;
    for (std::int64_t k = 0; k < 3000; ++k) {
        const std::int64_t arrival = dev.instant(k) + dev.delay();
        const MonoInstant t = dj.stamp(MonoInstant{arrival});
        if (k >= static_cast<std::int64_t>(ArrivalDejitter::kWindow)) {  // once a window has been seen
            // The grid sits at the earliest arrivals: the true instant plus the minimum delay (40 us).
            worst = std::max(worst, std::abs(static_cast<double>(t.ns - dev.instant(k) - 40'000)));
            worst_raw = std::max(worst_raw, static_cast<double>(arrival - dev.instant(k)));
        }
    }
    EXPECT_GT(worst_raw, 1'000'000);  // the raw arrivals were late by milliseconds
    EXPECT_LT(worst, 60'000);         // the stamps are within 60 us of the grid
    EXPECT_EQ(dj.counters().relocks, 1u);
    EXPECT_GT(dj.counters().late, 0u);  // the multi-millisecond ones were noticed
}

TEST(ArrivalDejitter, DroppedSamplesAndBurstsKeepTheirSlots) {
    Device dev;
    ArrivalDejitter dj(kRate);
    for (std::int64_t k = 0; k < 200; ++k) {
        if (k % 17 == 5 || k == 100 || k == 101) {
            continue;  // lost on the wire
        }
        std::int64_t arrival = dev.instant(k) + 50'000;
        if (k >= 150 && k < 153) {
            arrival = dev.instant(153) + 50'000;  // three arrive together, held up by the sender
        }
        const MonoInstant t = dj.stamp(MonoInstant{arrival});
        // A burst's members cannot be told apart without a sequence number: they share the slot
        // of their arrival; every other sample, before and after, sits exactly on its own slot.
        const std::int64_t slot = (k >= 150 && k < 153) ? 153 : k;
        if (k > 70) {
            EXPECT_NEAR(static_cast<double>(t.ns), static_cast<double>(dev.instant(slot) + 50'000), 2.0) << k;
        }
    }
    EXPECT_EQ(dj.counters().relocks, 1u);
}

TEST(ArrivalDejitter, FollowsADeviceClockThatRunsFastOrSlow) {
    for (const double ppm : {-200.0, 200.0}) {
        Device dev;
        dev.ppm = ppm;
        ArrivalDejitter dj(kRate);
        double worst = 0;
        for (std::int64_t k = 0; k < 20'000; ++k) {  // 5.5 minutes
            const MonoInstant t = dj.stamp(MonoInstant{dev.instant(k) + dev.delay()});
            if (k > 200) {
                worst = std::max(worst, std::abs(static_cast<double>(t.ns - dev.instant(k) - 40'000)));
            }
        }
        // A slow device's grid lags by the drift over one window (200 ppm * 1 s = 0.2 ms) at worst.
        EXPECT_LT(worst, 300'000) << ppm;
        EXPECT_EQ(dj.counters().relocks, 1u) << ppm;
    }
}

TEST(ArrivalDejitter, RelocksAfterAGapOrAJump) {
    ArrivalDejitter dj(kRate);
    std::int64_t t = 1'000'000'000;
    for (int k = 0; k < 100; ++k) {
        dj.stamp(MonoInstant{t + kClock.instant_ns(k)});
    }
    // The device stops for a second, then resumes on a new phase.
    const std::int64_t resume = t + kClock.instant_ns(100) + 1'000'000'000 + 1'234'567;
    const MonoInstant first = dj.stamp(MonoInstant{resume});
    EXPECT_EQ(first.ns, resume);  // nothing better is known yet
    EXPECT_EQ(dj.counters().relocks, 2u);
    const MonoInstant second = dj.stamp(MonoInstant{resume + kClock.instant_ns(1)});
    EXPECT_EQ(second.ns, resume + kClock.instant_ns(1));
    // A clock that jumps backwards re-locks instead of stamping into the past grid.
    const MonoInstant back = dj.stamp(MonoInstant{resume - 5'000'000'000LL});
    EXPECT_EQ(back.ns, resume - 5'000'000'000LL);
    EXPECT_EQ(dj.counters().relocks, 3u);
}

}  // namespace
}  // namespace vset::tracking
