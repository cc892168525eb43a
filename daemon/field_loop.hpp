// The field loop: once per field of the reference clock, evaluate the camera at the field's
// capture instant, render the set, key the live video, composite, hand the result to every
// sink. It never blocks on a device; a late field is counted, a starved one flagged.
#pragma once

#include <atomic>
#include <cstdint>
#include <cstdio>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "core/genlock.hpp"
#include "core/histogram.hpp"
#include "core/image.hpp"
#include "core/time.hpp"
#include "daemon/live_control.hpp"
#include "daemon/notify.hpp"
#include "daemon/preview.hpp"
#include "daemon/source_watch.hpp"
#include "daemon/status_snapshot.hpp"
#include "daemon/studio.hpp"
#include "render/compositor.hpp"
#include "sinks/camera_output.hpp"
#include "tracking/fusion.hpp"
#include "tracking/pose_buffer.hpp"

namespace vset::daemon {

struct FieldStats {
    std::uint64_t delivered = 0;           // fields handed to the sinks
    std::uint64_t late = 0;                // finished after their deadline (the next field's tick)
    std::uint64_t skipped = 0;             // never processed because the loop fell too far behind
    std::uint64_t video_missing = 0;       // no live field in time: the last one (or black) was used
    std::uint64_t tracking_held = 0;       // no sample after the field instant: held (single) or predicted (filter)
    std::uint64_t tracking_starved = 0;    // the newest sample was older than starve_after_ms
    std::uint64_t tracking_empty = 0;      // no sample at all yet: the default camera was used
    std::uint64_t prediction_bounded = 0;  // filter: predicted past max_prediction, held at that horizon
    std::int64_t first_index = -1;
    std::int64_t last_index = -1;
    DurationHistogram cost;         // wake-up to sinks fed, per field
    DurationHistogram render_cost;  // the compositor alone
};

// What [render] and the scene build: the compositor, the field budget's ladder and governor.
// A live reload builds a new one off the loop (daemon/reload.hpp) and the loop swaps it in
// between frames.
struct RenderPipeline {
    // Builds everything (loads images, builds passes); throws like FieldCompositor.
    RenderPipeline(render::RenderSettings settings, const VideoFormat& format);
    // Renders one field of a plain picture, so the first real field does not pay for first-touch
    // page faults and lazily built tables (the loop would be late by construction).
    void warm_up(const VideoFormat& format);
    // The lines the journal gets about it: the scene and its passes, the keyer, the budget.
    std::vector<std::string> describe() const;

    render::RenderSettings settings;  // first: the compositor keys with its clean plate
    render::FieldCompositor compositor;
    std::vector<render::QualityLevel> ladder;
    render::FieldBudgetGovernor governor;
    // The status board's view of the passes, made here so a swap does not build strings.
    std::vector<PassView> pass_views;
    bool has_realism = false;  // a colour match with a white probe
};

// The per-field settings a live reload may change: plain values, copied between fields.
struct LiveTiming {
    double tracking_offset_ms = 0.0;
    double starve_after_ms = 100.0;
    tracking::Interpolation interpolation = tracking::Interpolation::linear;
    int max_lag_fields = 4;
};
LiveTiming live_timing(const TimingSettings& t);

// A reload's live part, handed to the loop whole (FieldLoop::offer).
struct LiveChange {
    std::unique_ptr<RenderPipeline> pipeline;  // null: keep the running one; after: the one replaced
    LiveTiming timing;
    // Per source (the running ones, in order): added to the latency its driver stamps with, so a
    // changed latency_ms applies without reopening the device.
    std::vector<Duration> latency_shift;
    std::int64_t applied_field = -1;  // set by the loop: the first field rendered with it
};

class FieldLoop {
public:
    FieldLoop(Studio& studio, Notifier& notifier);
    ~FieldLoop();

    // Runs until `stop` becomes true or the configured duration has passed; either ends the run
    // at the next frame boundary (after the current field; with interlaced video, after the
    // current frame's second field). A LiveChange offered meanwhile is applied at a frame start.
    void run(const std::atomic<bool>& stop);
    const FieldStats& stats() const { return stats_; }
    // One line for STATUS= and the journal.
    std::string status_line() const;
    // Which sources drive which axis, and which are degraded (filter), as of the last field.
    std::string fusion_status() const;
    // The field budget: the quality level rendered at and how often it moved.
    std::string budget_status() const;
    const tracking::CameraFusion* fusion() const { return fusion_.get(); }
    // The render pipeline in use: from the loop's thread, or when run() is not running.
    const RenderPipeline& pipeline() const { return *pipeline_; }
    // Any thread but the loop's: hands `change` to the loop, which applies it at the next frame
    // boundary (pointer swaps and plain copies; latency_shift must have one entry per source).
    // Replaces a change still pending (returned, not applied).
    std::unique_ptr<LiveChange> offer(std::unique_ptr<LiveChange> change);
    // The change the loop applied, holding what it replaced (to be destroyed off the loop);
    // null while none was applied since the last call.
    std::unique_ptr<LiveChange> take_applied();
    // A pending change back, unapplied (null if the loop took it meanwhile: see take_applied).
    std::unique_ptr<LiveChange> withdraw();
    // Each source's field-stamped health (daemon/source_watch.hpp), in studio.sources order.
    const FieldHealth& source_health(std::size_t i) const { return watches_[i].health(); }
    const FieldReference& reference() const { return *reference_; }
    LatencyMonitor* latency() { return latency_.get(); }
    // From the next run(): the loop's status goes to `board` every `every`, between fields and
    // without waiting (StatusBoard::try_publish); the passes' texts with the STATUS= line. Null:
    // none. `board` must outlive the loop.
    void publish_status_to(StatusBoard* board, Duration every);
    // From the next run(): live adjustments (daemon/live_control.hpp) are taken from `mailbox`
    // once per field, between fields, without waiting; `initial` is what the loop runs with until
    // the first (the config's settings). Null: none. `mailbox` must outlive the loop.
    void take_live_settings_from(LiveMailbox* mailbox, const LiveSettings& initial);
    // From the next run(): every field is offered to `preview` after the sinks (it copies a few
    // times a second, never waits). Null: none. `preview` must outlive the loop.
    void preview_to(Preview* preview) { preview_ = preview; }

private:
    // What the camera of one field came from, for the field log and the counters.
    struct TrackingVerdict {
        const char* status = "empty";  // single: the PoseBuffer status; filter: fused, predicted, bounded
        Duration gap;                  // single: to the nearest sample used; filter: past the newest (>= 0)
        bool predicted = false;        // past the newest sample: held (single) or predicted (filter)
        bool starved = false;
    };
    void process_field(std::int64_t tick, MonoInstant wake);
    TrackingVerdict camera_single(MonoInstant eval, tracking::CameraState& camera);
    TrackingVerdict camera_fused(MonoInstant eval, tracking::CameraState& camera);
    void publish_camera(std::int64_t index, MonoInstant capture, const tracking::CameraState& camera, bool predicted);
    void log_fusion_changes();
    void log_health_change(std::size_t source, std::int64_t index);
    void write_field_log(const VideoField& field, const TrackingVerdict& v, bool video_ok, Duration cost, bool late);
    // Everything that changes per field into `s` (no allocation once its strings have grown);
    // `texts`: also the passes' and the background's status texts (which allocate).
    void fill_status(FieldLoopStatus& s, bool texts) const;
    // A change taken from the mailbox into adjust_: the keyer and the quality ladder of the pipeline
    // in use (the governor starts over at its level 0), the sources' latency shifts.
    void apply_live();
    // Between frames: applies an offered LiveChange if the hand-over lock is free (try_lock).
    void apply_offered(std::int64_t index);

    Studio& studio_;
    Notifier& notifier_;
    std::unique_ptr<FieldReference> reference_;
    std::uint64_t genlock_events_ = 0;
    drivers::TrackingSource* camera_source_ = nullptr;
    tracking::PoseBuffer poses_;
    std::unique_ptr<tracking::CameraFusion> fusion_;  // [fusion] method = "filter"
    std::unique_ptr<LatencyMonitor> latency_;         // with a reference source
    tracking::TrackingSample corrected_;
    tracking::FusedCamera fused_;
    std::uint64_t fused_axes_key_ = ~std::uint64_t{0};  // which sources drove which axes, last logged
    // The lens source's raw counts, for the tracking outputs (only sources that report counts).
    std::optional<double> zoom_raw_;
    std::optional<double> focus_raw_;
    sinks::PublishedCamera published_;
    std::vector<tracking::TrackingSample> drained_;
    std::unique_ptr<RenderPipeline> pipeline_;
    LiveTiming timing_;                    // the loop's copy of the live [timing] keys
    std::vector<Duration> latency_shift_;  // per source: latency_ms now - configured (reloads, live)
    std::mutex handover_mutex_;            // the loop only ever try_locks it
    std::atomic<bool> offered_flag_{false};
    std::unique_ptr<LiveChange> offered_;
    std::unique_ptr<LiveChange> applied_;
    std::vector<SourceHealthWatch> watches_;  // one per source
    // Per source: a flapping source logs at most one outage (degraded and its recovery) a second.
    struct HealthLog {
        MonoInstant last_logged;     // the last degradation logged
        bool outage_logged = false;  // the current outage's line went out: so does its recovery's
        std::uint64_t suppressed = 0;
    };
    std::vector<HealthLog> health_log_;
    MonoInstant skip_log_at_;  // the last "fell behind" line; at most one a second
    std::uint64_t skips_unlogged_ = 0, fields_unlogged_ = 0;
    VideoField live_;
    VideoField out_;
    cv::Mat matte_;
    tracking::CameraState last_camera_;
    bool have_live_ = false;
    FieldStats stats_;
    std::FILE* field_log_ = nullptr;
    StatusBoard* board_ = nullptr;
    LiveMailbox* mailbox_ = nullptr;
    Preview* preview_ = nullptr;
    LiveSettings adjust_;  // the live adjustments taken last (their latencies go to latency_shift_)
    Duration publish_every_{0};
};

}  // namespace vset::daemon
