// The daemon's status as plain data, and its two renderings: JSON for GET /status (and vsetctl)
// and the Prometheus text exposition format for GET /metrics (daemon/control_server.hpp).
//
// Two halves with two writers. FieldLoopStatus is what only the field loop knows (field counters
// and timing, genlock, fusion, the field budget, the passes); the loop fills it between fields
// and publishes it through a StatusBoard without ever waiting (try_lock: a reader that holds the
// lock makes the loop retry one field later). The devices' half (sources, input, sinks, tracking
// outputs, latency estimates) comes from their own thread-safe health() calls, made by the control
// server's thread. Rendering is a pure function of a StatusSnapshot, so tests render a known one.
//
// The JSON schema (docs/status.md has it with every key) groups: "daemon", "video", "fields",
// "tracking", "genlock", "fusion", "render", "sources", "input", "sinks", "tracking_outputs",
// "control", "preview" and "reload" (live reloads: daemon/reload.hpp).
#pragma once

#include <cstdint>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "core/genlock.hpp"
#include "core/histogram.hpp"
#include "core/time.hpp"
#include "daemon/latency_monitor.hpp"
#include "daemon/preview.hpp"
#include "daemon/reload.hpp"
#include "daemon/source_watch.hpp"
#include "drivers/source.hpp"
#include "drivers/video_input.hpp"
#include "render/colour_match_pass.hpp"
#include "sinks/camera_output.hpp"
#include "sinks/sink.hpp"
#include "tracking/fusion.hpp"

namespace vset::daemon {

// A duration histogram's summary, in milliseconds (sum in seconds, for Prometheus).
struct TimingSummary {
    std::uint64_t count = 0;
    double sum_s = 0.0;
    double p50_ms = 0.0, p90_ms = 0.0, p99_ms = 0.0, p999_ms = 0.0, max_ms = 0.0, mean_ms = 0.0;
};
// O(bins); no allocation.
TimingSummary summarize(const DurationHistogram& h);

struct FusionSourceView {
    std::string name;            // set once
    std::uint32_t observes = 0;  // tracking::axis_* bits
    tracking::FusionSourceStatus status;
};

struct PassView {
    std::string name;
    std::string status;  // RowPass::status(); refreshed with the STATUS= line only
};

struct FieldLoopStatus {
    MonoInstant published;  // when the loop last published (0: never)
    std::string format;     // "1080i59.94"
    double field_rate_hz = 0.0;
    double field_period_ms = 0.0;
    // FieldStats
    std::uint64_t delivered = 0, late = 0, skipped = 0, video_missing = 0;
    std::uint64_t tracking_held = 0, tracking_starved = 0, tracking_empty = 0, prediction_bounded = 0;
    std::int64_t first_index = -1, last_index = -1;
    TimingSummary cost;    // wake-up to sinks fed
    TimingSummary render;  // the compositor alone
    // The last field's camera.
    double pan_deg = 0, tilt_deg = 0, roll_deg = 0, x_m = 0, y_m = 0, z_m = 0, hfov_deg = 0, focus_m = 0;
    GenlockStatus genlock;
    // Fusion: "single" (one source, interpolated) or "filter".
    bool filter = false;
    std::string camera_source;  // single: the source that drives the camera
    std::vector<FusionSourceView> fusion_sources;
    std::uint64_t orientation_sources = 0, position_sources = 0, hfov_sources = 0, focus_sources = 0;
    double orientation_sigma_deg = 0, position_sigma_m = 0, hfov_sigma_deg = 0;
    tracking::FusionCounters fusion_counters;
    // The field budget (render/governor.hpp).
    bool budget_enabled = false;
    double budget_ms = 0.0;
    int level = 0;
    int levels = 1;  // ladder size
    std::string level_name;
    std::uint64_t steps_down = 0, steps_up = 0;
    std::string background_status;  // Background::status(), refreshed with the STATUS= line
    std::vector<PassView> passes;   // set passes then row passes, in pipeline order
    bool has_realism = false;       // a colour_match pass with a white probe
    render::RealismStats realism;
    // Each source's field-stamped health (daemon/source_watch.hpp), in studio.sources order.
    std::vector<FieldHealth> source_health;
};

struct SourceView {
    std::string name;
    drivers::SourceHealth health;
    double rate_hz = 0.0;              // accepted samples per second over the last ~2 s
    double last_sample_age_ms = -1.0;  // -1: no sample yet
    // "ok": running and a sample within stale_after_ms; "degraded": running but none that recent,
    // or the fusion ignores it (stale, failing the gate); "down": not running (waiting for the
    // device, an error).
    std::string verdict;
    std::optional<LatencyReport> latency;     // when [latency] estimates it
    std::optional<FieldHealth> field_health;  // as of the field loop's last published status
};

struct SinkView {
    std::string name;
    sinks::SinkHealth health;
};

struct TrackingOutputView {
    std::string name;
    sinks::CameraOutputHealth health;
};

struct InputView {
    std::string name;
    drivers::VideoInputHealth health;
};

// The live adjustments (daemon/live_control.hpp): every adjustable key's value now.
struct ControlValueView {
    std::string key;
    std::vector<double> value;  // one number, or three for a colour
    bool saved = true;          // as in the file (or changed and saved since)
};
struct ControlView {
    std::vector<ControlValueView> values;
    std::uint64_t accepted = 0, rejected = 0, applied = 0, saves = 0;  // applied: by the field loop
    bool can_save = false;                                             // false: the built-in config
};

struct StatusSnapshot {
    std::string version;  // PROJECT_VERSION
    std::string config;   // the config file ("" : built in)
    long pid = 0;
    double uptime_s = 0.0;
    double snapshot_age_ms = 0.0;  // now minus loop.published
    long rss_kb = -1;              // resident set (VmRSS of /proc/self/status); -1: unknown
    long rss_peak_kb = -1;         // its high-water mark (VmHWM)
    FieldLoopStatus loop;
    std::vector<SourceView> sources;
    std::optional<InputView> input;
    std::vector<SinkView> sinks;
    std::vector<TrackingOutputView> tracking_outputs;
    std::optional<ControlView> control;   // when the server offers live adjustments
    std::optional<PreviewStats> preview;  // when the operator page has a preview
    double preview_age_ms = -1.0;         // now minus preview->made; -1: none yet
    std::optional<ReloadStatus> reload;   // with a reloader (the daemon has one)
};

// "ok" | "degraded" | "down" (SourceView::verdict) from the health, the sample's age and the
// fusion's opinion.
std::string source_verdict(const drivers::SourceHealth& h, double last_sample_age_ms, double stale_after_ms,
                           bool fusion_degraded);

// GET /status (docs/status.md).
nlohmann::ordered_json status_json(const StatusSnapshot& s);
// GET /metrics: Prometheus text exposition format 0.0.4, every family with HELP and TYPE, the
// `vset_` prefix, labels source / sink / output / input / pass / reason / axis.
std::string prometheus_text(const StatusSnapshot& s);

// The field loop's half, handed over without blocking the loop.
class StatusBoard {
public:
    // Field loop: the copy it fills between fields.
    FieldLoopStatus& staging() { return staging_; }
    // Field loop: makes staging() the latest, unless a reader holds the lock right now (then
    // false: try again next field). Copy-assignment keeps the published copy's capacity, so in
    // steady state it does not allocate.
    bool try_publish();
    // Any other thread: a copy of the latest published status.
    FieldLoopStatus latest() const;

private:
    FieldLoopStatus staging_;
    mutable std::mutex mutex_;
    FieldLoopStatus published_;
};

}  // namespace vset::daemon
