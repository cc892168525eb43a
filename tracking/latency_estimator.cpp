#include "tracking/latency_estimator.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "tracking/camera.hpp"
#include "tracking/pose_buffer.hpp"

namespace vset::tracking {
namespace {

// The fine fit stays within a step of its whole-lag centre; the velocity interpolation there
// reads up to two steps either side.
constexpr std::int64_t kFinePad = 2;
constexpr std::size_t kCoarseStride = 4;
// The field loop waits for at most one chunk of the snapshot copy.
constexpr std::uint64_t kSnapshotChunk = 256;
constexpr int kMaxIterations = 20;
// The residual detrending window: at least this long, and this many sample spacings either side.
constexpr double kDetrendMinSeconds = 0.1;
constexpr double kDetrendSpacings = 10.0;

// Rotation vector (radians, in a's outer frame) of the rotation from a to b: log(b * a^-1).
glm::dvec3 rotation_vector(const glm::dquat& a, const glm::dquat& b) {
    glm::dquat d = b * glm::conjugate(a);
    if (d.w < 0.0) {
        d = -d;  // q and -q are the same rotation: take the short way round
    }
    const glm::dvec3 v(d.x, d.y, d.z);
    const double s = glm::length(v);
    if (s < 1e-12) {
        return 2.0 * v;
    }
    return (2.0 * std::atan2(s, d.w) / s) * v;
}

std::size_t ring_capacity(const LatencyEstimatorSettings& s, double rate_hz) {
    // The window, the lag range either side and a second of slack, at the stream's top rate.
    const double seconds = s.window.seconds() + 2.0 * s.max_lag.seconds() + 1.0;
    return static_cast<std::size_t>(std::ceil(seconds * rate_hz)) + 16;
}

// Linear interpolation of a grid signal at fractional index x (both neighbours valid).
glm::dvec3 lerp_at(const std::vector<glm::dvec3>& w, double x) {
    const double base = std::floor(x);
    const auto j = static_cast<std::size_t>(base);
    const double u = x - base;
    return w[j] + u * (w[j + 1] - w[j]);
}

}  // namespace

LatencyEstimator::LatencyEstimator(const LatencyEstimatorSettings& settings) : settings_(settings) {
    const auto& s = settings_;
    if (s.step.ns <= 0 || s.window.ns <= 0 || s.max_gap.ns <= 0 || s.min_span.ns <= 0) {
        throw std::invalid_argument("latency estimator: step, window, max_gap and min_span must be positive");
    }
    if (s.max_lag.ns < 2 * s.step.ns || s.velocity_baseline.ns < 2 * s.step.ns) {
        throw std::invalid_argument("latency estimator: max_lag and velocity_baseline must be at least two steps");
    }
    if (s.window.ns / s.step.ns > 10'000'000) {
        throw std::invalid_argument("latency estimator: window above 10^7 steps");
    }
    if (!(s.max_reference_rate_hz > 0.0) || !(s.max_source_rate_hz > 0.0) || !std::isfinite(s.max_reference_rate_hz) ||
        !std::isfinite(s.max_source_rate_hz) || s.max_reference_rate_hz * s.window.seconds() > 1e8 ||
        s.max_source_rate_hz * s.window.seconds() > 1e8) {
        throw std::invalid_argument("latency estimator: sample rates must be positive and finite");
    }
    if (!(s.ambiguity_ratio > 0.0 && s.ambiguity_ratio <= 1.0) || !(s.min_correlation <= 1.0) ||
        !std::isfinite(s.min_rate_deg_s)) {
        throw std::invalid_argument("latency estimator: ambiguity_ratio in (0, 1], min_correlation <= 1");
    }
    half_baseline_steps_ = std::max<std::int64_t>(
        1, std::llround(0.5 * static_cast<double>(s.velocity_baseline.ns) / static_cast<double>(s.step.ns)));
    lag_steps_ = (s.max_lag.ns + s.step.ns - 1) / s.step.ns;

    reference_.buf.resize(ring_capacity(s, s.max_reference_rate_hz));
    source_.buf.resize(ring_capacity(s, s.max_source_rate_hz));
    ref_snap_.resize(reference_.buf.size());
    src_snap_.resize(source_.buf.size());

    const auto grid = static_cast<std::size_t>(s.window.ns / s.step.ns + 1);
    const auto h2 = static_cast<std::size_t>(2 * half_baseline_steps_);
    const auto lead = static_cast<std::size_t>(2 * (lag_steps_ + kFinePad + half_baseline_steps_));
    auto size_velocity = [](Velocity& v, std::size_t points, std::size_t baseline) {
        v.q.resize(points + baseline);
        v.q_valid.resize(points + baseline);
        v.w.resize(points);
        v.valid.resize(points);
    };
    size_velocity(ref_vel_, grid, h2);
    size_velocity(src_vel_, grid + lead, h2);
    coarse_.resize(static_cast<std::size_t>(2 * lag_steps_ + 1));
    accel_.resize(grid);
    resid_.resize(grid + h2);
    resid_prefix_.resize(grid + h2 + 1);
    resid_count_.resize(grid + h2 + 1);
    z_.resize(grid + h2);
    src_invalid_prefix_.resize(grid + lead + 1);
}

void LatencyEstimator::add(Ring& ring, std::uint64_t& accepted, std::uint64_t& out_of_order, MonoInstant t,
                           const glm::dquat& q) {
    const double len = glm::length(q);
    const bool usable = std::isfinite(len) && len > 1e-9;
    std::lock_guard lock(feed_mutex_);
    if (!usable) {
        ++counters_.invalid;
        return;
    }
    if (ring.written > ring.first_valid && t.ns <= ring.last_t_ns) {
        if (t.ns >= ring.last_t_ns - settings_.window.ns) {
            ++out_of_order;  // duplicate or reversed stamp
            return;
        }
        ring.first_valid = ring.written;  // the stream's clock went back a long way: start over
        ++counters_.restarts;
    }
    ring.buf[ring.written % ring.buf.size()] = Stamped{t.ns, q / len};
    ++ring.written;
    ring.last_t_ns = t.ns;
    ++accepted;
}

void LatencyEstimator::add_reference(MonoInstant t, const glm::dquat& q) {
    add(reference_, counters_.reference_samples, counters_.reference_out_of_order, t, q);
}

void LatencyEstimator::add_source(MonoInstant t, const glm::dquat& q) {
    add(source_, counters_.source_samples, counters_.source_out_of_order, t, q);
}

void LatencyEstimator::clear() {
    std::lock_guard lock(feed_mutex_);
    reference_.first_valid = reference_.written;
    source_.first_valid = source_.written;
}

LatencyEstimatorCounters LatencyEstimator::counters() const {
    std::lock_guard lock(feed_mutex_);
    return counters_;
}

std::size_t LatencyEstimator::snapshot(const Ring& ring, std::vector<Stamped>& out) const {
    const std::uint64_t cap = ring.buf.size();
    auto oldest_held = [&] { return std::max(ring.first_valid, ring.written > cap ? ring.written - cap : 0); };
    std::uint64_t next = 0;
    std::uint64_t end = 0;
    std::uint64_t epoch = 0;
    {
        std::lock_guard lock(feed_mutex_);
        next = oldest_held();
        end = ring.written;
        epoch = ring.first_valid;
    }
    std::size_t n = 0;
    while (next < end) {
        std::lock_guard lock(feed_mutex_);
        if (ring.first_valid != epoch) {
            return 0;  // restarted or cleared meanwhile: the next call sees the new stream
        }
        next = std::max(next, oldest_held());  // the oldest may have been overwritten meanwhile
        const std::uint64_t stop = std::min(end, next + kSnapshotChunk);
        for (; next < stop; ++next) {
            out[n++] = ring.buf[next % cap];
        }
    }
    return n;
}

void LatencyEstimator::velocity_on_grid(const std::vector<Stamped>& s, std::size_t n, std::int64_t first_ns,
                                        std::size_t points, Velocity& out) const {
    // Orientation on the grid first_ns + i step, i < points + 2H; slerp between the samples
    // either side, none across a gap longer than max_gap or outside the samples.
    const auto h2 = static_cast<std::size_t>(2 * half_baseline_steps_);
    std::size_t i = 0;
    for (std::size_t g = 0; g < points + h2; ++g) {
        const std::int64_t x = first_ns + static_cast<std::int64_t>(g) * settings_.step.ns;
        while (i + 2 < n && s[i + 1].t_ns <= x) {
            ++i;
        }
        const bool inside = n >= 2 && x >= s[i].t_ns && x <= s[i + 1].t_ns;
        const std::int64_t gap = n >= 2 ? s[i + 1].t_ns - s[i].t_ns : 0;
        out.q_valid[g] = inside && gap <= settings_.max_gap.ns;
        if (out.q_valid[g]) {
            const double u = static_cast<double>(x - s[i].t_ns) / static_cast<double>(gap);
            out.q[g] = slerp_shortest(s[i].q, s[i + 1].q, u);
        }
    }
    // Velocity centred on grid point g + H, over the baseline 2H steps.
    const double baseline_s = static_cast<double>(h2) * settings_.step.seconds();
    for (std::size_t g = 0; g < points; ++g) {
        out.valid[g] = out.q_valid[g] && out.q_valid[g + h2];
        out.w[g] = out.valid[g] ? rotation_vector(out.q[g], out.q[g + h2]) / baseline_s : glm::dvec3(0.0);
    }
    out.size = points;
}

std::optional<LatencyEstimate> LatencyEstimator::estimate(const char** why_not) {
    const char* reason = nullptr;
    std::optional<LatencyEstimate> result;
    {
        std::lock_guard lock(compute_mutex_);
        result = compute(&reason);
    }
    {
        std::lock_guard lock(feed_mutex_);
        ++(result ? counters_.estimates : counters_.failed);
    }
    if (why_not != nullptr) {
        *why_not = result ? nullptr : reason;
    }
    return result;
}

std::optional<LatencyEstimate> LatencyEstimator::compute(const char** why_not) {
    const auto& cfg = settings_;
    const std::int64_t step = cfg.step.ns;
    const std::int64_t H = half_baseline_steps_;
    const std::int64_t M = lag_steps_;
    const std::int64_t lead = M + kFinePad + H;  // source grid points before the reference's first

    const std::size_t n_ref = snapshot(reference_, ref_snap_);
    const std::size_t n_src = snapshot(source_, src_snap_);
    if (n_ref < 2 || n_src < 2) {
        *why_not = "not enough samples";
        return std::nullopt;
    }

    // The newest stretch both streams cover, trimmed so the source covers every lag tried.
    const std::int64_t t_end = std::min(ref_snap_[n_ref - 1].t_ns, src_snap_[n_src - 1].t_ns);
    const std::int64_t t_begin = std::max({ref_snap_[0].t_ns, src_snap_[0].t_ns, t_end - cfg.window.ns});
    const std::int64_t margin = (lead + H) * step;
    const std::int64_t g0 = t_begin + margin;
    const std::int64_t usable = t_end - margin - g0;
    if (usable < cfg.min_span.ns) {
        *why_not = "not enough overlap between the streams";
        return std::nullopt;
    }
    const auto n_grid = std::min(static_cast<std::size_t>(usable / step + 1), accel_.size());

    velocity_on_grid(ref_snap_, n_ref, g0 - H * step, n_grid, ref_vel_);
    velocity_on_grid(src_snap_, n_src, g0 - (lead + H) * step, n_grid + static_cast<std::size_t>(2 * lead), src_vel_);
    const auto& wr = ref_vel_.w;
    const auto& ws = src_vel_.w;

    std::size_t ref_valid = 0;
    double ref_power = 0.0;
    for (std::size_t k = 0; k < n_grid; ++k) {
        if (ref_vel_.valid[k]) {
            ++ref_valid;
            ref_power += glm::dot(wr[k], wr[k]);
        }
    }
    const auto min_points = static_cast<std::size_t>(cfg.min_span.ns / step / 2);
    if (ref_valid < std::max<std::size_t>(min_points, 2)) {
        *why_not = "reference has too many gaps";
        return std::nullopt;
    }
    const double rms_rate = std::sqrt(ref_power / static_cast<double>(ref_valid));
    if (rad_to_deg(rms_rate) < cfg.min_rate_deg_s) {
        *why_not = "not enough motion";
        return std::nullopt;
    }

    // Coarse: normalised vector correlation at every whole lag, over every kCoarseStride-th point
    // (the velocities are smoothed over the baseline, so neighbours add little; the fine fit uses
    // them all).
    const double nan = std::numeric_limits<double>::quiet_NaN();
    std::size_t ref_valid_coarse = 0;
    for (std::size_t k = 0; k < n_grid; k += kCoarseStride) {
        ref_valid_coarse += ref_vel_.valid[k] ? 1 : 0;
    }
    std::int64_t best = 0;
    double best_c = -std::numeric_limits<double>::infinity();
    for (std::int64_t m = -M; m <= M; ++m) {
        double rs = 0.0, rr = 0.0, ss = 0.0;
        std::size_t count = 0;
        const auto off = static_cast<std::size_t>(lead + m);
        for (std::size_t k = 0; k < n_grid; k += kCoarseStride) {
            if (ref_vel_.valid[k] && src_vel_.valid[k + off]) {
                const glm::dvec3& a = wr[k];
                const glm::dvec3& b = ws[k + off];
                rs += glm::dot(a, b);
                rr += glm::dot(a, a);
                ss += glm::dot(b, b);
                ++count;
            }
        }
        const double c = count * 2 >= ref_valid_coarse && rr > 0.0 && ss > 0.0 ? rs / std::sqrt(rr * ss) : nan;
        coarse_[static_cast<std::size_t>(m + M)] = c;
        if (c > best_c) {
            best_c = c;
            best = m;
        }
    }
    if (!std::isfinite(best_c)) {
        *why_not = "the streams do not overlap at any lag";
        return std::nullopt;
    }
    // Disagreement first: where an unrelated stream peaks means nothing.
    if (best_c < cfg.min_correlation) {
        *why_not = "the streams do not agree (low correlation)";
        return std::nullopt;
    }
    if (best <= -M + 1 || best >= M - 1) {
        *why_not = "correlation peak at the edge of the lag range";
        return std::nullopt;
    }
    {
        // Another local maximum nearly as high, outside the main lobe (down to half the peak).
        auto c_at = [&](std::int64_t m) { return coarse_[static_cast<std::size_t>(m + M)]; };
        std::int64_t lo = best, hi = best;
        while (lo > -M && c_at(lo - 1) > 0.5 * best_c) {
            --lo;
        }
        while (hi < M && c_at(hi + 1) > 0.5 * best_c) {
            ++hi;
        }
        for (std::int64_t m = -M; m <= M; ++m) {
            if (m >= lo && m <= hi) {
                continue;
            }
            const double c = c_at(m);
            const bool local_max = (m == -M || !(c_at(m - 1) > c)) && (m == M || !(c_at(m + 1) > c));
            if (local_max && c >= cfg.ambiguity_ratio * best_c) {
                *why_not = "ambiguous correlation peak";
                return std::nullopt;
            }
        }
    }

    // Fine: reference points whose source neighbourhood is valid for every lag of the bracket.
    auto& prefix = src_invalid_prefix_;
    prefix[0] = 0;
    for (std::size_t j = 0; j < src_vel_.size; ++j) {
        prefix[j + 1] = prefix[j] + (src_vel_.valid[j] ? 0u : 1u);
    }
    const std::int64_t reach = kFinePad + H;
    std::int64_t centre_lag = best;  // the whole lag the fine fit works around
    auto fine_ok = [&](std::size_t k) {
        const auto j = static_cast<std::int64_t>(k) + lead + centre_lag;
        return ref_vel_.valid[k] &&
               prefix[static_cast<std::size_t>(j + reach + 1)] == prefix[static_cast<std::size_t>(j - reach)];
    };
    auto enough_fine_points = [&] {
        std::size_t fine_points = 0;
        for (std::size_t k = 0; k < n_grid; ++k) {
            fine_points += fine_ok(k) ? 1 : 0;
        }
        return fine_points * 2 >= ref_valid;
    };
    if (!enough_fine_points()) {
        *why_not = "source has too many gaps";
        return std::nullopt;
    }
    // Fine: Gauss-Newton on the least-squares fit w_ref ~ scale * w_src(t + tau), the scale taken
    // at the coarse peak. The update uses the wide-baseline derivative and nothing quadratic in
    // the interpolated source velocity: the noise variance of a linear interpolation changes with
    // the fractional lag, so maximising rho(tau) itself is pulled towards grid points or midpoints.
    // The slope of the fit's score is scale sum a_true . a. With a precise source, scale sum |a|^2
    // estimates it best. With a noisy one (a magnetic tracker's 0.1 degree) sum |a|^2 adds the
    // derivative's noise power, many times the motion's: the steps come out that much too short
    // (no convergence) and sigma that much too small. Then sum a_ref . a, with the reference's
    // own derivative (an independent noise), is the estimate: unbiased, as long as the reference
    // is the cleaner stream (a pattern tracker that lost fields has its velocity bridged over
    // the gaps, which also flattens its derivative). Which stream is cleaner is read off the
    // derivative powers at the coarse peak.
    const double baseline_s = static_cast<double>(2 * H) * cfg.step.seconds();
    const auto h = static_cast<std::size_t>(H);
    auto ref_accel_ok = [&](std::size_t k) {
        return k >= h && k + h < n_grid && ref_vel_.valid[k - h] && ref_vel_.valid[k + h];
    };
    struct Fit {
        double score = 0.0;            // sum e . a
        double curvature = 0.0;        // the score's slope (scale sum |a_true|^2), as chosen above
        double source_power = 0.0;     // sum |a|^2
        double cross_power = 0.0;      // sum a_ref . a
        double reference_power = 0.0;  // sum |a_ref|^2
        double rs = 0.0, rr = 0.0, ss = 0.0;
    };
    bool cross_slope = false;
    auto fit_at = [&](double f, double scale, bool keep_accel) {
        Fit fit;
        for (std::size_t k = 0; k < n_grid; ++k) {
            if (keep_accel) {
                accel_[k] = glm::dvec3(0.0);
            }
            if (!fine_ok(k) || !ref_accel_ok(k)) {
                continue;
            }
            const double x = static_cast<double>(k + static_cast<std::size_t>(lead + centre_lag)) + f;
            const glm::dvec3 b = lerp_at(ws, x);
            const glm::dvec3 a =
                (lerp_at(ws, x + static_cast<double>(H)) - lerp_at(ws, x - static_cast<double>(H))) / baseline_s;
            const double s_k = glm::dot(wr[k] - scale * b, a);
            if (keep_accel) {
                accel_[k] = a;
            }
            fit.score += s_k;
            const glm::dvec3 a_ref = (wr[k + h] - wr[k - h]) / baseline_s;
            fit.source_power += glm::dot(a, a);
            fit.cross_power += glm::dot(a_ref, a);
            fit.reference_power += glm::dot(a_ref, a_ref);
            fit.rs += glm::dot(wr[k], b);
            fit.rr += glm::dot(wr[k], wr[k]);
            fit.ss += glm::dot(b, b);
        }
        fit.curvature = cross_slope ? fit.cross_power : scale * fit.source_power;
        return fit;
    };
    const Fit at_peak = fit_at(0.0, 0.0, false);
    const double scale = at_peak.rs / at_peak.ss;
    // Both carry the same motion (the reference scale times the source's), so the one with more
    // derivative power carries more noise.
    cross_slope = scale * scale * at_peak.source_power > at_peak.reference_power;
    double f = 0.0;
    bool converged = false;
    for (int i = 0; i < kMaxIterations && !converged; ++i) {
        const Fit fit = fit_at(f, scale, false);
        const double delta = fit.score / fit.curvature / cfg.step.seconds();
        if (!std::isfinite(delta)) {
            break;
        }
        f += delta;
        if (std::abs(f) > 1.0) {
            // The coarse peak was off by more than a step (noise on a flat top): move the centre.
            const std::int64_t shift = std::llround(f);
            centre_lag += shift;
            f -= static_cast<double>(shift);
            if (centre_lag <= -M + 1 || centre_lag >= M - 1) {
                *why_not = "correlation peak at the edge of the lag range";
                return std::nullopt;
            }
        }
        converged = std::abs(delta) < 1e-6;
    }
    if (!converged || !enough_fine_points()) {
        *why_not = "the least-squares fit did not converge";
        return std::nullopt;
    }

    // Uncertainty, from the curvature of the fit and the noise seen in its residual. To first
    // order the score sum_k a_k . e_k is sum_j c_j . p_j, where p is the orientation-level
    // residual (reference against shifted source) on the grid and c_j = (a_{j-2H} - a_j) / h,
    // since each velocity is a difference of two orientations. p's noise is correlated only over
    // about two sample spacings (the interpolation), so a short flat lag window estimates the
    // variance stably; the velocity residual's own strong negative correlation at 2H steps would
    // nearly cancel its positive ones and make that estimate erratic.
    const Fit final_fit = fit_at(f, scale, true);
    const double curvature = final_fit.curvature;
    // Samples of a stream inside [t_begin, t_end], and their mean spacing.
    auto spacing = [&](const std::vector<Stamped>& s, std::size_t n) {
        const auto end = s.begin() + static_cast<std::ptrdiff_t>(n);
        auto before = [](const Stamped& a, std::int64_t t) { return a.t_ns < t; };
        const auto first = std::lower_bound(s.begin(), end, t_begin, before);
        const auto last =
            std::upper_bound(first, end, t_end, [](std::int64_t t, const Stamped& a) { return t < a.t_ns; });
        const auto count = static_cast<std::size_t>(last - first);
        const double mean =
            count >= 2 ? static_cast<double>((last - 1)->t_ns - first->t_ns) / static_cast<double>(count - 1) : 0.0;
        return std::pair{count, mean};
    };
    const auto [ref_count, ref_spacing] = spacing(ref_snap_, n_ref);
    const auto [src_count, src_spacing] = spacing(src_snap_, n_src);
    const double spacing_steps = std::max(ref_spacing, src_spacing) / static_cast<double>(step);

    const std::size_t n_q = n_grid + static_cast<std::size_t>(2 * H);
    const double src_offset = static_cast<double>(lead + centre_lag) + f;  // source q index of reference q index 0
    resid_prefix_[0] = glm::dvec3(0.0);
    resid_count_[0] = 0;
    for (std::size_t j = 0; j < n_q; ++j) {
        const double x = static_cast<double>(j) + src_offset;
        const auto i0 = static_cast<std::size_t>(std::floor(x));
        const bool ok = ref_vel_.q_valid[j] && src_vel_.q_valid[i0] && src_vel_.q_valid[i0 + 1];
        glm::dvec3 r(0.0);
        if (ok) {
            const glm::dquat qs = slerp_shortest(src_vel_.q[i0], src_vel_.q[i0 + 1], x - std::floor(x));
            r = rotation_vector(ref_vel_.q[j], qs);
        }
        resid_[j] = r;
        resid_prefix_[j + 1] = resid_prefix_[j] + r;
        resid_count_[j + 1] = resid_count_[j] + (ok ? 1u : 0u);
    }
    // The residual's slow part (mount offsets, a scale error) is removed by a centred moving
    // average, long against the sample spacing; what it takes of the noise is put back below.
    const auto half_window = static_cast<std::size_t>(
        std::ceil(std::max(kDetrendMinSeconds / cfg.step.seconds(), kDetrendSpacings * spacing_steps)));
    for (std::size_t j = 0; j < n_q; ++j) {
        const glm::dvec3 c =
            ((j >= static_cast<std::size_t>(2 * H) ? accel_[j - static_cast<std::size_t>(2 * H)] : glm::dvec3(0.0)) -
             (j < n_grid ? accel_[j] : glm::dvec3(0.0))) /
            baseline_s;
        z_[j] = 0.0;
        if (c != glm::dvec3(0.0) && resid_count_[j + 1] != resid_count_[j]) {
            const std::size_t lo = j > half_window ? j - half_window : 0;
            const std::size_t hi = std::min(n_q, j + half_window + 1);
            const auto count = static_cast<double>(resid_count_[hi] - resid_count_[lo]);
            z_[j] = glm::dot(c, resid_[j] - (resid_prefix_[hi] - resid_prefix_[lo]) / count);
        }
    }
    const auto max_lag_k = static_cast<std::size_t>(std::ceil(2.0 * spacing_steps)) + 1;
    auto z_variance = [&](bool bartlett) {
        double v = 0.0;
        for (std::size_t l = 0; l <= max_lag_k && l < n_q; ++l) {
            double acc = 0.0;
            for (std::size_t j = 0; j + l < n_q; ++j) {
                acc += z_[j] * z_[j + l];
            }
            const double w = bartlett ? 1.0 - static_cast<double>(l) / static_cast<double>(max_lag_k + 1) : 1.0;
            v += (l == 0 ? 1.0 : 2.0) * w * acc;
        }
        return v;
    };
    double variance = z_variance(false);
    if (!(variance > 0.0)) {
        variance = z_variance(true);  // the flat window is not guaranteed positive; Bartlett is
    }
    variance /= std::max(0.5, 1.0 - spacing_steps / static_cast<double>(2 * half_window + 1));
    const double sigma_s = std::sqrt(std::max(variance, 0.0)) / std::abs(curvature);
    if (!std::isfinite(sigma_s)) {
        *why_not = "degenerate fit";
        return std::nullopt;
    }

    LatencyEstimate out;
    out.latency = Duration{std::llround((static_cast<double>(centre_lag) + f) * static_cast<double>(step))};
    out.sigma = Duration{std::llround(sigma_s * 1e9)};
    out.correlation = final_fit.rs / std::sqrt(final_fit.rr * final_fit.ss);
    out.scale = scale;
    out.rms_rate_deg_s = rad_to_deg(rms_rate);
    out.reference_samples = ref_count;
    out.source_samples = src_count;
    out.span = Duration{static_cast<std::int64_t>(n_grid - 1) * step};
    return out;
}

}  // namespace vset::tracking
