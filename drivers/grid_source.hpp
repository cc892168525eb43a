// Pattern-grid tracking as a tracking source: the camera measured from the grid on the backing in
// the live video itself (tracking/grid_tracker.hpp), one sample per field, stamped with the
// field's capture instant.
//
// The source watches the live video input on its own thread and measures each new field as soon
// as it has been captured; the field loop renders that field video_delay_fields later, so the
// sample is there before the field is rendered (the historical system was three frames late).
// When the tracker falls behind it measures the newest field and counts the ones it skipped. A
// field where the grid cannot give a trustworthy pose publishes a "lost" sample (with the reason)
// so fusion knows to lean on the other sources; the grid never drifts, so the next good field is
// as accurate as any.
//
// Config ([[source]] table):
//   type = "grid", name = "..."   (read by the caller)
//   hfov_deg = 0                  a fixed lens's horizontal field of view (degrees, 0.5..150);
//                                 0 (the default): estimated from the grid every field
//   distortion = [0.0, 0.0]       the lens's radial distortion k1, k2 (OpenCV's model)
//   scale = 0.5                   working resolution of marker detection: 1 full, 0.5 half,
//                                 1/3, 0.25 (0.25..1)
//   auto_scale = true             go down to 1/4 while the markers stay readable
//   subpixel = true               sub-pixel corner refinement
//   refine_full_res = true        refine the corners on the full-resolution field
//   subpixel_window = 12          largest half-size of a refinement window, pixels (2..50)
//   opencv_interpolation = false  corners by cv::aruco::interpolateCornersCharuco instead of
//                                 the tracker's own prediction from the two neighbour markers
//   max_hfov_rel_sigma = 0.05     an estimated hfov less certain than this fraction: lost
//   threshold_windows = 1         ArUco adaptive-threshold passes (1..3)
//   aruco3 = false                OpenCV's ArUco3 fast marker detection
//   min_marker_fraction = 0.02    aruco3: smallest marker, fraction of the working width
//   roi_margin = -1               detect only where the last pose puts the board, grown by
//                                 this fraction of the raster (negative: the whole field)
//   max_points = 0                at most this many corners per field, spread over the view (0: all)
//   refine_iterations = 20        Levenberg-Marquardt iterations (0..200; 0: closed form only)
//   min_points = 6                fewer usable corners than this (4..1000): lost
//   ransac_px = 2.0               RANSAC inlier threshold, frame pixels (0.1..50)
//   matte_max = 0.02              a corner whose window the keyer sees as more than this opaque
//                                 is on the talent and dropped (0..1)
//   max_rms_px = 2.0              a fit with a larger RMS reprojection error is lost (0.01..50)
//   use_matte = true              mask the talent with the keyer's matte ([render.keyer])
// The board itself is the studio's [grid] table (tracking/grid_board.hpp); the grid measures the
// camera in the studio world directly, so there is no [source.mount], latency or sample_rate.
//
// Health: frames_received counts the fields measured; events count "lost: <reason>" per reason,
// "fields skipped (tracker behind)" and "video missing" (a field announced but gone before it
// could be copied). State: "waiting for video", "tracking", "lost: <reason>", or "no video input"
// (the daemon has no [input]).
#pragma once

#include <atomic>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "drivers/sample_publisher.hpp"
#include "drivers/source.hpp"
#include "drivers/video_input.hpp"
#include "tracking/grid_tracker.hpp"

namespace vset::drivers {

struct GridSourceSettings {
    tracking::GridTrackerSettings tracker;
    tracking::GridLens lens;
    bool use_matte = true;
};

// Reads a [[source]] table of type "grid" (see the header comment) and calls finish().
GridSourceSettings grid_source_settings_from(config::Table& t);

class GridSource final : public TrackingSource {
public:
    GridSource(std::string name, const GridSourceSettings& settings);
    ~GridSource() override;

    const std::string& name() const override { return name_; }
    // Before start(): the live video to watch, its format, the studio's board and the keyer's
    // matte (ignored when use_matte is off). Without video the source stays "no video input".
    void attach(VideoInput* input, const VideoFormat& format, std::shared_ptr<const tracking::GridBoard> board,
                tracking::MatteFunction matte);
    void start() override;
    void stop() override;
    void drain(std::vector<tracking::TrackingSample>& out) override { publisher_.drain(out); }
    SourceHealth health() const override;

    // For tests: the result of the newest measured field (under a lock; a copy).
    tracking::GridResult last_result() const;

private:
    void run();
    void measure(const VideoField& field);

    std::string name_;
    GridSourceSettings settings_;
    VideoInput* input_ = nullptr;
    VideoFormat format_;
    std::shared_ptr<const tracking::GridBoard> board_;
    tracking::MatteFunction matte_;
    std::unique_ptr<tracking::GridTracker> tracker_;
    SamplePublisher publisher_;
    VideoField field_;  // I/O thread only

    std::thread thread_;
    std::atomic<bool> stop_{false};
    std::atomic<std::uint64_t> measured_{0};
    mutable std::mutex mutex_;  // guards the fields below (written once per field)
    std::map<std::string, std::uint64_t> events_;
    std::string state_ = "stopped";
    tracking::GridResult last_;
};

// The registry's factory: grid_source_settings_from, then an unattached GridSource.
std::unique_ptr<TrackingSource> make_grid_source(const std::string& name, config::Table& t);

}  // namespace vset::drivers
