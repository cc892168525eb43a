// The publisher every source shares: stamping, the mount transform, the queue and its counters.
#include "drivers/sample_publisher.hpp"

#include <vector>

#include <gtest/gtest.h>

#include "drivers/named_counters.hpp"
#include "tracking/camera.hpp"

namespace vset::drivers {
namespace {

tracking::TrackingSample at(double x) {
    tracking::TrackingSample s;
    s.pose.position = {x, 0.0, 0.0};
    return s;
}

TEST(SamplePublisher, StampsArrivalMinusLatencyAndCountsInOrder) {
    SamplePublisher p({Duration{2'000'000}, std::nullopt}, {});
    p.publish(at(1), MonoInstant{10'000'000});
    p.publish(at(2), MonoInstant{20'000'000});
    std::vector<tracking::TrackingSample> out;
    p.drain(out);
    ASSERT_EQ(out.size(), 2u);
    EXPECT_EQ(out[0].t.ns, 8'000'000);
    EXPECT_EQ(out[0].received.ns, 10'000'000);
    EXPECT_EQ(out[1].sequence, out[0].sequence + 1);
    SourceHealth h;
    p.fill_health(h);
    EXPECT_EQ(h.samples_accepted, 2u);
    EXPECT_EQ(h.last_sample.ns, 20'000'000);
    EXPECT_EQ(h.queue_overflows, 0u);
}

// A "lost" sample reaches the field loop (fusion must know the source saw nothing at t) but is
// not an accepted measurement, and does not make the source look fresh.
TEST(SamplePublisher, LostSamplesAreDeliveredButNotAccepted) {
    SamplePublisher p({}, {});
    p.publish(at(1), MonoInstant{10'000'000});
    tracking::TrackingSample lost = at(0);
    lost.lost = "too few points";
    p.publish(lost, MonoInstant{20'000'000}, MonoInstant{19'000'000});
    std::vector<tracking::TrackingSample> out;
    p.drain(out);
    ASSERT_EQ(out.size(), 2u);
    EXPECT_STREQ(out[1].lost, "too few points");
    EXPECT_EQ(out[1].t.ns, 19'000'000);
    SourceHealth h;
    p.fill_health(h);
    EXPECT_EQ(h.samples_accepted, 1u);
    EXPECT_EQ(h.last_sample.ns, 10'000'000);
}

TEST(SamplePublisher, TheDevicesOwnTimestampWinsOverArrival) {
    SamplePublisher p({Duration{1'000'000}, Rational{50, 1}}, {});
    p.publish(at(1), MonoInstant{30'000'000}, MonoInstant{25'000'000});
    std::vector<tracking::TrackingSample> out;
    p.drain(out);
    ASSERT_EQ(out.size(), 1u);
    EXPECT_EQ(out[0].t.ns, 24'000'000);  // device time minus latency; no grid involved
    EXPECT_EQ(out[0].received.ns, 30'000'000);
}

TEST(SamplePublisher, AppliesTheMountTransform) {
    tracking::MountTransform m;
    m.base.position = {0.0, 0.0, 1.5};
    m.base.orientation = tracking::orientation_from_ptr({tracking::deg_to_rad(90.0), 0.0, 0.0});
    SamplePublisher p({}, m);
    p.publish(at(0), MonoInstant{1});
    tracking::TrackingSample y = at(0);
    y.pose.position = {0.0, 2.0, 0.0};  // 2 m ahead of the device: +X in the studio
    p.publish(y, MonoInstant{2});
    std::vector<tracking::TrackingSample> out;
    p.drain(out);
    ASSERT_EQ(out.size(), 2u);
    EXPECT_NEAR(out[0].pose.position.z, 1.5, 1e-12);
    EXPECT_NEAR(out[1].pose.position.x, 2.0, 1e-12);
    EXPECT_NEAR(out[1].pose.position.y, 0.0, 1e-12);
    EXPECT_NEAR(out[1].pose.position.z, 1.5, 1e-12);
}

TEST(SamplePublisher, OverflowIsCountedNotSilent) {
    SamplePublisher p({}, {});
    const std::size_t n = SamplePublisher::kQueueCapacity + 10;
    for (std::size_t i = 0; i < n; ++i) {
        p.publish(at(static_cast<double>(i)), MonoInstant{static_cast<std::int64_t>(i + 1)});
    }
    std::vector<tracking::TrackingSample> out;
    p.drain(out);
    SourceHealth h;
    p.fill_health(h);
    EXPECT_EQ(h.samples_accepted, n);
    EXPECT_EQ(out.size() + h.queue_overflows, n);
    EXPECT_GE(h.queue_overflows, 10u);
}

TEST(NamedCounters, ReportsOnlyWhatHappenedUnderItsName) {
    enum class E { a, b, c };
    NamedCounters c{"first", "second", "third"};
    c.add(E::a);
    c.add(E::c, 5);
    std::map<std::string, std::uint64_t> m;
    c.fill(m);
    EXPECT_EQ(m.size(), 2u);
    EXPECT_EQ(m["first"], 1u);
    EXPECT_EQ(m["third"], 5u);
    EXPECT_EQ(c.value(E::b), 0u);
}

}  // namespace
}  // namespace vset::drivers
