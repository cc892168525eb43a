// Section 6 of the accuracy-versus-time table: fusion of asynchronous tracking sources into one
// camera at each field instant, against the ground truth of simulated studios.
//
// Simulated at the sample level (no video): every source samples the true camera (a
// sim::CameraScript) at its own rate and phase, with its own noise, quantisation, stamp error and
// arrival delay, and the samples reach each method in arrival order. The video is delayed by two
// fields, so field n is evaluated when the instant two fields after it has come, with the samples
// that have arrived by then.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <map>
#include <memory>
#include <optional>
#include <ostream>
#include <random>
#include <string>
#include <vector>

#include <glm/gtc/quaternion.hpp>

#include "bench/accuracy/report.hpp"
#include "core/time.hpp"
#include "core/video_format.hpp"
#include "sim/camera_script.hpp"
#include "tracking/camera.hpp"
#include "tracking/fusion.hpp"
#include "tracking/fusion_settings.hpp"
#include "tracking/latency_estimator.hpp"
#include "tracking/pose_buffer.hpp"
#include "tracking/sample.hpp"

namespace vset::bench {

namespace {

using tracking::AxisMask;

constexpr std::int64_t kVideoDelayFields = 2;  // the frame store: video_delay_fields = 2
constexpr double kFreedAngleStepDeg = 1.0 / 32768.0;
constexpr double kFreedPositionStepMm = 1.0 / 64.0;
constexpr double kStartS = 100.0;  // runs start 100 s into the monotonic clock: no negative instants

double gauss(std::mt19937_64& rng, double sigma) {
    if (!(sigma > 0.0)) {
        return 0.0;
    }
    return std::normal_distribution<double>(0.0, sigma)(rng);
}

glm::dvec3 gauss3(std::mt19937_64& rng, double sigma) {
    return {gauss(rng, sigma), gauss(rng, sigma), gauss(rng, sigma)};
}

// exp of a rotation vector (radians, world axes).
glm::dquat rotation(const glm::dvec3& v) {
    const double angle = glm::length(v);
    return angle > 0.0 ? glm::angleAxis(angle, v / angle) : glm::dquat(1.0, 0.0, 0.0, 0.0);
}

double quantise(double v, double step) {
    return std::round(v / step) * step;
}

// ---------------------------------------------------------------------------------------------
// The studio.

// One tracking device. Arrival = instant + U(delay_min, delay_max) + j, stamp = instant +
// latency_error + j, with j ~ N(0, stamp_jitter): a source stamped on receipt has a fixed delay
// (its configured latency, wrong by latency_error) and carries its arrival jitter into its stamps;
// a device-stamped or frame-synchronous one arrives whenever its processing ends, its stamp
// unaffected.
struct SourceModel {
    std::string name;
    double rate_hz = 59.94;
    double clock_ppm = 0.0;          // the device's free-running clock against the host's
    bool frame_synchronous = false;  // samples exactly at the field instants (the pattern tracker)
    AxisMask observes = 0;
    bool encoder = false;                // noise per pan/tilt/roll axis and FreeD quantisation
    double orientation_noise_deg = 0.0;  // one sigma per axis
    double position_noise_mm = 0.0;      // one sigma per axis
    double hfov_noise_deg = 0.0;
    double focus_noise_m = 0.0;
    bool reports_covariance = false;  // a 6 x 6 covariance and an hfov sigma in each sample
    double lost_fraction = 0.0;       // samples that say "lost"
    double delay_min_ms = 1.0;
    double delay_max_ms = 1.0;
    double stamp_jitter_ms = 0.0;
    double latency_error_ms = 0.0;
    // A drifting source: a bias random walk whose standard deviation per axis reaches this much
    // by the end of the run.
    double drift_deg = 0.0;
    double drift_mm = 0.0;
    double fail_begin_s = -1.0;  // script time [begin, end): the source sends nothing
    double fail_end_s = -1.0;
};

struct Studio {
    std::string name;
    std::vector<SourceModel> sources;
    std::size_t best_single = 0;  // the source the single-source rows (PoseBuffer) use
};

SourceModel encoder_head() {
    SourceModel m;
    m.name = "head";
    m.rate_hz = 60000.0 / 1001.0;
    m.clock_ppm = 20.0;
    m.observes = tracking::kAllAxes;  // orientation and lens; position from the mount
    m.encoder = true;
    m.orientation_noise_deg = 0.0001;
    m.position_noise_mm = 0.05;
    m.hfov_noise_deg = 0.0005;
    m.focus_noise_m = 0.001;
    m.delay_min_ms = m.delay_max_ms = 1.0;
    m.stamp_jitter_ms = 0.02;
    m.latency_error_ms = 0.02;
    return m;
}

SourceModel pattern_tracker() {
    SourceModel m;
    m.name = "grid";
    m.rate_hz = 60000.0 / 1001.0;
    m.frame_synchronous = true;
    m.observes = tracking::axis_orientation | tracking::axis_position | tracking::axis_hfov;
    m.orientation_noise_deg = 0.006;
    m.position_noise_mm = 1.2;
    m.hfov_noise_deg = 0.013;
    m.reports_covariance = true;
    m.lost_fraction = 0.02;
    m.delay_min_ms = 10.0;
    m.delay_max_ms = 15.0;
    return m;
}

SourceModel magnetic() {
    SourceModel m;
    m.name = "magnetic";
    m.rate_hz = 100.0;
    m.clock_ppm = -35.0;
    m.observes = tracking::axis_orientation | tracking::axis_position;
    m.orientation_noise_deg = 0.1;
    m.position_noise_mm = 2.0;
    m.delay_min_ms = m.delay_max_ms = 8.0;
    m.stamp_jitter_ms = 0.1;
    m.latency_error_ms = 0.1;
    m.drift_deg = 0.05;
    m.drift_mm = 2.0;
    return m;
}

SourceModel optical() {
    SourceModel m;
    m.name = "optical";
    m.rate_hz = 120.0;
    m.clock_ppm = 10.0;
    m.observes = tracking::axis_orientation | tracking::axis_position;
    m.orientation_noise_deg = 0.02;
    m.position_noise_mm = 0.5;
    m.delay_min_ms = 3.0;
    m.delay_max_ms = 5.0;
    m.stamp_jitter_ms = 0.01;
    m.latency_error_ms = -0.05;
    return m;
}

std::string describe(const SourceModel& m) {
    std::string s = "`" + m.name + "`: " + fixed(m.rate_hz, 2) + " Hz";
    if (m.frame_synchronous) {
        s += " at the field instants";
    } else if (m.clock_ppm != 0.0) {
        s += " (own clock " + std::string(m.clock_ppm > 0 ? "+" : "") + fixed(m.clock_ppm, 0) + " ppm, random phase)";
    }
    s += ", observes " + tracking::axes_text(m.observes) + "; noise";
    if (m.observes & tracking::axis_orientation) {
        s += " " + fixed(m.orientation_noise_deg, 4) + " deg";
    }
    if (m.observes & (tracking::axis_position | tracking::axis_height)) {
        s += std::string(m.observes & tracking::axis_orientation ? " and " : " ") + fixed(m.position_noise_mm, 2) +
             " mm";
    }
    s += " per axis";
    if (m.observes & tracking::axis_hfov) {
        s += ", hfov " + fixed(m.hfov_noise_deg, 4) + " deg";
    }
    if (m.encoder) {
        s += " (on the pan/tilt/roll encoders), FreeD quantisation (1/32768 deg, 1/64 mm)";
    }
    if (m.reports_covariance) {
        s += ", a 6 x 6 covariance and hfov sigma in each sample matching that noise";
    }
    if (m.lost_fraction > 0.0) {
        s += ", " + fixed(100.0 * m.lost_fraction, 0) + "% lost samples";
    }
    if (m.drift_deg > 0.0 || m.drift_mm > 0.0) {
        s += ", a drifting bias (random walk reaching " + fixed(m.drift_deg, 2) + " deg and " + fixed(m.drift_mm, 1) +
             " mm per axis, one sigma, by the end of the run; configured `drifting = true`)";
    }
    s += "; arrives " +
         (m.delay_min_ms == m.delay_max_ms ? fixed(m.delay_min_ms, 1)
                                           : fixed(m.delay_min_ms, 0) + "-" + fixed(m.delay_max_ms, 0)) +
         " ms after its instant; stamp error " + fixed(m.latency_error_ms, 2) + " ms";
    if (m.stamp_jitter_ms > 0.0) {
        s += " +- " + fixed(m.stamp_jitter_ms, 2) + " ms (one sigma)";
    }
    if (m.fail_begin_s >= 0.0) {
        s += "; sends nothing from " + fixed(m.fail_begin_s, 1) + " s to " + fixed(m.fail_end_s, 1) + " s";
    }
    return s;
}

// What the source's commissioning would configure: its true noise, a bias walk that matches the
// simulated drift over a run of `run_s`, and with `stamp_jitter` its true stamp jitter.
tracking::FusionSourceSettings fusion_source(const SourceModel& m, double run_s, bool stamp_jitter) {
    tracking::FusionSourceSettings f;
    if (stamp_jitter) {
        f.stamp_jitter = Duration{std::llround(m.stamp_jitter_ms * 1e6)};
    }
    f.name = m.name;
    f.observes = m.observes;
    const double angle_q = m.encoder ? kFreedAngleStepDeg / std::sqrt(12.0) : 0.0;
    const double position_q = m.encoder ? kFreedPositionStepMm / std::sqrt(12.0) : 0.0;
    // Axes the source does not observe keep the defaults.
    if (m.observes & tracking::axis_orientation) {
        f.orientation_sigma_deg = std::hypot(m.orientation_noise_deg, angle_q);
    }
    if (m.observes & (tracking::axis_position | tracking::axis_height)) {
        f.position_sigma_m = 1e-3 * std::hypot(m.position_noise_mm, position_q);
    }
    if (m.observes & tracking::axis_hfov) {
        f.hfov_sigma_deg = m.hfov_noise_deg;
    }
    if (m.observes & tracking::axis_focus) {
        f.focus_sigma_m = m.focus_noise_m;
    }
    f.use_sample_covariance = m.reports_covariance;
    if (m.drift_deg > 0.0 || m.drift_mm > 0.0) {
        f.drifting = true;
        f.bias_walk_deg = m.drift_deg / std::sqrt(run_s);
        f.bias_walk_m = 1e-3 * m.drift_mm / std::sqrt(run_s);
    }
    return f;
}

// ---------------------------------------------------------------------------------------------
// The move and the sample streams.

struct Motion {
    std::string name;
    std::vector<sim::Keyframe> keys;
    double period_s = 0.0;
    double run_s = 0.0;  // simulated from script time 0
    double score_begin_s = 0.0;
    double score_end_s = 0.0;
    int repetitions = 1;  // runs with fresh phases and noise
    sim::CameraScript::Continuity continuity = sim::CameraScript::Continuity::c1;

    sim::CameraScript truth(MonoInstant begin) const { return {keys, period_s, begin.ns, continuity}; }
};

sim::Keyframe key_at(double t, double pan) {
    sim::Keyframe k;
    k.t_s = t;
    k.pan_deg = pan;
    k.tilt_deg = -3.0;
    k.x_m = 0.3;
    k.y_m = -2.0 + 0.002 * pan;  // a dolly move with the pan: 0.2 m/s at 100 deg/s
    k.z_m = 1.5;
    k.hfov_deg = kReferenceHfovDeg;
    k.focus_m = 4.0;
    return k;
}

Motion steady_motion() {
    return {"steady shot", {key_at(0.0, 12.0)}, 30.0, 20.0, 1.0, 20.0, 4};
}

// At rest until 1 s, a ramp (the monotone spline from rest: about 420 deg/s^2, overshooting to
// about 111 deg/s before 1.9 s), a steady 100 deg/s from 1.9 s to 3.9 s (evenly spaced keys on a
// line have exactly that slope), eased to rest at 4.8 s. Scored from 0.8 s to 5.6 s, ramps and
// all; the text prints the measured peaks.
Motion pan_motion() {
    std::vector<sim::Keyframe> keys = {key_at(0.0, 0.0), key_at(1.0, 0.0), key_at(1.4, 20.0)};
    for (int i = 1; i <= 6; ++i) {
        keys.push_back(key_at(1.4 + 0.5 * i, 20.0 + 50.0 * i));
    }
    keys.push_back(key_at(4.8, 340.0));
    keys.push_back(key_at(6.0, 340.0));
    // The loop closes by itself (a slow return from 6 s to 12 s), never simulated.
    return {"100 deg/s pan", keys, 12.0, 6.0, 0.8, 5.6, 16};
}

// The same keys with acceleration continuous (quintic segments, at rest in acceleration at every
// key): a pan whose torque ramps rather than steps, so its jerk is finite.
Motion smooth_pan_motion() {
    Motion m = pan_motion();
    m.name = "100 deg/s pan, acceleration continuous";
    m.continuity = sim::CameraScript::Continuity::c2;
    return m;
}

struct Arrival {
    std::size_t source = 0;
    tracking::TrackingSample sample;
};

struct Clocks {
    TickClock fields{find_format("1080i59.94")->field_rate()};
    std::int64_t first_field = 0;
    MonoInstant begin;  // script time 0 = the first field's instant
};

Clocks clocks() {
    Clocks c;
    c.first_field = c.fields.first_tick_at_or_after(static_cast<std::int64_t>(kStartS * 1e9));
    c.begin = MonoInstant{c.fields.instant_ns(c.first_field)};
    return c;
}

// Every sample of every source over the run, in arrival order.
std::vector<Arrival> simulate(const Studio& studio, const sim::CameraScript& truth, const Motion& motion,
                              const Clocks& clk, std::uint64_t seed) {
    std::vector<Arrival> out;
    const MonoInstant end = clk.begin + Duration::from_seconds(motion.run_s);
    for (std::size_t si = 0; si < studio.sources.size(); ++si) {
        const SourceModel& m = studio.sources[si];
        std::mt19937_64 rng(seed * 1000003u + si);
        std::uniform_real_distribution<double> unit(0.0, 1.0);
        const double period_ns = 1e9 / m.rate_hz * (1.0 + m.clock_ppm * 1e-6);
        const double phase_ns = unit(rng) * period_ns;
        const double expected = motion.run_s * m.rate_hz;
        const double rot_step = tracking::deg_to_rad(m.drift_deg) / std::sqrt(expected);
        const double pos_step = 1e-3 * m.drift_mm / std::sqrt(expected);
        glm::dvec3 bias_rot(0.0), bias_pos(0.0);
        std::uint32_t sequence = 0;
        for (std::int64_t k = 0;; ++k) {
            const MonoInstant instant =
                m.frame_synchronous ? MonoInstant{clk.fields.instant_ns(clk.first_field + k)}
                                    : clk.begin + Duration{std::llround(phase_ns + static_cast<double>(k) * period_ns)};
            if (instant >= end) {
                break;
            }
            bias_rot += gauss3(rng, rot_step);
            bias_pos += gauss3(rng, pos_step);
            const double st = truth.script_time(instant);
            if (st >= m.fail_begin_s && st < m.fail_end_s) {
                continue;
            }
            const double jitter_ns = gauss(rng, m.stamp_jitter_ms * 1e6);
            const double delay_ns = (m.delay_min_ms + (m.delay_max_ms - m.delay_min_ms) * unit(rng)) * 1e6;
            Arrival a;
            a.source = si;
            tracking::TrackingSample& s = a.sample;
            s.t = instant + Duration{std::llround(m.latency_error_ms * 1e6 + jitter_ns)};
            s.received = instant + Duration{std::max<std::int64_t>(std::llround(delay_ns + jitter_ns), 10'000)};
            s.sequence = sequence++;
            if (unit(rng) < m.lost_fraction) {
                s.lost = "no grid in view";
                out.push_back(a);
                continue;
            }
            const tracking::CameraState cam = truth.at(instant);
            const sim::Keyframe ch = truth.sample(st);
            if (m.encoder) {
                auto angle = [&](double deg) {
                    return tracking::deg_to_rad(
                        quantise(deg + gauss(rng, m.orientation_noise_deg), kFreedAngleStepDeg));
                };
                auto mm = [&](double metres) {
                    return 1e-3 * quantise(1e3 * metres + gauss(rng, m.position_noise_mm), kFreedPositionStepMm);
                };
                s.pose.orientation =
                    tracking::orientation_from_ptr({angle(ch.pan_deg), angle(ch.tilt_deg), angle(ch.roll_deg)});
                s.pose.position = glm::dvec3(mm(ch.x_m), mm(ch.y_m), mm(ch.z_m));
            } else {
                const glm::dvec3 noise = gauss3(rng, tracking::deg_to_rad(m.orientation_noise_deg));
                s.pose.orientation = rotation(bias_rot) * rotation(noise) * cam.pose.orientation;
                s.pose.position = cam.pose.position + bias_pos + gauss3(rng, 1e-3 * m.position_noise_mm);
            }
            if (m.observes & tracking::axis_hfov) {
                s.hfov = cam.hfov + tracking::deg_to_rad(gauss(rng, m.hfov_noise_deg));
            }
            if (m.observes & tracking::axis_focus) {
                s.focus_m = cam.focus_m + gauss(rng, m.focus_noise_m);
            }
            if (m.reports_covariance) {
                std::array<double, 36> c{};
                const double r = tracking::deg_to_rad(m.orientation_noise_deg);
                const double p = 1e-3 * m.position_noise_mm;
                for (int i = 0; i < 3; ++i) {
                    c[static_cast<std::size_t>(i * 7)] = r * r;
                    c[static_cast<std::size_t>((i + 3) * 7)] = p * p;
                }
                s.covariance = c;
                s.hfov_sigma = tracking::deg_to_rad(m.hfov_noise_deg);
            }
            out.push_back(a);
        }
    }
    std::stable_sort(out.begin(), out.end(),
                     [](const Arrival& a, const Arrival& b) { return a.sample.received < b.sample.received; });
    return out;
}

// ---------------------------------------------------------------------------------------------
// The methods.

class Method {
public:
    virtual ~Method() = default;
    virtual void add(std::size_t source, const tracking::TrackingSample& s) = 0;
    virtual tracking::CameraState evaluate(MonoInstant t) = 0;
    virtual std::string notes() const { return {}; }
};

// One source in a PoseBuffer: nearest sample or linear/slerp.
class BufferMethod final : public Method {
public:
    BufferMethod(std::size_t source, tracking::Interpolation mode) : source_(source), mode_(mode) {}
    void add(std::size_t source, const tracking::TrackingSample& s) override {
        if (source == source_) {
            buffer_.insert(s);
        }
    }
    tracking::CameraState evaluate(MonoInstant t) override { return buffer_.evaluate(t, mode_).camera; }

private:
    std::size_t source_;
    tracking::Interpolation mode_;
    tracking::PoseBuffer buffer_;
};

// Bench-only baseline: constant velocity from the last two samples at or before the instant, as a
// renderer without a video delay would have to (the samples after the instant are ignored).
class PredictMethod final : public Method {
public:
    explicit PredictMethod(std::size_t source) : source_(source) {}
    void add(std::size_t source, const tracking::TrackingSample& s) override {
        if (source == source_) {
            buffer_.insert(s);
        }
    }
    tracking::CameraState evaluate(MonoInstant t) override {
        std::size_t i = buffer_.size();
        while (i > 0 && buffer_[i - 1].t > t) {
            --i;
        }
        if (i < 2) {  // fewer than two samples before t: the nearest one, held
            return buffer_.evaluate(t, tracking::Interpolation::nearest).camera;
        }
        const tracking::TrackingSample& a = buffer_[i - 2];
        const tracking::TrackingSample& b = buffer_[i - 1];
        const double u = 1.0 + (t - b.t).seconds() / (b.t - a.t).seconds();
        tracking::CameraState c;
        c.pose.orientation = tracking::slerp_shortest(a.pose.orientation, b.pose.orientation, u);
        c.pose.position = a.pose.position + (b.pose.position - a.pose.position) * u;
        c.hfov = a.hfov + (b.hfov - a.hfov) * u;
        c.focus_m = b.focus_m;
        return c;
    }

private:
    std::size_t source_;
    tracking::PoseBuffer buffer_;
};

// The filter over every source, or over one (`only`: that studio source, as the filter's source 0).
class FusionMethod final : public Method {
public:
    static constexpr std::size_t kAll = static_cast<std::size_t>(-1);
    FusionMethod(const tracking::FusionSettings& settings, std::vector<tracking::FusionSourceSettings> sources,
                 std::size_t only = kAll)
        : fusion_(settings, std::move(sources)), only_(only) {}
    void add(std::size_t source, const tracking::TrackingSample& s) override {
        if (only_ == kAll) {
            (void)fusion_.add(source, s);
        } else if (source == only_) {
            (void)fusion_.add(0, s);
        }
    }
    tracking::CameraState evaluate(MonoInstant t) override { return fusion_.evaluate(t).camera; }
    std::string notes() const override {
        std::string s = "re-runs " + std::to_string(fusion_.counters().reruns) + "; gated";
        for (std::size_t i = 0; i < fusion_.source_count(); ++i) {
            const tracking::FusionSourceStatus& st = fusion_.source_status(i);
            s += (i == 0 ? " " : ", ") + fusion_.source_settings(i).name + " " + std::to_string(st.gated);
            if (st.too_old > 0) {
                s += " (" + std::to_string(st.too_old) + " too old)";
            }
        }
        return s;
    }

private:
    tracking::CameraFusion fusion_;
    std::size_t only_;
};

struct MethodSpec {
    enum Kind { nearest, linear, predict, filter };
    std::string label;
    Kind kind = filter;
    double angular_accel_deg = tracking::FusionSettings{}.angular_accel_deg;
    bool smoothing = false;
    std::string note;
    bool single_source = false;  // the filter fed only the best single source
    double smoothing_window_ms = tracking::FusionSettings{}.smoothing_window.ms();
    // Constant acceleration (white jerk of this density, deg/s^2 per sqrt s) instead of velocity.
    double angular_jerk_deg = 0.0;
    double adaptive_noise_max = 1.0;  // adaptive process noise up to this many times (1: off)
    bool stamp_jitter = false;        // each source's stamp_jitter_ms configured as simulated
};

std::vector<MethodSpec> method_specs() {
    const double q = tracking::FusionSettings{}.angular_accel_deg;
    return {
        {"nearest sample (best single source)", MethodSpec::nearest, q, false, ""},
        {"linear/slerp (best single source)", MethodSpec::linear, q, false, ""},
        {"constant velocity from the last two samples (best single source)", MethodSpec::predict, q, false,
         "bench-only baseline: no video delay used"},
        {"filter, constant velocity, angular_accel_deg " + fixed(q, 0) + "", MethodSpec::filter, q, false, ""},
        {"filter, constant velocity, angular_accel_deg " + fixed(q, 0) + ", smoothing", MethodSpec::filter, q, true,
         ""},
        {"filter, constant acceleration, angular_jerk_deg 300, smoothing", MethodSpec::filter, q, true, "", false, 25.0,
         300.0},
        {"filter, constant acceleration, angular_jerk_deg 300, adaptive noise up to 11x, smoothing", MethodSpec::filter,
         q, true, "", false, 25.0, 300.0, 11.0},
        {"filter, constant acceleration, angular_jerk_deg 300, adaptive noise up to 100x (daemon default), smoothing",
         MethodSpec::filter, q, true, "", false, 25.0, 300.0, 100.0},
        {"filter, constant acceleration, angular_jerk_deg 100, adaptive noise up to 100x, smoothing",
         MethodSpec::filter, q, true, "", false, 25.0, 100.0, 100.0},
        {"filter, constant acceleration, angular_jerk_deg 1000, smoothing", MethodSpec::filter, q, true, "", false,
         25.0, 1000.0},
        {"filter, constant acceleration, angular_jerk_deg 3000, smoothing", MethodSpec::filter, q, true, "", false,
         25.0, 3000.0},
        {"filter, constant acceleration, angular_jerk_deg 1000, no smoothing", MethodSpec::filter, q, false, "", false,
         25.0, 1000.0},
        {"filter, constant acceleration, angular_jerk_deg 30000, smoothing", MethodSpec::filter, q, true, "", false,
         25.0, 30000.0},
        {"filter, daemon defaults, smoothing over 100 ms (default 25 ms)", MethodSpec::filter, q, true,
         "smoothing_window_ms = 100", false, 100.0, 300.0, 100.0},
        {"filter, daemon defaults, best single source only", MethodSpec::filter, q, true,
         "what the other source adds or costs", true, 25.0, 300.0, 100.0},
        {"filter, daemon defaults, stamp jitter modelled", MethodSpec::filter, q, true,
         "each source's stamp_jitter_ms as simulated", false, 25.0, 300.0, 100.0, true},
        {"filter, constant velocity, angular_accel_deg " + fixed(q / 100.0, 0), MethodSpec::filter, q / 100.0, false,
         ""},
        {"filter, constant velocity, angular_accel_deg " + fixed(q / 100.0, 0) + ", smoothing", MethodSpec::filter,
         q / 100.0, true, ""},
        {"filter, constant velocity, angular_accel_deg " + fixed(q / 10.0, 0), MethodSpec::filter, q / 10.0, false, ""},
        {"filter, constant velocity, angular_accel_deg " + fixed(q / 10.0, 0) + ", smoothing", MethodSpec::filter,
         q / 10.0, true, ""},
        {"filter, constant velocity, angular_accel_deg " + fixed(q * 10.0, 0), MethodSpec::filter, q * 10.0, false, ""},
        {"filter, constant velocity, angular_accel_deg " + fixed(q * 10.0, 0) + ", smoothing", MethodSpec::filter,
         q * 10.0, true, ""},
    };
}

std::unique_ptr<Method> make_method(const MethodSpec& spec, const Studio& studio, double run_s) {
    switch (spec.kind) {
        case MethodSpec::nearest:
            return std::make_unique<BufferMethod>(studio.best_single, tracking::Interpolation::nearest);
        case MethodSpec::linear:
            return std::make_unique<BufferMethod>(studio.best_single, tracking::Interpolation::linear);
        case MethodSpec::predict:
            return std::make_unique<PredictMethod>(studio.best_single);
        case MethodSpec::filter:
            break;
    }
    tracking::FusionSettings settings;
    settings.angular_accel_deg = spec.angular_accel_deg;
    settings.smoothing = spec.smoothing;
    settings.smoothing_window = Duration::from_ms(spec.smoothing_window_ms);
    if (spec.angular_jerk_deg > 0.0) {
        settings.motion = tracking::MotionModel::constant_acceleration;
        settings.angular_jerk_deg = spec.angular_jerk_deg;
    }
    settings.adaptive_noise_max = spec.adaptive_noise_max;
    std::vector<tracking::FusionSourceSettings> sources;
    if (spec.single_source) {
        sources.push_back(fusion_source(studio.sources[studio.best_single], run_s, spec.stamp_jitter));
        return std::make_unique<FusionMethod>(settings, std::move(sources), studio.best_single);
    }
    for (const SourceModel& m : studio.sources) {
        sources.push_back(fusion_source(m, run_s, spec.stamp_jitter));
    }
    return std::make_unique<FusionMethod>(settings, std::move(sources));
}

// ---------------------------------------------------------------------------------------------
// Scoring.

struct Scores {
    std::vector<double> px, deg, mm, field_ns;
    std::vector<double> px_in_window;  // the fields inside the scenario's highlighted window
    std::string notes;                 // of the last repetition
};

struct Window {
    double begin_s = -1.0;
    double end_s = -1.0;
};

// Replays each repetition's arrivals into a fresh method, field by field.
Scores score(const MethodSpec& spec, const Studio& studio, const Motion& motion, const sim::CameraScript& truth,
             const Clocks& clk, const std::vector<std::vector<Arrival>>& runs, const Window& window) {
    Scores sc;
    const auto n_fields = static_cast<std::int64_t>(motion.run_s * clk.fields.rate().value());
    for (const std::vector<Arrival>& arrivals : runs) {
        const std::unique_ptr<Method> method = make_method(spec, studio, motion.run_s);
        std::size_t next = 0;
        for (std::int64_t i = 0; i < n_fields; ++i) {
            const std::int64_t n = clk.first_field + i;
            const MonoInstant t{clk.fields.instant_ns(n)};
            const MonoInstant now{clk.fields.instant_ns(n + kVideoDelayFields)};
            const auto t0 = SteadyClock::now();
            while (next < arrivals.size() && arrivals[next].sample.received <= now) {
                method->add(arrivals[next].source, arrivals[next].sample);
                ++next;
            }
            const tracking::CameraState c = method->evaluate(t);
            const auto t1 = SteadyClock::now();
            const double st = truth.script_time(t);
            if (st < motion.score_begin_s || st >= motion.score_end_s) {
                continue;
            }
            const tracking::CameraState want = truth.at(t);
            const double angle = angle_between(c.pose.orientation, want.pose.orientation);
            sc.px.push_back(angle_to_reference_px(angle));
            sc.deg.push_back(tracking::rad_to_deg(angle));
            sc.mm.push_back(1e3 * glm::length(c.pose.position - want.pose.position));
            sc.field_ns.push_back(elapsed_ns(t0, t1));
            if (st >= window.begin_s && st < window.end_s) {
                sc.px_in_window.push_back(sc.px.back());
            }
        }
        sc.notes = method->notes();
    }
    return sc;
}

double rms(const std::vector<double>& v) {
    double sum = 0.0;
    for (double x : v) {
        sum += x * x;
    }
    return v.empty() ? 0.0 : std::sqrt(sum / static_cast<double>(v.size()));
}

std::vector<std::vector<Arrival>> simulate_runs(const Studio& studio, const sim::CameraScript& truth,
                                                const Motion& motion, const Clocks& clk, std::uint64_t seed) {
    std::vector<std::vector<Arrival>> runs;
    for (int r = 0; r < motion.repetitions; ++r) {
        runs.push_back(simulate(studio, truth, motion, clk, seed + static_cast<std::uint64_t>(r)));
    }
    return runs;
}

std::size_t samples_per_run(const std::vector<std::vector<Arrival>>& runs) {
    return runs.empty() ? 0 : runs.front().size();
}

const char* kTableHead =
    "| method | motion | fields | RMS (px) | median (px) | p99 (px) | max (px) | p99 (deg) | position p99 (mm) | "
    "per field median (us) | p99 (us) | notes |\n"
    "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n";

void row(std::ostream& md, const std::string& label, const std::string& motion, const Scores& s,
         const std::string& notes) {
    const Stats px = summarize(s.px), deg = summarize(s.deg), mm = summarize(s.mm), t = summarize(s.field_ns);
    md << "| " << label << " | " << motion << " | " << px.count << " | " << fixed(rms(s.px), 3) << " | "
       << fixed(px.median, 3) << " | " << fixed(px.p99, 3) << " | " << fixed(px.max, 3) << " | " << fixed(deg.p99, 5)
       << " | " << fixed(mm.p99, 2) << " | " << fixed(t.median * 1e-3, 2) << " | " << fixed(t.p99 * 1e-3, 2) << " | "
       << notes << " |\n";
}

void studio_table(std::ostream& md, const Studio& studio, const std::vector<Motion>& motions, const Window& window,
                  std::uint64_t seed) {
    const Clocks clk = clocks();
    md << "| | |\n|---|---|\n";
    for (const SourceModel& m : studio.sources) {
        md << "| source " << m.name << " | " << describe(m) << " |\n";
    }
    md << "| single-source rows | `" << studio.sources[studio.best_single].name << "` |\n\n" << kTableHead;
    for (const Motion& motion : motions) {
        const sim::CameraScript truth = motion.truth(clk.begin);
        const auto runs = simulate_runs(studio, truth, motion, clk, seed);
        for (const MethodSpec& spec : method_specs()) {
            progress("fusion: " + studio.name + ", " + motion.name + ", " + spec.label);
            const Scores s = score(spec, studio, motion, truth, clk, runs, window);
            std::string notes = spec.note;
            if (!s.px_in_window.empty()) {
                const Stats w = summarize(s.px_in_window);
                notes += std::string(notes.empty() ? "" : "; ") + "while the head is out: p99 " + fixed(w.p99, 2) +
                         " px, max " + fixed(w.max, 2) + " px";
            }
            if (!s.notes.empty()) {
                notes += std::string(notes.empty() ? "" : "; ") + s.notes + " (last run)";
            }
            row(md, spec.label,
                motion.name + " (" + std::to_string(motion.repetitions) + " runs of " + fixed(motion.run_s, 0) +
                    " s, " + std::to_string(samples_per_run(runs)) + " samples each)",
                s, notes);
        }
    }
    md << "\n";
}

// The studio-1 pans with the head's stamp error varied: what a residual latency error costs.
void timing_table(std::ostream& md, std::uint64_t seed) {
    const Clocks clk = clocks();
    struct Case {
        std::string label;
        double head_error_ms, head_jitter_ms;
    };
    const SourceModel head = encoder_head();
    const std::vector<Case> cases = {
        {"exact stamps", 0.0, 0.0},
        {"jitter only, " + fixed(head.stamp_jitter_ms, 2) + " ms", 0.0, head.stamp_jitter_ms},
        {"error +" + fixed(head.latency_error_ms, 2) + " ms, jitter " + fixed(head.stamp_jitter_ms, 2) +
             " ms (the studio above)",
         head.latency_error_ms, head.stamp_jitter_ms},
        {"error +0.05 ms, no jitter", 0.05, 0.0},
        {"error +0.10 ms, no jitter", 0.10, 0.0},
        {"error +0.20 ms, no jitter (the latency goal's bound)", 0.20, 0.0},
    };
    const std::vector<MethodSpec> all = method_specs();
    const std::vector<MethodSpec> specs = {all[1], all[7], all[9], all[15]};
    md << "| move | head stamps | method | fields | RMS (px) | median (px) | p99 (px) | max (px) | p99 (deg) | notes "
          "|\n"
       << "|---|---|---|---:|---:|---:|---:|---:|---:|---|\n";
    for (const Motion& motion : {pan_motion(), smooth_pan_motion()}) {
        const sim::CameraScript truth = motion.truth(clk.begin);
        for (const Case& c : cases) {
            Studio studio{"encoder head + pattern tracker", {encoder_head(), pattern_tracker()}, 0};
            studio.sources[0].latency_error_ms = c.head_error_ms;
            studio.sources[0].stamp_jitter_ms = c.head_jitter_ms;
            const auto runs = simulate_runs(studio, truth, motion, clk, seed);
            for (const MethodSpec& spec : specs) {
                progress("fusion timing: " + motion.name + ", " + c.label + ", " + spec.label);
                const Scores s = score(spec, studio, motion, truth, clk, runs, {});
                const Stats px = summarize(s.px), deg = summarize(s.deg);
                md << "| " << motion.name << " | " << c.label << " | " << spec.label << " | " << px.count << " | "
                   << fixed(rms(s.px), 3) << " | " << fixed(px.median, 3) << " | " << fixed(px.p99, 3) << " | "
                   << fixed(px.max, 3) << " | " << fixed(deg.p99, 5) << " | " << s.notes << " |\n";
            }
        }
    }
    md << "\n";
}

// Six sources at 60-120 Hz: add() alone per sample and evaluate() per field.
void cost_table(std::ostream& md, std::uint64_t seed) {
    const Clocks clk = clocks();
    Motion motion = pan_motion();
    motion.repetitions = 8;
    const sim::CameraScript truth = motion.truth(clk.begin);
    SourceModel pedestal = encoder_head();
    pedestal.name = "pedestal";
    pedestal.rate_hz = 100.0;
    pedestal.observes = tracking::axis_height;
    pedestal.encoder = false;
    pedestal.orientation_noise_deg = 0.0;
    SourceModel optical_b = optical();
    optical_b.name = "optical-b";
    optical_b.rate_hz = 90.0;
    const Studio studio{
        "six sources", {encoder_head(), pedestal, pattern_tracker(), optical(), optical_b, magnetic()}, 0};
    struct Case {
        std::string label;
        bool smoothing;
        bool in_order;  // every sample arrives at its own instant: no late samples, no re-runs
    };
    const std::vector<Case> cases = {
        {"filter, daemon defaults (smoothing)", true, false},
        {"filter, smoothing off", false, false},
        {"filter, smoothing off, samples in time order (no late ones)", false, true},
    };
    md << "| setting | samples | fields | add() median (us/sample) | p99 | evaluate() median (us/field) | p99 | max | "
          "adds + evaluate per field median (us) | p99 | notes |\n"
       << "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n";
    auto runs = simulate_runs(studio, truth, motion, clk, seed);
    std::size_t total_samples = 0;
    for (const auto& r : runs) {
        total_samples += r.size();
    }
    const auto n_fields = static_cast<std::int64_t>(motion.run_s * clk.fields.rate().value());
    for (const Case& c : cases) {
        progress("fusion cost: " + c.label);
        std::vector<double> add_ns, eval_ns, field_ns;
        std::string notes;
        for (std::vector<Arrival> arrivals : runs) {
            if (c.in_order) {
                for (Arrival& a : arrivals) {
                    a.sample.received = a.sample.t;
                }
                std::stable_sort(arrivals.begin(), arrivals.end(), [](const Arrival& a, const Arrival& b) {
                    return a.sample.received < b.sample.received;
                });
            }
            // The daemon's defaults (constant acceleration, smoothing), smoothing as the case says.
            tracking::FusionSettings settings = tracking::FusionConfig::default_fusion_settings();
            settings.smoothing = c.smoothing;
            std::vector<tracking::FusionSourceSettings> sources;
            for (const SourceModel& m : studio.sources) {
                sources.push_back(fusion_source(m, motion.run_s, false));
            }
            FusionMethod method(settings, std::move(sources));
            std::size_t next = 0;
            double sink = 0.0;
            for (std::int64_t i = 0; i < n_fields; ++i) {
                const std::int64_t n = clk.first_field + i;
                const MonoInstant t{clk.fields.instant_ns(n)};
                const MonoInstant now{clk.fields.instant_ns(n + kVideoDelayFields)};
                const std::size_t first = next;
                const auto t0 = SteadyClock::now();
                while (next < arrivals.size() && arrivals[next].sample.received <= now) {
                    method.add(arrivals[next].source, arrivals[next].sample);
                    ++next;
                }
                const auto t1 = SteadyClock::now();
                sink += method.evaluate(t).hfov;
                const auto t2 = SteadyClock::now();
                if (next > first) {
                    add_ns.push_back(elapsed_ns(t0, t1) / static_cast<double>(next - first));
                }
                eval_ns.push_back(elapsed_ns(t1, t2));
                field_ns.push_back(elapsed_ns(t0, t2));
            }
            volatile double keep = sink;
            (void)keep;
            notes = method.notes() + " (last run)";
        }
        const Stats a = summarize(add_ns), e = summarize(eval_ns), f = summarize(field_ns);
        md << "| " << c.label << " | " << total_samples << " | " << f.count << " | " << fixed(a.median * 1e-3, 3)
           << " | " << fixed(a.p99 * 1e-3, 3) << " | " << fixed(e.median * 1e-3, 2) << " | " << fixed(e.p99 * 1e-3, 2)
           << " | " << fixed(e.max * 1e-3, 2) << " | " << fixed(f.median * 1e-3, 2) << " | " << fixed(f.p99 * 1e-3, 2)
           << " | " << notes << " |\n";
    }
    md << "\nSources: ";
    for (std::size_t i = 0; i < studio.sources.size(); ++i) {
        md << (i == 0 ? "" : "; ") << describe(studio.sources[i]);
    }
    md << ".\n\n";
}

// Peak angular speed and acceleration of a move over its scored span, from the ground truth.
std::string move_figures(const Motion& motion) {
    const sim::CameraScript s = motion.truth(MonoInstant{0});
    double speed = 0.0, accel = 0.0, prev = -1.0;
    constexpr double kStep = 0.001;
    for (double t = motion.score_begin_s; t < motion.score_end_s; t += kStep) {
        const double w = tracking::rad_to_deg(s.angular_speed(MonoInstant{std::llround(t * 1e9)}));
        speed = std::max(speed, w);
        if (prev >= 0.0) {
            accel = std::max(accel, std::abs(w - prev) / kStep);
        }
        prev = w;
    }
    return "peak " + fixed(speed, 1) + " deg/s, peak angular acceleration " + fixed(accel, 0) + " deg/s^2";
}

// An operator's move for the latency estimator, which needs motion all through its window: keys
// every 0.7-1.3 s at pans a random walk apart (25 deg per key, one sigma) and tilts within +-8
// deg, acceleration continuous. The script's loop is never reached.
Motion operator_motion(double run_s, std::uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::uniform_real_distribution<double> spacing(0.7, 1.3), tilt(-8.0, 8.0);
    std::vector<sim::Keyframe> keys;
    double pan = 0.0;
    for (double t = 0.0; t < run_s + 2.0; t += spacing(rng)) {
        sim::Keyframe k = key_at(t, pan);
        k.tilt_deg = tilt(rng);
        keys.push_back(k);
        pan += gauss(rng, 25.0);
    }
    Motion m{"operator's move", keys, keys.back().t_s + 10.0, run_s, 0.0, run_s, 1};
    m.continuity = sim::CameraScript::Continuity::c2;
    return m;
}

// Latency estimation (tracking::LatencyEstimator, what the daemon's [latency] runs): each source
// against the pattern tracker, its configured latency wrong by a known amount; the estimate's
// error against the window it correlates over.
void latency_table(std::ostream& md, std::uint64_t seed) {
    const Clocks clk = clocks();
    constexpr double kTruthMs = 25.0;  // how late the source's samples are stamped
    constexpr int kRuns = 24;
    md << "| source | window (s) | runs | estimated | RMS error (ms) | p95 abs error (ms) | max abs error (ms) | mean "
          "sigma (ms) | RMS error / sigma | estimate() median (ms) | p99 (ms) | notes |\n"
       << "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n";
    for (SourceModel src : {encoder_head(), optical(), magnetic()}) {
        src.latency_error_ms += kTruthMs;
        src.drift_deg = 0.0;  // a drifting bias turns slowly: it does not change the velocity
        for (const double window_s : {5.0, 10.0, 20.0}) {
            progress("latency estimation: " + src.name + ", window " + fixed(window_s, 0) + " s");
            tracking::LatencyEstimatorSettings settings;
            settings.window = Duration::from_seconds(window_s);
            std::vector<double> errors, abs_errors, sigmas, normalised, times;
            std::map<std::string, int> refused;  // why_not, counted
            for (int run = 0; run < kRuns; ++run) {
                const std::uint64_t run_seed = seed + static_cast<std::uint64_t>(run) * 7919u;
                const Motion motion = operator_motion(window_s + 1.0, run_seed);
                const Studio studio{"latency", {pattern_tracker(), src}, 0};
                const auto arrivals = simulate(studio, motion.truth(clk.begin), motion, clk, run_seed);
                tracking::LatencyEstimator estimator(settings);
                for (const Arrival& a : arrivals) {
                    if (a.sample.lost != nullptr) {
                        continue;
                    }
                    if (a.source == 0) {
                        estimator.add_reference(a.sample.t, a.sample.pose.orientation);
                    } else {
                        estimator.add_source(a.sample.t, a.sample.pose.orientation);
                    }
                }
                const auto t0 = SteadyClock::now();
                const char* why_not = nullptr;
                const std::optional<tracking::LatencyEstimate> e = estimator.estimate(&why_not);
                times.push_back(elapsed_ns(t0, SteadyClock::now()) * 1e-6);
                if (!e) {
                    ++refused[why_not != nullptr ? why_not : "no estimate"];
                    continue;
                }
                const double error = e->latency.ms() - src.latency_error_ms;
                errors.push_back(error);
                abs_errors.push_back(std::abs(error));
                sigmas.push_back(e->sigma.ms());
                normalised.push_back(error / e->sigma.ms());
            }
            std::sort(abs_errors.begin(), abs_errors.end());
            const Stats a = summarize(abs_errors), t = summarize(times);
            double sigma_sum = 0.0;
            for (const double v : sigmas) {
                sigma_sum += v;
            }
            md << "| " << src.name << " | " << fixed(window_s, 0) << " | " << kRuns << " | " << errors.size() << " | "
               << fixed(rms(errors), 3) << " | " << fixed(percentile_sorted(abs_errors, 95.0), 3) << " | "
               << fixed(a.max, 3) << " | " << fixed(sigmas.empty() ? 0.0 : sigma_sum / sigmas.size(), 3) << " | "
               << fixed(rms(normalised), 2) << " | " << fixed(t.median, 2) << " | " << fixed(t.p99, 2) << " | ";
            for (const auto& [why, count] : refused) {
                md << "no estimate in " << count << " runs: " << why << "; ";
            }
            md << " |\n";
        }
    }
    md << "\n";
}

}  // namespace

void fusion_table(std::ostream& md) {
    const tracking::FusionSettings defaults;
    const Motion steady = steady_motion(), pan = pan_motion(), smooth_pan = smooth_pan_motion();
    md << "## 6. Fusion at the field instant (`tracking::CameraFusion`)\n\n"
       << "Simulated studios at the sample level (no video): each source samples the ground-truth camera (a "
          "`sim::CameraScript`) at its own rate and phase, with its own noise, quantisation, stamp error (a "
          "configured latency slightly wrong, and the jitter of a receive stamp) and arrival delay; the samples "
          "reach each method in arrival order, so the filter sees the pattern tracker's samples 10-15 ms late, "
          "after later head samples. Every 1080i59.94 field instant is evaluated two fields after it (the frame "
          "store, `video_delay_fields = 2`), with the samples that have arrived by then. Error: the angle between "
          "the evaluated and the true orientation, in pixels of a "
       << fixed(kReferenceHfovDeg, 0) << " deg view across " << fixed(kReferenceWidthPx, 0)
       << " px (px = deg / 5 * 1920), RMS and nearest-rank percentiles over the scored fields of every run; "
          "position error: the distance to the true position. Time: wall clock of one field's work, the add() of "
          "the samples that arrived since the previous field plus the one evaluation. The filter's sources are "
          "configured with their true noise (a commissioned studio). Rows: the single-source baselines "
          "(a `tracking::PoseBuffer` of the studio's best source; constant velocity is a bench-only baseline, "
          "what a renderer without a video delay would do); the filter at four `angular_accel_deg` (process "
          "noise: lower smooths more and lags more), each without and with smoothing; and the default filter "
          "fed only the best single source, which shows what fusing the other source adds or costs. "
          "`linear_accel_m` "
       << fixed(defaults.linear_accel_m, 1) << ", history " << fixed(defaults.history.ms(), 0)
       << " ms, other settings default. The goals: under 0.1 px RMS on a steady shot, under 0.5 px p99 during a "
          "100 deg/s pan, ingest under 2 us per sample and evaluation under 20 us per field with six sources.\n\n"
       << "Moves: **" << steady.name << "** (pan 12, tilt -3 deg, still; " << steady.repetitions << " runs of "
       << fixed(steady.run_s, 0) << " s, scored from " << fixed(steady.score_begin_s, 0)
       << " s: the error is pure jitter); **" << pan.name
       << "** (at rest, a ramp up, a steady 100 deg/s from 1.9 s to 3.9 s, eased to rest by 4.8 s, 340 deg "
          "in all, with a 0.2 m/s dolly along y; "
       << move_figures(pan) << "; " << pan.repetitions << " runs of " << fixed(pan.run_s, 0) << " s, scored from "
       << fixed(pan.score_begin_s, 1) << " s to " << fixed(pan.score_end_s, 1)
       << " s, ramps included; the ground truth is a cubic spline, so its acceleration steps at each key, "
          "the hard case); **"
       << smooth_pan.name
       << "** (the same keys, quintic segments at rest in acceleration at every key: " << move_figures(smooth_pan)
       << "; a pan whose torque ramps rather than steps). Each run draws fresh phases and noise; every method "
          "sees the same samples.\n\n";

    md << "### Studio 1: encoder head + pattern tracker\n\n";
    const Studio studio1{"encoder head + pattern tracker", {encoder_head(), pattern_tracker()}, 0};
    studio_table(md, studio1, {steady, pan, smooth_pan}, {}, 101);

    md << "### Studio 1b: the same, the pattern tracker configured to observe position and field of view only\n\n"
       << "`[source.fusion] observes = [\"position\", \"hfov\"]` on the grid source: the head, 60 times more "
          "precise in angle, alone carries the orientation; the grid still gives the position and the zoom.\n\n";
    Studio studio1b = studio1;
    studio1b.sources[1].observes = tracking::axis_position | tracking::axis_hfov;
    studio_table(md, studio1b, {steady, pan, smooth_pan}, {}, 101);

    md << "### Studio 2: magnetic + optical\n\n";
    const Studio studio2{"magnetic + optical", {magnetic(), optical()}, 1};
    studio_table(md, studio2, {steady, pan}, {}, 202);

    md << "### Studio 3: studio 1 with the head failing for 2 s in the middle of the pan\n\n";
    Studio studio3{"head failing", {encoder_head(), pattern_tracker()}, 0};
    studio3.sources[0].fail_begin_s = 1.9;
    studio3.sources[0].fail_end_s = 3.9;
    Motion failing = pan;
    failing.name = "100 deg/s pan, head out 1.9-3.9 s";
    studio_table(md, studio3, {failing}, {1.9, 3.9}, 303);
    md << "The single-source rows hold the head's last sample while it is out, as a PoseBuffer does.\n\n";

    md << "### What a stamp error costs during the pan\n\n"
       << "Studio 1's pan with the head's stamp error varied (the pattern tracker, frame-synchronous, is exact). "
          "At 100 deg/s, 0.5 px of a 5 deg view is 0.0013 deg, i.e. 13 us of timing error: the pan goal "
          "needs stamps good to about 10 us, and the latency goal's 0.2 ms is worth 7.7 px. With exact "
          "stamps the rows show what the filter itself leaves: the error of interpolating 60 Hz samples "
          "through the steps in acceleration of the cubic pan, or, on the acceleration-continuous pan, "
          "almost nothing.\n\n";
    timing_table(md, 404);

    md << "### Cost with six sources\n\n"
       << "Six sources at 60-120 Hz (head, pedestal height, pattern tracker, two optical trackers, a drifting "
          "magnetic tracker), the pan, "
       << 8
       << " runs. add() alone: each field's adds timed together, per sample; the filter is lazy (add() files, "
          "evaluate() applies what is pending, re-runs for late samples and answers), so the work of a sample "
          "shows in evaluate().\n\n";
    cost_table(md, 505);

    md << "### Latency estimation against the pattern tracker\n\n"
       << "`[latency]` (daemon/latency_monitor.hpp, tracking/latency_estimator.hpp): each source's angular "
          "velocity cross-correlated with the frame-synchronous pattern tracker's, over the newest `window_s` "
          "(default 10 s). The source is configured 25 ms too early (its samples are stamped 25 ms after their "
          "instant, on top of the stamp error and jitter described above); the pattern tracker (" +
              fixed(pattern_tracker().orientation_noise_deg, 3) +
              " deg, 2 % lost) is the reference. Each run is a fresh operator's move (pans a random walk of 25 "
              "deg per key every 0.7-1.3 s, tilts within +-8 deg, acceleration continuous) and fresh noise. "
              "Error: the estimate minus the truth (25 ms plus the source's own latency error); sigma: the "
              "estimator's own uncertainty. The goal: within 0.2 ms of truth after estimation. The cost is one "
              "estimate() on the monitor's thread, every `interval_s` (default 5 s), not in the field loop.\n\n";
    latency_table(md, 606);
}

}  // namespace vset::bench
