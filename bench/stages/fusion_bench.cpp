// The fusion's cost per field with six sources: every 1080i59.94 field, the samples that arrived
// since the previous one are added and the field two fields back (the frame store) is evaluated,
// as the daemon's field loop does, with the daemon's default filter (smoothing on and off). The
// studio is the accuracy table's "Cost with six sources" one (bench/accuracy/fusion_table.cpp,
// cost_table): a head with lens (59.94 Hz), a pedestal giving height (100 Hz), the
// frame-synchronous pattern tracker (10-15 ms late), two optical trackers (120 and 90 Hz, 3-5 ms)
// and a drifting magnetic tracker (100 Hz, 8 ms); samples that arrive after later ones already
// applied make the filter re-run (the reruns_per_field counter). The move is the 100 deg/s pan
// with its ramps, looping.
#include <algorithm>
#include <array>
#include <cstdint>
#include <random>
#include <vector>

#include <benchmark/benchmark.h>
#include <glm/gtc/quaternion.hpp>

#include "core/time.hpp"
#include "core/video_format.hpp"
#include "sim/camera_script.hpp"
#include "tracking/camera.hpp"
#include "tracking/fusion.hpp"
#include "tracking/fusion_settings.hpp"
#include "tracking/sample.hpp"

namespace {

using namespace vset;

struct SourceSpec {
    tracking::FusionSourceSettings fusion;
    double rate_hz = 59.94;
    bool frame_synchronous = false;
    double delay_min_ms = 1.0;
    double delay_max_ms = 1.0;
    bool reports_covariance = false;
};

SourceSpec spec(const char* name, tracking::AxisMask observes, double rate_hz, double rot_deg, double pos_m,
                double delay_min_ms, double delay_max_ms) {
    SourceSpec s;
    s.fusion.name = name;
    s.fusion.observes = observes;
    s.fusion.orientation_sigma_deg = rot_deg;
    s.fusion.position_sigma_m = pos_m;
    s.fusion.use_sample_covariance = false;
    s.rate_hz = rate_hz;
    s.delay_min_ms = delay_min_ms;
    s.delay_max_ms = delay_max_ms;
    return s;
}

std::vector<SourceSpec> six_sources() {
    SourceSpec head = spec("head", tracking::kAllAxes, 60000.0 / 1001.0, 0.0001, 0.00005, 1.0, 1.0);
    head.fusion.hfov_sigma_deg = 0.0005;
    head.fusion.focus_sigma_m = 0.001;
    const SourceSpec pedestal = spec("pedestal", tracking::axis_height, 100.0, 0.01, 0.00005, 1.0, 1.0);
    SourceSpec grid = spec("grid", tracking::axis_orientation | tracking::axis_position | tracking::axis_hfov,
                           60000.0 / 1001.0, 0.006, 0.0012, 10.0, 15.0);
    grid.frame_synchronous = true;
    grid.reports_covariance = true;
    grid.fusion.use_sample_covariance = true;
    grid.fusion.hfov_sigma_deg = 0.013;
    constexpr tracking::AxisMask kPose = tracking::axis_orientation | tracking::axis_position;
    const SourceSpec optical = spec("optical", kPose, 120.0, 0.02, 0.0005, 3.0, 5.0);
    const SourceSpec optical_b = spec("optical-b", kPose, 90.0, 0.02, 0.0005, 3.0, 5.0);
    SourceSpec magnetic = spec("magnetic", kPose, 100.0, 0.1, 0.002, 8.0, 8.0);
    magnetic.fusion.drifting = true;
    return {head, pedestal, grid, optical, optical_b, magnetic};
}

// The accuracy table's pan: at rest, a ramp, a steady 100 deg/s, eased to rest at 4.8 s, and
// back slowly; 12 s, looping (so lap k of the samples is lap 0 shifted by 12 s).
sim::CameraScript pan_script() {
    const auto key = [](double t, double pan) {
        sim::Keyframe k;
        k.t_s = t;
        k.pan_deg = pan;
        k.tilt_deg = -3.0;
        k.x_m = 0.3;
        k.y_m = -2.0 + 0.002 * pan;
        k.z_m = 1.5;
        k.hfov_deg = 5.0;
        k.focus_m = 4.0;
        return k;
    };
    std::vector<sim::Keyframe> keys = {key(0.0, 0.0), key(1.0, 0.0), key(1.4, 20.0)};
    for (int i = 1; i <= 6; ++i) {
        keys.push_back(key(1.4 + 0.5 * i, 20.0 + 50.0 * i));
    }
    keys.push_back(key(4.8, 340.0));
    keys.push_back(key(6.0, 340.0));
    return {keys, 12.0};
}

struct Arrival {
    std::size_t source = 0;
    tracking::TrackingSample sample;
};

// One lap of every source's samples, noisy as configured, in arrival order.
std::vector<Arrival> one_lap(const std::vector<SourceSpec>& sources, const sim::CameraScript& truth,
                             const TickClock& fields) {
    std::vector<Arrival> out;
    const std::int64_t lap_ns = truth.period_ns();
    std::mt19937_64 rng(505);
    std::uniform_real_distribution<double> unit(0.0, 1.0);
    for (std::size_t si = 0; si < sources.size(); ++si) {
        const SourceSpec& m = sources[si];
        std::normal_distribution<double> rot_noise(0.0, tracking::deg_to_rad(m.fusion.orientation_sigma_deg));
        std::normal_distribution<double> pos_noise(0.0, m.fusion.position_sigma_m);
        std::normal_distribution<double> hfov_noise(0.0, tracking::deg_to_rad(m.fusion.hfov_sigma_deg));
        const double period_ns = 1e9 / m.rate_hz;
        const double phase_ns = unit(rng) * period_ns;
        for (std::int64_t k = 0;; ++k) {
            const std::int64_t t = m.frame_synchronous ? fields.instant_ns(k)
                                                       : std::llround(phase_ns + static_cast<double>(k) * period_ns);
            if (t >= lap_ns) {
                break;
            }
            const tracking::CameraState cam = truth.at(MonoInstant{t});
            Arrival a;
            a.source = si;
            tracking::TrackingSample& s = a.sample;
            s.t = MonoInstant{t};
            s.received =
                MonoInstant{t + std::llround((m.delay_min_ms + (m.delay_max_ms - m.delay_min_ms) * unit(rng)) * 1e6)};
            const glm::dvec3 rv(rot_noise(rng), rot_noise(rng), rot_noise(rng));
            const double angle = glm::length(rv);
            s.pose.orientation = (angle > 0.0 ? glm::angleAxis(angle, rv / angle) : glm::dquat(1.0, 0.0, 0.0, 0.0)) *
                                 cam.pose.orientation;
            s.pose.position = cam.pose.position + glm::dvec3(pos_noise(rng), pos_noise(rng), pos_noise(rng));
            if (m.fusion.observes & tracking::axis_hfov) {
                s.hfov = cam.hfov + hfov_noise(rng);
            }
            if (m.fusion.observes & tracking::axis_focus) {
                s.focus_m = cam.focus_m;
            }
            if (m.reports_covariance) {
                std::array<double, 36> c{};
                const double r = tracking::deg_to_rad(m.fusion.orientation_sigma_deg);
                const double p = m.fusion.position_sigma_m;
                for (std::size_t i = 0; i < 3; ++i) {
                    c[i * 7] = r * r;
                    c[(i + 3) * 7] = p * p;
                }
                s.covariance = c;
                s.hfov_sigma = tracking::deg_to_rad(m.fusion.hfov_sigma_deg);
            }
            out.push_back(a);
        }
    }
    std::stable_sort(out.begin(), out.end(),
                     [](const Arrival& a, const Arrival& b) { return a.sample.received < b.sample.received; });
    return out;
}

// One iteration: one field (its adds and its evaluate). Arg 1: smoothing (the daemon's
// default), 0: smoothing off.
void BM_FusionFieldSixSources(benchmark::State& state) {
    const std::vector<SourceSpec> sources = six_sources();
    const sim::CameraScript truth = pan_script();
    const TickClock fields{find_format("1080i59.94")->field_rate()};
    const std::vector<Arrival> lap = one_lap(sources, truth, fields);
    const std::int64_t lap_ns = truth.period_ns();

    tracking::FusionSettings settings = tracking::FusionConfig::default_fusion_settings();
    settings.smoothing = state.range(0) != 0;
    std::vector<tracking::FusionSourceSettings> fusion_sources;
    for (const SourceSpec& s : sources) {
        fusion_sources.push_back(s.fusion);
    }
    tracking::CameraFusion fusion(settings, fusion_sources);

    constexpr std::int64_t kVideoDelayFields = 2;
    std::int64_t field = fields.first_tick_at_or_after(0);
    std::size_t next = 0;  // in lap `laps`
    std::int64_t laps = 0;
    std::uint64_t samples = 0;
    const auto one_field = [&] {
        const std::int64_t now = fields.instant_ns(field + kVideoDelayFields);
        for (;;) {
            if (next == lap.size()) {
                next = 0;
                ++laps;
            }
            const Arrival& a = lap[next];
            if (a.sample.received.ns + laps * lap_ns > now) {
                break;
            }
            tracking::TrackingSample s = a.sample;
            s.t.ns += laps * lap_ns;
            s.received.ns += laps * lap_ns;
            fusion.add(a.source, s);
            ++next;
            ++samples;
        }
        const tracking::FusedCamera c = fusion.evaluate(MonoInstant{fields.instant_ns(field)});
        benchmark::DoNotOptimize(c);
        ++field;
    };
    // A second of fields first: the history full, every block initialised.
    for (int i = 0; i < 60; ++i) {
        one_field();
    }
    samples = 0;
    const std::uint64_t reruns = fusion.counters().reruns;
    for (auto _ : state) {
        one_field();
    }
    const auto fields_run = static_cast<double>(state.iterations());
    state.SetItemsProcessed(state.iterations());
    state.counters["samples_per_field"] = benchmark::Counter(static_cast<double>(samples) / fields_run);
    state.counters["reruns_per_field"] =
        benchmark::Counter(static_cast<double>(fusion.counters().reruns - reruns) / fields_run);
}
// A fixed ten laps of the move (12 s at 59.94 fields/s), so every run does the same work,
// ramps, pan and rest in proportion.
BENCHMARK(BM_FusionFieldSixSources)->ArgName("smoothing")->Arg(1)->Arg(0)->Iterations(7193);

}  // namespace
