// vset-accuracy: the accuracy-versus-time table. Every knob that trades quality for time is
// measured here in one run on one machine, against the simulator's ground truth, and printed as
// Markdown (stdout, and --output FILE). Nothing in the tables is hard-coded: rerun to refresh.
//
//   vset-accuracy [--output FILE] [--config FILE] [--fields N] [--only
//   pipeline|fusion|keyers|effects|lightfield|raytrace|still|lens|occlusion]
//
// --config: the studio config whose [render] section is measured (default: the built-in
// simulated studio, config/examples/studio-sim.toml); --fields: fields per pipeline row (2000);
// --only fusion: section 6 alone, --only pipeline: sections 3 and 4 (4 keys section 3's fields)
// (default: every section).
#include <malloc.h>
#include <sys/resource.h>
#include <sys/utsname.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <iostream>
#include <optional>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <glm/gtc/quaternion.hpp>
#include <opencv2/core.hpp>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>

#include "bench/accuracy/report.hpp"
#include "config/reader.hpp"
#include "core/colour.hpp"
#include "core/image.hpp"
#include "core/row_codec.hpp"
#include "core/simd.hpp"
#include "core/time.hpp"
#include "core/video_format.hpp"
#include "drivers/freed.hpp"
#include "drivers/freed_udp.hpp"
#include "render/compositor.hpp"
#include "render/keyer.hpp"
#include "render/panorama.hpp"
#include "render/settings.hpp"
#include "sim/camera_script.hpp"
#include "sim/freed_sender.hpp"
#include "sim/synthetic_camera.hpp"
#include "sim/synthetic_set.hpp"
#include "tracking/camera.hpp"
#include "tracking/pose_buffer.hpp"
#include "tracking/sample.hpp"

#ifndef VSET_SOURCE_DIR
#define VSET_SOURCE_DIR "."
#endif
#ifndef VSET_BUILD_TYPE
#define VSET_BUILD_TYPE "unknown"
#endif
#ifndef VSET_BUILD_FLAGS
#define VSET_BUILD_FLAGS ""
#endif

namespace {

using namespace vset;
using namespace vset::bench;

// Written with the results of timed calls, so the optimiser cannot drop them.
volatile double g_sink = 0.0;

// ---------------------------------------------------------------------------------------------
// The machine.

std::string trim(std::string s) {
    const auto b = s.find_first_not_of(" \t");
    const auto e = s.find_last_not_of(" \t\r\n");
    return b == std::string::npos ? std::string() : s.substr(b, e - b + 1);
}

std::string cpu_model() {
    std::ifstream in("/proc/cpuinfo");
    std::string line;
    while (std::getline(in, line)) {
        if (line.rfind("model name", 0) == 0) {
            const auto colon = line.find(':');
            if (colon != std::string::npos) {
                return trim(line.substr(colon + 1));
            }
        }
    }
    return "unknown (no model name in /proc/cpuinfo)";
}

std::string kernel() {
    utsname u{};
    if (uname(&u) != 0) {
        return "unknown";
    }
    return std::string(u.sysname) + " " + u.release + " " + u.machine + " (" + u.version + ")";
}

std::string load_average() {
    double l[3] = {0.0, 0.0, 0.0};
    if (getloadavg(l, 3) != 3) {
        return "unknown";
    }
    return fixed(l[0], 2) + ", " + fixed(l[1], 2) + ", " + fixed(l[2], 2);
}

// The machine's busy and total CPU time (/proc/stat, seconds summed over cores) and this
// process's own: their difference over the run says how quiet the machine really was, which a
// load average (a lagging mean of runnable tasks) does not.
struct CpuTimes {
    double busy_s = 0.0;
    double total_s = 0.0;
    double self_s = 0.0;
};

CpuTimes cpu_times() {
    CpuTimes c;
    std::ifstream in("/proc/stat");
    std::string cpu;
    double user = 0, nice = 0, system = 0, idle = 0, iowait = 0, irq = 0, softirq = 0, steal = 0;
    in >> cpu >> user >> nice >> system >> idle >> iowait >> irq >> softirq >> steal;
    const double tick = static_cast<double>(sysconf(_SC_CLK_TCK));
    c.busy_s = (user + nice + system + irq + softirq + steal) / tick;
    c.total_s = c.busy_s + (idle + iowait) / tick;
    rusage u{};
    getrusage(RUSAGE_SELF, &u);
    c.self_s = static_cast<double>(u.ru_utime.tv_sec + u.ru_stime.tv_sec) +
               static_cast<double>(u.ru_utime.tv_usec + u.ru_stime.tv_usec) * 1e-6;
    return c;
}

std::string utc_now() {
    const std::time_t t = std::time(nullptr);
    std::tm tm{};
    gmtime_r(&t, &tm);
    char buf[64];
    std::strftime(buf, sizeof buf, "%Y-%m-%d %H:%M UTC", &tm);
    return buf;
}

// ---------------------------------------------------------------------------------------------
// 1. Pose at the field instant.

// What the FreeD driver makes of one datagram (drivers/freed_udp.cpp), with the sample's instant
// given directly instead of a receive stamp minus latency: the timing error under test is the
// sample/field phase, not network jitter.
tracking::TrackingSample sample_from_wire(const sim::FreedSample& fs, MonoInstant t, const tracking::LensTable& lens) {
    const drivers::freed::DecodeResult r = drivers::freed::decode_d1(fs.bytes);
    if (!r.ok()) {
        throw std::runtime_error("FreeD sample " + std::to_string(fs.k) +
                                 " did not decode: " + std::string(drivers::freed::reject_reason(r.reject)));
    }
    const drivers::freed::D1& m = r.message;
    tracking::TrackingSample s;
    s.t = t;
    s.received = t;
    s.sequence = static_cast<std::uint32_t>(fs.k);
    s.pose.position = glm::dvec3(m.x_mm, m.y_mm, m.z_mm) * 1e-3;
    s.pose.orientation = tracking::orientation_from_ptr(
        {tracking::deg_to_rad(m.pan_deg), tracking::deg_to_rad(m.tilt_deg), tracking::deg_to_rad(m.roll_deg)});
    s.hfov = lens.hfov_for_zoom(static_cast<double>(m.zoom));
    s.zoom_raw = static_cast<double>(m.zoom);
    s.focus_raw = static_cast<double>(m.focus);
    return s;
}

struct Motion {
    std::string name;
    std::vector<sim::Keyframe> keys;
    double period_s = 0.0;
    double window_begin_s = 0.0;  // script-time window whose fields are scored
    double window_end_s = 0.0;
};

Motion default_motion() {
    const sim::CameraScript s = sim::CameraScript::default_move();
    return {"default move, whole 18 s loop", s.keys(), s.period_s(), 0.0, s.period_s()};
}

// The stress case: a steady 100 deg/s pan. Evenly spaced keys on a straight line get
// exactly that slope as their Fritsch-Carlson tangents, so the spline is linear from 1.5 s to
// 3.5 s; the ends ease in and out and are not scored (nor are the fields next to them, whose
// bracketing samples would lie on the curve).
Motion fast_pan_motion() {
    std::vector<sim::Keyframe> keys;
    auto key = [&](double t, double pan) {
        sim::Keyframe k;
        k.t_s = t;
        k.pan_deg = pan;
        k.tilt_deg = 0.0;
        k.z_m = 1.5;
        k.hfov_deg = 40.0;
        keys.push_back(k);
    };
    key(0.0, -160.0);
    for (int i = 0; i <= 6; ++i) {
        const double t = 1.0 + 0.5 * i;
        key(t, -110.0 + 100.0 * (t - 1.0));
    }
    key(5.0, 220.0);
    return {"100 deg/s pan, steady 1.8 s segment", keys, 10.0, 1.6, 3.4};
}

struct PoseRow {
    std::string mode;
    std::string motion;
    std::string phase;
    Stats error_px;
    Stats eval_ns;             // per evaluate(), from batch means
    double speed_deg_s = 0.0;  // median ground-truth angular speed over the scored fields
};

PoseRow run_pose(const Motion& motion, tracking::Interpolation mode, double phase_fraction, const std::string& phase) {
    const VideoFormat format = *find_format("1080i59.94");
    sim::FreedSenderSettings fs;  // the studio-sim head: 59.94 Hz, no noise, the default lens
    fs.rate = Rational{60000, 1001};
    const TickClock samples(fs.rate);
    const TickClock fields(format.field_rate());
    const Duration sample_period = samples.nominal_period();
    const Duration field_period = fields.nominal_period();
    // Sample k describes the instant t_k + offset: the sender's script runs `offset` ahead.
    const Duration offset{std::llround(phase_fraction * static_cast<double>(sample_period.ns))};
    const sim::CameraScript truth(motion.keys, motion.period_s, 0);
    const sim::FreedSender sender(sim::CameraScript(motion.keys, motion.period_s, -offset.ns), fs);
    const tracking::LensTable lens = drivers::default_freed_lens();

    // Two fields of lookahead: the daemon's frame store (video_delay_fields = 2) holds the video
    // back so the samples after the field instant have arrived when it is composited.
    const Duration lookahead{2 * field_period.ns};
    tracking::PoseBuffer buffer;
    const std::int64_t n0 = fields.first_tick_at_or_after(100'000'000'000);  // 100 s in: no negatives
    const auto n_fields = static_cast<std::int64_t>(std::ceil(motion.period_s * format.field_rate().value()));
    std::int64_t k = samples.first_tick_at_or_after(fields.instant_ns(n0) - 5'000'000'000);

    std::vector<double> errors;
    std::vector<double> speeds;
    for (std::int64_t n = n0; n < n0 + n_fields; ++n) {
        const MonoInstant t{fields.instant_ns(n)};
        while (MonoInstant{samples.instant_ns(k)} + offset <= t + lookahead) {
            buffer.insert(sample_from_wire(sender.sample(k), MonoInstant{samples.instant_ns(k)} + offset, lens));
            ++k;
        }
        const double st = truth.script_time(t);
        if (st < motion.window_begin_s || st >= motion.window_end_s) {
            continue;
        }
        const tracking::PoseQuery q = buffer.evaluate(t, mode);
        errors.push_back(angle_to_reference_px(angle_between(q.camera.pose.orientation, truth.at(t).pose.orientation)));
        speeds.push_back(tracking::rad_to_deg(truth.angular_speed(t)));
    }

    // evaluate() is tens of nanoseconds, below what one clock read resolves: time batches over
    // the field instants inside the (full) history and keep the per-call mean of each batch.
    std::vector<MonoInstant> queries;
    for (std::int64_t n = n0 + n_fields - 1; n > n0 && queries.size() < 200; --n) {
        const MonoInstant t{fields.instant_ns(n)};
        if (t > buffer.oldest()->t && t < buffer.newest()->t) {
            queries.push_back(t);
        }
    }
    std::vector<double> batch_ns;
    double sink = 0.0;
    for (int b = 0; b < 3000; ++b) {
        const auto t0 = SteadyClock::now();
        for (const MonoInstant& t : queries) {
            sink += buffer.evaluate(t, mode).camera.hfov;
        }
        const auto t1 = SteadyClock::now();
        if (b >= 100) {  // warm-up
            batch_ns.push_back(elapsed_ns(t0, t1) / static_cast<double>(queries.size()));
        }
    }
    g_sink = sink;

    PoseRow row;
    row.mode = mode == tracking::Interpolation::nearest ? "nearest" : "linear";
    row.motion = motion.name;
    row.phase = phase;
    row.error_px = summarize(std::move(errors));
    row.eval_ns = summarize(std::move(batch_ns));
    row.speed_deg_s = summarize(std::move(speeds)).median;
    return row;
}

void pose_table(std::ostream& md) {
    progress("pose at the field instant");
    std::mt19937_64 rng(20240601);
    const double random_phase = std::uniform_real_distribution<double>(0.0, 1.0)(rng);
    const std::vector<Motion> motions = {default_motion(), fast_pan_motion()};
    const std::vector<std::pair<double, std::string>> phases = {
        {0.5, "half a sample period (worst case)"},
        {random_phase, "random: " + fixed(random_phase, 3) + " of a sample period"},
    };
    md << "## 1. Pose at the field instant (`timing.interpolation`)\n\n"
       << "FreeD head at 59.94 Hz (studio-sim: no angle noise), every datagram encoded and decoded by "
          "`drivers::freed`, into a `tracking::PoseBuffer` with two fields of lookahead (the frame store); "
          "evaluated at every 1080i59.94 field instant of the scored span. Error: angle between the evaluated "
          "and the ground-truth orientation, in pixels of a "
       << fixed(kReferenceHfovDeg, 0) << " deg view across " << fixed(kReferenceWidthPx, 0)
       << " px (px = deg / 5 * 1920). Time: one `evaluate()` on a full 256-sample history, per-call mean of "
          "batches of ~200 calls, median and p99 over 2,900 batches.\n\n"
       << "| setting | motion | sample phase | fields | error median (px) | p99 (px) | max (px) | evaluate() median "
          "(ns) | p99 (ns) | notes |\n"
       << "|---|---|---|---:|---:|---:|---:|---:|---:|---|\n";
    for (const Motion& m : motions) {
        for (const auto& [fraction, label] : phases) {
            for (const auto mode : {tracking::Interpolation::nearest, tracking::Interpolation::linear}) {
                const PoseRow r = run_pose(m, mode, fraction, label);
                md << "| `" << r.mode << "` | " << r.motion << " | " << r.phase << " | " << r.error_px.count << " | "
                   << fixed(r.error_px.median, 3) << " | " << fixed(r.error_px.p99, 3) << " | "
                   << fixed(r.error_px.max, 3) << " | " << fixed(r.eval_ns.median, 1) << " | "
                   << fixed(r.eval_ns.p99, 1) << " | median ground-truth speed " << fixed(r.speed_deg_s, 1)
                   << " deg/s |\n";
            }
        }
    }
    md << "\n";
}

// ---------------------------------------------------------------------------------------------
// 2. Panorama lookup grid.

// `renders` renders of one field (parities alternating) after 10 of warm-up, wall time each.
Stats time_panorama_renders(render::Panorama& pano, const tracking::CameraState& camera, const VideoFormat& format,
                            int renders, cv::Mat& out) {
    std::vector<double> times;
    for (int i = 0; i < renders + 10; ++i) {
        const auto t0 = SteadyClock::now();
        pano.render_planar(camera, format, i % 2, out);
        const auto t1 = SteadyClock::now();
        if (i >= 10) {
            times.push_back(elapsed_ns(t0, t1));
        }
    }
    return summarize(std::move(times));
}

struct PanoramaCamera {
    std::string name;
    tracking::CameraState state;
};

// Every other column sampled (render.background.column_step 2) against every column, both at
// the configured map_step: the same grid, so the difference is the column interpolation alone.
void column_step_table(std::ostream& md, const render::RenderSettings& settings, render::Panorama& pano,
                       const VideoFormat& format, std::vector<PanoramaCamera> cams) {
    constexpr int kRenders = 200;
    cams.push_back({"level, 90 deg hfov", camera_at({0.0, 0.0, 1.5}, 10.0, 0.0, 90.0)});
    const int step = settings.scene.background.map_step;
    pano.set_map_step(step);
    md << "### Every other column (`render.background.column_step`)\n\n"
       << "The same panorama and field, map_step " << step
       << ": column_step 2 samples the texture at the even columns (and the last) and gives each odd column "
          "the mean of its neighbours. Error against column_step 1: PSNR (dB) and the largest difference in "
          "8-bit code values, both after the BT.709 OETF, over the field. The texture has "
       << fixed(pano.width() / 360.0, 1)
       << " texels per degree: at 40 deg over 1920 columns a texel spans 1.7 columns, at 90 deg 0.8, so "
          "wide views are where interpolating between columns loses detail. Time as above (level 40 deg).\n\n"
       << "| column_step |";
    for (const PanoramaCamera& c : cams) {
        md << " " << c.name << ": PSNR (dB) / max (codes) |";
    }
    md << " render median (ms) | p99 (ms) |\n|---:|";
    for (std::size_t i = 0; i < cams.size(); ++i) {
        md << "---:|";
    }
    md << "---:|---:|\n";
    std::vector<cv::Mat> reference(cams.size());
    pano.set_column_step(1);
    for (std::size_t i = 0; i < cams.size(); ++i) {
        pano.render_planar(cams[i].state, format, 0, reference[i]);
    }
    const auto oetf8 = [](float v) { return 255.0 * oetf_709(std::clamp(v, 0.f, 1.f)); };
    cv::Mat out;
    for (const int columns : {1, 2}) {
        pano.set_column_step(columns);
        md << "| " << columns << (columns == settings.scene.background.column_step ? " (configured)" : "") << " |";
        for (std::size_t i = 0; i < cams.size(); ++i) {
            pano.render_planar(cams[i].state, format, 0, out);
            double worst = 0.0;
            for (int r = 0; r < out.rows; ++r) {
                const float* a = out.ptr<float>(r);
                const float* b = reference[i].ptr<float>(r);
                for (int c = 0; c < out.cols; ++c) {
                    worst = std::max(worst, std::abs(oetf8(a[c]) - oetf8(b[c])));
                }
            }
            if (columns == 1) {
                md << " the reference |";
                continue;
            }
            md << " " << fixed(sim::psnr_709(out, reference[i]), 1) << " / " << fixed(worst, 1) << " |";
        }
        const Stats t = time_panorama_renders(pano, cams[0].state, format, kRenders, out);
        md << " " << ms(t.median) << " | " << ms(t.p99) << " |\n";
    }
    pano.set_column_step(settings.scene.background.column_step);
    md << "\n";
}

void panorama_table(std::ostream& md, const render::RenderSettings& settings, render::Panorama pano) {
    progress("panorama lookup grid");
    const VideoFormat format = *find_format("1080i59.94");
    using Cam = PanoramaCamera;
    const std::vector<Cam> cams = {
        {"level, 40 deg hfov", camera_at({0.0, 0.0, 1.5}, 10.0, 0.0, 40.0)},
        {"tilt 60 deg, 40 deg hfov", camera_at({0.0, 0.0, 1.5}, 10.0, 60.0, 40.0)},
        {"level, 5 deg hfov", camera_at({0.0, 0.0, 1.5}, 10.0, 0.0, 5.0)},
    };
    constexpr int kRenders = 200;
    md << "## 2. Panorama lookup grid (`render.background.map_step`)\n\n"
       << "Built-in studio panorama, " << pano.width() << " x " << pano.height()
       << ", 1080i59.94 top field (1920 x 540). Error: `render::measure_lookup_error`, the distance in output "
          "pixels between each pixel's centre and the projection of the direction it actually samples (what "
          "map_step 1 samples exactly), max / RMS over the field. Time: `Panorama::render_planar` of one field "
          "(parities alternating) for the level 40 deg camera, "
       << kRenders << " renders after 10 warm-up, on OpenCV's pool (" << cv::getNumThreads() << " threads).\n\n"
       << "| map_step |";
    for (const Cam& c : cams) {
        md << " " << c.name << ": max / RMS (px) |";
    }
    md << " render median (ms) | p99 (ms) | notes |\n|---:|";
    for (std::size_t i = 0; i < cams.size(); ++i) {
        md << "---:|";
    }
    md << "---:|---:|---|\n";
    cv::Mat out;
    for (const int step : {1, 2, 4, 8, 16, 32}) {
        md << "| " << step << (step == settings.scene.background.map_step ? " (configured)" : "") << " |";
        for (const Cam& c : cams) {
            const render::LookupError e = render::measure_lookup_error(pano, c.state, format, 0, step);
            md << " " << fixed(e.max_px, 4) << " / " << fixed(e.rms_px, 4) << " |";
        }
        pano.set_map_step(step);
        const Stats t = time_panorama_renders(pano, cams[0].state, format, kRenders, out);
        md << " " << ms(t.median) << " | " << ms(t.p99) << " | "
           << (step == 1 ? "exact lookup at every pixel; the error is float rounding" : "") << " |\n";
    }
    md << "\n";
    column_step_table(md, settings, pano, format, cams);
}

// ---------------------------------------------------------------------------------------------
// 3. The whole per-field pipeline, and 4. keyer accuracy.

// Live fields of the default move from the simulated camera, spread evenly over one loop, with
// their ground-truth cameras (ground truth, so the compositor's cost is measured on its own).
struct LiveSet {
    std::vector<VideoField> fields;
    std::vector<tracking::CameraState> cameras;
};

struct KeyerAccumulator {
    double sum_abs = 0.0;       // over every pixel of every field
    double sum_abs_edge = 0.0;  // over the edge region
    std::uint64_t pixels = 0;
    std::uint64_t edge_pixels = 0;
    std::uint64_t backing_pixels = 0;   // true alpha == 0
    std::uint64_t backing_left = 0;     // of those, keyed to a non-zero 8-bit matte
    std::uint64_t opaque_pixels = 0;    // true alpha == 1
    std::uint64_t opaque_holes = 0;     // of those, keyed below 254/255
    std::vector<double> sad_per_field;  // SAD / 1000
};

// Keys one field exactly as FieldCompositor does (RowCodec decode, LinearKeyer, float alpha)
// and scores it against the ground truth.
void score_keyer(const render::LinearKeyer& keyer, const RowCodec& codec, const Image422& image,
                 const cv::Mat& true_alpha, const cv::Mat& edge, KeyerAccumulator& acc) {
    const int w = image.width();
    std::vector<float> r(static_cast<std::size_t>(w)), g(r.size()), b(r.size());
    double sad = 0.0;
    for (int row = 0; row < image.height(); ++row) {
        codec.decode(image.y.ptr<std::uint8_t>(row), image.cb.ptr<std::uint8_t>(row), image.cr.ptr<std::uint8_t>(row),
                     w, r.data(), g.data(), b.data());
        const float* ta = true_alpha.ptr<float>(row);
        const std::uint8_t* e = edge.ptr<std::uint8_t>(row);
        for (int c = 0; c < w; ++c) {
            const auto i = static_cast<std::size_t>(c);
            float fr;
            float fg;
            float fb;
            const float a = keyer.key(r[i], g[i], b[i], fr, fg, fb);
            const double err = std::abs(static_cast<double>(a) - static_cast<double>(ta[c]));
            sad += err;
            if (e[c] != 0) {
                acc.sum_abs_edge += err;
                ++acc.edge_pixels;
            }
            if (ta[c] <= 0.f) {
                ++acc.backing_pixels;
                acc.backing_left += a >= 0.5f / 255.f ? 1 : 0;
            } else if (ta[c] >= 1.f) {
                ++acc.opaque_pixels;
                acc.opaque_holes += a < 253.5f / 255.f ? 1 : 0;
            }
        }
    }
    acc.sum_abs += sad;
    acc.pixels += static_cast<std::uint64_t>(w) * static_cast<std::uint64_t>(image.height());
    acc.sad_per_field.push_back(sad / 1000.0);
}

LiveSet render_live(const VideoFormat& format, const sim::SceneSettings& scene, int count,
                    const std::vector<float>& gains, const render::KeyerSettings& base_keyer,
                    std::vector<KeyerAccumulator>* keyer_scores) {
    const sim::CameraScript script = sim::CameraScript::default_move();
    const TickClock fields(format.field_rate());
    const auto per_loop = static_cast<std::int64_t>(std::ceil(script.period_s() * format.field_rate().value()));
    const std::int64_t n0 = fields.first_tick_at_or_after(100'000'000'000);
    sim::SyntheticCamera camera(format, scene);
    std::vector<render::LinearKeyer> keyers;
    for (const float gain : gains) {
        render::KeyerSettings k = base_keyer;
        k.gain = gain;
        keyers.emplace_back(k, format.matrix);
    }
    const RowCodec codec(format.matrix);
    LiveSet set;
    cv::Mat alpha;
    cv::Mat edge;
    for (int i = 0; i < count; ++i) {
        const std::int64_t n = n0 + per_loop * i / count;
        const MonoInstant capture{fields.instant_ns(n)};
        VideoField f;
        camera.render_field(script, n, capture, f, keyer_scores ? &alpha : nullptr);
        if (keyer_scores) {
            // Edge region: partly covered pixels, dilated by one pixel.
            cv::Mat partial = (alpha > 0.f) & (alpha < 1.f);
            cv::dilate(partial, edge, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(3, 3)));
            for (std::size_t g = 0; g < keyers.size(); ++g) {
                score_keyer(keyers[g], codec, f.image, alpha, edge, (*keyer_scores)[g]);
            }
        }
        set.cameras.push_back(script.at(capture));
        set.fields.push_back(std::move(f));
    }
    return set;
}

struct PipelineRow {
    std::string format;
    std::string variant;  // an effect or keyer beyond the configured pipeline; empty: as configured
    int map_step = 0;
    Stats total_ns;
    Stats background_ns;
    Stats key_ns;
    double budget_ns = 0.0;
    std::size_t over_budget = 0;  // fields that took longer than one field period
    double held_mb = 0.0;         // heap the compositor holds once warmed up (its buffers, grid, passes)
};

// Bytes the process holds from malloc now (small blocks and mmapped ones): the difference over a
// compositor's construction and warm-up is the memory it keeps for the format.
double heap_in_use_bytes() {
    const struct mallinfo2 m = mallinfo2();
    return static_cast<double>(m.uordblks) + static_cast<double>(m.hblkhd);
}

// The configured pipeline with one thing added or changed, labelled for the table.
std::vector<std::pair<std::string, render::RenderSettings>> pipeline_variants(const render::RenderSettings& base) {
    std::vector<std::pair<std::string, render::RenderSettings>> out;
    render::RenderSettings colour = base;
    colour.scene.effects = {render::Effect::colour_match};
    colour.scene.colour = render::ColourReferences{
        {0.03f, 0.025f, 0.04f}, {0.85f, 0.80f, 0.70f}, {0.01f, 0.012f, 0.008f}, {0.90f, 0.88f, 0.86f}};
    out.emplace_back("+ colour_match (the example scene's references)", colour);
    render::ShadowSettings light;
    light.light_direction = {0.6, -1.0, -1.1};  // the example scene's
    render::RenderSettings shadow = base;
    shadow.scene.effects = {render::Effect::shadow};
    shadow.scene.shadow = light;
    out.emplace_back("+ shadow (the example scene's light)", shadow);
    render::RenderSettings both = colour;
    both.scene.effects = {render::Effect::shadow, render::Effect::colour_match};
    both.scene.shadow = light;
    out.emplace_back("+ shadow + colour_match", both);
    render::RenderSettings reflection = base;
    reflection.scene.effects = {render::Effect::reflection};
    reflection.scene.reflection.fade_m = 1.5;  // the example scene's
    out.emplace_back("+ reflection (the example scene's)", reflection);
    // The goal: the image-based set with soft shadow, reflection and colour matching.
    render::RenderSettings goal = both;
    goal.scene.effects = {render::Effect::shadow, render::Effect::reflection, render::Effect::colour_match};
    goal.scene.reflection = reflection.scene.reflection;
    out.emplace_back("+ shadow + reflection + colour_match (the goal's configuration)", goal);
    render::RenderSettings goal_half = goal;
    goal_half.scene.background.column_step = 2;
    out.emplace_back("the goal's configuration, column_step 2 (every other column sampled, section 2)", goal_half);
    render::RenderSettings half = base;
    half.scene.background.column_step = 2;
    out.emplace_back("column_step 2 (every other column sampled, section 2)", half);
    render::RenderSettings occlusion = base;
    occlusion.scene.effects = {render::Effect::occlusion};
    occlusion.scene.occlusion.occluders = {{{glm::dvec3(-0.8, 2.5, 0.0), glm::dvec3(0.8, 2.5, 0.0),
                                             glm::dvec3(0.8, 2.5, 0.9), glm::dvec3(-0.8, 2.5, 0.9)}}};
    out.emplace_back("+ occlusion (the example scene's desk occluder)", occlusion);
    render::RenderSettings dof = base;
    dof.scene.effects = {render::Effect::depth_of_field};
    out.emplace_back("+ depth_of_field (f/2.8, the panorama at infinity)", dof);
    render::RenderSettings lens = base;
    lens.scene.effects = {render::Effect::lens_distortion};
    lens.scene.lens_distortion = render::LensDistortionSettings{};
    lens.scene.lens_distortion->points[0].k1 = -0.05;  // the example scene's
    out.emplace_back("+ lens_distortion (the example scene's k1, in the panorama's grid)", lens);
    render::RenderSettings binary = base;
    binary.keyer.type = render::KeyerType::binary;
    out.emplace_back("binary keyer", binary);
    return out;
}

PipelineRow run_pipeline(const VideoFormat& format, const LiveSet& live, const render::RenderSettings& base,
                         const render::Panorama& pano, int map_step, int n_fields) {
    render::RenderSettings settings = base;
    settings.scene.background.map_step = map_step;
    std::vector<double> total;
    std::vector<double> background;
    std::vector<double> key;
    total.reserve(static_cast<std::size_t>(n_fields));
    background.reserve(static_cast<std::size_t>(n_fields));
    key.reserve(static_cast<std::size_t>(n_fields));
    VideoField out;
    cv::Mat matte;
    const double heap_before = heap_in_use_bytes();
    // The texture is shared (cv::Mat), the lookup grid is the compositor's own.
    render::FieldCompositor comp(settings, format, pano);
    constexpr int kWarmup = 20;
    const double budget_ns = 1e9 / format.field_rate().value();
    PipelineRow row;
    for (int i = 0; i < n_fields + kWarmup; ++i) {
        const auto j = static_cast<std::size_t>(i) % live.fields.size();
        const auto t0 = SteadyClock::now();
        comp.process(live.fields[j], live.cameras[j], out, matte);
        const auto t1 = SteadyClock::now();
        if (i + 1 == kWarmup) {
            row.held_mb = (heap_in_use_bytes() - heap_before) / (1024.0 * 1024.0);
        }
        if (i >= kWarmup) {
            total.push_back(elapsed_ns(t0, t1));
            row.over_budget += total.back() > budget_ns ? 1 : 0;
            background.push_back(static_cast<double>(comp.last_times().background_ns));
            key.push_back(static_cast<double>(comp.last_times().key_composite_ns));
        }
    }
    row.format = format.name;
    row.map_step = map_step;
    row.total_ns = summarize(std::move(total));
    row.background_ns = summarize(std::move(background));
    row.key_ns = summarize(std::move(key));
    row.budget_ns = budget_ns;
    return row;
}

constexpr int kLiveFields = 32;

void pipeline_and_keyer_tables(std::ostream& md, const render::RenderSettings& settings,
                               const sim::SceneSettings& scene, const render::Panorama& pano,
                               const std::string& config_path, int n_fields) {
    // 1.0, 1.2 and 1.5 are the rows the project asked for; 1.1 shows where between them the screen clears.
    const std::vector<float> gains = {1.0f, 1.1f, 1.2f, 1.5f};
    std::vector<KeyerAccumulator> keyer_scores(gains.size());

    std::vector<PipelineRow> rows;
    LiveSet live_1080;
    // Largest first; map_step 1 (every pixel traced) only where it is affordable to measure.
    for (const char* name : {"2160p59.94", "1080p59.94", "1080i59.94", "720p59.94", "486i59.94"}) {
        const VideoFormat format = *find_format(name);
        const bool main_format = format.name == "1080i59.94";
        const bool large = format.width * format.field_height() > 1920 * 540;
        progress(std::string("pipeline ") + name + ": rendering live fields");
        LiveSet live =
            render_live(format, scene, kLiveFields, gains, settings.keyer, main_format ? &keyer_scores : nullptr);
        for (const int step : large ? std::vector<int>{8} : std::vector<int>{8, 1}) {
            progress(std::string("pipeline ") + name + ", map_step " + std::to_string(step));
            rows.push_back(run_pipeline(format, live, settings, pano, step, n_fields));
        }
        if (main_format) {
            // What each effect and keyer costs on top: the scene asks, the pass is built.
            for (const auto& [label, variant] : pipeline_variants(settings)) {
                progress(std::string("pipeline ") + name + ", " + label);
                rows.push_back(run_pipeline(format, live, variant, pano, settings.scene.background.map_step, n_fields));
                rows.back().variant = label;
            }
        }
        if (main_format) {
            live_1080 = std::move(live);
        }
    }

    md << "## 3. The whole per-field pipeline (`FieldCompositor::process`)\n\n"
       << "**These are the per-field figures to quote.** One `FieldCompositor::process` per field: panorama "
          "background for the field's camera and parity, decode of the live 4:2:2 field, linear key, "
          "premultiplied over in linear light, encode to 4:2:2 and the 8-bit matte. Live fields: "
       << kLiveFields
       << " fields of the default move from `sim::SyntheticCamera`, cycled, with their ground-truth cameras; "
          "keyer and background settings from `"
       << config_path << "` with map_step as in the row. " << n_fields
       << " fields per row after 20 warm-up, wall time of each call (steady clock), OpenCV pool of "
       << cv::getNumThreads()
       << " threads, nothing else running in the process (in the daemon the simulated camera and the sinks "
          "also take CPU). Budget: one field period. Rows with an effect or another keyer after the format: the "
          "configured 1080i59.94 pipeline with only that change (a scene asking for the effect builds its pass; "
          "without one the compositor runs its fused key-and-over loop). Background median: what runs before the "
          "rows (the lookup grid, the set passes and rendering the set whole for them, the row passes' per-field "
          "set-up); without a set pass the set's rows are sampled inside the row loop and counted in key+composite. "
          "Memory: the heap the compositor holds after its warm-up (its field buffers, lookup grid, scratch and "
          "passes; the panorama texture, shared, not counted; glibc's mallinfo2). Vector path: "
       << (simd::avx2() ? "AVX2 kernels for the row codec, key, over, panorama sampling and the passes' rows"
                        : "SSE2 (no AVX2 on this CPU, or VSET_NO_AVX2 set)")
       << " (`core/simd.hpp`; both give the same bits).\n\n"
       << "| format | map_step | fields | median (ms) | p90 (ms) | p99 (ms) | p99.9 (ms) | max (ms) | background "
          "median (ms) | key+composite median (ms) | median / budget | fields over budget | memory (MB) | notes |\n"
       << "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n";
    for (const PipelineRow& r : rows) {
        std::string notes = r.format == "1080i59.94" && r.map_step == 8 && r.variant.empty()
                                ? "the daemon's default configuration"
                                : "";
        if (r.total_ns.p99 > r.budget_ns) {
            notes += std::string(notes.empty() ? "" : "; ") + "p99 over the field budget";
        }
        md << "| " << r.format << (r.variant.empty() ? "" : ", " + r.variant) << " | " << r.map_step
           << (r.map_step == 8 ? " (default)" : "") << " | " << r.total_ns.count << " | " << ms(r.total_ns.median)
           << " | " << ms(r.total_ns.p90) << " | " << ms(r.total_ns.p99) << " | " << ms(r.total_ns.p999) << " | "
           << ms(r.total_ns.max) << " | " << ms(r.background_ns.median) << " | " << ms(r.key_ns.median) << " | "
           << fixed(100.0 * r.total_ns.median / r.budget_ns, 0) << "% of " << ms(r.budget_ns) << " ms | "
           << r.over_budget << " | " << fixed(r.held_mb, 1) << " | " << notes << " |\n";
    }
    md << "\n";

    // Keyer: the key+composite stage's time per gain, on the 1080i fields scored above.
    progress("keyer accuracy");
    const VideoFormat format = *find_format("1080i59.94");
    constexpr int kRepeats = 8;
    md << "## 4. Keyer accuracy (`render.keyer.gain`)\n\n"
       << "Linear keyer with the `[render.keyer]` settings of `" << config_path << "` (backing "
       << fixed(settings.keyer.backing.r, 2) << ", " << fixed(settings.keyer.backing.g, 2) << ", "
       << fixed(settings.keyer.backing.b, 2) << ", black_clip " << fixed(settings.keyer.black_clip, 3)
       << ", white_clip " << fixed(settings.keyer.white_clip, 3) << ", spill " << fixed(settings.keyer.spill, 2)
       << ", desaturation " << fixed(settings.keyer.desaturation, 2) << "; configured gain "
       << fixed(settings.keyer.gain, 2) << ") with only the gain changed, on " << kLiveFields
       << " 1080i59.94 fields of the default move from `sim::SyntheticCamera` (backing " << fixed(scene.backing.r, 2)
       << ", " << fixed(scene.backing.g, 2) << ", " << fixed(scene.backing.b, 2) << " lit 1 +- "
       << fixed(scene.unevenness, 2) << ", sensor noise " << fixed(scene.noise_sigma, 1) << " code values, spill "
       << fixed(scene.spill, 2) << ", veil alpha " << fixed(scene.veil_alpha, 2) << " colour "
       << fixed(scene.veil_colour.r, 2) << ", " << fixed(scene.veil_colour.g, 2) << ", "
       << fixed(scene.veil_colour.b, 2)
       << "), decoded as the compositor decodes them. Alpha error: |keyed float alpha - "
          "ground-truth alpha|, mean over every pixel, and over the edge region (0 < true alpha < 1, dilated by "
          "one pixel); SAD/1000: sum of the errors over one field / 1000, mean over the fields. Backing left: "
          "pixels of pure backing whose 8-bit matte is not 0. Holes: fully opaque talent pixels keyed below "
          "254/255. Time: the key+composite stage (`StageTimes::key_composite_ns`: decode, key, over, encode) of "
       << kLiveFields * kRepeats << " `process` calls per gain (" << kRepeats
       << " passes over the fields after one warm-up pass, the gains taking turns pass by pass).\n\n"
       << "| gain | alpha MAE, field | alpha MAE, edge | SAD/1000 per field | backing left | opaque holes | "
          "key+composite median (ms) | p99 (ms) | notes |\n"
       << "|---:|---:|---:|---:|---:|---:|---:|---:|---|\n";
    // The gains take turns, a pass over the fields each, so a change in machine load between
    // passes falls on every row alike.
    std::vector<render::FieldCompositor> comps;
    for (const float gain : gains) {
        render::RenderSettings s = settings;
        s.keyer.gain = gain;
        comps.emplace_back(s, format, pano);
    }
    std::vector<std::vector<double>> key_ns(gains.size());
    VideoField out;
    cv::Mat matte;
    for (int pass = -1; pass < kRepeats; ++pass) {  // pass -1: warm-up
        for (std::size_t g = 0; g < gains.size(); ++g) {
            for (std::size_t j = 0; j < live_1080.fields.size(); ++j) {
                comps[g].process(live_1080.fields[j], live_1080.cameras[j], out, matte);
                if (pass >= 0) {
                    key_ns[g].push_back(static_cast<double>(comps[g].last_times().key_composite_ns));
                }
            }
        }
    }
    for (std::size_t g = 0; g < gains.size(); ++g) {
        const Stats t = summarize(std::move(key_ns[g]));
        const KeyerAccumulator& a = keyer_scores[g];
        const Stats sad = summarize(a.sad_per_field);
        const bool configured = std::abs(gains[g] - settings.keyer.gain) < 1e-6f;
        md << "| " << fixed(gains[g], 1) << (configured ? " (configured)" : "") << " | "
           << fixed(a.sum_abs / static_cast<double>(a.pixels), 5) << " | "
           << fixed(a.sum_abs_edge / static_cast<double>(std::max<std::uint64_t>(a.edge_pixels, 1)), 4) << " | "
           << fixed(sad.mean, 2) << " | "
           << fixed(100.0 * static_cast<double>(a.backing_left) /
                        static_cast<double>(std::max<std::uint64_t>(a.backing_pixels, 1)),
                    3)
           << "% | "
           << fixed(100.0 * static_cast<double>(a.opaque_holes) /
                        static_cast<double>(std::max<std::uint64_t>(a.opaque_pixels, 1)),
                    3)
           << "% | " << ms(t.median) << " | " << ms(t.p99) << " | edge region "
           << fixed(100.0 * static_cast<double>(a.edge_pixels) / static_cast<double>(a.pixels), 2) << "% of pixels"
           << (configured ? "; the configured gain" : "") << " |\n";
    }
    md << "\n";
}

// ---------------------------------------------------------------------------------------------

struct Options {
    std::string output;
    std::string config = std::string(VSET_SOURCE_DIR) + "/config/examples/studio-sim.toml";
    int fields = 2000;
    std::string only;  // empty: every section
};

Options parse_options(int argc, char** argv) {
    Options o;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        auto value = [&]() -> std::string {
            if (i + 1 >= argc) {
                throw std::invalid_argument(a + " needs a value");
            }
            return argv[++i];
        };
        if (a == "--output") {
            o.output = value();
        } else if (a == "--config") {
            o.config = value();
        } else if (a == "--fields") {
            o.fields = std::stoi(value());
            if (o.fields < 100) {
                throw std::invalid_argument("--fields must be at least 100");
            }
        } else if (a == "--only") {
            o.only = value();
            if (o.only != "pipeline" && o.only != "fusion" && o.only != "keyers" && o.only != "effects" &&
                o.only != "lightfield" && o.only != "raytrace" && o.only != "still" && o.only != "lens" &&
                o.only != "occlusion") {
                throw std::invalid_argument(
                    "--only takes: pipeline, fusion, keyers, effects, lightfield, raytrace, still, lens, occlusion");
            }
        } else if (a == "--help" || a == "-h") {
            std::cout << "usage: vset-accuracy [--output FILE] [--config FILE] [--fields N] "
                         "[--only pipeline|fusion|keyers|effects|lightfield|raytrace|still|lens|occlusion]\n";
            std::exit(0);
        } else {
            throw std::invalid_argument("unknown argument '" + a + "' (try --help)");
        }
    }
    return o;
}

int run(int argc, char** argv) {
    const Options opt = parse_options(argc, argv);
    const auto start = SteadyClock::now();
    const std::string load_before = load_average();
    const CpuTimes cpu_before = cpu_times();

    const auto doc = config::Document::parse_file(opt.config);
    config::Table root = doc->root();
    std::optional<config::Table> render_table = root.table("render");
    const render::RenderSettings settings =
        render_table ? render::render_settings_from(*render_table) : render::default_render_settings();
    // The simulated scene the keyer is scored on: the studio's [sim.scene], if it has one.
    sim::SceneSettings scene;
    if (std::optional<config::Table> sim_table = root.table("sim")) {
        if (std::optional<config::Table> scene_table = sim_table->table("scene")) {
            scene = sim::scene_settings_from(*scene_table);
        }
    }
    // Named relative to the source tree when it lies there, so the table does not depend on the checkout.
    const std::string source_dir = std::string(VSET_SOURCE_DIR) + "/";
    const std::string config_name =
        opt.config.rfind(source_dir, 0) == 0 ? opt.config.substr(source_dir.size()) : opt.config;

    std::ostringstream body;
    if (opt.only.empty()) {
        progress("building the background");
        const render::Panorama pano = render::make_panorama(settings.scene.background);
        pose_table(body);
        panorama_table(body, settings, pano);
        pipeline_and_keyer_tables(body, settings, scene, pano, config_name, opt.fields);
        grid_table(body);
    }
    if (opt.only == "pipeline") {
        progress("building the background");
        const render::Panorama pano = render::make_panorama(settings.scene.background);
        panorama_table(body, settings, pano);
        pipeline_and_keyer_tables(body, settings, scene, pano, config_name, opt.fields);
    }
    if (opt.only.empty() || opt.only == "fusion") {
        fusion_table(body);
    }
    if (opt.only.empty() || opt.only == "keyers") {
        keyer_table(body, scene, settings.keyer);
    }
    if (opt.only.empty() || opt.only == "effects") {
        effects_table(body, scene);
    }
    if (opt.only.empty() || opt.only == "lightfield") {
        light_field_table(body);
    }
    if (opt.only.empty() || opt.only == "raytrace") {
        ray_trace_table(body);
    }
    if (opt.only.empty() || opt.only == "still") {
        still_table(body);
    }
    if (opt.only.empty() || opt.only == "lens") {
        lens_table(body);
    }
    if (opt.only == "occlusion") {
        occlusion_table(body);  // a part of the effects section, alone
    }

    const double seconds = elapsed_ns(start, SteadyClock::now()) * 1e-9;
    const CpuTimes cpu_after = cpu_times();
    const double total = std::max(cpu_after.total_s - cpu_before.total_s, 1e-9);
    const double others =
        std::max(0.0, (cpu_after.busy_s - cpu_before.busy_s) - (cpu_after.self_s - cpu_before.self_s));
    std::ostringstream md;
    md << "# Accuracy versus time\n\n"
       << "Generated by `vset-accuracy` (bench/accuracy/accuracy_main.cpp; `ninja accuracy-table` rewrites this "
          "file). Every figure below was measured in one run on this machine; medians and percentiles are "
          "nearest-rank.\n\n"
       << "- Date: " << utc_now() << "\n"
       << "- CPU: " << cpu_model() << ", " << std::thread::hardware_concurrency() << " logical cores (OpenCV pool "
       << cv::getNumThreads() << " threads)\n"
       << "- Kernel: " << kernel() << "\n"
       << "- Compiler: " << __VERSION__ << ", build type " << VSET_BUILD_TYPE << " (`" << trim(VSET_BUILD_FLAGS)
       << "`)\n"
       << "- OpenCV " << CV_VERSION << "\n"
       << "- Load average (1, 5, 15 min): " << load_before << " at the start, " << load_average() << " at the end\n"
       << "- CPU used by other processes during the run: " << fixed(100.0 * others / total, 0)
       << "% of the machine (this program: " << fixed(100.0 * (cpu_after.self_s - cpu_before.self_s) / total, 0)
       << "%)\n"
       << "- Run time: " << fixed(seconds, 0) << " s\n\n"
       << body.str();

    std::cout << md.str();
    if (!opt.output.empty()) {
        std::ofstream f(opt.output);
        f << md.str();
        if (!f) {
            throw std::runtime_error("could not write " + opt.output);
        }
        progress("wrote " + opt.output);
    }
    progress("done in " + fixed(seconds, 1) + " s");
    return 0;
}

}  // namespace

int main(int argc, char** argv) {
    try {
        return run(argc, argv);
    } catch (const std::exception& e) {
        std::cerr << "vset-accuracy: " << e.what() << "\n";
        return 1;
    }
}
