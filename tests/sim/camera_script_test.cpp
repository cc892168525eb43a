#include "sim/camera_script.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "config/reader.hpp"

namespace vset::sim {
namespace {

constexpr std::int64_t kSec = 1'000'000'000;

MonoInstant at_s(double s, std::int64_t epoch = 0) {
    return MonoInstant{epoch + std::llround(s * 1e9)};
}

void expect_same(const Keyframe& a, const Keyframe& b) {
    EXPECT_DOUBLE_EQ(a.pan_deg, b.pan_deg);
    EXPECT_DOUBLE_EQ(a.tilt_deg, b.tilt_deg);
    EXPECT_DOUBLE_EQ(a.roll_deg, b.roll_deg);
    EXPECT_DOUBLE_EQ(a.x_m, b.x_m);
    EXPECT_DOUBLE_EQ(a.y_m, b.y_m);
    EXPECT_DOUBLE_EQ(a.z_m, b.z_m);
    EXPECT_DOUBLE_EQ(a.hfov_deg, b.hfov_deg);
    EXPECT_DOUBLE_EQ(a.focus_m, b.focus_m);
}

// A move whose first key is not an extreme of pan, so the seam has a non-zero velocity that only
// a correctly periodic spline gets right.
CameraScript through_seam(std::int64_t epoch = 0) {
    return CameraScript({{0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.5, 40.0, 3.5},
                         {2.0, 10.0, 5.0, 0.0, 1.0, 0.0, 1.5, 30.0, 3.5},
                         {4.0, -10.0, -5.0, 0.0, -1.0, 0.0, 1.5, 20.0, 3.5}},
                        6.0, epoch);
}

TEST(CameraScript, HitsEveryKeyExactlyInEveryPeriod) {
    const std::int64_t epoch = 123'456'789;
    const CameraScript script = CameraScript::default_move(epoch);
    for (const Keyframe& k : script.keys()) {
        for (std::int64_t period : {-3, 0, 1, 1000}) {
            const MonoInstant t = at_s(k.t_s, epoch) + Duration{period * script.period_ns()};
            SCOPED_TRACE("key at " + std::to_string(k.t_s) + " s, period " + std::to_string(period));
            expect_same(script.sample_at(t), k);
            const tracking::CameraState s = script.at(t);
            const tracking::CameraState e = CameraScript::state_of(k);
            EXPECT_DOUBLE_EQ(s.hfov, tracking::deg_to_rad(k.hfov_deg));
            EXPECT_NEAR(glm::dot(s.pose.orientation, e.pose.orientation), 1.0, 1e-15);
            EXPECT_EQ(s.pose.position, glm::dvec3(k.x_m, k.y_m, k.z_m));
        }
    }
}

TEST(CameraScript, OrientationFollowsPanTiltRoll) {
    const CameraScript script = CameraScript::default_move();
    const MonoInstant t = at_s(6.1);
    const Keyframe k = script.sample_at(t);
    const tracking::PanTiltRoll ptr = tracking::ptr_from_orientation(script.at(t).pose.orientation);
    EXPECT_NEAR(tracking::rad_to_deg(ptr.pan), k.pan_deg, 1e-9);
    EXPECT_NEAR(tracking::rad_to_deg(ptr.tilt), k.tilt_deg, 1e-9);
    EXPECT_NEAR(tracking::rad_to_deg(ptr.roll), k.roll_deg, 1e-9);
}

TEST(CameraScript, LoopSeamIsContinuousInValueAndVelocity) {
    for (const CameraScript& script : {through_seam(), CameraScript::default_move()}) {
        const double p = script.period_s();
        const Keyframe before = script.sample(p - 1e-7);
        const Keyframe after = script.sample(1e-7);
        EXPECT_NEAR(before.pan_deg, after.pan_deg, 1e-4);
        EXPECT_NEAR(before.tilt_deg, after.tilt_deg, 1e-4);
        EXPECT_NEAR(before.hfov_deg, after.hfov_deg, 1e-4);
        EXPECT_NEAR(before.x_m, after.x_m, 1e-6);
        const KeyframeRate rb = script.rate(p - 1e-7);
        const KeyframeRate ra = script.rate(1e-7);
        EXPECT_NEAR(rb.pan_deg, ra.pan_deg, 1e-3);
        EXPECT_NEAR(rb.tilt_deg, ra.tilt_deg, 1e-3);
        EXPECT_NEAR(rb.hfov_deg, ra.hfov_deg, 1e-3);
        EXPECT_NEAR(rb.x_m, ra.x_m, 1e-4);
    }
    // Through the seam pan runs from -10 (t = 4) via 0 (t = 6 = 0) to +10 (t = 2): it must not stop.
    const CameraScript s = through_seam();
    EXPECT_GT(s.rate(1e-7).pan_deg, 2.0);
    // Same across absolute instants on both sides of an epoch-aligned seam.
    const Keyframe a = s.sample_at(MonoInstant{6 * kSec * 50 - 1});
    const Keyframe b = s.sample_at(MonoInstant{6 * kSec * 50 + 1});
    EXPECT_NEAR(a.pan_deg, b.pan_deg, 1e-6);
}

TEST(CameraScript, RateIsTheDerivativeAndIsContinuousAtKeys) {
    const CameraScript script = CameraScript::default_move();
    const double h = 1e-5;
    for (double t = 0.05; t < script.period_s(); t += 0.37) {
        const Keyframe a = script.sample(t - h);
        const Keyframe b = script.sample(t + h);
        const KeyframeRate r = script.rate(t);
        EXPECT_NEAR((b.pan_deg - a.pan_deg) / (2 * h), r.pan_deg, 1e-4) << t;
        EXPECT_NEAR((b.hfov_deg - a.hfov_deg) / (2 * h), r.hfov_deg, 1e-4) << t;
        EXPECT_NEAR((b.y_m - a.y_m) / (2 * h), r.y_m, 1e-6) << t;
    }
    for (const Keyframe& k : script.keys()) {
        if (k.t_s == 0.0 || k.t_s == script.period_s()) {
            continue;
        }
        EXPECT_NEAR(script.rate(k.t_s - 1e-9).pan_deg, script.rate(k.t_s + 1e-9).pan_deg, 1e-5) << k.t_s;
        EXPECT_NEAR(script.rate(k.t_s - 1e-9).hfov_deg, script.rate(k.t_s + 1e-9).hfov_deg, 1e-5) << k.t_s;
    }
}

// Acceleration from the rate by central differences.
double pan_accel(const CameraScript& s, double t, double h = 1e-6) {
    return (s.rate(t + h).pan_deg - s.rate(t - h).pan_deg) / (2 * h);
}

TEST(CameraScript, AccelerationContinuousMoveKeepsKeysAndRatesAndSmoothsTheKeys) {
    const std::vector<Keyframe> keys = CameraScript::default_move().keys();
    const std::vector<Keyframe> distinct(keys.begin(), keys.end() - 1);
    const CameraScript c1(distinct, 18.0);
    const CameraScript c2(distinct, 18.0, 0, CameraScript::Continuity::c2);
    double c1_jump = 0.0;
    for (const Keyframe& k : c2.keys()) {
        expect_same(c2.sample(k.t_s), k);
        EXPECT_NEAR(c2.rate(k.t_s).pan_deg, c1.rate(k.t_s).pan_deg, 1e-9) << k.t_s;  // same tangents
        if (k.t_s == 0.0 || k.t_s == c2.period_s()) {
            continue;
        }
        // At a key the quintic is at rest in acceleration on both sides; the cubic is not.
        EXPECT_NEAR(pan_accel(c2, k.t_s - 1e-4), 0.0, 0.05) << k.t_s;
        EXPECT_NEAR(pan_accel(c2, k.t_s + 1e-4), 0.0, 0.05) << k.t_s;
        c1_jump = std::max(c1_jump, std::abs(pan_accel(c1, k.t_s + 1e-4) - pan_accel(c1, k.t_s - 1e-4)));
    }
    EXPECT_GT(c1_jump, 1.0);
    const double h = 1e-5;
    for (double t = 0.05; t < c2.period_s(); t += 0.37) {
        const double numeric = (c2.sample(t + h).pan_deg - c2.sample(t - h).pan_deg) / (2 * h);
        EXPECT_NEAR(numeric, c2.rate(t).pan_deg, 1e-4) << t;
    }
}

TEST(CameraScript, IsAPureFunctionOfTheInstant) {
    const CameraScript a = CameraScript::default_move();
    const CameraScript b = CameraScript::default_move();
    for (std::int64_t t = -7 * kSec; t < 400 * kSec; t += 987'654'321) {
        const tracking::CameraState sa = a.at(MonoInstant{t});
        const tracking::CameraState sb = b.at(MonoInstant{t});
        EXPECT_EQ(sa.pose.position, sb.pose.position);
        EXPECT_EQ(sa.pose.orientation, sb.pose.orientation);
        EXPECT_EQ(sa.hfov, sb.hfov);
        // A whole number of periods later the camera is exactly the same.
        const tracking::CameraState later = a.at(MonoInstant{t + 17 * a.period_ns()});
        EXPECT_EQ(later.pose.orientation, sa.pose.orientation);
        EXPECT_EQ(later.hfov, sa.hfov);
    }
    // The epoch shifts the move in time.
    const CameraScript shifted = CameraScript::default_move(5 * kSec);
    EXPECT_EQ(shifted.at(MonoInstant{8 * kSec}).pose.orientation, a.at(MonoInstant{3 * kSec}).pose.orientation);
}

TEST(CameraScript, DefaultMoveHasTheAdvertisedShape) {
    const CameraScript s = CameraScript::default_move();
    EXPECT_GE(s.period_s(), 12.0);
    EXPECT_LE(s.period_s(), 20.0);
    double pan_min = 1e9, pan_max = -1e9, hfov_min = 1e9, hfov_max = -1e9, peak_speed = 0, tilt_span = 0;
    double y_min = 1e9, y_max = -1e9;
    const double tilt0 = s.sample(0).tilt_deg;
    for (double t = 0; t <= s.period_s(); t += 0.001) {
        const Keyframe k = s.sample(t);
        pan_min = std::min(pan_min, k.pan_deg), pan_max = std::max(pan_max, k.pan_deg);
        hfov_min = std::min(hfov_min, k.hfov_deg), hfov_max = std::max(hfov_max, k.hfov_deg);
        y_min = std::min(y_min, k.y_m), y_max = std::max(y_max, k.y_m);
        tilt_span = std::max(tilt_span, std::abs(k.tilt_deg - tilt0));
        peak_speed = std::max(peak_speed, std::abs(s.rate(t).pan_deg));
    }
    EXPECT_LE(pan_min, -20.0);
    EXPECT_GE(pan_max, 20.0);
    EXPECT_GE(pan_min, -30.0);
    EXPECT_LE(pan_max, 30.0);
    EXPECT_NEAR(hfov_min, 20.0, 1e-9);  // monotone spline: no overshoot past the keys
    EXPECT_NEAR(hfov_max, 40.0, 1e-9);
    EXPECT_GT(y_max - y_min, 0.3);  // a dolly
    EXPECT_GT(tilt_span, 1.0);      // a tilt
    EXPECT_GE(peak_speed, 10.0);
    EXPECT_LE(peak_speed, 15.0);
    // angular_speed agrees with the pan rate when only pan moves fast.
    EXPECT_NEAR(tracking::rad_to_deg(s.angular_speed(at_s(6.0))), std::hypot(s.rate(6.0).pan_deg, s.rate(6.0).tilt_deg),
                1.0);
}

TEST(CameraScript, RejectsMalformedMoves) {
    EXPECT_THROW(CameraScript({}, 10.0), std::invalid_argument);
    EXPECT_THROW(CameraScript({{1.0}}, 10.0), std::invalid_argument);          // first key not at 0
    EXPECT_THROW(CameraScript({{0.0}, {0.0}}, 10.0), std::invalid_argument);   // not increasing
    EXPECT_THROW(CameraScript({{0.0}, {11.0}}, 10.0), std::invalid_argument);  // past the period
    Keyframe end{10.0};
    end.pan_deg = 5.0;
    EXPECT_THROW(CameraScript({{0.0}, end}, 10.0), std::invalid_argument);  // loop not closed
    EXPECT_NO_THROW(CameraScript({{0.0}, {10.0}}, 10.0));                   // closed explicitly
}

// ---- config ----

CameraScript parse(const std::string& text) {
    auto doc = config::Document::parse_string(text, "test.toml");
    auto sim = doc->root().table("sim");
    auto move = sim->table("move");
    return camera_script_from(*move);
}

void expect_error(const std::string& text, const std::string& key, int line) {
    try {
        (void)parse(text);
        ADD_FAILURE() << "no error for:\n" << text;
    } catch (const config::ConfigError& e) {
        EXPECT_EQ(e.key, key) << e.what();
        EXPECT_EQ(e.line, line) << e.what();
        EXPECT_EQ(e.file, "test.toml");
    }
}

TEST(CameraScriptConfig, ReadsKeysPeriodAndEpoch) {
    const CameraScript s = parse(R"(
[sim.move]
period_s = 8
epoch_ns = 1000

[[sim.move.key]]
t_s = 0
pan_deg = -10
tilt_deg = 2
x_m = 0
y_m = 0
z_m = 1.5
hfov_deg = 30

[[sim.move.key]]
t_s = 4.0
pan_deg = 10
tilt_deg = -2
roll_deg = 1.5
x_m = 0.5
y_m = 0.25
z_m = 1.6
hfov_deg = 25
focus_m = 4
)");
    EXPECT_EQ(s.period_ns(), 8 * kSec);
    EXPECT_EQ(s.epoch_ns(), 1000);
    ASSERT_EQ(s.keys().size(), 3u);  // closed by the first key at 8 s
    const Keyframe k = s.sample_at(MonoInstant{1000 + 4 * kSec});
    EXPECT_DOUBLE_EQ(k.pan_deg, 10.0);
    EXPECT_DOUBLE_EQ(k.roll_deg, 1.5);
    EXPECT_DOUBLE_EQ(k.focus_m, 4.0);
    EXPECT_DOUBLE_EQ(s.sample_at(MonoInstant{1000 + 8 * kSec}).pan_deg, -10.0);
    EXPECT_DOUBLE_EQ(s.sample_at(MonoInstant{1000}).focus_m, 3.5);  // default
}

TEST(CameraScriptConfig, NoKeysMeansTheBuiltInMoveOptionallyRescaled) {
    const CameraScript builtin = CameraScript::default_move();
    const CameraScript same = parse("[sim.move]\n");
    EXPECT_EQ(same.period_ns(), builtin.period_ns());
    const CameraScript slow = parse("[sim.move]\nperiod_s = 36\n");
    EXPECT_EQ(slow.period_ns(), 36 * kSec);
    EXPECT_DOUBLE_EQ(slow.sample(7.0).pan_deg, builtin.sample(3.5).pan_deg);
}

const char* kKey0 =
    "[[sim.move.key]]\nt_s = 0\npan_deg = 0\ntilt_deg = 0\nx_m = 0\ny_m = 0\nz_m = 1.5\nhfov_deg = 30\n";

TEST(CameraScriptConfig, ErrorsNameTheKeyAndLine) {
    // Line numbers count from 1; kKey0 is lines 2-9 after "[sim.move]".
    expect_error(
        std::string("[sim.move]\n") + kKey0 +
            "[[sim.move.key]]\nt_s = 0\npan_deg = 0\ntilt_deg = 0\nx_m = 0\ny_m = 0\nz_m = 1.5\nhfov_deg = 30\n",
        "sim.move.key[1].t_s", 11);
    expect_error(std::string("[sim.move]\n") + kKey0 + "panning = 3\n", "sim.move.key[0].panning", 10);
    expect_error("[sim.move]\nperiod = 3\n", "sim.move.period", 2);
    expect_error(
        std::string("[sim.move]\nperiod_s = 2\n") + kKey0 +
            "[[sim.move.key]]\nt_s = 5\npan_deg = 0\ntilt_deg = 0\nx_m = 0\ny_m = 0\nz_m = 1.5\nhfov_deg = 30\n",
        "sim.move.period_s", 2);
    expect_error(
        "[sim.move]\n[[sim.move.key]]\nt_s = 1\npan_deg = 0\ntilt_deg = 0\nx_m = 0\ny_m = 0\nz_m = 1.5\n"
        "hfov_deg = 30\n",
        "sim.move.key[0].t_s", 3);
    expect_error("[sim.move]\n[[sim.move.key]]\nt_s = 0\npan_deg = 0\ntilt_deg = 0\nx_m = 0\ny_m = 0\nz_m = 1.5\n",
                 "sim.move.key[0].hfov_deg", 2);
    expect_error(
        std::string("[sim.move]\n") + kKey0 +
            "[[sim.move.key]]\nt_s = 4\npan_deg = 0\ntilt_deg = 91\nx_m = 0\ny_m = 0\nz_m = 1.5\nhfov_deg = 30\n",
        "sim.move.key[1].tilt_deg", 13);
    // A last key at the end of the period that does not repeat the first one.
    expect_error(
        std::string("[sim.move]\nperiod_s = 4\n") + kKey0 +
            "[[sim.move.key]]\nt_s = 4\npan_deg = 9\ntilt_deg = 0\nx_m = 0\ny_m = 0\nz_m = 1.5\nhfov_deg = 30\n",
        "sim.move.key[1]", 11);
    expect_error("[sim.move]\nepoch_ns = 1.5\n", "sim.move.epoch_ns", 2);
}

}  // namespace
}  // namespace vset::sim
