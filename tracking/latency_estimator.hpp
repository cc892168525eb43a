// Estimates a tracking source's latency against a time reference by matching angular velocity.
//
// The reference is a source whose stamps are right (the frame-synchronous pattern tracker: its
// sample for field n describes field n's instant), or a source designated as the reference. Both
// streams are fed camera orientations in the world (after their mount transforms) with their
// stamped instants. A constant rotation between the two (a mount calibration error on either
// side) changes the world angular velocity by at most that small rotation, so it does not bias
// the estimate; a scale error (wrong counts per degree) is reported as `scale`.
//
// Method, per estimate():
//  1. Each stream's orientations are slerped onto a uniform grid (settings.step) and turned into
//     world angular velocity over a centred baseline (settings.velocity_baseline):
//     w(t) = rotvec(q(t + h/2) * q(t - h/2)^-1) / h. The baseline is the same for both streams,
//     so its smoothing is the same symmetric filter on both and shifts neither; it keeps the
//     differencing of 0.01 degree noise from swamping the motion. Grid points whose interpolation
//     spans a gap longer than settings.max_gap (lost fields) are left out.
//  2. Coarse: the vector cross-correlation (sum of per-axis products, normalised per lag)
//     rho(m) = sum w_ref(t) . w_src(t + m step) / sqrt(sum |w_ref|^2 sum |w_src(t + m step)|^2)
//     for |m step| <= max_lag; its maximum must be unique (no other local maximum outside the
//     half-height main lobe reaching ambiguity_ratio of it) and not at the edge of the range.
//     Every 4th grid point is used there: the velocities are smooth over the baseline.
//  3. Fine: Gauss-Newton on the least-squares fit w_ref(t) ~ scale * w_src(t + tau), from the
//     coarse peak, with the source velocity linearly interpolated between grid points and its
//     derivative taken over the same baseline. (Maximising rho(tau) itself would be biased: the
//     noise variance of a linear interpolation changes with the fractional lag, and near the top
//     rho is so flat that this ripple, not the motion, would place the peak.) The fit's slope is
//     taken against the reference's own derivative, whose noise is independent of the source's:
//     with the source's derivative squared, a noisy source (a magnetic tracker's 0.1 degree)
//     made the steps many times too short and sigma many times too small.
//  4. Uncertainty: the curvature of that fit and the noise in its residual, measured on the data.
//     To first order the fit's score is sum_j c_j . p_j, with p the orientation residual
//     (reference against shifted source, a moving average removed) and c the fit's weights; p's
//     noise is correlated only over a couple of sample spacings, so its variance is summed over
//     that short lag window. Sigma covers orientation noise, stamp jitter, interpolation across
//     lost fields; it cannot see an error common to both streams.
//
// Measured (40-150 simulated 10 s windows each, tests/tracking/latency_estimator_test.cpp
// motions; reference 59.94 Hz, 0.01 degree noise, 2 % lost fields; source 0.005 degree noise,
// 0.3 ms stamp jitter): RMS error 0.014-0.022 ms on busy pans and tilts and 0.029-0.062 ms on
// pan-fast-and-stop (worst single window 0.15 ms, a 50 Hz source), for 50 Hz to 1 kHz sources;
// RMS of error / sigma 1.0-1.2 (1.45 at 1 kHz with 0.3 ms jitter, where reordered stamps are
// dropped). A 59.94 Hz source with 1 ms of stamp jitter: RMS 0.06 ms on pans, 0.14 ms on
// pan-fast-and-stop (sigma says so: use a longer window there). A 100 Hz source with 0.1 degree
// of noise (a magnetic tracker): 0.07 ms RMS on pans, sigma about twice that (cautious). The
// accuracy table's section 6 has the window against the error for the studio's sources. About
// 5-7 ms per estimate() on a 10 s window; about 10 ns per add_*().
//
// Threading: add_reference()/add_source() are called from the field loop thread; each appends to
// a ring allocated at construction under a mutex held only for the append (no allocation, no
// maths beyond normalising q). estimate() may run on any other thread: it copies the rings in
// short chunks (the field loop never waits for more than one chunk) and computes outside the
// lock, in buffers allocated at construction. Calls to estimate() are serialised.
#pragma once

#include <cstddef>
#include <cstdint>
#include <mutex>
#include <optional>
#include <vector>

#include <glm/gtc/quaternion.hpp>
#include <glm/vec3.hpp>

#include "core/time.hpp"

namespace vset::tracking {

struct LatencyEstimatorSettings {
    Duration window = Duration::from_seconds(10.0);  // the newest stretch of overlap used
    Duration max_lag = Duration::from_ms(200.0);     // latencies searched: -max_lag .. +max_lag
    // Resampling grid, about 1 ms, deliberately no divisor of common sample periods: a grid in step
    // with a source (1 ms against 1 kHz) puts every point at the same phase between samples, and
    // stamp jitter then biases the interpolation (measured 0.008 ms at 0.2 ms jitter).
    Duration step{987'654};
    Duration velocity_baseline = Duration::from_ms(40.0);  // h above; rounded to an even number of steps
    Duration max_gap = Duration::from_ms(100.0);           // longer gaps between samples are not bridged
    Duration min_span = Duration::from_seconds(3.0);       // usable overlap needed
    double min_rate_deg_s = 5.0;                           // RMS angular speed of the reference over the window needed
    double min_correlation = 0.8;                          // a lower peak: the sources do not see the same motion
    double ambiguity_ratio = 0.9;          // a second peak this high (relative) makes the peak ambiguous
    double max_reference_rate_hz = 120.0;  // ring sizes (window + lag range at these rates);
    double max_source_rate_hz = 1000.0;    // faster streams still work, over a shorter span
};

struct LatencyEstimate {
    // The source's samples describe instants this much earlier than their stamps (true instant =
    // stamped t - latency). Relative to the stamps fed: add it to the latency already subtracted.
    Duration latency;
    Duration sigma;                     // one standard deviation (see the header comment)
    double correlation = 0.0;           // normalised vector correlation at the peak, <= 1
    double scale = 0.0;                 // |w_ref| / |w_src| fitted; 1 when both measure angles alike
    double rms_rate_deg_s = 0.0;        // the reference's RMS angular speed over the span
    std::size_t reference_samples = 0;  // samples of each stream inside the span used
    std::size_t source_samples = 0;
    Duration span;  // length of the stretch compared
};

struct LatencyEstimatorCounters {
    std::uint64_t reference_samples = 0;  // accepted
    std::uint64_t source_samples = 0;
    std::uint64_t reference_out_of_order = 0;  // stamp not after the previous one: skipped
    std::uint64_t source_out_of_order = 0;
    std::uint64_t invalid = 0;   // non-finite or zero quaternion: skipped
    std::uint64_t restarts = 0;  // a stamp more than a window before the previous: the ring restarted
    std::uint64_t estimates = 0;
    std::uint64_t failed = 0;  // estimate() returned nullopt
};

class LatencyEstimator {
public:
    // Throws std::invalid_argument on settings that cannot work (non-positive durations or rates,
    // a lag range or baseline shorter than two steps, a window above 10^7 steps).
    explicit LatencyEstimator(const LatencyEstimatorSettings& settings = {});

    // t: the sample's stamped instant (after the latency already configured); q: camera -> world.
    void add_reference(MonoInstant t, const glm::dquat& q);
    void add_source(MonoInstant t, const glm::dquat& q);

    // nullopt with *why_not set to a static string when there is not enough data, overlap or
    // motion, the sources disagree, or the correlation peak is ambiguous or at the edge of the
    // lag range.
    std::optional<LatencyEstimate> estimate(const char** why_not = nullptr);

    // Forgets both streams (e.g. after the source's configured latency changed, since its stamps
    // changed meaning). Counters keep counting.
    void clear();
    LatencyEstimatorCounters counters() const;
    const LatencyEstimatorSettings& settings() const { return settings_; }

private:
    struct Stamped {
        std::int64_t t_ns = 0;
        glm::dquat q{1.0, 0.0, 0.0, 0.0};
    };

    // Append-only ring; `written` counts every append, the oldest held is written - size.
    struct Ring {
        std::vector<Stamped> buf;
        std::uint64_t written = 0;
        std::uint64_t first_valid = 0;  // index of the first sample since the last restart/clear
        std::int64_t last_t_ns = 0;
    };

    // A stream's velocity on the grid: w[i] at grid time origin + (i - lead) * step.
    struct Velocity {
        std::vector<glm::dvec3> w;
        std::vector<std::uint8_t> valid;
        std::vector<glm::dquat> q;  // orientation grid scratch
        std::vector<std::uint8_t> q_valid;
        std::size_t size = 0;
    };

    void add(Ring& ring, std::uint64_t& accepted, std::uint64_t& out_of_order, MonoInstant t, const glm::dquat& q);
    std::size_t snapshot(const Ring& ring, std::vector<Stamped>& out) const;
    std::optional<LatencyEstimate> compute(const char** why_not);
    void velocity_on_grid(const std::vector<Stamped>& s, std::size_t n, std::int64_t first_ns, std::size_t points,
                          Velocity& out) const;

    LatencyEstimatorSettings settings_;
    std::int64_t half_baseline_steps_ = 1;  // H: velocity over +-H steps
    std::int64_t lag_steps_ = 1;            // M: coarse lags -M .. M

    mutable std::mutex feed_mutex_;  // guards the rings and counters_
    Ring reference_;
    Ring source_;
    LatencyEstimatorCounters counters_;

    std::mutex compute_mutex_;  // serialises estimate(); guards the scratch below
    std::vector<Stamped> ref_snap_;
    std::vector<Stamped> src_snap_;
    Velocity ref_vel_;
    Velocity src_vel_;
    std::vector<double> coarse_;
    std::vector<glm::dvec3> accel_;         // d w_src / d tau per reference grid point
    std::vector<glm::dvec3> resid_;         // orientation residual per reference q-grid point
    std::vector<glm::dvec3> resid_prefix_;  // its running sum, and the count of valid points
    std::vector<std::uint32_t> resid_count_;
    std::vector<double> z_;
    std::vector<std::uint32_t> src_invalid_prefix_;
};

}  // namespace vset::tracking
