#include "tracking/latency_estimator.hpp"

#include <atomic>
#include <cmath>
#include <functional>
#include <numbers>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <glm/gtc/quaternion.hpp>

#include "tracking/camera.hpp"

namespace vset::tracking {
namespace {

using Motion = std::function<glm::dquat(double)>;  // true camera orientation at t seconds

constexpr double kTwoPi = 2.0 * std::numbers::pi;
constexpr double kField5994 = 1001.0 / 60000.0;
// Sample instants are offset so they are far from zero, as monotonic time is.
constexpr std::int64_t kEpochNs = 5'000'000'000'000;

// A busy operator: overlapping pans, tilts and a little roll.
glm::dquat sines(double t) {
    return orientation_from_ptr(
        {deg_to_rad(30.0 * std::sin(kTwoPi * 0.31 * t) + 12.0 * std::sin(kTwoPi * 0.83 * t + 1.0)),
         deg_to_rad(8.0 * std::sin(kTwoPi * 0.47 * t + 0.5) + 3.0 * std::sin(kTwoPi * 1.3 * t + 2.0)),
         deg_to_rad(1.0 * std::sin(kTwoPi * 0.2 * t))});
}

// Quintic ease from 0 to 1 over u in [0, 1] (zero velocity and acceleration at both ends).
double ease(double u) {
    u = std::clamp(u, 0.0, 1.0);
    return u * u * u * (10.0 + u * (-15.0 + 6.0 * u));
}

// The commissioning ritual: whip-pans that stop dead, then hold still. Peak 150 deg/s.
glm::dquat pan_fast_and_stop(double t) {
    const double cycle = 3.0;
    const double c = std::fmod(t, cycle);
    double pan = 0.0;
    if (c < 0.5) {
        pan = 40.0 * ease(c / 0.5);
    } else if (c < 1.4) {
        pan = 40.0;
    } else if (c < 1.75) {
        pan = 40.0 - 35.0 * ease((c - 1.4) / 0.35);
    } else {
        pan = 5.0 - 5.0 * ease((c - 1.75) / 0.4);
    }
    return orientation_from_ptr({deg_to_rad(pan), deg_to_rad(0.05 * pan), 0.0});  // a little tilt along
}

glm::dquat still(double) {
    return orientation_from_ptr({0.3, 0.1, 0.0});
}

struct Stream {
    double rate_hz = 100.0;
    double noise_deg = 0.005;  // per axis, a rotation-vector perturbation in the world
    double jitter_ms = 0.3;    // stamp error, standard deviation
    double latency_ms = 0.0;   // stamp = true instant + latency
    double lost = 0.0;         // probability a sample is missing
    double gap_from_s = -1.0;  // no samples between these true instants
    double gap_to_s = -1.0;
    bool flip_signs = false;               // every other sample fed as -q
    double scale = 1.0;                    // the source's angles multiplied (a wrong counts-per-degree)
    glm::dquat mount{1.0, 0.0, 0.0, 0.0};  // a constant world-side offset (mount calibration error)
};

glm::dquat noisy(const glm::dquat& q, double sigma_deg, std::mt19937_64& rng) {
    std::normal_distribution<double> n;  // unit: a zero standard deviation is not allowed
    const glm::dvec3 v = deg_to_rad(sigma_deg) * glm::dvec3(n(rng), n(rng), n(rng));
    const double a = glm::length(v);
    return a > 0.0 ? glm::angleAxis(a, v / a) * q : q;
}

// Feeds true instants [from_s, to_s) of `motion` sampled as `s` describes.
void feed(LatencyEstimator& est, bool reference, const Motion& motion, const Stream& s, double from_s, double to_s,
          std::uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> unit;
    std::uniform_real_distribution<double> uniform(0.0, 1.0);
    const double phase = uniform(rng) / s.rate_hz;
    for (std::int64_t k = 0;; ++k) {
        const double t = from_s + phase + static_cast<double>(k) / s.rate_hz;
        if (t >= to_s) {
            break;
        }
        if (uniform(rng) < s.lost || (t >= s.gap_from_s && t < s.gap_to_s)) {
            continue;
        }
        glm::dquat q = motion(t);
        if (s.scale != 1.0) {
            const PanTiltRoll a = ptr_from_orientation(q);
            q = orientation_from_ptr({a.pan * s.scale, a.tilt * s.scale, a.roll * s.scale});
        }
        q = noisy(s.mount * q, s.noise_deg, rng);
        if (s.flip_signs && k % 2 == 1) {
            q = -q;
        }
        const MonoInstant stamp{kEpochNs +
                                std::llround((t + s.latency_ms * 1e-3 + s.jitter_ms * 1e-3 * unit(rng)) * 1e9)};
        if (reference) {
            est.add_reference(stamp, q);
        } else {
            est.add_source(stamp, q);
        }
    }
}

// The pattern tracker: frame-synchronous stamps at 59.94 Hz, 0.01 degree noise, a few lost fields.
Stream grid_reference() {
    Stream r;
    r.rate_hz = 1.0 / kField5994;
    r.noise_deg = 0.01;
    r.jitter_ms = 0.0;
    r.lost = 0.02;
    return r;
}

Stream encoder(double rate_hz, double latency_ms) {
    Stream s;
    s.rate_hz = rate_hz;
    s.latency_ms = latency_ms;
    return s;
}

struct Outcome {
    std::optional<LatencyEstimate> estimate;
    const char* why_not = nullptr;
};

Outcome estimate_now(LatencyEstimator& est) {
    Outcome r;
    r.estimate = est.estimate(&r.why_not);
    return r;
}

Outcome simulate(const Motion& motion, const Stream& ref, const Stream& src, std::uint64_t seed = 1,
                 double seconds = 10.5, const LatencyEstimatorSettings& settings = {}) {
    LatencyEstimator est(settings);
    feed(est, true, motion, ref, 0.0, seconds, seed);
    feed(est, false, motion, src, 0.0, seconds, seed + 1000);
    const Outcome r = estimate_now(est);
    return r;
}

// Within the 0.2 ms, and the truth within the 3 sigma the estimator claims.
void expect_latency(const Outcome& r, double truth_ms) {
    ASSERT_TRUE(r.estimate.has_value()) << r.why_not;
    const double error_ms = r.estimate->latency.ms() - truth_ms;
    EXPECT_LT(std::abs(error_ms), 0.2);
    EXPECT_LT(std::abs(error_ms), 3.0 * r.estimate->sigma.ms()) << "sigma " << r.estimate->sigma.ms() << " ms";
    EXPECT_GT(r.estimate->sigma.ns, 0);
    EXPECT_LT(r.estimate->sigma.ms(), 0.1);  // and it claims a useful precision
    EXPECT_GT(r.estimate->correlation, 0.99);
}

TEST(LatencyEstimator, HundredHertzSourceOnSines) {
    for (const double truth : {23.4, -5.0, 0.0}) {
        SCOPED_TRACE(truth);
        const Outcome r = simulate(sines, grid_reference(), encoder(100.0, truth));
        expect_latency(r, truth);
        EXPECT_NEAR(r.estimate->scale, 1.0, 0.01);
        EXPECT_NEAR(r.estimate->span.seconds(), 9.5, 0.5);
        EXPECT_GT(r.estimate->reference_samples, 560u);
        EXPECT_GT(r.estimate->source_samples, 950u);
    }
}

TEST(LatencyEstimator, FiftyHertzReference) {
    Stream ref = grid_reference();
    ref.rate_hz = 50.0;
    expect_latency(simulate(sines, ref, encoder(100.0, 23.4)), 23.4);
    expect_latency(simulate(pan_fast_and_stop, ref, encoder(59.94, -5.0)), -5.0);
}

TEST(LatencyEstimator, FiftyHertzSourcePanFastAndStop) {
    for (const double truth : {23.4, -5.0}) {
        SCOPED_TRACE(truth);
        expect_latency(simulate(pan_fast_and_stop, grid_reference(), encoder(50.0, truth)), truth);
    }
}

TEST(LatencyEstimator, KilohertzSourceWithItsOwnNoise) {
    Stream src = encoder(1000.0, 7.3);
    src.noise_deg = 0.01;
    src.jitter_ms = 0.1;
    expect_latency(simulate(sines, grid_reference(), src), 7.3);
    expect_latency(simulate(pan_fast_and_stop, grid_reference(), src, 7), 7.3);
}

TEST(LatencyEstimator, JitteryFieldRateSourceAtFieldRate) {
    // A FreeD head at 59.94 Hz whose receive stamps were not dejittered: 1 ms of jitter.
    Stream src = encoder(1.0 / kField5994, 41.7);
    src.jitter_ms = 1.0;
    expect_latency(simulate(sines, grid_reference(), src), 41.7);
}

TEST(LatencyEstimator, SigmaIsHonestOverManyRuns) {
    // The stated uncertainty matches the scatter: over seeds, (error / sigma)^2 averages about 1.
    double sum_z2 = 0.0;
    const int runs = 12;
    for (int seed = 0; seed < runs; ++seed) {
        const Outcome r =
            simulate(sines, grid_reference(), encoder(100.0, 12.0), 100 + static_cast<std::uint64_t>(seed));
        ASSERT_TRUE(r.estimate.has_value()) << r.why_not;
        const double z = (r.estimate->latency.ms() - 12.0) / r.estimate->sigma.ms();
        EXPECT_LT(std::abs(z), 4.0);
        sum_z2 += z * z;
    }
    // Mean of 12 chi-square(1) draws: 0.25 .. 2.5 holds with probability about 0.99.
    EXPECT_GT(sum_z2 / runs, 0.25);
    EXPECT_LT(sum_z2 / runs, 2.5);
}

TEST(LatencyEstimator, ANoisyMagneticTrackerConvergesWithAnHonestSigma) {
    // 0.1 degree of noise at 100 Hz: the source's velocity derivative is mostly noise. The fit's
    // slope must come from the reference's derivative (an independent noise), else the steps are
    // far too short (no convergence in the iterations allowed) and sigma far too small.
    Stream src = encoder(100.0, 18.0);
    src.noise_deg = 0.1;
    src.jitter_ms = 0.1;
    double sum_z2 = 0.0;
    const int runs = 12;
    for (int seed = 0; seed < runs; ++seed) {
        const Outcome r = simulate(sines, grid_reference(), src, 300 + static_cast<std::uint64_t>(seed));
        ASSERT_TRUE(r.estimate.has_value()) << r.why_not;
        const double error_ms = r.estimate->latency.ms() - 18.0;
        EXPECT_LT(std::abs(error_ms), 0.5);  // noise-limited: 0.07 ms RMS over 10 s of this move
        const double z = error_ms / r.estimate->sigma.ms();
        EXPECT_LT(std::abs(z), 4.0);
        sum_z2 += z * z;
    }
    // Sigma is honest or cautious: on this move it comes out about twice the scatter (errors
    // 0.07 ms RMS, sigma 0.13 ms), which only delays an `apply`. Before the fix it did not converge.
    EXPECT_GT(sum_z2 / runs, 0.08);
    EXPECT_LT(sum_z2 / runs, 2.5);
}

TEST(LatencyEstimator, MountOffsetAndScaleErrorDoNotBias) {
    Stream src = encoder(100.0, 15.0);
    src.mount = orientation_from_ptr({deg_to_rad(0.3), deg_to_rad(-0.2), deg_to_rad(0.1)});
    src.scale = 1.01;
    const Outcome r = simulate(sines, grid_reference(), src);
    expect_latency(r, 15.0);
    EXPECT_NEAR(r.estimate->scale, 1.0 / 1.01, 0.002);
}

TEST(LatencyEstimator, AntipodalSignsDoNotMatter) {
    Stream ref = grid_reference();
    Stream src = encoder(100.0, 23.4);
    const Outcome plain = simulate(sines, ref, src);
    ref.flip_signs = true;
    src.flip_signs = true;
    const Outcome flipped = simulate(sines, ref, src);
    ASSERT_TRUE(plain.estimate && flipped.estimate);
    EXPECT_NEAR(flipped.estimate->latency.ms(), plain.estimate->latency.ms(), 1e-5);
    EXPECT_NEAR(flipped.estimate->sigma.ms(), plain.estimate->sigma.ms(), 1e-5);
    expect_latency(flipped, 23.4);
}

TEST(LatencyEstimator, NoMotionGivesNoEstimate) {
    const Outcome r = simulate(still, grid_reference(), encoder(100.0, 10.0));
    EXPECT_FALSE(r.estimate.has_value());
    EXPECT_STREQ(r.why_not, "not enough motion");
}

TEST(LatencyEstimator, LagOutsideTheRangeIsAtTheEdge) {
    const Outcome r = simulate(sines, grid_reference(), encoder(100.0, 300.0));
    EXPECT_FALSE(r.estimate.has_value());
    EXPECT_STREQ(r.why_not, "correlation peak at the edge of the lag range");
    // The same stream with a wider range is found.
    LatencyEstimatorSettings wide;
    wide.max_lag = Duration::from_ms(400.0);
    expect_latency(simulate(sines, grid_reference(), encoder(100.0, 300.0), 1, 10.5, wide), 300.0);
}

TEST(LatencyEstimator, PeriodicShakeIsAmbiguous) {
    // An 8 Hz shake repeats every 125 ms, inside the +-200 ms searched: no unique answer.
    auto shake = [](double t) {
        return orientation_from_ptr({deg_to_rad(1.0 * std::sin(kTwoPi * 8.0 * t)), 0.0, 0.0});
    };
    const Outcome r = simulate(shake, grid_reference(), encoder(100.0, 10.0));
    EXPECT_FALSE(r.estimate.has_value());
    EXPECT_STREQ(r.why_not, "ambiguous correlation peak");
}

TEST(LatencyEstimator, UnrelatedMotionIsRejected) {
    LatencyEstimator est;
    feed(est, true, sines, grid_reference(), 0.0, 10.5, 1);
    auto other = [](double t) {
        return orientation_from_ptr({deg_to_rad(20.0 * std::sin(kTwoPi * 0.53 * t + 2.0)),
                                     deg_to_rad(-15.0 * std::sin(kTwoPi * 0.71 * t)), 0.0});
    };
    feed(est, false, other, encoder(100.0, 0.0), 0.0, 10.5, 2);
    const char* why = nullptr;
    EXPECT_FALSE(est.estimate(&why).has_value());
    EXPECT_STREQ(why, "the streams do not agree (low correlation)");
    EXPECT_EQ(est.counters().failed, 1u);
}

TEST(LatencyEstimator, NotEnoughDataOrOverlap) {
    LatencyEstimator est;
    const char* why = nullptr;
    EXPECT_FALSE(est.estimate(&why).has_value());
    EXPECT_STREQ(why, "not enough samples");
    feed(est, true, sines, grid_reference(), 0.0, 10.0, 1);
    feed(est, false, sines, encoder(100.0, 0.0), 8.5, 10.0, 2);  // 1.5 s of overlap
    EXPECT_FALSE(est.estimate(&why).has_value());
    EXPECT_STREQ(why, "not enough overlap between the streams");
    EXPECT_EQ(est.counters().failed, 2u);
    EXPECT_EQ(est.counters().estimates, 0u);
}

TEST(LatencyEstimator, DuplicateAndReversedStampsAreSkipped) {
    LatencyEstimator est;
    feed(est, true, sines, grid_reference(), 0.0, 10.5, 1);
    // The source, with every 10th sample repeated (same stamp) and every 25th followed by a stale
    // one (an earlier stamp); both carry a wild orientation that would spoil the estimate.
    std::mt19937_64 rng(3);
    const glm::dquat wild = orientation_from_ptr({2.0, -1.0, 0.5});
    for (int k = 0; k < 1050; ++k) {
        const double t = 0.004 + k * 0.01;
        const MonoInstant stamp{kEpochNs + std::llround((t + 0.0234) * 1e9)};
        est.add_source(stamp, noisy(sines(t), 0.005, rng));
        if (k % 10 == 0) {
            est.add_source(stamp, wild);
        }
        if (k % 25 == 0) {
            est.add_source(stamp - Duration::from_ms(3.0), wild);
        }
    }
    const LatencyEstimatorCounters c = est.counters();
    EXPECT_EQ(c.source_samples, 1050u);
    EXPECT_EQ(c.source_out_of_order, 105u + 42u);
    const Outcome r = estimate_now(est);
    expect_latency(r, 23.4);
}

TEST(LatencyEstimator, GapInTheReferenceIsTolerated) {
    Stream ref = grid_reference();
    ref.lost = 0.05;
    ref.gap_from_s = 4.0;  // 30 fields lost in a row, mid-move
    ref.gap_to_s = 4.5;
    expect_latency(simulate(sines, ref, encoder(100.0, 23.4)), 23.4);
    expect_latency(simulate(pan_fast_and_stop, ref, encoder(100.0, -5.0)), -5.0);
}

TEST(LatencyEstimator, InvalidQuaternionsAreCountedAndSkipped) {
    LatencyEstimator est;
    const double nan = std::numeric_limits<double>::quiet_NaN();
    est.add_reference(MonoInstant{1}, glm::dquat(nan, 0.0, 0.0, 0.0));
    est.add_source(MonoInstant{1}, glm::dquat(0.0, 0.0, 0.0, 0.0));
    est.add_source(MonoInstant{2}, glm::dquat(std::numeric_limits<double>::infinity(), 0.0, 0.0, 0.0));
    EXPECT_EQ(est.counters().invalid, 3u);
    EXPECT_EQ(est.counters().reference_samples, 0u);
    // Unnormalised but finite is fine: normalised on the way in.
    LatencyEstimator scaled;
    feed(scaled, true, sines, grid_reference(), 0.0, 10.5, 1);
    std::mt19937_64 rng(5);
    for (int k = 0; k < 1050; ++k) {
        const double t = 0.002 + k * 0.01;
        scaled.add_source(MonoInstant{kEpochNs + std::llround((t + 0.003) * 1e9)}, 3.0 * noisy(sines(t), 0.005, rng));
    }
    const Outcome r = estimate_now(scaled);
    expect_latency(r, 3.0);
}

TEST(LatencyEstimator, ClockGoingFarBackRestartsTheStream) {
    LatencyEstimator est;
    const Stream ref = grid_reference();
    feed(est, true, sines, ref, 0.0, 10.5, 1);
    feed(est, false, sines, encoder(100.0, 40.0), 0.0, 10.5, 2);
    // The source's clock mapping was reset an hour back: its new stamps are an hour early.
    feed(est, false, sines, encoder(100.0, 8.0 - 3600e3), 10.5, 21.0, 3);
    EXPECT_EQ(est.counters().restarts, 1u);
    feed(est, true, sines, ref, 10.5, 21.0, 4);
    const char* why = nullptr;
    // The old source samples are gone; the new ones do not overlap the reference.
    EXPECT_FALSE(est.estimate(&why).has_value());
    EXPECT_STREQ(why, "not enough overlap between the streams");
}

TEST(LatencyEstimator, GapOfHoursUsesOnlyTheNewData) {
    LatencyEstimator est;
    feed(est, true, sines, grid_reference(), 0.0, 10.5, 1);
    feed(est, false, sines, encoder(100.0, 40.0), 0.0, 10.5, 2);
    // Two hours later the source comes back with a different latency.
    feed(est, true, pan_fast_and_stop, grid_reference(), 7200.0, 7210.5, 3);
    feed(est, false, pan_fast_and_stop, encoder(100.0, 12.5), 7200.0, 7210.5, 4);
    const Outcome r = estimate_now(est);
    expect_latency(r, 12.5);
}

TEST(LatencyEstimator, ClearForgetsBothStreams) {
    LatencyEstimator est;
    feed(est, true, sines, grid_reference(), 0.0, 10.5, 1);
    feed(est, false, sines, encoder(100.0, 40.0), 0.0, 10.5, 2);
    ASSERT_TRUE(est.estimate().has_value());
    est.clear();
    const char* why = nullptr;
    EXPECT_FALSE(est.estimate(&why).has_value());
    EXPECT_STREQ(why, "not enough samples");
    // After the latency was changed, the stamps restart at the same times: accepted again.
    feed(est, true, sines, grid_reference(), 0.0, 10.5, 5);
    feed(est, false, sines, encoder(100.0, 2.0), 0.0, 10.5, 6);
    const Outcome r = estimate_now(est);
    expect_latency(r, 2.0);
}

TEST(LatencyEstimator, EstimatesWhileTheFieldLoopFeeds) {
    // Feeding on one thread while another estimates: the rings wrap during the snapshots.
    LatencyEstimator est;
    std::atomic<bool> done{false};
    std::atomic<bool> estimating{false};
    std::thread field_loop([&] {
        while (!estimating) {  // on a busy machine the feeding could otherwise end before any estimate
            std::this_thread::yield();
        }
        feed(est, true, sines, grid_reference(), 0.0, 30.0, 1);
        feed(est, false, sines, encoder(100.0, 23.4), 0.0, 30.0, 2);
        done = true;
    });
    int calls = 0;
    do {
        estimating = true;
        (void)est.estimate();
        ++calls;
    } while (!done);
    field_loop.join();
    EXPECT_GT(calls, 0);
    const Outcome r = estimate_now(est);
    expect_latency(r, 23.4);
}

TEST(LatencyEstimator, RejectsSettingsThatCannotWork) {
    auto make = [](auto change) {
        LatencyEstimatorSettings s;
        change(s);
        return s;
    };
    EXPECT_THROW(LatencyEstimator(make([](auto& s) { s.step = Duration{0}; })), std::invalid_argument);
    EXPECT_THROW(LatencyEstimator(make([](auto& s) { s.max_lag = Duration::from_ms(1.0); })), std::invalid_argument);
    EXPECT_THROW(LatencyEstimator(make([](auto& s) { s.velocity_baseline = Duration{1}; })), std::invalid_argument);
    EXPECT_THROW(LatencyEstimator(make([](auto& s) { s.window = Duration::from_seconds(-1.0); })),
                 std::invalid_argument);
    EXPECT_THROW(LatencyEstimator(make([](auto& s) { s.max_source_rate_hz = 0.0; })), std::invalid_argument);
    EXPECT_THROW(LatencyEstimator(make([](auto& s) { s.ambiguity_ratio = 1.5; })), std::invalid_argument);
    EXPECT_THROW(LatencyEstimator(make([](auto& s) { s.step = Duration{1}; })), std::invalid_argument);
}

}  // namespace
}  // namespace vset::tracking
