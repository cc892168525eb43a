// The daemon's latency estimation: a source whose configured latency is wrong is found out
// against the reference, reported with its uncertainty, and, when the config asks, corrected.
#include "daemon/latency_monitor.hpp"

#include <cmath>

#include <gtest/gtest.h>

#include "tracking/camera.hpp"

namespace vset::daemon {
namespace {

// Busy pans and tilts: what a camera does on air (sums of sines, several deg/s).
glm::dquat move(double t_s) {
    const double pan = 20.0 * std::sin(0.9 * t_s) + 6.0 * std::sin(2.3 * t_s + 1.0);
    const double tilt = 5.0 * std::sin(1.3 * t_s + 0.4) + 2.0 * std::sin(3.1 * t_s);
    return tracking::orientation_from_ptr({tracking::deg_to_rad(pan), tracking::deg_to_rad(tilt), 0.0});
}

tracking::TrackingSample sample(std::int64_t stamp_ns, double true_s) {
    tracking::TrackingSample s;
    s.t = MonoInstant{stamp_ns};
    s.pose.orientation = move(true_s);
    return s;
}

// Feeds 12 s: the reference (index 0, the grid) at 59.94 Hz on its true instants; the head
// (index 1) at 100 Hz, stamped 7.5 ms later than the instant it describes (its configured latency
// is 7.5 ms short), shifted by any correction the monitor has applied.
void feed(LatencyMonitor& m, double from_s, double to_s) {
    const double field = 1001.0 / 60000.0;
    for (double t = std::ceil(from_s / field) * field; t < to_s; t += field) {
        m.feed(0, sample(std::llround(t * 1e9), t));
    }
    for (double t = std::ceil(from_s * 100.0) / 100.0; t < to_s; t += 0.01) {
        const std::int64_t stamped = std::llround((t + 0.0075) * 1e9) - m.correction(1).ns;
        m.feed(1, sample(stamped, t));
    }
}

TEST(LatencyMonitor, FindsASourcesLatencyAgainstTheReference) {
    LatencySettings ls;
    LatencyMonitor m(ls, {"grid", "head", "lens"}, {Duration{0}, Duration::from_ms(2.0), Duration{0}}, 0,
                     {true, true, false});
    ASSERT_EQ(m.reports().size(), 1u);  // only the head: the reference and a lens-only source are not estimated
    EXPECT_FALSE(m.reports()[0].has_estimate);
    feed(m, 100.0, 112.0);
    m.estimate_all();
    const LatencyReport r = m.reports()[0];
    ASSERT_TRUE(r.has_estimate) << r.why_not;
    EXPECT_EQ(r.source, "head");
    EXPECT_NEAR(r.estimate.latency.ms(), 7.5, 0.2);
    EXPECT_LT(r.estimate.sigma.ms(), 0.2);
    EXPECT_EQ(m.correction(1).ns, 0);  // not asked to apply it
}

TEST(LatencyMonitor, AppliesTheEstimateWhenAskedAndThenMeasuresAgain) {
    LatencySettings ls;
    ls.apply = true;
    ls.apply_below_ms = 0.2;
    LatencyMonitor m(ls, {"grid", "head"}, {Duration{0}, Duration::from_ms(2.0)}, 0, {true, true});
    feed(m, 100.0, 112.0);
    m.estimate_all();
    EXPECT_NEAR(m.correction(1).ms(), 7.5, 0.2);
    EXPECT_NEAR(m.reports()[0].applied.ms(), 7.5, 0.2);
    EXPECT_FALSE(m.reports()[0].has_estimate);  // its stamps changed meaning: measured afresh
    // With the correction in the stamps, what is left is within the estimator's error.
    feed(m, 112.0, 124.0);
    m.estimate_all();
    ASSERT_TRUE(m.reports()[0].has_estimate) << m.reports()[0].why_not;
    EXPECT_LT(std::abs((m.correction(1) + m.reports()[0].estimate.latency).ms() - 7.5), 0.2);
}

TEST(LatencyMonitor, NoMotionIsReportedNotGuessed) {
    LatencyMonitor m({}, {"grid", "head"}, {Duration{0}, Duration{0}}, 0, {true, true});
    for (int k = 0; k < 1200; ++k) {
        tracking::TrackingSample s;
        s.t = MonoInstant{100'000'000'000 + k * 10'000'000LL};
        m.feed(0, s);
        m.feed(1, s);
    }
    m.estimate_all();
    EXPECT_FALSE(m.reports()[0].has_estimate);
    EXPECT_STRNE(m.reports()[0].why_not, "");
    tracking::TrackingSample lost;
    lost.lost = "no grid in view";
    m.feed(0, lost);  // ignored, never a crash
}

}  // namespace
}  // namespace vset::daemon
