#include "tracking/pose_buffer.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

#include <gtest/gtest.h>
#include <glm/gtc/quaternion.hpp>

#include "tracking/camera.hpp"

namespace vset::tracking {
namespace {

using Status = PoseQuery::Status;

constexpr std::int64_t kMs = 1'000'000;

TrackingSample sample(std::int64_t t_ns, glm::dvec3 pos = glm::dvec3(0.0), glm::dquat q = glm::dquat(1, 0, 0, 0),
                      double hfov = 0.5) {
    TrackingSample s;
    s.t = MonoInstant{t_ns};
    s.received = s.t;
    s.pose.position = pos;
    s.pose.orientation = q;
    s.hfov = hfov;
    return s;
}

bool finite_unit(const glm::dquat& q) {
    return std::isfinite(q.w) && std::isfinite(q.x) && std::isfinite(q.y) && std::isfinite(q.z) &&
           std::abs(glm::length(q) - 1.0) < 1e-12;
}

// About half the angle between two rotations, in radians; q and -q are the same rotation.
double rotation_distance(const glm::dquat& a, const glm::dquat& b) {
    return std::min(glm::length(a - b), glm::length(a + b));
}

TEST(PoseBuffer, EmptyBufferReportsEmpty) {
    const PoseBuffer b;
    EXPECT_EQ(b.capacity(), PoseBuffer::kDefaultCapacity);
    EXPECT_EQ(b.newest(), nullptr);
    const PoseQuery q = b.evaluate(MonoInstant{123}, Interpolation::linear);
    EXPECT_EQ(q.status, Status::empty);
    EXPECT_EQ(q.gap.ns, 0);
    EXPECT_THROW(PoseBuffer(1), std::invalid_argument);
}

TEST(PoseBuffer, LinearMotionReproducedAtMidpoints) {
    PoseBuffer b;
    const glm::dvec3 p0(1.0, -2.0, 1.5);
    const glm::dvec3 v(0.75, 2.5, -0.125);  // metres per second
    for (int i = 0; i <= 10; ++i) {
        const double ts = 0.02 * i;
        b.insert(sample(20 * kMs * i, p0 + v * ts, glm::dquat(1, 0, 0, 0), 0.4 + 0.01 * i));
    }
    for (int i = 0; i < 10; ++i) {
        const std::int64_t t = 20 * kMs * i + 10 * kMs;
        const PoseQuery q = b.evaluate(MonoInstant{t}, Interpolation::linear);
        ASSERT_EQ(q.status, Status::interpolated);
        EXPECT_EQ(q.gap.ns, 10 * kMs);
        const glm::dvec3 want = p0 + v * (static_cast<double>(t) * 1e-9);
        EXPECT_NEAR(q.camera.pose.position.x, want.x, 1e-12);
        EXPECT_NEAR(q.camera.pose.position.y, want.y, 1e-12);
        EXPECT_NEAR(q.camera.pose.position.z, want.z, 1e-12);
        EXPECT_NEAR(q.camera.hfov, 0.4 + 0.01 * i + 0.005, 1e-12);
    }
    // A quarter of the way, too: not just the midpoint.
    const PoseQuery q = b.evaluate(MonoInstant{5 * kMs}, Interpolation::linear);
    EXPECT_NEAR(q.camera.pose.position.y, p0.y + v.y * 0.005, 1e-12);
    EXPECT_EQ(q.gap.ns, 5 * kMs);
}

TEST(PoseBuffer, ConstantRateRotationMatchesAnalytic) {
    const glm::dvec3 axis = glm::normalize(glm::dvec3(0.3, -0.5, 0.8));
    const double rate = 2.0;  // rad/s
    auto at = [&](double s) { return glm::angleAxis(rate * s, axis); };
    PoseBuffer b;
    for (int i = 0; i <= 50; ++i) {  // 1 s, 2 rad in all
        b.insert(sample(20 * kMs * i, glm::dvec3(0.0), at(0.02 * i)));
    }
    for (int k = 1; k < 1000; k += 7) {
        const std::int64_t t = k * kMs;
        const PoseQuery q = b.evaluate(MonoInstant{t}, Interpolation::linear);
        if (t % (20 * kMs) == 0) {
            EXPECT_EQ(q.status, Status::exact);
        } else {
            EXPECT_EQ(q.status, Status::interpolated);
        }
        EXPECT_TRUE(finite_unit(q.camera.pose.orientation));
        EXPECT_LT(rotation_distance(q.camera.pose.orientation, at(static_cast<double>(t) * 1e-9)), 1e-12) << t;
    }
}

TEST(PoseBuffer, NearestModePicksTheNearest) {
    PoseBuffer b;
    b.insert(sample(0, glm::dvec3(1, 0, 0)));
    b.insert(sample(20 * kMs, glm::dvec3(2, 0, 0)));
    PoseQuery q = b.evaluate(MonoInstant{8 * kMs}, Interpolation::nearest);
    EXPECT_EQ(q.status, Status::nearest);
    EXPECT_EQ(q.camera.pose.position.x, 1.0);
    EXPECT_EQ(q.gap.ns, 8 * kMs);
    q = b.evaluate(MonoInstant{12 * kMs}, Interpolation::nearest);
    EXPECT_EQ(q.camera.pose.position.x, 2.0);
    EXPECT_EQ(q.gap.ns, 8 * kMs);
    q = b.evaluate(MonoInstant{10 * kMs}, Interpolation::nearest);  // a tie goes to the earlier
    EXPECT_EQ(q.camera.pose.position.x, 1.0);
    q = b.evaluate(MonoInstant{20 * kMs}, Interpolation::nearest);
    EXPECT_EQ(q.status, Status::exact);
    EXPECT_EQ(q.camera.pose.position.x, 2.0);
}

TEST(PoseBuffer, AntipodalQuaternionsInterpolateToTheirRotation) {
    const glm::dquat q = orientation_from_ptr({deg_to_rad(40.0), deg_to_rad(-15.0), deg_to_rad(5.0)});
    PoseBuffer b;
    b.insert(sample(0, glm::dvec3(0.0), q));
    b.insert(sample(20 * kMs, glm::dvec3(0.0), -q));
    for (int ms = 1; ms < 20; ++ms) {
        const PoseQuery r = b.evaluate(MonoInstant{ms * kMs}, Interpolation::linear);
        ASSERT_TRUE(finite_unit(r.camera.pose.orientation)) << ms;
        EXPECT_LT(rotation_distance(r.camera.pose.orientation, q), 1e-12) << ms;
    }
}

TEST(PoseBuffer, OppositeSignsStillTakeTheShortArc) {
    const glm::dquat a = glm::angleAxis(deg_to_rad(10.0), glm::dvec3(0, 0, 1));
    const glm::dquat c = glm::angleAxis(deg_to_rad(50.0), glm::dvec3(0, 0, 1));
    PoseBuffer b;
    b.insert(sample(0, glm::dvec3(0.0), a));
    b.insert(sample(20 * kMs, glm::dvec3(0.0), -c));  // the same rotation as c, other hemisphere
    const PoseQuery r = b.evaluate(MonoInstant{10 * kMs}, Interpolation::linear);
    const glm::dquat want = glm::angleAxis(deg_to_rad(30.0), glm::dvec3(0, 0, 1));
    EXPECT_LT(rotation_distance(r.camera.pose.orientation, want), 1e-12);
}

TEST(PoseBuffer, NearlyIdenticalQuaternionsStayFiniteAndUnit) {
    const glm::dquat q = orientation_from_ptr({0.3, 0.2, 0.1});
    glm::dquat p = q;
    p.x += 1e-12;
    p = glm::normalize(p);
    PoseBuffer b;
    b.insert(sample(0, glm::dvec3(0.0), q));
    b.insert(sample(20 * kMs, glm::dvec3(0.0), p));
    for (int ms = 1; ms < 20; ++ms) {
        const PoseQuery r = b.evaluate(MonoInstant{ms * kMs}, Interpolation::linear);
        ASSERT_TRUE(finite_unit(r.camera.pose.orientation)) << ms;
        EXPECT_LT(rotation_distance(r.camera.pose.orientation, q), 1e-12);
    }
    // Identical ones as well.
    PoseBuffer same;
    same.insert(sample(0, glm::dvec3(0.0), q));
    same.insert(sample(20 * kMs, glm::dvec3(0.0), q));
    EXPECT_TRUE(finite_unit(same.evaluate(MonoInstant{7 * kMs}, Interpolation::linear).camera.pose.orientation));
}

TEST(PoseBuffer, SlerpShortestEdgeCases) {
    const glm::dquat q = glm::angleAxis(1.0, glm::normalize(glm::dvec3(1, 2, 3)));
    EXPECT_LT(rotation_distance(slerp_shortest(q, -q, 0.5), q), 1e-12);
    EXPECT_TRUE(finite_unit(slerp_shortest(q, q, 0.5)));
    EXPECT_LT(rotation_distance(slerp_shortest(q, glm::dquat(1, 0, 0, 0), 0.0), q), 1e-12);
    EXPECT_LT(rotation_distance(slerp_shortest(q, glm::dquat(1, 0, 0, 0), 1.0), glm::dquat(1, 0, 0, 0)), 1e-12);
}

TEST(PoseBuffer, DuplicateTimestampsReplaceWithoutDividingByZero) {
    PoseBuffer b;
    EXPECT_EQ(b.insert(sample(0, glm::dvec3(1, 0, 0))), InsertResult::appended);
    EXPECT_EQ(b.insert(sample(20 * kMs, glm::dvec3(2, 0, 0))), InsertResult::appended);
    EXPECT_EQ(b.insert(sample(20 * kMs, glm::dvec3(3, 0, 0))), InsertResult::replaced);
    EXPECT_EQ(b.insert(sample(0, glm::dvec3(5, 0, 0))), InsertResult::replaced);
    EXPECT_EQ(b.size(), 2u);
    EXPECT_EQ(b.counters().duplicates, 2u);
    PoseQuery q = b.evaluate(MonoInstant{20 * kMs}, Interpolation::linear);
    EXPECT_EQ(q.status, Status::exact);
    EXPECT_EQ(q.camera.pose.position.x, 3.0);
    q = b.evaluate(MonoInstant{10 * kMs}, Interpolation::linear);
    EXPECT_EQ(q.status, Status::interpolated);
    EXPECT_EQ(q.camera.pose.position.x, 4.0);

    // A single sample queried at its own instant: no interval at all.
    PoseBuffer one;
    one.insert(sample(5, glm::dvec3(7, 0, 0)));
    one.insert(sample(5, glm::dvec3(8, 0, 0)));
    q = one.evaluate(MonoInstant{5}, Interpolation::linear);
    EXPECT_EQ(q.status, Status::exact);
    EXPECT_EQ(q.camera.pose.position.x, 8.0);
    EXPECT_TRUE(std::isfinite(q.camera.hfov));
}

TEST(PoseBuffer, OutOfOrderInsertsLandInTimeOrder) {
    PoseBuffer b;
    for (const std::int64_t ms : {0, 40, 20, 10, 30, 5}) {
        b.insert(sample(ms * kMs, glm::dvec3(static_cast<double>(ms), 0, 0)));
    }
    ASSERT_EQ(b.size(), 6u);
    const std::int64_t order[] = {0, 5, 10, 20, 30, 40};
    for (std::size_t i = 0; i < b.size(); ++i) {
        EXPECT_EQ(b[i].t.ns, order[i] * kMs);
    }
    EXPECT_EQ(b.counters().appended, 2u);
    EXPECT_EQ(b.counters().out_of_order, 4u);
    EXPECT_EQ(b.newest()->t.ns, 40 * kMs);
    EXPECT_EQ(b.oldest()->t.ns, 0);
    const PoseQuery q = b.evaluate(MonoInstant{15 * kMs}, Interpolation::linear);
    EXPECT_EQ(q.status, Status::interpolated);
    EXPECT_NEAR(q.camera.pose.position.x, 15.0, 1e-12);
}

TEST(PoseBuffer, HeldAfterNewestAndBeforeOldest) {
    PoseBuffer b;
    b.insert(sample(10 * kMs, glm::dvec3(1, 0, 0), glm::dquat(1, 0, 0, 0), 0.3));
    b.insert(sample(20 * kMs, glm::dvec3(2, 0, 0), glm::dquat(1, 0, 0, 0), 0.4));
    // Later than the newest: held, not extrapolated to x = 3.
    PoseQuery q = b.evaluate(MonoInstant{30 * kMs}, Interpolation::linear);
    EXPECT_EQ(q.status, Status::held_after_newest);
    EXPECT_EQ(q.camera.pose.position.x, 2.0);
    EXPECT_EQ(q.camera.hfov, 0.4);
    EXPECT_EQ(q.gap.ns, 10 * kMs);
    q = b.evaluate(MonoInstant{3 * kMs}, Interpolation::nearest);
    EXPECT_EQ(q.status, Status::before_oldest);
    EXPECT_EQ(q.camera.pose.position.x, 1.0);
    EXPECT_EQ(q.gap.ns, 7 * kMs);
}

TEST(PoseBuffer, CapacityOverflowIsCounted) {
    PoseBuffer b(4);
    for (std::int64_t i = 0; i < 6; ++i) {
        b.insert(sample(i * 10 * kMs, glm::dvec3(static_cast<double>(i), 0, 0)));
    }
    EXPECT_EQ(b.size(), 4u);
    EXPECT_EQ(b.counters().evicted, 2u);
    EXPECT_EQ(b.oldest()->t.ns, 20 * kMs);
    // Older than the whole (full) history: dropped and counted.
    EXPECT_EQ(b.insert(sample(5 * kMs)), InsertResult::dropped_too_old);
    EXPECT_EQ(b.counters().dropped_too_old, 1u);
    EXPECT_EQ(b.size(), 4u);
    EXPECT_EQ(b.oldest()->t.ns, 20 * kMs);
    // Late but inside the history: the oldest makes room.
    EXPECT_EQ(b.insert(sample(25 * kMs, glm::dvec3(2.5, 0, 0))), InsertResult::inserted);
    ASSERT_EQ(b.size(), 4u);
    EXPECT_EQ(b[0].t.ns, 25 * kMs);
    EXPECT_EQ(b[1].t.ns, 30 * kMs);
    EXPECT_EQ(b[3].t.ns, 50 * kMs);
    EXPECT_EQ(b.counters().evicted, 3u);
    // Wrapping the ring many times keeps order.
    for (std::int64_t i = 6; i < 1000; ++i) {
        b.insert(sample(i * 10 * kMs, glm::dvec3(static_cast<double>(i), 0, 0)));
    }
    for (std::size_t i = 0; i < 4; ++i) {
        EXPECT_EQ(b[i].t.ns, (996 + static_cast<std::int64_t>(i)) * 10 * kMs);
    }
    b.clear();
    EXPECT_TRUE(b.empty());
    EXPECT_EQ(b.evaluate(MonoInstant{0}, Interpolation::linear).status, Status::empty);
}

TEST(PoseBuffer, TiltThroughTheZenithHasNoNaN) {
    // Tilting from 80 to 100 degrees about the camera's x axis passes straight up; 100 degrees is
    // the same orientation as pan 180, tilt 80, roll 180.
    const glm::dquat a = orientation_from_ptr({0.0, deg_to_rad(80.0), 0.0});
    const glm::dquat c = orientation_from_ptr({std::numbers::pi, deg_to_rad(80.0), std::numbers::pi});
    ASSERT_LT(rotation_distance(c, glm::angleAxis(deg_to_rad(100.0), glm::dvec3(1, 0, 0))), 1e-12);
    PoseBuffer b;
    b.insert(sample(0, glm::dvec3(0.0), a));
    b.insert(sample(20 * kMs, glm::dvec3(0.0), c));
    for (int i = 1; i < 200; ++i) {
        const std::int64_t t = i * 100'000;
        const PoseQuery q = b.evaluate(MonoInstant{t}, Interpolation::linear);
        ASSERT_TRUE(finite_unit(q.camera.pose.orientation)) << t;
        const double tilt_path = deg_to_rad(80.0 + 20.0 * static_cast<double>(t) / (20.0 * kMs));
        const glm::dvec3 fwd = q.camera.pose.orientation * glm::dvec3(0, 1, 0);
        EXPECT_NEAR(fwd.z, std::sin(tilt_path), 1e-12);
        const PanTiltRoll ptr = ptr_from_orientation(q.camera.pose.orientation);
        ASSERT_TRUE(std::isfinite(ptr.pan) && std::isfinite(ptr.tilt) && std::isfinite(ptr.roll)) << t;
    }
    const PoseQuery top = b.evaluate(MonoInstant{10 * kMs}, Interpolation::linear);
    EXPECT_NEAR(ptr_from_orientation(top.camera.pose.orientation).tilt, std::numbers::pi / 2, 1e-7);
}

TEST(PoseBuffer, UnreportedLensValuesAreNotBlended) {
    PoseBuffer b;
    b.insert(sample(0, glm::dvec3(0.0), glm::dquat(1, 0, 0, 0), 0.0));  // hfov not reported
    b.insert(sample(20 * kMs, glm::dvec3(0.0), glm::dquat(1, 0, 0, 0), 0.6));
    EXPECT_EQ(b.evaluate(MonoInstant{5 * kMs}, Interpolation::linear).camera.hfov, 0.0);
    EXPECT_EQ(b.evaluate(MonoInstant{15 * kMs}, Interpolation::linear).camera.hfov, 0.6);
}

// A "lost" sample (the grid saw too little) carries no pose: interpolating towards its zero pose
// would swing the camera, so the buffer ignores it and counts it.
TEST(PoseBufferLost, LostSamplesAreIgnoredAndCounted) {
    PoseBuffer b;
    TrackingSample a;
    a.t = MonoInstant{0};
    a.pose.position = glm::dvec3(1.0, 2.0, 3.0);
    b.insert(a);
    TrackingSample lost;
    lost.t = MonoInstant{10'000'000};
    lost.lost = "too few points";
    EXPECT_EQ(b.insert(lost), InsertResult::ignored_lost);
    EXPECT_EQ(b.size(), 1u);
    EXPECT_EQ(b.counters().lost, 1u);
    TrackingSample c = a;
    c.t = MonoInstant{20'000'000};
    c.pose.position = glm::dvec3(3.0, 2.0, 3.0);
    b.insert(c);
    const PoseQuery q = b.evaluate(MonoInstant{10'000'000}, Interpolation::linear);
    EXPECT_EQ(q.status, PoseStatus::interpolated);
    EXPECT_NEAR(q.camera.pose.position.x, 2.0, 1e-12);  // between a and c, not towards the lost zero
}

}  // namespace
}  // namespace vset::tracking
