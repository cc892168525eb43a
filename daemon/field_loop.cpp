#include "daemon/field_loop.hpp"

#include <algorithm>
#include <cinttypes>
#include <cmath>
#include <stdexcept>

#include "core/colour.hpp"
#include "core/log.hpp"
#include "render/colour_match_pass.hpp"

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

// The status board's fields that come with the pipeline (plain values; the pass names are
// handed over separately).
void set_pipeline_status(FieldLoopStatus& s, const RenderPipeline& p) {
    s.budget_enabled = p.settings.budget.enabled;
    s.budget_ms = p.governor.budget().ms();
    s.has_realism = p.has_realism;
}

}  // namespace

RenderPipeline::RenderPipeline(render::RenderSettings s, const VideoFormat& format)
    : settings(std::move(s)),
      compositor(settings, format),
      ladder(render::quality_ladder(settings)),
      governor(settings.budget, Duration::from_seconds(1.0 / format.field_rate().value()),
               static_cast<int>(ladder.size())) {
    for (const auto& pass : compositor.set_passes()) {
        pass_views.push_back({std::string(pass->name()), {}});
    }
    for (const auto& pass : compositor.passes()) {
        pass_views.push_back({std::string(pass->name()), {}});
        // A colour match with a white probe judges realism (its status says so from the start).
        const auto* cm = dynamic_cast<const render::ColourMatchPass*>(pass.get());
        has_realism = has_realism || (cm && !cm->status().empty());
    }
}

void RenderPipeline::warm_up(const VideoFormat& format) {
    VideoField live;
    live.image.create(format.width, format.field_height());
    live.image.fill(16, 128, 128);
    live.interlaced = format.interlaced();
    VideoField out;
    out.image.create(format.width, format.field_height());
    cv::Mat matte(format.field_height(), format.width, CV_8UC1);
    compositor.process(live, tracking::CameraState{}, out, matte);
}

std::vector<std::string> RenderPipeline::describe() const {
    std::vector<std::string> lines;
    std::string passes;
    if (compositor.background_source().lens_distortion() != nullptr) {
        passes = "lens_distortion (in the background's lookup grid)";
    }
    for (const std::string& n : compositor.set_pass_names()) {
        passes += (passes.empty() ? "" : ", ") + n;
    }
    for (const std::string& n : compositor.pass_names()) {
        passes += (passes.empty() ? "" : ", ") + n;
    }
    const render::Scene& scene = settings.scene;
    lines.push_back("scene " + scene.name + (scene.file.empty() ? " (built in)" : " from " + scene.file) +
                    ": background " + scene.background.type + ", effects: " + (passes.empty() ? "none" : passes));
    if (settings.keyer.type == render::KeyerType::clean_plate) {
        lines.push_back("keyer: clean plate " + settings.keyer.clean_plate);
    }
    for (const auto& pass : compositor.set_passes()) {
        if (const std::string d = pass->describe(); !d.empty()) {
            lines.push_back(std::string(pass->name()) + ": " + d);
        }
    }
    for (const auto& pass : compositor.passes()) {
        if (const std::string d = pass->describe(); !d.empty()) {
            lines.push_back(std::string(pass->name()) + ": " + d);
        }
    }
    std::string rungs;
    for (std::size_t i = 1; i < ladder.size(); ++i) {
        rungs += (i > 1 ? ", " : "") + ladder[i].name;
    }
    lines.push_back("field budget: p99 under " + ms(governor.budget()) + " ms" +
                    (settings.budget.enabled ? "" : " (governor off)") +
                    (rungs.empty() ? ", nothing to give up" : ", giving up in turn: " + rungs));
    return lines;
}

LiveTiming live_timing(const TimingSettings& t) {
    return {t.tracking_offset_ms, t.starve_after_ms, t.interpolation, t.max_lag_fields};
}

FieldLoop::FieldLoop(Studio& studio, Notifier& notifier)
    : studio_(studio),
      notifier_(notifier),
      reference_(
          make_field_reference(field_grid(studio.format, studio.timing.video_delay_fields), studio.timing.reference)),
      poses_(kPoseHistory),
      pipeline_(std::make_unique<RenderPipeline>(studio.render, studio.format)),
      timing_(live_timing(studio.timing)),
      latency_shift_(studio.sources.size(), Duration{0}) {
    // A PTP clock without a TAI offset says so in its first event; the first read overwrites it.
    if (reference_->status().events > 0) {
        log::warning(std::string("genlock: ") + reference_->status().event.data());
    }
    genlock_events_ = reference_->status().events;
    for (const std::string& line : pipeline_->describe()) {
        log::info(line);
    }
    if (studio_.fusion.method == tracking::FusionMethod::filter) {
        fusion_ = std::make_unique<tracking::CameraFusion>(studio_.fusion.filter, studio_.fusion_sources);
    }
    if (studio_.latency_reference) {
        std::vector<std::string> names;
        std::vector<bool> measured;
        for (std::size_t i = 0; i < studio_.sources.size(); ++i) {
            names.push_back(studio_.sources[i]->name());
            measured.push_back(i < studio_.fusion_sources.size() &&
                               (studio_.fusion_sources[i].observes & tracking::axis_orientation));
        }
        latency_ = std::make_unique<LatencyMonitor>(studio_.latency, names, studio_.configured_latency,
                                                    *studio_.latency_reference, measured);
    }
    for (auto& s : studio_.sources) {
        if (studio_.timing.camera_source.empty() || s->name() == studio_.timing.camera_source) {
            camera_source_ = s.get();
            break;
        }
    }
    drained_.reserve(4096);
    watches_.assign(studio_.sources.size(), SourceHealthWatch(Duration::from_ms(studio_.timing.starve_after_ms)));
    health_log_.assign(studio_.sources.size(), HealthLog{});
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
    pipeline_->compositor.process(live_, last_camera_, out_, matte_);
}

FieldLoop::~FieldLoop() {
    if (field_log_) {
        std::fclose(field_log_);
    }
}

void FieldLoop::run(const std::atomic<bool>& stop) {
    const MonoInstant start = now_monotonic();
    const MonoInstant end =
        studio_.run.duration_s > 0 ? start + Duration::from_seconds(studio_.run.duration_s) : MonoInstant{INT64_MAX};
    const Duration status_every = Duration::from_seconds(studio_.run.status_interval_s);
    MonoInstant next_status = start + status_every;
    MonoInstant next_publish = start;
    bool texts_due = true;  // the status texts go with the STATUS= line
    // The reference starts on the first field of a frame, so sinks can weave whole frames.
    ScheduledField field = reference_->first(start);
    for (;;) {
        const std::int64_t tick = field.index;
        // Stop (on SIGTERM or at the end of the run) only between frames, so sinks never get
        // half a frame: with interlaced video that is at most one more field.
        if (reference_->frame_start(tick) && (stop.load(std::memory_order_relaxed) || field.instant >= end)) {
            break;
        }
        if (reference_->frame_start(tick) && offered_flag_.load(std::memory_order_acquire)) {
            apply_offered(tick - studio_.timing.video_delay_fields);
        }
        // After a reload's swap, so a live change taken with it applies to the new compositor.
        if (mailbox_ && mailbox_->take(adjust_)) {  // one atomic load unless a change waits
            apply_live();
        }
        sleep_until(field.instant);
        const MonoInstant wake = now_monotonic();
        process_field(tick, wake);

        // Fell behind by more than the allowed lag: skip to the present (the reference resumes
        // on the first field of a frame, so the sinks lose whole frames, not halves).
        ScheduledField next = reference_->next();
        const MonoInstant after = now_monotonic();
        if ((after - next.instant).ns > timing_.max_lag_fields * reference_->nominal_period().ns) {
            const ScheduledField resume = reference_->skip_ahead(after);
            const std::int64_t lost = std::max<std::int64_t>(0, resume.index - next.index);
            stats_.skipped += static_cast<std::uint64_t>(lost);
            // At most one line a second: a starved machine skips many times a second, and the
            // counts are in the status anyway; the next line says what went unlogged.
            if (skip_log_at_.ns != 0 && after - skip_log_at_ < Duration::from_seconds(1.0)) {
                ++skips_unlogged_;
                fields_unlogged_ += static_cast<std::uint64_t>(lost);
            } else {
                log::warning("field loop fell " + std::to_string(lost) + " fields behind; skipped to field " +
                             std::to_string(resume.index - studio_.timing.video_delay_fields) +
                             (skips_unlogged_ > 0
                                  ? " (and " + std::to_string(skips_unlogged_) + " skips of " +
                                        std::to_string(fields_unlogged_) + " fields since the last line)"
                                  : std::string()));
                skip_log_at_ = after;
                skips_unlogged_ = 0;
                fields_unlogged_ = 0;
            }
            next = resume;
        }
        field = next;
        const GenlockStatus g = reference_->status();
        if (g.events != genlock_events_) {  // rare: only then is a string built
            genlock_events_ = g.events;
            log::info(std::string("genlock: ") + g.event.data());
        }

        const MonoInstant now = now_monotonic();
        if (now >= next_status) {
            next_status = now + status_every;
            notifier_.status(status_line());
            texts_due = true;
        }
        if (board_ && now >= next_publish) {
            fill_status(board_->staging(), texts_due);
            if (board_->try_publish()) {  // else a reader holds it: next field
                next_publish = now + publish_every_;
                texts_due = false;
            }
        }
    }
    if (field_log_) {
        std::fflush(field_log_);
    }
}

FieldLoop::TrackingVerdict FieldLoop::camera_single(MonoInstant eval, tracking::CameraState& camera) {
    const tracking::PoseQuery q = poses_.evaluate(eval, timing_.interpolation);
    TrackingVerdict v;
    v.status = status_name(q.status);
    v.gap = q.gap;
    switch (q.status) {
        case tracking::PoseStatus::empty:
            ++stats_.tracking_empty;
            break;
        case tracking::PoseStatus::held_after_newest:
            ++stats_.tracking_held;
            v.predicted = true;
            v.starved = q.gap > Duration::from_ms(timing_.starve_after_ms);
            camera = q.camera;
            break;
        default:
            camera = q.camera;
            break;
    }
    return v;
}

FieldLoop::TrackingVerdict FieldLoop::camera_fused(MonoInstant eval, tracking::CameraState& camera) {
    fused_ = fusion_->evaluate(eval);
    TrackingVerdict v;
    if (!fused_.has_orientation && !fused_.has_position && !fused_.has_hfov) {
        ++stats_.tracking_empty;
        return v;
    }
    // Each axis only where some source gave it: the rest keeps what the camera had.
    if (fused_.has_orientation) {
        camera.pose.orientation = fused_.camera.pose.orientation;
    }
    if (fused_.has_position) {
        camera.pose.position = fused_.camera.pose.position;
    }
    if (fused_.has_hfov) {
        camera.hfov = fused_.camera.hfov;
    }
    if (fused_.has_focus) {
        camera.focus_m = fused_.camera.focus_m;
    }
    v.status = fused_.prediction_bounded ? "bounded" : fused_.predicted ? "predicted" : "fused";
    v.gap = fused_.ahead.ns > 0 ? fused_.ahead : Duration{0};
    v.predicted = fused_.predicted;
    if (fused_.predicted) {
        ++stats_.tracking_held;
        v.starved = fused_.ahead > Duration::from_ms(timing_.starve_after_ms);
    }
    stats_.prediction_bounded += fused_.prediction_bounded ? 1 : 0;
    log_fusion_changes();
    return v;
}

void FieldLoop::log_fusion_changes() {
    // One line when the set of sources driving each axis changes (a source degraded or back),
    // never per field.
    const std::uint64_t key = fused_.orientation_sources * 0x9E3779B97F4A7C15ull ^ fused_.position_sources * 31 ^
                              fused_.hfov_sources * 131 ^ fused_.focus_sources * 1031;
    if (key == fused_axes_key_) {
        return;
    }
    fused_axes_key_ = key;
    log::info("fusion: " + fusion_status());
}

void FieldLoop::log_health_change(std::size_t source, std::int64_t index) {
    const FieldHealth& h = watches_[source].health();
    HealthLog& l = health_log_[source];
    if (h.state == FieldHealthState::degraded) {
        if (l.last_logged.ns != 0 && h.last_degraded.at - l.last_logged < Duration::from_seconds(1.0)) {
            ++l.suppressed;  // counted in /status; the next line says how many went unlogged
            l.outage_logged = false;
            return;
        }
        l.last_logged = h.last_degraded.at;
        l.outage_logged = true;
    } else if (h.recoveries > 0 && !l.outage_logged) {
        return;  // the recovery from an outage that was not logged
    }
    const std::string who = "source \"" + studio_.sources[source]->name() + "\": ";
    const std::string at = "field " + std::to_string(index);
    switch (h.state) {
        case FieldHealthState::waiting:
            break;
        case FieldHealthState::ok:
            if (h.recoveries == 0) {
                log::info(who + "first sample by " + at);
            } else {
                log::notice(who + "recovered at " + at + " after " + std::to_string(index - h.last_degraded.field) +
                            " fields degraded");
            }
            break;
        case FieldHealthState::degraded:
            log::warning(who + "degraded at " + at + ": no sample for " +
                         ms(h.last_degraded.at - h.last_degraded.newest_sample) + " ms (the newest came by field " +
                         std::to_string(h.last_degraded.newest_sample_field) + ")" +
                         (l.suppressed > 0 ? "; " + std::to_string(l.suppressed) + " more outages since the last line"
                                           : std::string()));
            l.suppressed = 0;
            break;
    }
}

std::string FieldLoop::budget_status() const {
    const RenderPipeline& p = *pipeline_;
    const int level = p.governor.level();
    return "field budget " + ms(p.governor.budget()) + " ms" + (p.settings.budget.enabled ? "" : " (governor off)") +
           ": quality level " + std::to_string(level) + " of " + std::to_string(p.ladder.size() - 1) + " (" +
           p.ladder[static_cast<std::size_t>(level)].name + "), " + std::to_string(p.governor.steps_down()) +
           " step(s) down, " + std::to_string(p.governor.steps_up()) + " up";
}

std::string FieldLoop::fusion_status() const {
    if (!fusion_) {
        return "single source";
    }
    const auto names = [&](std::uint64_t bits) {
        std::string s;
        for (std::size_t i = 0; i < fusion_->source_count(); ++i) {
            if (bits & (std::uint64_t{1} << i)) {
                s += (s.empty() ? "" : "+") + fusion_->source_settings(i).name;
            }
        }
        return s.empty() ? std::string("none") : s;
    };
    std::string s = "orientation <- " + names(fused_.orientation_sources) + ", position <- " +
                    names(fused_.position_sources) + ", hfov <- " + names(fused_.hfov_sources) + ", focus <- " +
                    names(fused_.focus_sources);
    for (std::size_t i = 0; i < fusion_->source_count(); ++i) {
        const tracking::FusionSourceStatus& st = fusion_->source_status(i);
        if (st.degraded) {
            s += "; " + fusion_->source_settings(i).name + " degraded (" + st.degraded_reason + ")";
        }
    }
    return s;
}

void FieldLoop::publish_camera(std::int64_t index, MonoInstant capture, const tracking::CameraState& camera,
                               bool predicted) {
    if (studio_.tracking_outputs.empty()) {
        return;
    }
    published_.field_index = index;
    published_.capture = capture;
    published_.capture_tai.reset();
    published_.camera = camera;
    published_.zoom_raw = zoom_raw_;
    published_.focus_raw = focus_raw_;
    published_.predicted = predicted;
    for (auto& o : studio_.tracking_outputs) {
        o->publish(published_);
    }
}

void FieldLoop::process_field(std::int64_t tick, MonoInstant wake) {
    const std::int64_t index = tick - studio_.timing.video_delay_fields;
    const MonoInstant capture = reference_->instant_of(index);
    const int parity = studio_.format.parity_of_field(index);

    // Tracking: take what arrived, evaluate at the field's own instant. Every source is drained
    // every field so no queue overflows.
    for (std::size_t i = 0; i < studio_.sources.size(); ++i) {
        auto& source = studio_.sources[i];
        drained_.clear();
        source->drain(drained_);
        // latency_shift_: a latency_ms changed live or by a reload; the driver stamped with the
        // configured one, so the stamps move by the difference (t = receive - latency).
        const Duration correction = (latency_ ? latency_->correction(i) : Duration{0}) + latency_shift_[i];
        for (const auto& raw : drained_) {
            if (!raw.lost) {
                watches_[i].sample(raw.received, index);
            }
            const tracking::TrackingSample* sp = &raw;
            if (correction.ns != 0) {  // an applied latency estimate
                corrected_ = raw;
                corrected_.t = raw.t - correction;
                sp = &corrected_;
            }
            const tracking::TrackingSample& s = *sp;
            if (latency_) {
                latency_->feed(i, s);
            }
            if (fusion_) {
                fusion_->add(i, s);
            } else if (source.get() == camera_source_) {
                poses_.insert(s);
            }
            if (i < studio_.lens_counts.size() && studio_.lens_counts[i] && !s.lost) {
                zoom_raw_ = s.zoom_raw;
                focus_raw_ = s.focus_raw;
            }
        }
        if (watches_[i].evaluate(index, wake)) {  // rare: only then is a string built
            log_health_change(i, index);
        }
    }
    const MonoInstant eval = capture + Duration::from_ms(timing_.tracking_offset_ms);
    tracking::CameraState camera = last_camera_;
    const TrackingVerdict verdict = fusion_ ? camera_fused(eval, camera) : camera_single(eval, camera);
    stats_.tracking_starved += verdict.starved ? 1 : 0;
    // A source without a lens (a magnetic tracker, a HID tracker without [source.lens]) reports
    // no field of view (0) and no focus: keep what the camera had, never render a 0-degree view.
    if (!(camera.hfov > 0.0)) {
        camera.hfov = last_camera_.hfov;
    }
    if (!(camera.focus_m > 0.0)) {
        camera.focus_m = last_camera_.focus_m;
    }
    last_camera_ = camera;
    // Other engines get the camera as early as possible: before this field is rendered.
    publish_camera(index, capture, camera, verdict.predicted);

    // Live video: the field captured at `capture`; when it is missing, the last one is reused.
    bool video_ok = studio_.input && studio_.input->take_field(index, live_);
    if (video_ok) {
        reference_->observe(live_.index, live_.capture);
    } else if (studio_.input && studio_.timing.reference.kind == ReferenceKind::video) {
        // Not locked yet, or the input renumbered: its newest field tells the PLL where it is.
        const std::int64_t newest = studio_.input->latest_index();
        if (newest >= 0 && studio_.input->take_field(newest, live_)) {
            reference_->observe(live_.index, live_.capture);
        }
    }
    if (!video_ok) {
        ++stats_.video_missing;
    }
    have_live_ = have_live_ || video_ok;
    live_.index = index;
    live_.parity = parity;
    live_.interlaced = studio_.format.interlaced();
    live_.capture = capture;

    const MonoInstant render_start = now_monotonic();
    pipeline_->compositor.process(live_, camera, out_, matte_);
    stats_.render_cost.record(now_monotonic() - render_start);
    for (auto& sink : studio_.sinks) {
        sink->consume(out_, matte_);
    }
    if (preview_) {  // a copy a few times a second, inside this field's cost
        preview_->offer(out_, matte_, now_monotonic());
    }

    const MonoInstant done = now_monotonic();
    const Duration cost = done - wake;
    const bool late = done > reference_->deadline();
    stats_.late += late ? 1 : 0;
    stats_.cost.record(cost);
    ++stats_.delivered;
    RenderPipeline& p = *pipeline_;
    if (const render::FieldBudgetGovernor::Decision d = p.governor.record(cost); d.changed) {
        // Between fields: the next one renders at the new level.
        const render::QualityLevel& q = p.ladder[static_cast<std::size_t>(d.level)];
        p.compositor.set_quality(q);
        const std::string why = "p99 " + ms(d.p99) + " ms against the budget of " + ms(p.governor.budget()) + " ms";
        log::notice("field budget: " + why + ": quality level " + std::to_string(d.level) + " (" + q.name + ")");
    }
    if (stats_.first_index < 0) {
        stats_.first_index = index;
    }
    stats_.last_index = index;
    if (field_log_) {
        write_field_log(out_, verdict, video_ok, cost, late);
    }
    notifier_.ready();
    if (!late) {
        notifier_.watchdog(done);
    }
}

void FieldLoop::write_field_log(const VideoField& field, const TrackingVerdict& v, bool video_ok, Duration cost,
                                bool late) {
    const tracking::PanTiltRoll a = tracking::ptr_from_orientation(last_camera_.pose.orientation);
    const auto& p = last_camera_.pose.position;
    std::fprintf(field_log_,
                 "{\"field\":%" PRId64 ",\"parity\":%d,\"capture_ns\":%" PRId64
                 ",\"pan_deg\":%.6f,\"tilt_deg\":%.6f,\"roll_deg\":%.6f,\"x_m\":%.6f,\"y_m\":%.6f,\"z_m\":%.6f,"
                 "\"hfov_deg\":%.6f,\"tracking\":\"%s\",\"starved\":%s,\"gap_ms\":%.3f,\"video\":%s,\"cost_ms\":%.3f,"
                 "\"late\":%s}\n",
                 field.index, field.parity, field.capture.ns, tracking::rad_to_deg(a.pan), tracking::rad_to_deg(a.tilt),
                 tracking::rad_to_deg(a.roll), p.x, p.y, p.z, tracking::rad_to_deg(last_camera_.hfov), v.status,
                 v.starved ? "true" : "false", v.gap.ms(), video_ok ? "true" : "false", cost.ms(),
                 late ? "true" : "false");
}

void FieldLoop::publish_status_to(StatusBoard* board, Duration every) {
    board_ = board;
    publish_every_ = every;
    if (!board_) {
        return;
    }
    // What does not change while running, once; the strings and vectors keep their capacity.
    FieldLoopStatus& s = board_->staging();
    s.format = studio_.format.name;
    s.field_rate_hz = studio_.format.field_rate().value();
    s.field_period_ms = reference_->nominal_period().ms();
    s.filter = fusion_ != nullptr;
    s.camera_source = camera_source_ ? camera_source_->name() : std::string();
    s.fusion_sources.clear();
    if (fusion_) {
        for (std::size_t i = 0; i < fusion_->source_count(); ++i) {
            s.fusion_sources.push_back({fusion_->source_settings(i).name, fusion_->source_settings(i).observes, {}});
        }
    }
    s.source_health.assign(watches_.size(), FieldHealth{});
    s.level_name.reserve(128);
    s.passes = pipeline_->pass_views;
    set_pipeline_status(s, *pipeline_);
    fill_status(s, true);
}

void FieldLoop::take_live_settings_from(LiveMailbox* mailbox, const LiveSettings& initial) {
    mailbox_ = mailbox;
    adjust_ = initial;
}

void FieldLoop::apply_live() {
    // The pipeline in use: a reload's, if it swapped one in.
    RenderPipeline& p = *pipeline_;
    if (adjust_.keyer_changed) {
        p.compositor.set_keyer(adjust_.keyer);
    }
    if (adjust_.quality_changed && !adjust_.ladder.empty()) {
        // The ladder comes built; the old one goes back through the mailbox to the control side.
        p.ladder.swap(adjust_.ladder);
        p.governor = render::FieldBudgetGovernor(p.settings.budget,
                                                 Duration::from_seconds(1.0 / studio_.format.field_rate().value()),
                                                 static_cast<int>(p.ladder.size()));
        p.compositor.set_quality(p.ladder.front());
    }
    // The latencies in force: one shift per source, shared with reloads (the newer one wins).
    for (std::size_t i = 0; i < latency_shift_.size(); ++i) {
        if (i < adjust_.latency.size() && i < studio_.configured_latency.size()) {
            latency_shift_[i] = adjust_.latency[i] - studio_.configured_latency[i];
        }
    }
    mailbox_->applied(adjust_.sequence);
}

void FieldLoop::fill_status(FieldLoopStatus& s, bool texts) const {
    s.published = now_monotonic();
    s.delivered = stats_.delivered;
    s.late = stats_.late;
    s.skipped = stats_.skipped;
    s.video_missing = stats_.video_missing;
    s.tracking_held = stats_.tracking_held;
    s.tracking_starved = stats_.tracking_starved;
    s.tracking_empty = stats_.tracking_empty;
    s.prediction_bounded = stats_.prediction_bounded;
    s.first_index = stats_.first_index;
    s.last_index = stats_.last_index;
    s.cost = summarize(stats_.cost);
    s.render = summarize(stats_.render_cost);
    const tracking::PanTiltRoll a = tracking::ptr_from_orientation(last_camera_.pose.orientation);
    s.pan_deg = tracking::rad_to_deg(a.pan);
    s.tilt_deg = tracking::rad_to_deg(a.tilt);
    s.roll_deg = tracking::rad_to_deg(a.roll);
    s.x_m = last_camera_.pose.position.x;
    s.y_m = last_camera_.pose.position.y;
    s.z_m = last_camera_.pose.position.z;
    s.hfov_deg = tracking::rad_to_deg(last_camera_.hfov);
    s.focus_m = last_camera_.focus_m;
    s.genlock = reference_->status();
    if (fusion_) {
        for (std::size_t i = 0; i < s.fusion_sources.size() && i < fusion_->source_count(); ++i) {
            s.fusion_sources[i].status = fusion_->source_status(i);
        }
        s.orientation_sources = fused_.orientation_sources;
        s.position_sources = fused_.position_sources;
        s.hfov_sources = fused_.hfov_sources;
        s.focus_sources = fused_.focus_sources;
        s.orientation_sigma_deg = tracking::rad_to_deg(fused_.orientation_sigma_rad);
        s.position_sigma_m = fused_.position_sigma_m;
        s.hfov_sigma_deg = tracking::rad_to_deg(fused_.hfov_sigma_rad);
        s.fusion_counters = fusion_->counters();
    }
    for (std::size_t i = 0; i < s.source_health.size() && i < watches_.size(); ++i) {
        s.source_health[i] = watches_[i].health();
    }
    const RenderPipeline& p = *pipeline_;
    s.level = p.governor.level();
    s.levels = static_cast<int>(p.ladder.size());  // a live quality change rebuilds the ladder
    s.level_name = p.ladder[static_cast<std::size_t>(s.level)].name;
    s.steps_down = p.governor.steps_down();
    s.steps_up = p.governor.steps_up();
    for (const auto& pass : p.compositor.passes()) {
        if (const auto* cm = dynamic_cast<const render::ColourMatchPass*>(pass.get()); cm && s.has_realism) {
            s.realism = cm->realism_stats();
        }
    }
    if (texts) {
        s.background_status = p.compositor.background_source().status();
        // Set passes have no status text; the row passes follow them in s.passes.
        std::size_t i = p.compositor.set_passes().size();
        for (const auto& pass : p.compositor.passes()) {
            if (i < s.passes.size()) {
                s.passes[i++].status = pass->status();
            }
        }
    }
}

std::unique_ptr<LiveChange> FieldLoop::offer(std::unique_ptr<LiveChange> change) {
    const std::lock_guard lock(handover_mutex_);
    std::swap(offered_, change);
    offered_flag_.store(offered_ != nullptr, std::memory_order_release);
    return change;
}

std::unique_ptr<LiveChange> FieldLoop::take_applied() {
    const std::lock_guard lock(handover_mutex_);
    return std::move(applied_);
}

std::unique_ptr<LiveChange> FieldLoop::withdraw() {
    const std::lock_guard lock(handover_mutex_);
    offered_flag_.store(false, std::memory_order_release);
    return std::move(offered_);
}

void FieldLoop::apply_offered(std::int64_t index) {
    // try_lock: the other side holds it only to move a pointer, but the loop never waits.
    std::unique_lock lock(handover_mutex_, std::try_to_lock);
    if (!lock.owns_lock() || !offered_ || applied_) {  // applied_: the last one not yet taken back
        return;
    }
    LiveChange& c = *offered_;
    if (c.pipeline) {
        std::swap(pipeline_, c.pipeline);  // c keeps the old one, destroyed by the reloader
        if (board_) {
            // The new pass names were made off the loop: a swap, not a copy.
            FieldLoopStatus& s = board_->staging();
            std::swap(s.passes, pipeline_->pass_views);
            set_pipeline_status(s, *pipeline_);
        }
    }
    timing_ = c.timing;
    if (c.latency_shift.size() == latency_shift_.size()) {
        std::copy(c.latency_shift.begin(), c.latency_shift.end(), latency_shift_.begin());
    }
    c.applied_field = index;
    applied_ = std::move(offered_);
    offered_flag_.store(false, std::memory_order_release);
}

std::string FieldLoop::status_line() const {
    // The light field says how often the camera left its track.
    const std::string background = pipeline_->compositor.background_source().status();
    std::string background_status = background.empty() ? "" : "; " + background;
    for (const auto& pass : pipeline_->compositor.passes()) {  // the realism report, ...
        if (const std::string p = pass->status(); !p.empty()) {
            background_status += "; " + p;
        }
    }
    return "fields " + std::to_string(stats_.delivered) + ", late " + std::to_string(stats_.late) + ", skipped " +
           std::to_string(stats_.skipped) + ", per-field median " + ms(stats_.cost.percentile(50)) + " ms, p99 " +
           ms(stats_.cost.percentile(99)) + " ms, tracking held " + std::to_string(stats_.tracking_held) +
           ", starved " + std::to_string(stats_.tracking_starved) + ", video missing " +
           std::to_string(stats_.video_missing) + "; " + describe(reference_->status()) + "; " + fusion_status() +
           background_status;
}

}  // namespace vset::daemon
