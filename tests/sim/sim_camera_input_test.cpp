#include "sim/sim_camera_input.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <thread>

#include "drivers/source.hpp"

namespace vset::sim {
namespace {

const VideoFormat& hd() {
    static const VideoFormat f = *find_format("1080i59.94");
    return f;
}

// Polls for up to about 2 s until a field at or after `n` has been rendered; returns its index
// (-1 on timeout). A loaded machine may render slower than the field rate, and the camera then
// skips to the newest field, so a particular index is not guaranteed to appear.
std::int64_t wait_for(const SimCameraInput& in, std::int64_t n) {
    for (int i = 0; i < 1000; ++i) {
        const std::int64_t latest = in.latest_index();
        if (latest >= n) {
            return latest;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    return -1;
}

TEST(SimCameraInput, DeliversFieldsOnTheFieldClock) {
    const CameraScript script = CameraScript::default_move();
    SimCameraInput in("sim-cam", script, SceneSettings{}, SimCameraInput::kDefaultRing, true);
    EXPECT_EQ(in.name(), "sim-cam");
    VideoField f;
    EXPECT_FALSE(in.take_field(0, f));  // not started
    const TickClock clock(hd().field_rate());
    const std::int64_t first = clock.first_tick_at_or_after(now_monotonic().ns);
    in.start(hd());
    EXPECT_THROW(in.start(hd()), drivers::DeviceError);
    std::int64_t previous = first - 1;
    for (int i = 0; i < 2; ++i) {
        const std::int64_t n = wait_for(in, previous + 1);
        ASSERT_GT(n, previous) << "no field after " << previous;
        previous = n;
        ASSERT_TRUE(in.take_field(n, f)) << "field " << n;
        EXPECT_EQ(f.index, n);
        EXPECT_EQ(f.parity, hd().parity_of_field(n));
        EXPECT_TRUE(f.interlaced);
        EXPECT_EQ(f.capture.ns, clock.instant_ns(n));
        EXPECT_EQ(f.image.width(), 1920);
        EXPECT_EQ(f.image.height(), 540);
        // The field is exactly the synthetic camera's render of the ground truth at t_n.
        cv::Mat alpha;
        ASSERT_TRUE(in.take_alpha(n, alpha));
        SyntheticCamera cam(hd());
        VideoField direct;
        cv::Mat direct_alpha;
        cam.render_field(script, n, f.capture, direct, &direct_alpha);
        EXPECT_EQ(cv::norm(direct.image.y, f.image.y, cv::NORM_INF), 0.0);
        EXPECT_EQ(cv::norm(direct.image.cr, f.image.cr, cv::NORM_INF), 0.0);
        EXPECT_EQ(cv::norm(direct_alpha, alpha, cv::NORM_INF), 0.0);
    }
    EXPECT_GE(previous, first + 1);
    const std::uint64_t missing = in.health().fields_missing;
    // Far in the future: not there, returns at once, counted as missing.
    EXPECT_FALSE(in.take_field(first + 1'000'000, f));
    EXPECT_FALSE(in.take_field(-5, f));
    EXPECT_EQ(in.health().fields_missing, missing + 2);
    EXPECT_GE(in.health().fields_captured, 2u);
    EXPECT_EQ(in.health().state.rfind("running", 0), 0u);
    in.stop();
    EXPECT_EQ(in.health().state, "stopped");
    in.stop();  // idempotent
}

TEST(SimCameraInput, FieldsFallOutOfTheRing) {
    SimCameraInput in("sim-cam", CameraScript::default_move(), SceneSettings{}, 2);
    const TickClock clock(hd().field_rate());
    const std::int64_t first = clock.first_tick_at_or_after(now_monotonic().ns);
    in.start(hd());
    const std::int64_t n = wait_for(in, first + 2);
    ASSERT_GE(n, first + 2);
    VideoField f;
    // Field n's slot held n - 2 before it (two slots), so that one is gone whatever was skipped.
    EXPECT_FALSE(in.take_field(n - 2, f));
    cv::Mat alpha;
    EXPECT_FALSE(in.take_alpha(n, alpha));  // alpha not kept
    in.stop();
    // After stop the ring keeps its last fields; a stopped camera still never blocks.
    EXPECT_TRUE(in.take_field(in.latest_index(), f));
    EXPECT_EQ(f.index, in.latest_index());
}

TEST(CameraFieldClock, WithoutAnErrorItIsTheStudioFieldClock) {
    const TickClock studio(hd().field_rate());
    const CameraFieldClock locked(hd().field_rate());
    const CameraFieldClock late(hd().field_rate(), CameraClockError{0.0, 2.5});
    for (std::int64_t n : {0LL, 1LL, 599'400LL, 1'890'269'731LL, 123'456'789'012LL}) {
        EXPECT_EQ(locked.capture_instant(n).ns, studio.instant_ns(n));
        EXPECT_EQ(late.capture_instant(n).ns, studio.instant_ns(n) + 2'500'000);
        EXPECT_EQ(locked.last_field_at_or_before(MonoInstant{studio.instant_ns(n)}), n);
        EXPECT_EQ(locked.first_field_at_or_after(MonoInstant{studio.instant_ns(n) + 1}), n + 1);
        EXPECT_EQ(late.first_field_at_or_after(MonoInstant{studio.instant_ns(n) + 2'500'000}), n);
    }
}

TEST(CameraFieldClock, AFastCrystalCapturesMoreOftenOnTheMonotonicClock) {
    const Rational rate = hd().field_rate();
    const CameraClockError error{100.0, -3.0};
    const CameraFieldClock clock(rate, error);
    const double nominal = 1e9 * 1001.0 / 60000.0;
    // Field n at phase + (n * 1001 / 60000 s) / (1 + 100e-6), to the ns.
    for (std::int64_t n : {0LL, 1000LL, 600'000'000LL}) {
        const double expected = -3e6 + static_cast<double>(n) * nominal / (1.0 + 100e-6);
        EXPECT_NEAR(static_cast<double>(clock.capture_instant(n).ns), expected, 1.0 + expected * 1e-15);
        const double spacing = static_cast<double>(clock.capture_instant(n + 1).ns - clock.capture_instant(n).ns);
        EXPECT_NEAR(spacing, nominal / (1.0 + 100e-6), 1.5);  // each end rounded to the ns
    }
    // The inverse agrees with the forward rule at and around every capture.
    for (std::int64_t n = 5'000'000; n < 5'000'050; ++n) {
        const MonoInstant t = clock.capture_instant(n);
        EXPECT_EQ(clock.last_field_at_or_before(t), n);
        EXPECT_EQ(clock.last_field_at_or_before(t - Duration{1}), n - 1);
        EXPECT_EQ(clock.first_field_at_or_after(t + Duration{1}), n + 1);
        EXPECT_EQ(clock.first_field_at_or_after(t), n);
    }
    // An hour later the camera is 0.36 s (21.6 fields) ahead of the studio's field clock.
    const TickClock studio(rate);
    const std::int64_t hour = 3600LL * 1'000'000'000;
    EXPECT_NEAR(
        static_cast<double>(clock.last_field_at_or_before(MonoInstant{hour}) - studio.last_tick_at_or_before(hour)),
        3600.0 * 100e-6 * 60000.0 / 1001.0, 1.0);
}

TEST(SimCameraInput, AnUnlockedCameraStampsItsOwnCaptures) {
    const CameraClockError error{50.0, 3.5};
    SimCameraInput in("sim-cam", CameraScript::default_move(), SceneSettings{}, SimCameraInput::kDefaultRing, false,
                      error);
    EXPECT_EQ(in.clock_error().rate_ppm, 50.0);
    const CameraFieldClock clock(hd().field_rate(), error);
    const TickClock studio(hd().field_rate());
    const std::int64_t first = clock.first_field_at_or_after(now_monotonic());
    in.start(hd());
    const std::int64_t n = wait_for(in, first + 1);
    ASSERT_GE(n, first + 1);
    VideoField f;
    ASSERT_TRUE(in.take_field(n, f));
    EXPECT_EQ(f.index, n);
    EXPECT_EQ(f.parity, hd().parity_of_field(n));
    // Stamped at the camera's own capture instant, on CLOCK_MONOTONIC: not the studio's field n.
    EXPECT_EQ(f.capture, clock.capture_instant(n));
    EXPECT_NE(f.capture.ns, studio.instant_ns(n));
    EXPECT_LE(f.capture, now_monotonic());
    in.stop();
    EXPECT_THROW(
        SimCameraInput("x", CameraScript::default_move(), SceneSettings{}, 2, false, CameraClockError{1e9, 0.0}),
        drivers::DeviceError);
}

TEST(SimCameraInput, RejectsBadSetups) {
    EXPECT_THROW(SimCameraInput("x", CameraScript::default_move(), SceneSettings{}, 1), drivers::DeviceError);
    SimCameraInput in("x", CameraScript::default_move());
    VideoFormat odd = hd();
    odd.width = 1919;
    EXPECT_THROW(in.start(odd), drivers::DeviceError);
}

}  // namespace
}  // namespace vset::sim
