#include "daemon/field_loop.hpp"

#include <algorithm>
#include <cinttypes>
#include <cmath>
#include <stdexcept>

#include "core/colour.hpp"
#include "core/log.hpp"

namespace vset::daemon {

namespace {

constexpr std::size_t kPoseHistory = 512;  // about 8 s of samples at field rate

const char* status_name(tracking::PoseStatus s) {
    switch (s) {
        case tracking::PoseStatus::interpolated:
            return "interpolated";
        case tracking::PoseStatus::exact:
            return "exact";
        case tracking::PoseStatus::nearest:
            return "nearest";
        case tracking::PoseStatus::held_after_newest:
            return "held";
        case tracking::PoseStatus::before_oldest:
            return "before_oldest";
        case tracking::PoseStatus::empty:
            return "empty";
    }
    return "?";
}

std::string ms(Duration d) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.2f", d.ms());
    return buf;
}

}  // namespace

FieldLoop::FieldLoop(Studio& studio, Notifier& notifier)
    : studio_(studio),
      notifier_(notifier),
      clock_(studio.format.field_rate()),
      poses_(kPoseHistory),
      compositor_(studio.render, studio.format) {
    for (auto& s : studio_.sources) {
        if (studio_.timing.camera_source.empty() || s->name() == studio_.timing.camera_source) {
            camera_source_ = s.get();
            break;
        }
    }
    drained_.reserve(4096);
    // Until the first live field arrives (or with no input at all) the loop keys an empty,
    // evenly lit screen of the keyer's backing colour: the set shows on its own.
    live_.image.create(studio.format.width, studio.format.field_height());
    {
        std::uint8_t y = 16;
        float cb = 128.f;
        float cr = 128.f;
        const Rgb& b = studio.render.keyer.backing;
        encode_ycbcr(studio.format.matrix, Rgb{oetf_709(b.r), oetf_709(b.g), oetf_709(b.b)}, y, cb, cr);
        live_.image.fill(y, static_cast<std::uint8_t>(std::lround(cb)), static_cast<std::uint8_t>(std::lround(cr)));
    }
    out_.image.create(studio.format.width, studio.format.field_height());
    matte_.create(studio.format.field_height(), studio.format.width, CV_8UC1);
    if (!studio_.run.field_log.empty()) {
        field_log_ = std::fopen(studio_.run.field_log.c_str(), "w");
        if (!field_log_) {
            throw std::runtime_error("cannot write the field log " + studio_.run.field_log);
        }
        // Buffered: the loop only copies into memory; the kernel write happens rarely.
        std::setvbuf(field_log_, nullptr, _IOFBF, 1 << 20);
    }
    // One field before the clock starts: the first real field must not pay for first-touch page
    // faults and lazily built tables, or it is late by construction.
    compositor_.process(live_, last_camera_, out_, matte_);
}

FieldLoop::~FieldLoop() {
    if (field_log_) {
        std::fclose(field_log_);
    }
}

void FieldLoop::run(const std::atomic<bool>& stop, std::atomic<bool>& reload) {
    const MonoInstant start = now_monotonic();
    const MonoInstant end =
        studio_.run.duration_s > 0 ? start + Duration::from_seconds(studio_.run.duration_s) : MonoInstant{INT64_MAX};
    const Duration status_every = Duration::from_seconds(studio_.run.status_interval_s);
    MonoInstant next_status = start + status_every;
    // Start on the first field of a frame so sinks can weave whole frames.
    std::int64_t tick = clock_.first_tick_at_or_after(start.ns + clock_.nominal_period().ns);
    if (studio_.format.interlaced() && (tick - studio_.timing.video_delay_fields) % 2 != 0) {
        ++tick;
    }
    for (;;) {
        const MonoInstant due{clock_.instant_ns(tick)};
        // Stop (on SIGTERM or at the end of the run) only between frames, so sinks never get
        // half a frame: with interlaced video that is at most one more field.
        const bool frame_start = !studio_.format.interlaced() || (tick - studio_.timing.video_delay_fields) % 2 == 0;
        if (frame_start && (stop.load(std::memory_order_relaxed) || due >= end)) {
            break;
        }
        if (reload.exchange(false)) {
            log::warning("SIGHUP: live reload is not implemented yet; restart the service to apply a new config");
        }
        sleep_until(due);
        const MonoInstant wake = now_monotonic();
        process_field(tick, wake);

        // Fell behind by more than the allowed lag: skip to the present, keeping frame parity.
        const std::int64_t now_tick = clock_.last_tick_at_or_before(now_monotonic().ns);
        std::int64_t next = tick + 1;
        if (now_tick - next > studio_.timing.max_lag_fields) {
            // Resume on the first field of a frame, so the sinks lose whole frames, not halves.
            std::int64_t resume = now_tick + 1;
            if (studio_.format.interlaced() && (resume - studio_.timing.video_delay_fields) % 2 != 0) {
                ++resume;
            }
            stats_.skipped += static_cast<std::uint64_t>(resume - next);
            log::warning("field loop fell " + std::to_string(resume - next) + " fields behind; skipped to field " +
                         std::to_string(resume - studio_.timing.video_delay_fields));
            next = resume;
        }
        tick = next;

        const MonoInstant now = now_monotonic();
        if (now >= next_status) {
            next_status = now + status_every;
            notifier_.status(status_line());
        }
    }
    if (field_log_) {
        std::fflush(field_log_);
    }
}

void FieldLoop::process_field(std::int64_t tick, MonoInstant wake) {
    const std::int64_t index = tick - studio_.timing.video_delay_fields;
    const MonoInstant capture{clock_.instant_ns(index)};
    const int parity = studio_.format.parity_of_field(index);

    // Tracking: take what arrived, evaluate at the field's own instant.
    // Every source is drained every field so no queue overflows; until fusion combines them,
    // only the camera source's samples drive the camera.
    for (auto& source : studio_.sources) {
        drained_.clear();
        source->drain(drained_);
        if (source.get() == camera_source_) {
            for (const auto& s : drained_) {
                poses_.insert(s);
            }
        }
    }
    const MonoInstant eval = capture + Duration::from_ms(studio_.timing.tracking_offset_ms);
    const tracking::PoseQuery q = poses_.evaluate(eval, studio_.timing.interpolation);
    tracking::CameraState camera = last_camera_;
    bool starved = false;
    switch (q.status) {
        case tracking::PoseStatus::empty:
            ++stats_.tracking_empty;
            break;
        case tracking::PoseStatus::held_after_newest:
            ++stats_.tracking_held;
            starved = q.gap > Duration::from_ms(studio_.timing.starve_after_ms);
            stats_.tracking_starved += starved ? 1 : 0;
            camera = q.camera;
            break;
        default:
            camera = q.camera;
            break;
    }
    // A source without a lens (a magnetic tracker, a HID tracker without [source.lens]) reports
    // no field of view (0) and no focus: keep what the camera had, never render a 0-degree view.
    if (!(camera.hfov > 0.0)) {
        camera.hfov = last_camera_.hfov;
    }
    if (!(camera.focus_m > 0.0)) {
        camera.focus_m = last_camera_.focus_m;
    }
    last_camera_ = camera;

    // Live video: the field captured at `capture`; when it is missing, the last one is reused.
    bool video_ok = studio_.input && studio_.input->take_field(index, live_);
    if (!video_ok) {
        ++stats_.video_missing;
    }
    have_live_ = have_live_ || video_ok;
    live_.index = index;
    live_.parity = parity;
    live_.interlaced = studio_.format.interlaced();
    live_.capture = capture;

    const MonoInstant render_start = now_monotonic();
    compositor_.process(live_, camera, out_, matte_);
    stats_.render_cost.record(now_monotonic() - render_start);
    for (auto& sink : studio_.sinks) {
        sink->consume(out_, matte_);
    }

    const MonoInstant done = now_monotonic();
    const Duration cost = done - wake;
    const bool late = done.ns > clock_.instant_ns(tick + 1);
    stats_.late += late ? 1 : 0;
    stats_.cost.record(cost);
    ++stats_.delivered;
    if (stats_.first_index < 0) {
        stats_.first_index = index;
    }
    stats_.last_index = index;
    if (field_log_) {
        write_field_log(out_, q, starved, video_ok, cost, late);
    }
    notifier_.ready();
    if (!late) {
        notifier_.watchdog(done);
    }
}

void FieldLoop::write_field_log(const VideoField& field, const tracking::PoseQuery& q, bool starved, bool video_ok,
                                Duration cost, bool late) {
    const tracking::PanTiltRoll a = tracking::ptr_from_orientation(last_camera_.pose.orientation);
    const auto& p = last_camera_.pose.position;
    std::fprintf(field_log_,
                 "{\"field\":%" PRId64 ",\"parity\":%d,\"capture_ns\":%" PRId64
                 ",\"pan_deg\":%.6f,\"tilt_deg\":%.6f,\"roll_deg\":%.6f,\"x_m\":%.6f,\"y_m\":%.6f,\"z_m\":%.6f,"
                 "\"hfov_deg\":%.6f,\"tracking\":\"%s\",\"starved\":%s,\"gap_ms\":%.3f,\"video\":%s,\"cost_ms\":%.3f,"
                 "\"late\":%s}\n",
                 field.index, field.parity, field.capture.ns, tracking::rad_to_deg(a.pan), tracking::rad_to_deg(a.tilt),
                 tracking::rad_to_deg(a.roll), p.x, p.y, p.z, tracking::rad_to_deg(last_camera_.hfov),
                 status_name(q.status), starved ? "true" : "false", q.gap.ms(), video_ok ? "true" : "false", cost.ms(),
                 late ? "true" : "false");
}

std::string FieldLoop::status_line() const {
    return "fields " + std::to_string(stats_.delivered) + ", late " + std::to_string(stats_.late) + ", skipped " +
           std::to_string(stats_.skipped) + ", per-field median " + ms(stats_.cost.percentile(50)) + " ms, p99 " +
           ms(stats_.cost.percentile(99)) + " ms, tracking held " + std::to_string(stats_.tracking_held) +
           ", starved " + std::to_string(stats_.tracking_starved) + ", video missing " +
           std::to_string(stats_.video_missing);
}

}  // namespace vset::daemon
