// The field loop: once per field of the reference clock, evaluate the camera at the field's
// capture instant, render the set, key the live video, composite, hand the result to every
// sink. It never blocks on a device; a late field is counted, a starved one flagged.
#pragma once

#include <atomic>
#include <cstdint>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include "core/genlock.hpp"
#include "core/histogram.hpp"
#include "core/image.hpp"
#include "core/time.hpp"
#include "daemon/notify.hpp"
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

class FieldLoop {
public:
    FieldLoop(Studio& studio, Notifier& notifier);
    ~FieldLoop();

    // Runs until `stop` becomes true or the configured duration has passed; either ends the run
    // at the next frame boundary (after the current field; with interlaced video, after the
    // current frame's second field). `reload` (SIGHUP) is acknowledged in the log.
    void run(const std::atomic<bool>& stop, std::atomic<bool>& reload);
    const FieldStats& stats() const { return stats_; }
    // One line for STATUS= and the journal.
    std::string status_line() const;
    // Which sources drive which axis, and which are degraded (filter), as of the last field.
    std::string fusion_status() const;
    // The field budget: the quality level rendered at and how often it moved.
    std::string budget_status() const;
    const tracking::CameraFusion* fusion() const { return fusion_.get(); }
    // Each source's field-stamped health (daemon/source_watch.hpp), in studio.sources order.
    const FieldHealth& source_health(std::size_t i) const { return watches_[i].health(); }
    const FieldReference& reference() const { return *reference_; }
    LatencyMonitor* latency() { return latency_.get(); }
    // From the next run(): the loop's status goes to `board` every `every`, between fields and
    // without waiting (StatusBoard::try_publish); the passes' texts with the STATUS= line. Null:
    // none. `board` must outlive the loop.
    void publish_status_to(StatusBoard* board, Duration every);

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
    render::FieldCompositor compositor_;
    std::vector<render::QualityLevel> ladder_;  // the field budget's quality levels
    render::FieldBudgetGovernor governor_;
    VideoField live_;
    VideoField out_;
    cv::Mat matte_;
    tracking::CameraState last_camera_;
    bool have_live_ = false;
    FieldStats stats_;
    std::FILE* field_log_ = nullptr;
    StatusBoard* board_ = nullptr;
    Duration publish_every_{0};
};

}  // namespace vset::daemon
