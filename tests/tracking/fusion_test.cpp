#include "tracking/fusion.hpp"
#include "tracking/fusion_settings.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <numbers>
#include <random>
#include <vector>

#include <gtest/gtest.h>
#include <glm/gtc/quaternion.hpp>

namespace vset::tracking {
namespace {

constexpr std::int64_t kMs = 1'000'000;

// The angle between two orientations, accurate near zero too (acos of the dot is not).
double angle_deg(const glm::dquat& a, const glm::dquat& b) {
    const glm::dquat d = glm::normalize(a) * glm::inverse(glm::normalize(b));
    return rad_to_deg(2.0 * std::atan2(glm::length(glm::dvec3(d.x, d.y, d.z)), std::abs(d.w)));
}

TrackingSample sample_at(std::int64_t t_ns, const PanTiltRoll& a, glm::dvec3 p = {0.0, 0.0, 1.5}, double hfov = 0.0) {
    TrackingSample s;
    s.t = MonoInstant{t_ns};
    s.received = s.t;
    s.pose.orientation = orientation_from_ptr(a);
    s.pose.position = p;
    s.hfov = hfov;
    return s;
}

FusionSourceSettings source(const char* name, AxisMask observes = axis_orientation | axis_position,
                            double rot_sigma_deg = 0.01, double pos_sigma_m = 0.001) {
    FusionSourceSettings s;
    s.name = name;
    s.observes = observes;
    s.orientation_sigma_deg = rot_sigma_deg;
    s.position_sigma_m = pos_sigma_m;
    return s;
}

// The tests that must hold for either motion model.
class FusionModels : public ::testing::TestWithParam<MotionModel> {};

INSTANTIATE_TEST_SUITE_P(Fusion, FusionModels,
                         ::testing::Values(MotionModel::constant_velocity, MotionModel::constant_acceleration));

// Pan at a constant rate: the motion model's own case.
PanTiltRoll pan_at(double t_s, double rate_deg_s) {
    return {deg_to_rad(rate_deg_s * t_s), deg_to_rad(5.0), 0.0};
}

TEST(Fusion, ConstantPanBetweenSamplesIsExactWithinAHundredthOfAPixel) {
    CameraFusion f({}, {source("head")});
    const double rate = 100.0;  // deg/s
    double worst = 0.0;
    for (int k = 0; k < 600; ++k) {
        const std::int64_t t = std::int64_t{k} * 16'683'333;  // 59.94 Hz
        f.add(0, sample_at(t, pan_at(t * 1e-9, rate)));
        // Evaluate halfway between this sample and the previous one, as a delayed field would.
        const std::int64_t mid = t - 8'341'666;
        if (k > 60) {
            const FusedCamera c = f.evaluate(MonoInstant{mid});
            ASSERT_TRUE(c.has_orientation);
            EXPECT_FALSE(c.predicted);
            worst =
                std::max(worst, angle_deg(c.camera.pose.orientation, orientation_from_ptr(pan_at(mid * 1e-9, rate))));
        }
    }
    // 0.01 px of a 5-degree, 1920-px view.
    EXPECT_LT(worst, 0.01 * 5.0 / 1920.0);
}

// A precise encoder whose stamps jitter: at 100 deg/s a 0.05 ms stamp error is 0.005 deg, fifty
// times the encoder's noise. Told the jitter, the filter averages the samples along the motion.
TEST(Fusion, ModelledStampJitterAveragesAJitteryPreciseSourceAtSpeed) {
    // The daemon's filter (constant acceleration, adaptive noise, smoothing): with constant velocity
    // and its loose default process noise the filter follows every sample whatever their noise.
    const auto run = [](Duration jitter, double rate_deg_s) {
        FusionSourceSettings head = source("head", axis_orientation, 0.0001);
        head.stamp_jitter = jitter;
        CameraFusion f(FusionConfig::default_fusion_settings(), {head});
        std::mt19937_64 rng(5);
        std::normal_distribution<double> stamp_error(0.0, 0.05e6);  // ns
        double sum2 = 0.0;
        int n = 0;
        for (int k = 0; k < 900; ++k) {
            const std::int64_t t = std::int64_t{k} * 16'683'333;
            TrackingSample s = sample_at(t, pan_at(t * 1e-9, rate_deg_s));
            s.t = MonoInstant{t + std::llround(stamp_error(rng))};
            f.add(0, s);
            const std::int64_t field = t - 2 * 16'683'333 + 5'000'000;  // two fields back, off the samples
            if (k > 60) {
                const FusedCamera c = f.evaluate(MonoInstant{field});
                const double e =
                    angle_deg(c.camera.pose.orientation, orientation_from_ptr(pan_at(field * 1e-9, rate_deg_s)));
                sum2 += e * e;
                ++n;
            }
        }
        return std::sqrt(sum2 / n);
    };
    const double unmodelled = run(Duration{0}, 100.0);
    const double modelled = run(Duration::from_ms(0.05), 100.0);
    EXPECT_GT(unmodelled, 0.004);           // the jitter shows: 0.005 deg per sample
    EXPECT_LT(modelled, 0.7 * unmodelled);  // measured 0.0060 and 0.0033 deg RMS
    // Still, the model adds nothing: the same camera to the last bit.
    EXPECT_EQ(run(Duration{0}, 0.0), run(Duration::from_ms(0.05), 0.0));
}

TEST(Fusion, ConstantAccelerationFollowsARampThatConstantVelocityLags) {
    // A pan ramping up at 200 deg/s^2: the constant-acceleration model's own case.
    const auto truth = [](std::int64_t t_ns) {
        const double t = t_ns * 1e-9;
        return PanTiltRoll{deg_to_rad(0.5 * 200.0 * t * t), deg_to_rad(2.0), 0.0};
    };
    FusionSettings ca;
    ca.motion = MotionModel::constant_acceleration;
    CameraFusion fa(ca, {source("head")});
    CameraFusion fv({}, {source("head")});
    double worst_ca = 0.0;
    double worst_cv = 0.0;
    for (int k = 0; k < 120; ++k) {
        const std::int64_t t = std::int64_t{k} * 16'683'333;
        fa.add(0, sample_at(t, truth(t)));
        fv.add(0, sample_at(t, truth(t)));
        if (k > 40) {
            const std::int64_t mid = t - 8'341'666;
            const glm::dquat want = orientation_from_ptr(truth(mid));
            worst_ca = std::max(worst_ca, angle_deg(fa.evaluate(MonoInstant{mid}).camera.pose.orientation, want));
            worst_cv = std::max(worst_cv, angle_deg(fv.evaluate(MonoInstant{mid}).camera.pose.orientation, want));
        }
    }
    EXPECT_LT(worst_ca, 0.05 * 5.0 / 1920.0);  // 0.05 px of a 5-degree view
    EXPECT_GT(worst_cv, 10.0 * worst_ca);      // the other model lags the ramp
}

TEST(Fusion, AdaptiveNoiseHoldsAStillShotStillAndFollowsASuddenPan) {
    // Still for 2 s (noisy samples), then the operator starts a pan at 400 deg/s^2: an
    // acceleration step, which a low fixed jerk cannot follow (its samples fail the gate).
    std::mt19937_64 rng(9);
    std::normal_distribution<double> noise(0.0, 0.003);
    const auto truth = [](std::int64_t t_ns) {
        const double t = std::max(0.0, t_ns * 1e-9 - 2.0);
        return PanTiltRoll{deg_to_rad(0.5 * 400.0 * t * t), 0.0, 0.0};
    };
    FusionSettings adaptive;
    adaptive.motion = MotionModel::constant_acceleration;
    adaptive.angular_jerk_deg = 300.0;
    adaptive.adaptive_noise_max = 100.0;
    adaptive.smoothing = true;
    FusionSettings stiff = adaptive;
    stiff.adaptive_noise_max = 1.0;
    const FusionSourceSettings head = source("head", axis_orientation, 0.003);
    CameraFusion fa(adaptive, {head});
    CameraFusion fs(stiff, {head});
    double still_a = 0.0;
    double still_s = 0.0;
    int still_n = 0;
    double start_a = 0.0;  // worst error in the first half second of the pan
    double start_s = 0.0;
    for (int k = 0; k < 200; ++k) {
        const std::int64_t t = std::int64_t{k} * 16'683'333;
        PanTiltRoll a = truth(t);
        a.pan += deg_to_rad(noise(rng));
        a.tilt += deg_to_rad(noise(rng));
        fa.add(0, sample_at(t, a));
        fs.add(0, sample_at(t, a));
        const std::int64_t at = t - 33'366'666;  // two fields behind
        const glm::dquat want = orientation_from_ptr(truth(at));
        const double ea = angle_deg(fa.evaluate(MonoInstant{at}).camera.pose.orientation, want);
        const double es = angle_deg(fs.evaluate(MonoInstant{at}).camera.pose.orientation, want);
        if (at > 500'000'000 && at < 2'000'000'000) {
            still_a += ea * ea;
            still_s += es * es;
            ++still_n;
        } else if (at >= 2'000'000'000 && at < 2'500'000'000) {
            start_a = std::max(start_a, ea);
            start_s = std::max(start_s, es);
        }
    }
    still_a = std::sqrt(still_a / still_n);
    still_s = std::sqrt(still_s / still_n);
    EXPECT_LT(still_a, 0.8 * 0.003 * std::sqrt(2.0));  // smoother than the samples on the still shot,
    EXPECT_LT(still_a, 1.2 * still_s);                 // about as still as the stiff model,
    EXPECT_LE(fa.source_status(0).gated, 1u);          // but the pan's samples pass its gate
    EXPECT_GE(fs.source_status(0).gated, 3u);          // where the stiff model rejects them
    EXPECT_LT(start_a, 0.6 * start_s);                 // and it is on the pan sooner
}

TEST(Fusion, TwoNoisySourcesOnASteadyShotJitterLessThanOne) {
    std::mt19937_64 rng(7);
    std::normal_distribution<double> noise(0.0, deg_to_rad(0.02));
    const PanTiltRoll truth{deg_to_rad(10.0), deg_to_rad(-3.0), 0.0};
    FusionSettings calm;  // a steady shot: little process noise
    calm.angular_accel_deg = 10.0;
    CameraFusion both(calm, {source("a", axis_orientation, 0.02), source("b", axis_orientation, 0.02)});
    CameraFusion one(calm, {source("a", axis_orientation, 0.02)});
    double sum_both = 0.0;
    double sum_one = 0.0;
    double sum_raw = 0.0;
    int n = 0;
    for (int k = 0; k < 3000; ++k) {
        const std::int64_t t = k * 10 * kMs;
        PanTiltRoll a = truth;
        a.pan += noise(rng);
        a.tilt += noise(rng);
        PanTiltRoll b = truth;
        b.pan += noise(rng);
        b.tilt += noise(rng);
        both.add(0, sample_at(t, a));
        both.add(1, sample_at(t + 5 * kMs, b));
        one.add(0, sample_at(t, a));
        if (k > 100) {
            const MonoInstant at{t - 2 * kMs};
            const double e2 = angle_deg(both.evaluate(at).camera.pose.orientation, orientation_from_ptr(truth));
            const double e1 = angle_deg(one.evaluate(at).camera.pose.orientation, orientation_from_ptr(truth));
            sum_both += e2 * e2;
            sum_one += e1 * e1;
            sum_raw += rad_to_deg(std::hypot(a.pan - truth.pan, a.tilt - truth.tilt)) *
                       rad_to_deg(std::hypot(a.pan - truth.pan, a.tilt - truth.tilt));
            ++n;
        }
    }
    const double rms_both = std::sqrt(sum_both / n);
    const double rms_one = std::sqrt(sum_one / n);
    const double rms_raw = std::sqrt(sum_raw / n);
    EXPECT_LT(rms_one, rms_raw);          // the filter smooths one source
    EXPECT_LT(rms_both, 0.85 * rms_one);  // and two sources beat one
}

TEST_P(FusionModels, OutOfOrderSamplesGiveTheSameCameraAsInOrder) {
    std::vector<std::pair<std::size_t, TrackingSample>> in_order;
    for (int k = 0; k < 200; ++k) {
        const std::int64_t t = k * 8 * kMs;
        in_order.emplace_back(k % 2, sample_at(t, pan_at(t * 1e-9, 40.0 + 20.0 * std::sin(k * 0.05))));
    }
    std::vector<std::pair<std::size_t, TrackingSample>> shuffled = in_order;
    // Swap neighbours in blocks of 5 (late by up to 4 samples = 32 ms, inside the history).
    std::mt19937_64 rng(3);
    for (std::size_t i = 0; i + 5 <= shuffled.size(); i += 5) {
        std::shuffle(shuffled.begin() + static_cast<std::ptrdiff_t>(i),
                     shuffled.begin() + static_cast<std::ptrdiff_t>(i + 5), rng);
    }
    FusionSettings fs;
    fs.motion = GetParam();
    fs.smoothing = true;
    CameraFusion a(fs, {source("s0"), source("s1")});
    CameraFusion b(fs, {source("s0"), source("s1")});
    for (std::size_t i = 0; i < in_order.size(); ++i) {
        a.add(in_order[i].first, in_order[i].second);
        b.add(shuffled[i].first, shuffled[i].second);
        // Evaluating between arrivals makes b apply samples before the late ones come: re-runs.
        b.evaluate(MonoInstant{static_cast<std::int64_t>(i) * 8 * kMs - 40 * kMs});
    }
    EXPECT_GT(b.counters().reruns, 10u);
    for (std::int64_t t = 1200 * kMs; t < 1580 * kMs; t += 7 * kMs) {
        const FusedCamera ca = a.evaluate(MonoInstant{t});
        const FusedCamera cb = b.evaluate(MonoInstant{t});
        EXPECT_LT(angle_deg(ca.camera.pose.orientation, cb.camera.pose.orientation), 1e-9) << t;
        EXPECT_NEAR(ca.camera.pose.position.z, cb.camera.pose.position.z, 1e-12);
    }
}

TEST(Fusion, SamplesOlderThanTheHistoryAreDroppedAndCounted) {
    FusionSettings fs;
    fs.history = Duration::from_ms(100);
    CameraFusion f(fs, {source("s")});
    for (int k = 0; k < 50; ++k) {
        EXPECT_EQ(f.add(0, sample_at(k * 10 * kMs, {})), AddResult::filed);
    }
    f.evaluate(MonoInstant{490 * kMs});
    EXPECT_EQ(f.add(0, sample_at(300 * kMs, {})), AddResult::too_old);
    EXPECT_EQ(f.add(0, sample_at(445 * kMs, {})), AddResult::filed_late);
    EXPECT_EQ(f.source_status(0).too_old, 1u);
    EXPECT_EQ(f.source_status(0).late, 1u);
}

TEST(Fusion, AnOutlierFailsTheGateAndLeavesTheCameraAlone) {
    CameraFusion f({}, {source("s", axis_orientation, 0.01)});
    const PanTiltRoll truth{deg_to_rad(3.0), 0.0, 0.0};
    for (int k = 0; k < 100; ++k) {
        f.add(0, sample_at(k * 10 * kMs, truth));
    }
    PanTiltRoll wild = truth;
    wild.pan += deg_to_rad(10.0);
    f.add(0, sample_at(1000 * kMs, wild));
    f.add(0, sample_at(1010 * kMs, truth));
    const FusedCamera c = f.evaluate(MonoInstant{1005 * kMs});
    EXPECT_LT(angle_deg(c.camera.pose.orientation, orientation_from_ptr(truth)), 0.01);
    EXPECT_EQ(f.source_status(0).gated, 1u);
    EXPECT_EQ(f.source_status(0).accepted, 101u);
}

TEST(Fusion, ASourceThatStopsIsDegradedAndTheOtherCarriesTheCamera) {
    CameraFusion f({}, {source("encoder", axis_orientation), source("grid", axis_orientation | axis_position)});
    for (int k = 0; k < 200; ++k) {
        const std::int64_t t = k * 10 * kMs;
        if (k < 100) {
            f.add(0, sample_at(t, pan_at(t * 1e-9, 10.0)));
        }
        f.add(1, sample_at(t + 3 * kMs, pan_at((t + 3 * kMs) * 1e-9, 10.0)));
    }
    const FusedCamera early = f.evaluate(MonoInstant{500 * kMs});
    EXPECT_EQ(early.orientation_sources, 3u);  // evaluated at 0.5 s both were carrying
    const FusedCamera c = f.evaluate(MonoInstant{1900 * kMs});
    EXPECT_TRUE(f.source_status(0).degraded);
    EXPECT_STREQ(f.source_status(0).degraded_reason, "stale");
    EXPECT_FALSE(f.source_status(1).degraded);
    EXPECT_EQ(c.orientation_sources, 2u);
    EXPECT_EQ(c.position_sources, 2u);
    EXPECT_LT(angle_deg(c.camera.pose.orientation, orientation_from_ptr(pan_at(1.9, 10.0))), 0.001);
}

TEST(Fusion, ASourceThatKeepsFailingTheGateIsDegradedWhileAnotherAgrees) {
    CameraFusion f({}, {source("good", axis_orientation), source("bad", axis_orientation)});
    const PanTiltRoll truth{};
    PanTiltRoll off = truth;
    off.tilt += deg_to_rad(5.0);
    for (int k = 0; k < 100; ++k) {
        f.add(0, sample_at(k * 10 * kMs, truth));
        f.add(1, sample_at(k * 10 * kMs + 5 * kMs, k < 20 ? truth : off));
    }
    const FusedCamera c = f.evaluate(MonoInstant{990 * kMs});
    EXPECT_TRUE(f.source_status(1).degraded);
    EXPECT_STREQ(f.source_status(1).degraded_reason, "failing the gate");
    EXPECT_EQ(c.orientation_sources, 1u);
    EXPECT_LT(angle_deg(c.camera.pose.orientation, orientation_from_ptr(truth)), 0.01);
}

TEST(Fusion, ALoneSourceThatJumpsIsFollowedAfterTheRejectLimit) {
    FusionSourceSettings s = source("only", axis_orientation);
    s.reject_limit = 5;
    CameraFusion f({}, {s});
    PanTiltRoll moved{deg_to_rad(20.0), 0.0, 0.0};
    for (int k = 0; k < 100; ++k) {
        f.add(0, sample_at(k * 10 * kMs, k < 50 ? PanTiltRoll{} : moved));
    }
    const FusedCamera c = f.evaluate(MonoInstant{990 * kMs});
    EXPECT_LT(angle_deg(c.camera.pose.orientation, orientation_from_ptr(moved)), 0.01);
    EXPECT_EQ(f.source_status(0).gated, 4u);
    EXPECT_GE(f.counters().restarts, 2u);  // the first sample, and the re-acquisition
}

TEST_P(FusionModels, TiltThroughTheVerticalHasNoSingularity) {
    // Tilt from -100 to +100 degrees at 50 deg/s: through both poles of the Euler angles.
    FusionSettings fs;
    fs.motion = GetParam();
    fs.smoothing = true;
    CameraFusion f(fs, {source("s", axis_orientation, 0.001)});
    const auto truth = [](double t_s) {
        // Built from axis-angle, not from pan/tilt/roll, so the truth itself has no singularity.
        return glm::angleAxis(deg_to_rad(-100.0 + 50.0 * t_s), glm::dvec3(1, 0, 0)) *
               glm::angleAxis(deg_to_rad(30.0), glm::dvec3(0, 0, 1));
    };
    double worst = 0.0;
    for (int k = 0; k <= 400; ++k) {
        const std::int64_t t = k * 10 * kMs;
        TrackingSample s = sample_at(t, {});
        s.pose.orientation = truth(t * 1e-9);
        f.add(0, s);
        if (k > 20) {
            const std::int64_t at = t - 5 * kMs;
            const FusedCamera c = f.evaluate(MonoInstant{at});
            EXPECT_NEAR(glm::length(c.camera.pose.orientation), 1.0, 1e-12);
            worst = std::max(worst, angle_deg(c.camera.pose.orientation, truth(at * 1e-9)));
        }
    }
    EXPECT_LT(worst, 1e-4);
    EXPECT_TRUE(f.covariance_healthy());
}

TEST(Fusion, AntipodalQuaternionsAreTheSameRotation) {
    CameraFusion f({}, {source("s", axis_orientation)});
    for (int k = 0; k < 100; ++k) {
        TrackingSample s = sample_at(k * 10 * kMs, pan_at(k * 0.01, 30.0));
        if (k % 2) {
            s.pose.orientation = -s.pose.orientation;
        }
        f.add(0, s);
    }
    const FusedCamera c = f.evaluate(MonoInstant{985 * kMs});
    EXPECT_LT(angle_deg(c.camera.pose.orientation, orientation_from_ptr(pan_at(0.985, 30.0))), 1e-4);
    EXPECT_EQ(f.source_status(0).gated, 0u);
}

TEST(Fusion, DuplicateAndReversedTimestampsAndZeroIntervals) {
    CameraFusion f({}, {source("a"), source("b")});
    const PanTiltRoll a{deg_to_rad(1.0), 0.0, 0.0};
    for (int k = 0; k < 50; ++k) {
        const std::int64_t t = k * 10 * kMs;
        f.add(0, sample_at(t, a));
        f.add(1, sample_at(t, a));  // same instant from another source: dt = 0
        f.add(0, sample_at(t, a));  // an exact duplicate
    }
    // Reversed: a run of samples arriving newest first.
    for (int k = 60; k > 50; --k) {
        f.add(0, sample_at(k * 10 * kMs, a));
    }
    const FusedCamera c = f.evaluate(MonoInstant{555 * kMs});
    EXPECT_LT(angle_deg(c.camera.pose.orientation, orientation_from_ptr(a)), 1e-6);
    EXPECT_TRUE(f.covariance_healthy());
    // Evaluating at a sample's own instant, and twice at the same instant, agree.
    const FusedCamera c1 = f.evaluate(MonoInstant{300 * kMs});
    const FusedCamera c2 = f.evaluate(MonoInstant{300 * kMs});
    EXPECT_EQ(c1.camera.pose.orientation, c2.camera.pose.orientation);
}

TEST_P(FusionModels, AGapOfHoursRestartsInsteadOfPredicting) {
    FusionSettings fs;
    fs.motion = GetParam();
    CameraFusion f(fs, {source("s")});
    for (int k = 0; k < 100; ++k) {
        const std::int64_t t = k * 10 * kMs;
        f.add(0, sample_at(t, pan_at(t * 1e-9, 50.0)));
    }
    const std::int64_t later = 3LL * 3600 * 1'000'000'000;
    const PanTiltRoll there{deg_to_rad(-40.0), deg_to_rad(10.0), 0.0};
    // Hours after the newest sample, the camera is predicted at most max_prediction ahead.
    const FusedCamera held = f.evaluate(MonoInstant{later});
    EXPECT_TRUE(held.prediction_bounded);
    EXPECT_LT(angle_deg(held.camera.pose.orientation, orientation_from_ptr(pan_at(0.99 + 0.05, 50.0))), 0.01);
    f.add(0, sample_at(later, there, {1.0, 2.0, 1.2}));
    f.add(0, sample_at(later + 10 * kMs, there, {1.0, 2.0, 1.2}));
    const FusedCamera c = f.evaluate(MonoInstant{later + 5 * kMs});
    EXPECT_FALSE(c.predicted);
    EXPECT_LT(angle_deg(c.camera.pose.orientation, orientation_from_ptr(there)), 0.01);
    EXPECT_NEAR(c.camera.pose.position.x, 1.0, 1e-3);
    EXPECT_GE(f.counters().restarts, 4u);  // rotation and translation, twice
    EXPECT_TRUE(f.covariance_healthy());
}

TEST_P(FusionModels, NoiseTenOrdersOfMagnitudeApartStaysPositiveDefinite) {
    // 1e-6 m and 1e4 m position noise: the precise source wins, the covariance stays healthy.
    FusionSettings fs;
    fs.motion = GetParam();
    CameraFusion f(fs, {source("precise", axis_position, 1e-6, 1e-6), source("coarse", axis_position, 1e4, 1e4)});
    std::mt19937_64 rng(11);
    std::normal_distribution<double> coarse(0.0, 1e4);
    std::normal_distribution<double> fine(0.0, 1e-6);
    const glm::dvec3 truth{1.0, 2.0, 3.0};
    for (int k = 0; k < 20000; ++k) {
        const std::int64_t t = k * 5 * kMs;
        f.add(0, sample_at(t, {}, truth + glm::dvec3(fine(rng), fine(rng), fine(rng))));
        f.add(1, sample_at(t + 2 * kMs, {}, truth + glm::dvec3(coarse(rng), coarse(rng), coarse(rng))));
        if (k % 100 == 0) {
            f.evaluate(MonoInstant{t});
            ASSERT_TRUE(f.covariance_healthy()) << k;
        }
    }
    const FusedCamera c = f.evaluate(MonoInstant{20000 * 5 * kMs - 10 * kMs});
    EXPECT_LT(glm::length(c.camera.pose.position - truth), 1e-5);
    EXPECT_EQ(f.counters().covariance_repairs, 0u);
}

TEST_P(FusionModels, ADriftingTrackerIsCorrectedByItsEstimatedBias) {
    FusionSettings fs;
    fs.motion = GetParam();
    FusionSourceSettings magnetic = source("magnetic", axis_orientation | axis_position, 0.05, 0.002);
    magnetic.drifting = true;
    CameraFusion f(fs, {magnetic, source("optical", axis_orientation | axis_position, 0.01, 0.0005)});
    const glm::dquat bias = glm::angleAxis(deg_to_rad(0.8), glm::normalize(glm::dvec3(0.3, 1.0, 0.2)));
    const glm::dvec3 pos_bias{0.02, -0.01, 0.005};
    const auto move = [](std::int64_t t_ns) {
        return PanTiltRoll{deg_to_rad(10.0 * std::sin(0.5 * t_ns * 1e-9)), deg_to_rad(5.0), 0.0};
    };
    for (int k = 0; k < 3000; ++k) {
        const std::int64_t t = k * 10 * kMs;
        TrackingSample m = sample_at(t, move(t), glm::dvec3(0.0, 0.0, 1.5) + pos_bias);
        m.pose.orientation = bias * m.pose.orientation;
        f.add(0, m);
        if (k < 2000) {  // the optical tracker is lost for the last 10 s
            f.add(1, sample_at(t + 4 * kMs, move(t + 4 * kMs)));
        }
    }
    const std::int64_t at = 2995 * 10 * kMs;
    const FusedCamera c = f.evaluate(MonoInstant{at});
    EXPECT_TRUE(f.source_status(1).degraded);
    EXPECT_EQ(c.orientation_sources, 1u);
    const glm::dquat truth = orientation_from_ptr(move(at));
    // The raw magnetic report is 0.8 deg off; corrected by its estimated bias, far less.
    EXPECT_LT(angle_deg(c.camera.pose.orientation, truth), 0.1);
    EXPECT_LT(glm::length(c.camera.pose.position - glm::dvec3(0.0, 0.0, 1.5)), 0.004);
    EXPECT_NEAR(glm::length(f.source_status(0).bias_rotation_deg), 0.8, 0.15);
}

TEST(Fusion, PredictionIsFlaggedAndBounded) {
    FusionSettings fs;
    fs.max_prediction = Duration::from_ms(30);
    CameraFusion f(fs, {source("s", axis_orientation)});
    for (int k = 0; k < 100; ++k) {
        const std::int64_t t = k * 10 * kMs;
        f.add(0, sample_at(t, pan_at(t * 1e-9, 20.0)));
    }
    const FusedCamera near_ahead = f.evaluate(MonoInstant{1000 * kMs});
    EXPECT_TRUE(near_ahead.predicted);
    EXPECT_FALSE(near_ahead.prediction_bounded);
    EXPECT_LT(angle_deg(near_ahead.camera.pose.orientation, orientation_from_ptr(pan_at(1.0, 20.0))), 1e-4);
    const FusedCamera far_ahead = f.evaluate(MonoInstant{5000 * kMs});
    EXPECT_TRUE(far_ahead.prediction_bounded);
    EXPECT_EQ(far_ahead.ahead, Duration::from_ms(4010));
    EXPECT_LT(angle_deg(far_ahead.camera.pose.orientation, orientation_from_ptr(pan_at(1.02, 20.0))), 1e-4);
}

TEST(Fusion, APedestalObservesOnlyHeightAndALensOnlyTheFieldOfView) {
    CameraFusion f({}, {source("pedestal", axis_height, 0.01, 0.0005), source("lens", axis_hfov)});
    for (int k = 0; k < 100; ++k) {
        const std::int64_t t = k * 10 * kMs;
        // The pedestal's samples carry x, y and an orientation too: they must be ignored.
        f.add(0, sample_at(t, {deg_to_rad(45.0), 0.0, 0.0}, {9.0, 9.0, 1.25}));
        f.add(1, sample_at(t + 3 * kMs, {}, {5.0, 5.0, 5.0}, deg_to_rad(30.0)));
    }
    const FusedCamera c = f.evaluate(MonoInstant{900 * kMs});
    EXPECT_FALSE(c.has_orientation);
    EXPECT_TRUE(c.has_position);
    EXPECT_NEAR(c.camera.pose.position.z, 1.25, 1e-4);
    EXPECT_TRUE(c.has_hfov);
    EXPECT_NEAR(rad_to_deg(c.camera.hfov), 30.0, 1e-3);
    EXPECT_EQ(c.hfov_sources, 2u);
    EXPECT_EQ(c.position_sources, 1u);
}

TEST(Fusion, SmoothingReducesJitterOnASteadyShotWithTheVideoDelay) {
    std::mt19937_64 rng(5);
    std::normal_distribution<double> noise(0.0, deg_to_rad(0.02));
    FusionSettings smooth;
    smooth.smoothing = true;
    CameraFusion causal({}, {source("s", axis_orientation, 0.02)});
    CameraFusion smoothed(smooth, {source("s", axis_orientation, 0.02)});
    double e_causal = 0.0;
    double e_smooth = 0.0;
    for (int k = 0; k < 2000; ++k) {
        const std::int64_t t = k * 10 * kMs;
        TrackingSample s = sample_at(t, {noise(rng), noise(rng), 0.0});
        causal.add(0, s);
        smoothed.add(0, s);
        if (k > 100) {
            const MonoInstant at{t - 33 * kMs};  // two fields behind the newest sample
            e_causal += std::pow(angle_deg(causal.evaluate(at).camera.pose.orientation, glm::dquat(1, 0, 0, 0)), 2);
            e_smooth += std::pow(angle_deg(smoothed.evaluate(at).camera.pose.orientation, glm::dquat(1, 0, 0, 0)), 2);
        }
    }
    EXPECT_LT(e_smooth, 0.8 * e_causal);
}

// Ground truth for the smoother: one axis of CameraFusion's linear blocks (constant velocity and,
// with N == 3, a Gauss-Markov bias that a drifting source adds to its reports), filtered and then
// smoothed in covariance form, x_s = x + P F' (F P F' + Q)^-1 (x_s' - F x), written out here
// independently of the filter's adjoint form.
template <std::size_t N>
class AxisReference {
public:
    using Vector = std::array<double, N>;
    using Matrix = std::array<Vector, N>;
    struct Observation {
        std::int64_t t_ns;
        double z;
        double variance;
        bool biased;  // z = x + bias
    };

    AxisReference(double accel_density, double bias_sigma, double bias_tau_s, Vector initial_variance)
        : q_(accel_density * accel_density),
          bias_sigma_(bias_sigma),
          bias_tau_(bias_tau_s),
          initial_variance_(initial_variance) {}

    // The estimate of x at t from the observations (in any order) up to t + window: causal, or
    // smoothed over the updates after t. Observations whose normalised innovation squared exceeds
    // `gate` are refused, as the filter's gate would.
    double at(std::vector<Observation> obs, std::int64_t t_ns, std::int64_t window_ns, bool smoothed,
              double gate) const {
        std::stable_sort(obs.begin(), obs.end(), [](const auto& a, const auto& b) { return a.t_ns < b.t_ns; });
        struct Node {
            std::int64_t t_ns;
            Vector x;
            Matrix P;
        };
        std::vector<Node> nodes;
        Vector x{};
        x[0] = obs.front().z;
        Matrix P{};
        for (std::size_t i = 0; i < N; ++i) {
            P[i][i] = initial_variance_[i];
        }
        P[0][0] = obs.front().variance;
        nodes.push_back({obs.front().t_ns, x, P});
        for (std::size_t k = 1; k < obs.size() && obs[k].t_ns <= t_ns + window_ns; ++k) {
            const Observation& o = obs[k];
            Node n = predict(nodes.back(), o.t_ns);
            const double hx = n.x[0] + (o.biased ? n.x[N - 1] : 0.0);
            Vector pht{};  // P H'
            for (std::size_t i = 0; i < N; ++i) {
                pht[i] = n.P[i][0] + (o.biased ? n.P[i][N - 1] : 0.0);
            }
            const double s = pht[0] + (o.biased ? pht[N - 1] : 0.0) + o.variance;
            const double r = o.z - hx;
            if (r * r / s > gate) {
                continue;
            }
            for (std::size_t i = 0; i < N; ++i) {
                n.x[i] += pht[i] / s * r;
                for (std::size_t j = 0; j < N; ++j) {
                    n.P[i][j] -= pht[i] * pht[j] / s;
                }
            }
            nodes.push_back(n);
        }
        std::size_t last = 0;  // the newest node at or before t
        while (last + 1 < nodes.size() && nodes[last + 1].t_ns <= t_ns) {
            ++last;
        }
        const Node at_t = predict(nodes[last], t_ns);
        if (!smoothed || last + 1 == nodes.size()) {
            return at_t.x[0];
        }
        std::vector<Node> chain = {at_t};
        chain.insert(chain.end(), nodes.begin() + static_cast<std::ptrdiff_t>(last) + 1, nodes.end());
        Vector xs = chain.back().x;
        for (std::size_t j = chain.size() - 1; j-- > 0;) {
            const Node prior = predict(chain[j], chain[j + 1].t_ns);
            const Matrix gain = multiply(multiply(chain[j].P, transpose(transition(chain[j + 1].t_ns - chain[j].t_ns))),
                                         inverse(prior.P));
            Vector next = chain[j].x;
            for (std::size_t i = 0; i < N; ++i) {
                for (std::size_t c = 0; c < N; ++c) {
                    next[i] += gain[i][c] * (xs[c] - prior.x[c]);
                }
            }
            xs = next;
        }
        return xs[0];
    }

private:
    Matrix transition(std::int64_t dt_ns) const {
        const double dt = static_cast<double>(dt_ns) * 1e-9;
        Matrix F{};
        F[0][0] = F[1][1] = 1.0;
        F[0][1] = dt;
        if (N == 3) {
            F[2][2] = std::exp(-dt / bias_tau_);
        }
        return F;
    }
    template <typename Node>
    Node predict(Node n, std::int64_t t_ns) const {
        const double dt = static_cast<double>(t_ns - n.t_ns) * 1e-9;
        const Matrix F = transition(t_ns - n.t_ns);
        Vector x{};
        for (std::size_t i = 0; i < N; ++i) {
            for (std::size_t j = 0; j < N; ++j) {
                x[i] += F[i][j] * n.x[j];
            }
        }
        Matrix P = multiply(multiply(F, n.P), transpose(F));
        P[0][0] += q_ * dt * dt * dt / 3.0;
        P[0][1] += q_ * dt * dt / 2.0;
        P[1][0] += q_ * dt * dt / 2.0;
        P[1][1] += q_ * dt;
        if (N == 3) {
            P[2][2] += bias_sigma_ * bias_sigma_ * (1.0 - F[2][2] * F[2][2]);
        }
        return {t_ns, x, P};
    }
    static Matrix multiply(const Matrix& a, const Matrix& b) {
        Matrix c{};
        for (std::size_t i = 0; i < N; ++i) {
            for (std::size_t j = 0; j < N; ++j) {
                for (std::size_t k = 0; k < N; ++k) {
                    c[i][j] += a[i][k] * b[k][j];
                }
            }
        }
        return c;
    }
    static Matrix transpose(const Matrix& a) {
        Matrix t{};
        for (std::size_t i = 0; i < N; ++i) {
            for (std::size_t j = 0; j < N; ++j) {
                t[i][j] = a[j][i];
            }
        }
        return t;
    }
    // Gauss-Jordan with partial pivoting.
    static Matrix inverse(Matrix a) {
        Matrix inv{};
        for (std::size_t i = 0; i < N; ++i) {
            inv[i][i] = 1.0;
        }
        for (std::size_t c = 0; c < N; ++c) {
            std::size_t pivot = c;
            for (std::size_t r = c + 1; r < N; ++r) {
                pivot = std::abs(a[r][c]) > std::abs(a[pivot][c]) ? r : pivot;
            }
            std::swap(a[c], a[pivot]);
            std::swap(inv[c], inv[pivot]);
            const double d = a[c][c];
            for (std::size_t j = 0; j < N; ++j) {
                a[c][j] /= d;
                inv[c][j] /= d;
            }
            for (std::size_t r = 0; r < N; ++r) {
                if (r != c) {
                    const double f = a[r][c];
                    for (std::size_t j = 0; j < N; ++j) {
                        a[r][j] -= f * a[c][j];
                        inv[r][j] -= f * inv[c][j];
                    }
                }
            }
        }
        return inv;
    }

    double q_;
    double bias_sigma_;
    double bias_tau_;
    Vector initial_variance_;
};

// A sample, when it arrives.
struct Arrival {
    std::int64_t received_ns;
    std::size_t source;
    TrackingSample sample;
};

std::vector<Arrival> in_arrival_order(std::vector<Arrival> a) {
    std::stable_sort(a.begin(), a.end(),
                     [](const Arrival& x, const Arrival& y) { return x.received_ns < y.received_ns; });
    return a;
}

// Noise of at most 1.5 sigma: no honest sample comes near the gate, so the reference and the
// filter refuse exactly the outliers.
double bounded_noise(std::mt19937_64& rng, double sigma) {
    return std::uniform_real_distribution<double>(-1.5 * sigma, 1.5 * sigma)(rng);
}

TEST(Fusion, SmoothedFieldOfViewEqualsTheCovarianceFormSmoother) {
    // Two lens sources of different noise and rate, the coarse one arriving 15 ms late (the
    // filter re-runs) and once wildly wrong (gated: the smoother steps over it).
    FusionSourceSettings fine = source("fine", axis_hfov);
    fine.hfov_sigma_deg = 0.01;
    FusionSourceSettings coarse = source("coarse", axis_hfov);
    coarse.hfov_sigma_deg = 0.03;
    std::mt19937_64 rng(11);
    std::vector<Arrival> arrivals;
    std::vector<AxisReference<2>::Observation> observations;
    const auto zoom = [](std::int64_t t) { return 0.5 + 0.05 * std::sin(std::numbers::pi * t * 1e-9); };
    for (int k = 0; k < 120; ++k) {
        const std::int64_t t = k * 16'683'333 + 2 * kMs;
        const double z = zoom(t) + bounded_noise(rng, deg_to_rad(fine.hfov_sigma_deg));
        arrivals.push_back({t + kMs, 0, sample_at(t, {}, {0.0, 0.0, 1.5}, z)});
        observations.push_back({t, z, std::pow(deg_to_rad(fine.hfov_sigma_deg), 2), false});
    }
    for (int k = 0; k < 200; ++k) {
        const std::int64_t t = k * 10 * kMs + 5 * kMs;
        const bool outlier = k == 120;
        const double z = zoom(t) + bounded_noise(rng, deg_to_rad(coarse.hfov_sigma_deg)) + (outlier ? 0.02 : 0.0);
        arrivals.push_back({t + 15 * kMs, 1, sample_at(t, {}, {0.0, 0.0, 1.5}, z)});
        if (!outlier) {
            observations.push_back({t, z, std::pow(deg_to_rad(coarse.hfov_sigma_deg), 2), false});
        }
    }
    arrivals = in_arrival_order(arrivals);
    FusionSettings smooth;
    smooth.smoothing = true;
    CameraFusion smoothed(smooth, {fine, coarse});
    CameraFusion causal({}, {fine, coarse});
    const AxisReference<2> reference(deg_to_rad(smooth.hfov_accel_deg), 0.0, 1.0,
                                     {0.0, std::pow(deg_to_rad(fine.hfov_sigma_deg), 2) * 100.0 + 1e-6});
    constexpr double kGate = 15.0;  // the filter's 1-dof gate at 0.9999; no sample comes near it
    double largest_correction = 0.0;
    int compared = 0;
    for (const Arrival& a : arrivals) {
        smoothed.add(a.source, a.sample);
        causal.add(a.source, a.sample);
        // Two fields and more behind the newest arrival: every sample of the window is in.
        const std::int64_t t = a.received_ns - 45 * kMs;
        if (t < 100 * kMs) {
            continue;
        }
        const double fused_smoothed = smoothed.evaluate(MonoInstant{t}).camera.hfov;
        const double fused_causal = causal.evaluate(MonoInstant{t}).camera.hfov;
        EXPECT_NEAR(fused_causal, reference.at(observations, t, smooth.smoothing_window.ns, false, kGate), 1e-12) << t;
        EXPECT_NEAR(fused_smoothed, reference.at(observations, t, smooth.smoothing_window.ns, true, kGate), 1e-12) << t;
        largest_correction = std::max(largest_correction, std::abs(fused_smoothed - fused_causal));
        ++compared;
    }
    EXPECT_GT(compared, 250);
    EXPECT_GT(largest_correction, 1e-5);  // the smoother did move the estimate
    EXPECT_GT(smoothed.counters().reruns, 50u);
    EXPECT_EQ(smoothed.source_status(1).gated, 1u);
}

TEST(Fusion, SmoothedPositionWithADriftingSourceEqualsTheCovarianceFormSmoother) {
    // An optical tracker and a drifting magnetic one 5 mm off on x (its bias estimated beside the
    // position), both late by different amounts.
    FusionSourceSettings optical = source("optical", axis_position, 0.01, 0.001);
    FusionSourceSettings magnetic = source("magnetic", axis_position, 0.05, 0.002);
    magnetic.drifting = true;
    std::mt19937_64 rng(12);
    std::vector<Arrival> arrivals;
    std::vector<AxisReference<3>::Observation> observations;
    const auto x_at = [](std::int64_t t) { return 0.3 + 0.2 * t * 1e-9 + 0.01 * std::sin(3.0 * t * 1e-9); };
    const auto add = [&](std::size_t src, std::int64_t t, std::int64_t late, double sigma, double bias) {
        const double x = x_at(t) + bias + bounded_noise(rng, sigma);
        arrivals.push_back({t + late, src, sample_at(t, {}, {x, -2.0, 1.5})});
        observations.push_back({t, x, sigma * sigma, src == 1});
    };
    for (int k = 0; k < 150; ++k) {
        add(0, k * 8'333'333 + kMs, 4 * kMs, optical.position_sigma_m, 0.0);
    }
    for (int k = 0; k < 120; ++k) {
        add(1, k * 10 * kMs + 3 * kMs, 8 * kMs, magnetic.position_sigma_m, 0.005);
    }
    arrivals = in_arrival_order(arrivals);
    FusionSettings smooth;
    smooth.smoothing = true;
    CameraFusion smoothed(smooth, {optical, magnetic});
    CameraFusion causal({}, {optical, magnetic});
    const double tau = magnetic.bias_time_constant.seconds();
    const AxisReference<3> reference(smooth.linear_accel_m, magnetic.bias_walk_m * std::sqrt(tau / 2.0), tau,
                                     {0.0, 1.0, 0.01});
    constexpr double kGate = 1e9;  // 1.5-sigma noise: nothing is gated (the filter's gate is 3-dof)
    double largest_correction = 0.0;
    int compared = 0;
    for (const Arrival& a : arrivals) {
        smoothed.add(a.source, a.sample);
        causal.add(a.source, a.sample);
        const std::int64_t t = a.received_ns - 40 * kMs;
        if (t < 100 * kMs) {
            continue;
        }
        const double fused_smoothed = smoothed.evaluate(MonoInstant{t}).camera.pose.position.x;
        const double fused_causal = causal.evaluate(MonoInstant{t}).camera.pose.position.x;
        EXPECT_NEAR(fused_causal, reference.at(observations, t, smooth.smoothing_window.ns, false, kGate), 1e-12) << t;
        EXPECT_NEAR(fused_smoothed, reference.at(observations, t, smooth.smoothing_window.ns, true, kGate), 1e-12) << t;
        largest_correction = std::max(largest_correction, std::abs(fused_smoothed - fused_causal));
        ++compared;
    }
    EXPECT_GT(compared, 200);
    EXPECT_GT(largest_correction, 1e-5);
    EXPECT_GT(smoothed.counters().reruns, 20u);
    EXPECT_EQ(smoothed.source_status(0).gated + smoothed.source_status(1).gated, 0u);
}

TEST(Fusion, LostAndNonFiniteSamplesAreCountedNotApplied) {
    CameraFusion f({}, {source("s")});
    TrackingSample lost = sample_at(0, {});
    lost.lost = "no grid in view";
    EXPECT_EQ(f.add(0, lost), AddResult::lost);
    TrackingSample nan = sample_at(0, {});
    nan.pose.position.x = std::nan("");
    EXPECT_EQ(f.add(0, nan), AddResult::not_finite);
    TrackingSample zero = sample_at(0, {});
    zero.pose.orientation = glm::dquat(0, 0, 0, 0);
    EXPECT_EQ(f.add(0, zero), AddResult::not_finite);
    EXPECT_EQ(f.add(5, sample_at(0, {})), AddResult::unknown_source);
    EXPECT_EQ(f.source_status(0).lost, 1u);
    EXPECT_EQ(f.source_status(0).not_finite, 2u);
    EXPECT_FALSE(f.evaluate(MonoInstant{0}).has_orientation);
}

TEST(Fusion, BadSettingsAreRefused) {
    FusionSettings bad;
    bad.gate_probability = 1.0;
    EXPECT_THROW(CameraFusion(bad, {}), std::invalid_argument);
    FusionSourceSettings d = source("m");
    d.drifting = true;
    EXPECT_THROW(CameraFusion({}, {d, d, d}), std::invalid_argument);
    FusionSourceSettings z = source("z", axis_orientation, 0.0);
    EXPECT_THROW(CameraFusion({}, {z}), std::invalid_argument);
}

// 10^8 measurement updates (VSET_FUSION_UPDATES overrides, for a quick local run): the
// covariance stays symmetric positive definite, nothing is repaired, and the estimate is right.
TEST(Fusion, AHundredMillionUpdatesKeepTheCovariancePositiveDefinite) {
    long long updates = 100'000'000;
    if (const char* env = std::getenv("VSET_FUSION_UPDATES"); env && std::atoll(env) > 0) {
        updates = std::atoll(env);
    }
    FusionSettings fs;
    fs.max_samples = 64;
    // Two lens sources (the cheapest block, so 10^8 updates fit in the suite) alternating, one
    // of them 10^4 times noisier.
    FusionSourceSettings fine = source("fine", axis_hfov);
    FusionSourceSettings coarse = source("coarse", axis_hfov);
    coarse.hfov_sigma_deg = 100.0;
    CameraFusion f(fs, {fine, coarse});
    std::mt19937_64 rng(1);
    std::normal_distribution<double> noise(0.0, deg_to_rad(0.01));
    TrackingSample s = sample_at(0, {}, {0.0, 0.0, 1.5}, deg_to_rad(20.0));
    for (long long i = 0; i < updates; ++i) {
        s.t = MonoInstant{i * 1'000'000};  // 1 kHz: 10^8 updates are ~28 hours of samples
        s.hfov = deg_to_rad(20.0) + noise(rng);
        f.add(static_cast<std::size_t>(i & 1), s);
        if ((i & 31) == 31) {
            f.evaluate(s.t);
        }
        if ((i & ((1 << 24) - 1)) == 0) {
            ASSERT_TRUE(f.covariance_healthy()) << i;
        }
    }
    const FusedCamera c = f.evaluate(s.t);
    EXPECT_TRUE(f.covariance_healthy());
    EXPECT_EQ(f.counters().covariance_repairs, 0u);
    EXPECT_NEAR(rad_to_deg(c.camera.hfov), 20.0, 0.05);  // 5 sigma of the fine source
    // The 0.9999 gate rejects about 1e-4 of honest samples, no more.
    EXPECT_LT(static_cast<double>(f.source_status(0).gated + f.source_status(1).gated), 3e-4 * updates + 5);
}

}  // namespace
}  // namespace vset::tracking
