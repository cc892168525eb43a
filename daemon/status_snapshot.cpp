#include "daemon/status_snapshot.hpp"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <initializer_list>
#include <map>
#include <string_view>
#include <utility>

#include <nlohmann/json.hpp>

namespace vset::daemon {

// Insertion order: the groups read top-down as docs/status.md lists them.
using json = nlohmann::ordered_json;

TimingSummary summarize(const DurationHistogram& h) {
    TimingSummary t;
    t.count = h.count();
    t.mean_ms = h.mean().ms();
    t.sum_s = h.mean().seconds() * static_cast<double>(t.count);
    t.p50_ms = h.percentile(50).ms();
    t.p90_ms = h.percentile(90).ms();
    t.p99_ms = h.percentile(99).ms();
    t.p999_ms = h.percentile(99.9).ms();
    t.max_ms = h.max().ms();
    return t;
}

std::string source_verdict(const drivers::SourceHealth& h, double last_sample_age_ms, double stale_after_ms,
                           bool fusion_degraded) {
    if (h.state != "running") {
        return "down";
    }
    if (last_sample_age_ms < 0.0 || last_sample_age_ms > stale_after_ms || fusion_degraded) {
        return "degraded";
    }
    return "ok";
}

bool StatusBoard::try_publish() {
    std::unique_lock lock(mutex_, std::try_to_lock);
    if (!lock.owns_lock()) {
        return false;
    }
    published_ = staging_;
    return true;
}

FieldLoopStatus StatusBoard::latest() const {
    const std::lock_guard lock(mutex_);
    return published_;
}

namespace {

// ---------------------------------------------------------------------------------------------
// JSON

constexpr std::pair<tracking::Axis, const char*> kAxes[] = {{tracking::axis_orientation, "orientation"},
                                                            {tracking::axis_position, "position"},
                                                            {tracking::axis_height, "height"},
                                                            {tracking::axis_hfov, "hfov"},
                                                            {tracking::axis_focus, "focus"}};

json timing_json(const TimingSummary& t) {
    return {{"count", t.count},  {"p50", t.p50_ms}, {"p90", t.p90_ms},  {"p99", t.p99_ms},
            {"p999", t.p999_ms}, {"max", t.max_ms}, {"mean", t.mean_ms}};
}

json counts_json(const std::map<std::string, std::uint64_t>& m) {
    json j = json::object();
    for (const auto& [k, v] : m) {
        j[k] = v;
    }
    return j;
}

json genlock_json(const GenlockStatus& g) {
    return {{"reference", to_string(g.kind)},
            {"state", to_string(g.state)},
            {"phase_error_us", g.phase_error.ns / 1e3},
            {"schedule_error_us", g.schedule_error.ns / 1e3},
            {"frequency_offset_ppm", g.frequency_offset_ppm},
            {"slewing", g.slewing},
            {"lock_time_s", g.lock_time.ns >= 0 ? json(g.lock_time.seconds()) : json(nullptr)},
            {"observations", g.observations},
            {"outliers", g.outliers},
            {"duplicates", g.duplicates},
            {"losses", g.losses},
            {"unlocks", g.unlocks},
            {"phase_steps", g.phase_steps},
            {"reacquisitions", g.reacquisitions},
            {"realignments", g.realignments},
            {"read_failures", g.read_failures},
            {"wide_reads", g.wide_reads},
            {"last_event", std::string(g.event.data())}};
}

json names_of(const FieldLoopStatus& l, std::uint64_t bits) {
    json a = json::array();
    for (std::size_t i = 0; i < l.fusion_sources.size(); ++i) {
        if (bits & (std::uint64_t{1} << i)) {
            a.push_back(l.fusion_sources[i].name);
        }
    }
    return a;
}

json fusion_json(const FieldLoopStatus& l) {
    if (!l.filter) {
        return {{"method", "single"}, {"camera_source", l.camera_source}};
    }
    json sources = json::array();
    for (const FusionSourceView& f : l.fusion_sources) {
        json observes = json::array();
        for (const auto& [bit, name] : kAxes) {
            if (f.observes & bit) {
                observes.push_back(name);
            }
        }
        const tracking::FusionSourceStatus& st = f.status;
        sources.push_back({{"name", f.name},
                           {"observes", observes},
                           {"degraded", st.degraded},
                           {"degraded_reason", st.degraded ? json(st.degraded_reason) : json(nullptr)},
                           {"filed", st.filed},
                           {"accepted", st.accepted},
                           {"gated", st.gated},
                           {"late", st.late},
                           {"too_old", st.too_old},
                           {"lost", st.lost},
                           {"not_finite", st.not_finite}});
    }
    const tracking::FusionCounters& c = l.fusion_counters;
    return {{"method", "filter"},
            {"drives",
             {{"orientation", names_of(l, l.orientation_sources)},
              {"position", names_of(l, l.position_sources)},
              {"hfov", names_of(l, l.hfov_sources)},
              {"focus", names_of(l, l.focus_sources)}}},
            {"sigma",
             {{"orientation_deg", l.orientation_sigma_deg},
              {"position_m", l.position_sigma_m},
              {"hfov_deg", l.hfov_sigma_deg}}},
            {"sources", sources},
            {"counters",
             {{"reruns", c.reruns},
              {"reapplied", c.reapplied},
              {"restarts", c.restarts},
              {"covariance_repairs", c.covariance_repairs},
              {"evicted", c.evicted}}}};
}

json realism_json(const FieldLoopStatus& l) {
    if (!l.has_realism) {
        return nullptr;
    }
    const render::RealismStats& r = l.realism;
    json last = nullptr;
    if (r.judged > 0) {
        const render::RealismReport& p = r.last;
        last = {{"intensity_error_percent", p.intensity_error_percent},
                {"mired_shift", p.mired_shift},
                {"cct_live_k", p.cct_live_k},
                {"cct_set_k", p.cct_set_k},
                {"duv_shift", p.duv_shift},
                {"intensity_detectable", p.intensity_detectable},
                {"chromaticity_detectable", p.chromaticity_detectable},
                {"cct_reliable", p.cct_reliable}};
    }
    return {{"judged", r.judged},
            {"unmeasured", r.unmeasured},
            {"no_live_white", r.no_live_white},
            {"intensity_detectable", r.intensity_detectable},
            {"chromaticity_detectable", r.chromaticity_detectable},
            {"adopted", r.adopted},
            {"rejected", r.rejected},
            {"last", last}};
}

json change_json(const FieldHealthChange& c) {
    if (c.field < 0) {
        return nullptr;
    }
    return {{"field", c.field},
            {"at_ns", c.at.ns},
            {"newest_sample_field", c.newest_sample_field},
            {"newest_sample_ns", c.newest_sample.ns},
            {"sample_age_ms", (c.at - c.newest_sample).ms()}};
}

json field_health_json(const std::optional<FieldHealth>& f) {
    if (!f) {
        return nullptr;
    }
    return {{"state", to_string(f->state)},
            {"since_field", f->since_field},
            {"degradations", f->degradations},
            {"recoveries", f->recoveries},
            {"newest_sample_field", f->newest_sample_field},
            {"newest_sample_ns", f->newest_sample.ns > 0 ? json(f->newest_sample.ns) : json(nullptr)},
            {"last_degraded", change_json(f->last_degraded)},
            {"last_recovered", change_json(f->last_recovered)},
            {"longest_outage_fields", f->longest_outage_fields}};
}

json source_json(const SourceView& s) {
    const drivers::SourceHealth& h = s.health;
    json latency = nullptr;
    if (s.latency) {
        const LatencyReport& r = *s.latency;
        latency = {{"configured_ms", r.configured.ms()},
                   {"applied_ms", r.applied.ms()},
                   {"estimated", r.has_estimate},
                   {"estimate_ms", r.has_estimate ? json(r.estimate.latency.ms()) : json(nullptr)},
                   {"sigma_ms", r.has_estimate ? json(r.estimate.sigma.ms()) : json(nullptr)},
                   {"why_not", r.has_estimate ? json(nullptr) : json(r.why_not)}};
    }
    return {{"name", s.name},
            {"health", s.verdict},
            {"state", h.state},
            {"rate_hz", s.rate_hz},
            {"last_sample_age_ms", s.last_sample_age_ms >= 0.0 ? json(s.last_sample_age_ms) : json(nullptr)},
            {"frames_received", h.frames_received},
            {"samples_accepted", h.samples_accepted},
            {"queue_overflows", h.queue_overflows},
            {"rejected", counts_json(h.rejected)},
            {"events", counts_json(h.events)},
            {"latency", latency},
            {"field_health", field_health_json(s.field_health)}};
}

json sink_json(const SinkView& s) {
    const sinks::SinkHealth& h = s.health;
    return {{"name", s.name},
            {"state", h.state},
            {"frames_written", h.frames_written},
            {"frames_dropped", h.frames_dropped},
            {"frames_field_filled", h.frames_field_filled},
            {"frames_filled", h.frames_filled},
            {"fields_missing", h.fields_missing},
            {"fields_rejected", h.fields_rejected},
            {"frames_discarded", h.frames_discarded},
            {"reader_lost", h.reader_lost},
            {"write_errors", h.write_errors}};
}

json reload_outcome_json(const ReloadOutcome& o) {
    return {{"time", o.time},
            {"result", o.result},
            {"message", o.message},
            {"applied", o.applied},
            {"needs_restart", o.needs_restart},
            {"field", o.field >= 0 ? json(o.field) : json(nullptr)}};
}

json reload_json(const ReloadStatus& r) {
    json latency = json::object();
    for (const auto& [name, ms] : r.source_latency_ms) {
        latency[name] = ms;
    }
    return {{"requests", r.requests},
            {"applied", r.applied},
            {"refused", r.refused},
            {"last", r.last ? reload_outcome_json(*r.last) : json(nullptr)},
            {"in_effect",
             {{"tracking_offset_ms", r.tracking_offset_ms},
              {"starve_after_ms", r.starve_after_ms},
              {"interpolation", r.interpolation},
              {"max_lag_fields", r.max_lag_fields},
              {"source_latency_ms", latency}}}};
}

json control_json(const std::optional<ControlView>& c) {
    if (!c) {
        return nullptr;
    }
    json values = json::object();
    json unsaved = json::array();
    for (const ControlValueView& v : c->values) {
        values[v.key] = v.value.size() == 1 ? json(v.value[0]) : json(v.value);
        if (!v.saved) {
            unsaved.push_back(v.key);
        }
    }
    return {{"can_save", c->can_save}, {"accepted", c->accepted}, {"rejected", c->rejected}, {"applied", c->applied},
            {"saves", c->saves},       {"unsaved", unsaved},      {"values", values}};
}

}  // namespace

nlohmann::ordered_json status_json(const StatusSnapshot& s) {
    const FieldLoopStatus& l = s.loop;
    json j;
    j["daemon"] = {{"version", s.version},
                   {"config", s.config},
                   {"pid", s.pid},
                   {"uptime_s", s.uptime_s},
                   {"snapshot_age_ms", s.snapshot_age_ms},
                   {"rss_kb", s.rss_kb >= 0 ? json(s.rss_kb) : json(nullptr)},
                   {"rss_peak_kb", s.rss_peak_kb >= 0 ? json(s.rss_peak_kb) : json(nullptr)}};
    j["video"] = {{"format", l.format}, {"field_rate_hz", l.field_rate_hz}, {"field_period_ms", l.field_period_ms}};
    j["fields"] = {{"delivered", l.delivered},       {"late", l.late},
                   {"skipped", l.skipped},           {"video_missing", l.video_missing},
                   {"first_index", l.first_index},   {"last_index", l.last_index},
                   {"cost_ms", timing_json(l.cost)}, {"render_ms", timing_json(l.render)}};
    j["tracking"] = {{"held", l.tracking_held},
                     {"starved", l.tracking_starved},
                     {"empty", l.tracking_empty},
                     {"prediction_bounded", l.prediction_bounded},
                     {"camera",
                      {{"pan_deg", l.pan_deg},
                       {"tilt_deg", l.tilt_deg},
                       {"roll_deg", l.roll_deg},
                       {"x_m", l.x_m},
                       {"y_m", l.y_m},
                       {"z_m", l.z_m},
                       {"hfov_deg", l.hfov_deg},
                       {"focus_m", l.focus_m}}}};
    j["genlock"] = genlock_json(l.genlock);
    j["fusion"] = fusion_json(l);
    json passes = json::array();
    for (const PassView& p : l.passes) {
        passes.push_back({{"name", p.name}, {"status", p.status}});
    }
    j["render"] = {{"budget",
                    {{"enabled", l.budget_enabled},
                     {"budget_ms", l.budget_ms},
                     {"level", l.level},
                     {"max_level", l.levels - 1},
                     {"level_name", l.level_name},
                     {"steps_down", l.steps_down},
                     {"steps_up", l.steps_up}}},
                   {"background_status", l.background_status},
                   {"passes", passes},
                   {"realism", realism_json(l)}};
    json sources = json::array();
    for (const SourceView& v : s.sources) {
        sources.push_back(source_json(v));
    }
    j["sources"] = sources;
    j["input"] = s.input ? json{{"name", s.input->name},
                                {"state", s.input->health.state},
                                {"fields_captured", s.input->health.fields_captured},
                                {"fields_missing", s.input->health.fields_missing},
                                {"frames_dropped", s.input->health.frames_dropped},
                                {"signal_lost", s.input->health.signal_lost},
                                {"signal_losses", s.input->health.signal_losses},
                                {"reopens", s.input->health.reopens}}
                         : json(nullptr);
    json sinks = json::array();
    for (const SinkView& v : s.sinks) {
        sinks.push_back(sink_json(v));
    }
    j["sinks"] = sinks;
    json outputs = json::array();
    for (const TrackingOutputView& o : s.tracking_outputs) {
        outputs.push_back({{"name", o.name},
                           {"state", o.health.state},
                           {"published", o.health.published},
                           {"sent", o.health.sent},
                           {"dropped", counts_json(o.health.dropped)},
                           {"events", counts_json(o.health.events)}});
    }
    j["tracking_outputs"] = outputs;
    j["control"] = control_json(s.control);
    j["preview"] = s.preview ? json{{"rate_hz", s.preview->rate_hz},
                                    {"frames", s.preview->frames},
                                    {"field", s.preview->field},
                                    {"age_ms", s.preview_age_ms},
                                    {"width", s.preview->width},
                                    {"height", s.preview->height},
                                    {"matte",
                                     {{"mean", s.preview->matte_mean},
                                      {"opaque", s.preview->matte_opaque},
                                      {"clear", s.preview->matte_clear}}}}
                             : json(nullptr);
    j["reload"] = s.reload ? reload_json(*s.reload) : json(nullptr);
    return j;
}

// ---------------------------------------------------------------------------------------------
// Prometheus

namespace {

// Label values escape backslash, double quote and line feed (exposition format 0.0.4).
std::string escape_label(std::string_view v) {
    std::string out;
    out.reserve(v.size());
    for (const char c : v) {
        if (c == '\\') {
            out += "\\\\";
        } else if (c == '"') {
            out += "\\\"";
        } else if (c == '\n') {
            out += "\\n";
        } else {
            out += c;
        }
    }
    return out;
}

// The shortest decimal that reads back as the same double (Prometheus's own clients print Go's
// shortest 'g'); the format's own spellings for the non-finite values.
std::string number(double v) {
    if (std::isnan(v)) {
        return "NaN";
    }
    if (std::isinf(v)) {
        return v > 0 ? "+Inf" : "-Inf";
    }
    char b[40];
    if (v == std::floor(v) && std::fabs(v) < 9007199254740992.0) {  // integral (counters): "790", not "7.9e+02"
        std::snprintf(b, sizeof b, "%.0f", v);
        return b;
    }
    std::snprintf(b, sizeof b, "%.17g", v);
    // The shortest that reads back as the same double.
    for (int precision = 1; precision < 17; ++precision) {
        char s[40];
        std::snprintf(s, sizeof s, "%.*g", precision, v);
        if (std::strtod(s, nullptr) == v) {
            return s;
        }
    }
    return b;
}

using Labels = std::initializer_list<std::pair<const char*, std::string_view>>;

// One metric family: HELP and TYPE once, then its samples, all together as the format requires.
class Family {
public:
    Family(std::string& out, const char* name, const char* type, const char* help) : out_(out), name_(name) {
        out_ += "# HELP ";
        out_ += name;
        out_ += ' ';
        out_ += help;
        out_ += "\n# TYPE ";
        out_ += name;
        out_ += ' ';
        out_ += type;
        out_ += '\n';
    }
    Family& sample(double v, Labels labels = {}, const char* suffix = "") {
        out_ += name_;
        out_ += suffix;
        if (labels.size() > 0) {
            out_ += '{';
            bool first = true;
            for (const auto& [k, val] : labels) {
                out_ += first ? "" : ",";
                out_ += k;
                out_ += "=\"";
                out_ += escape_label(val);
                out_ += '"';
                first = false;
            }
            out_ += '}';
        }
        out_ += ' ';
        out_ += number(v);
        out_ += '\n';
        return *this;
    }

private:
    std::string& out_;
    const char* name_;
};

double u(std::uint64_t n) {
    return static_cast<double>(n);
}

void summary(std::string& out, const char* name, const char* help, const TimingSummary& t) {
    Family f(out, name, "summary", help);
    f.sample(t.p50_ms / 1e3, {{"quantile", "0.5"}})
        .sample(t.p90_ms / 1e3, {{"quantile", "0.9"}})
        .sample(t.p99_ms / 1e3, {{"quantile", "0.99"}})
        .sample(t.p999_ms / 1e3, {{"quantile", "0.999"}})
        .sample(t.sum_s, {}, "_sum")
        .sample(u(t.count), {}, "_count");
}

}  // namespace

std::string prometheus_text(const StatusSnapshot& s) {
    const FieldLoopStatus& l = s.loop;
    std::string o;
    o.reserve(16384);
    Family(o, "vset_build_info", "gauge", "Always 1; the daemon's version as a label.")
        .sample(1, {{"version", s.version}, {"format", l.format}});
    Family(o, "vset_uptime_seconds", "gauge", "Seconds since the daemon started.").sample(s.uptime_s);
    Family(o, "vset_field_period_seconds", "gauge", "The nominal field period.").sample(l.field_period_ms / 1e3);
    if (s.rss_kb >= 0) {
        Family(o, "vset_resident_memory_bytes", "gauge", "The daemon's resident set (VmRSS).")
            .sample(static_cast<double>(s.rss_kb) * 1024.0);
    }
    Family(o, "vset_fields_delivered_total", "counter", "Fields handed to the sinks.").sample(u(l.delivered));
    Family(o, "vset_fields_late_total", "counter", "Fields that finished after their deadline.").sample(u(l.late));
    Family(o, "vset_fields_skipped_total", "counter", "Fields never processed because the loop fell behind.")
        .sample(u(l.skipped));
    Family(o, "vset_video_fields_missing_total", "counter", "Fields without a live video field in time.")
        .sample(u(l.video_missing));
    Family(o, "vset_tracking_fields_total", "counter",
           "Fields whose camera was not interpolated between samples, by what happened.")
        .sample(u(l.tracking_held), {{"status", "held"}})
        .sample(u(l.tracking_starved), {{"status", "starved"}})
        .sample(u(l.tracking_empty), {{"status", "empty"}})
        .sample(u(l.prediction_bounded), {{"status", "prediction_bounded"}});
    summary(o, "vset_field_cost_seconds", "Per-field cost, wake-up to sinks fed, since the start.", l.cost);
    summary(o, "vset_render_cost_seconds", "Per-field compositor time, since the start.", l.render);

    const GenlockStatus& g = l.genlock;
    {
        Family f(o, "vset_genlock_state", "gauge", "1 for the field reference's current state.");
        for (const GenlockState st :
             {GenlockState::free_run, GenlockState::acquiring, GenlockState::locked, GenlockState::holdover}) {
            f.sample(g.state == st ? 1 : 0, {{"reference", to_string(g.kind)}, {"state", to_string(st)}});
        }
    }
    Family(o, "vset_genlock_phase_error_seconds", "gauge", "Our fields minus the reference's (positive: late).")
        .sample(static_cast<double>(g.phase_error.ns) / 1e9);
    Family(o, "vset_genlock_frequency_offset_ppm", "gauge", "Reference field rate against nominal.")
        .sample(g.frequency_offset_ppm);
    Family(o, "vset_genlock_events_total", "counter", "Genlock events by kind.")
        .sample(u(g.losses), {{"event", "loss"}})
        .sample(u(g.unlocks), {{"event", "unlock"}})
        .sample(u(g.outliers), {{"event", "outlier"}})
        .sample(u(g.phase_steps), {{"event", "phase_step"}})
        .sample(u(g.reacquisitions), {{"event", "reacquisition"}})
        .sample(u(g.realignments), {{"event", "realignment"}});

    if (l.filter) {
        Family drives(o, "vset_fusion_drives", "gauge", "1 when the source drives the camera axis.");
        for (std::size_t i = 0; i < l.fusion_sources.size(); ++i) {
            const std::uint64_t bit = std::uint64_t{1} << i;
            const std::string_view name = l.fusion_sources[i].name;
            drives.sample((l.orientation_sources & bit) ? 1 : 0, {{"source", name}, {"axis", "orientation"}})
                .sample((l.position_sources & bit) ? 1 : 0, {{"source", name}, {"axis", "position"}})
                .sample((l.hfov_sources & bit) ? 1 : 0, {{"source", name}, {"axis", "hfov"}})
                .sample((l.focus_sources & bit) ? 1 : 0, {{"source", name}, {"axis", "focus"}});
        }
        Family degraded(o, "vset_fusion_degraded", "gauge", "1 when the fusion ignores the source.");
        for (const FusionSourceView& f : l.fusion_sources) {
            degraded.sample(f.status.degraded ? 1 : 0, {{"source", f.name}});
        }
        Family updates(o, "vset_fusion_samples_total", "counter", "Fusion samples per source by outcome.");
        for (const FusionSourceView& f : l.fusion_sources) {
            updates.sample(u(f.status.accepted), {{"source", f.name}, {"outcome", "accepted"}})
                .sample(u(f.status.gated), {{"source", f.name}, {"outcome", "gated"}})
                .sample(u(f.status.late), {{"source", f.name}, {"outcome", "late"}})
                .sample(u(f.status.too_old), {{"source", f.name}, {"outcome", "too_old"}});
        }
    }

    Family(o, "vset_budget_level", "gauge", "The field budget's quality level (0: as configured).").sample(l.level);
    Family(o, "vset_budget_seconds", "gauge", "The p99 render time the governor keeps under.")
        .sample(l.budget_ms / 1e3);
    Family(o, "vset_budget_steps_total", "counter", "Quality level changes.")
        .sample(u(l.steps_down), {{"direction", "down"}})
        .sample(u(l.steps_up), {{"direction", "up"}});
    if (l.has_realism) {
        const render::RealismStats& r = l.realism;
        Family(o, "vset_realism_fields_total", "counter", "colour_match probe fields by outcome.")
            .sample(u(r.judged), {{"outcome", "judged"}})
            .sample(u(r.unmeasured + r.no_live_white), {{"outcome", "unmeasured"}})
            .sample(u(r.intensity_detectable), {{"outcome", "intensity_detectable"}})
            .sample(u(r.chromaticity_detectable), {{"outcome", "chromaticity_detectable"}});
        if (r.judged > 0) {
            Family(o, "vset_realism_intensity_error_percent", "gauge", "The last judged field's live/set luminance.")
                .sample(r.last.intensity_error_percent);
            Family(o, "vset_realism_mired_shift", "gauge", "The last judged field's live minus set mired.")
                .sample(r.last.mired_shift);
        }
    }

    if (!s.sources.empty()) {
        Family up(o, "vset_source_up", "gauge", "1 when the source's state is running.");
        for (const SourceView& v : s.sources) {
            up.sample(v.health.state == "running" ? 1 : 0, {{"source", v.name}});
        }
        Family ok(o, "vset_source_healthy", "gauge", "1 when running with a recent sample (health \"ok\").");
        for (const SourceView& v : s.sources) {
            ok.sample(v.verdict == "ok" ? 1 : 0, {{"source", v.name}});
        }
        Family frames(o, "vset_source_frames_received_total", "counter", "Datagrams or frames read.");
        for (const SourceView& v : s.sources) {
            frames.sample(u(v.health.frames_received), {{"source", v.name}});
        }
        Family samples(o, "vset_source_samples_total", "counter", "Samples accepted.");
        for (const SourceView& v : s.sources) {
            samples.sample(u(v.health.samples_accepted), {{"source", v.name}});
        }
        Family overflows(o, "vset_source_queue_overflows_total", "counter", "Samples lost to a full queue.");
        for (const SourceView& v : s.sources) {
            overflows.sample(u(v.health.queue_overflows), {{"source", v.name}});
        }
        Family rejected(o, "vset_source_rejected_total", "counter", "Frames rejected, by reason.");
        for (const SourceView& v : s.sources) {
            for (const auto& [reason, n] : v.health.rejected) {
                rejected.sample(u(n), {{"source", v.name}, {"reason", reason}});
            }
        }
        Family events(o, "vset_source_events_total", "counter", "Source events (reconnects, ...), by kind.");
        for (const SourceView& v : s.sources) {
            for (const auto& [event, n] : v.health.events) {
                events.sample(u(n), {{"source", v.name}, {"event", event}});
            }
        }
        Family degradations(o, "vset_source_degradations_total", "counter",
                            "Times the field loop marked the source degraded (no sample within starve_after_ms).");
        for (const SourceView& v : s.sources) {
            if (v.field_health) {
                degradations.sample(u(v.field_health->degradations), {{"source", v.name}});
            }
        }
        Family rate(o, "vset_source_rate_hertz", "gauge", "Accepted samples per second over the last 2 s.");
        for (const SourceView& v : s.sources) {
            rate.sample(v.rate_hz, {{"source", v.name}});
        }
        Family age(o, "vset_source_last_sample_age_seconds", "gauge", "Age of the newest sample (+Inf: none yet).");
        for (const SourceView& v : s.sources) {
            age.sample(v.last_sample_age_ms >= 0 ? v.last_sample_age_ms / 1e3 : INFINITY, {{"source", v.name}});
        }
        Family latency(o, "vset_source_latency_seconds", "gauge",
                       "Configured latency, applied correction and estimate (relative to both).");
        for (const SourceView& v : s.sources) {
            if (!v.latency) {
                continue;
            }
            latency.sample(v.latency->configured.seconds(), {{"source", v.name}, {"kind", "configured"}})
                .sample(v.latency->applied.seconds(), {{"source", v.name}, {"kind", "applied"}});
            if (v.latency->has_estimate) {
                latency.sample(v.latency->estimate.latency.seconds(), {{"source", v.name}, {"kind", "estimate"}})
                    .sample(v.latency->estimate.sigma.seconds(), {{"source", v.name}, {"kind", "sigma"}});
            }
        }
    }
    if (s.input) {
        Family(o, "vset_input_fields_total", "counter", "Live video fields, by outcome.")
            .sample(u(s.input->health.fields_captured), {{"input", s.input->name}, {"outcome", "captured"}})
            .sample(u(s.input->health.fields_missing), {{"input", s.input->name}, {"outcome", "missing"}});
        Family(o, "vset_input_frames_dropped_total", "counter", "Frames lost between the device and the input.")
            .sample(u(s.input->health.frames_dropped), {{"input", s.input->name}});
        Family(o, "vset_input_signal_lost", "gauge",
               "1 while the input has no signal (the last field or a slate is shown).")
            .sample(s.input->health.signal_lost ? 1.0 : 0.0, {{"input", s.input->name}});
        Family(o, "vset_input_signal_losses_total", "counter", "Times the signal or the device went away.")
            .sample(u(s.input->health.signal_losses), {{"input", s.input->name}});
        Family(o, "vset_input_reopens_total", "counter", "Attempts to open the device again after it went away.")
            .sample(u(s.input->health.reopens), {{"input", s.input->name}});
    }
    if (!s.sinks.empty()) {
        Family frames(o, "vset_sink_frames_total", "counter", "Sink frames and fields, by outcome.");
        for (const SinkView& v : s.sinks) {
            const sinks::SinkHealth& h = v.health;
            for (const auto& [what, n] :
                 {std::pair{"written", h.frames_written}, std::pair{"dropped", h.frames_dropped},
                  std::pair{"field_filled", h.frames_field_filled}, std::pair{"filled", h.frames_filled},
                  std::pair{"discarded", h.frames_discarded}}) {
                frames.sample(u(n), {{"sink", v.name}, {"outcome", what}});
            }
        }
        Family errors(o, "vset_sink_errors_total", "counter", "Sink errors, by kind.");
        for (const SinkView& v : s.sinks) {
            const sinks::SinkHealth& h = v.health;
            for (const auto& [what, n] :
                 {std::pair{"fields_missing", h.fields_missing}, std::pair{"fields_rejected", h.fields_rejected},
                  std::pair{"reader_lost", h.reader_lost}, std::pair{"write_errors", h.write_errors}}) {
                errors.sample(u(n), {{"sink", v.name}, {"kind", what}});
            }
        }
    }
    if (!s.tracking_outputs.empty()) {
        Family fields(o, "vset_tracking_output_fields_total", "counter", "Tracking output fields, by outcome.");
        for (const TrackingOutputView& v : s.tracking_outputs) {
            fields.sample(u(v.health.published), {{"output", v.name}, {"outcome", "published"}})
                .sample(u(v.health.sent), {{"output", v.name}, {"outcome", "sent"}});
        }
        Family dropped(o, "vset_tracking_output_dropped_total", "counter", "Tracking output fields not sent.");
        for (const TrackingOutputView& v : s.tracking_outputs) {
            for (const auto& [reason, n] : v.health.dropped) {
                dropped.sample(u(n), {{"output", v.name}, {"reason", reason}});
            }
        }
    }
    if (s.preview) {
        Family(o, "vset_preview_frames_total", "counter", "Operator page previews made.").sample(u(s.preview->frames));
        Family(o, "vset_matte_share", "gauge", "The matte of the newest preview: mean opacity and pixel shares.")
            .sample(s.preview->matte_mean, {{"measure", "mean"}})
            .sample(s.preview->matte_opaque, {{"measure", "opaque"}})
            .sample(s.preview->matte_clear, {{"measure", "clear"}});
    }
    if (s.control) {
        const ControlView& c = *s.control;
        Family(o, "vset_control_changes_total", "counter", "Live adjustments asked for, by result.")
            .sample(u(c.accepted), {{"result", "accepted"}})
            .sample(u(c.rejected), {{"result", "rejected"}});
        Family(o, "vset_control_applied", "gauge", "The number of the last live adjustment the field loop applied.")
            .sample(u(c.applied));
        Family values(o, "vset_control_value", "gauge",
                      "Each live-adjustable setting's value now (colours by channel).");
        for (const ControlValueView& v : c.values) {
            if (v.value.size() == 1) {
                values.sample(v.value[0], {{"key", v.key}});
            } else {
                for (std::size_t i = 0; i < v.value.size(); ++i) {
                    values.sample(v.value[i], {{"key", v.key}, {"channel", std::to_string(i)}});
                }
            }
        }
    }
    if (s.reload) {
        Family reloads(o, "vset_reloads_total", "counter", "Live reload requests, by outcome.");
        const ReloadStatus& r = *s.reload;
        reloads.sample(u(r.applied), {{"result", "applied"}})
            .sample(u(r.refused), {{"result", "refused"}})
            .sample(u(r.requests - r.applied - r.refused), {{"result", "nothing_applied"}});
    }
    return o;
}

}  // namespace vset::daemon
