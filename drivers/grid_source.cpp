#include "drivers/grid_source.hpp"

#include <chrono>

#include "config/reader.hpp"
#include "drivers/source_settings.hpp"

namespace vset::drivers {

namespace {

// How often the thread looks for a new field: well under a field period, so a field waits at
// most this long before it is measured.
constexpr auto kPollInterval = std::chrono::microseconds(500);

}  // namespace

GridSource::GridSource(std::string name, const GridSourceSettings& settings)
    : name_(std::move(name)),
      settings_(settings),
      // The grid measures the camera in the studio world: no mount, no latency, no arrival grid.
      publisher_(SourceTiming{}, tracking::MountTransform{}) {}

GridSource::~GridSource() {
    stop();
}

void GridSource::attach(VideoInput* input, const VideoFormat& format, std::shared_ptr<const tracking::GridBoard> board,
                        tracking::MatteFunction matte) {
    input_ = input;
    format_ = format;
    board_ = std::move(board);
    matte_ = settings_.use_matte ? std::move(matte) : tracking::MatteFunction{};
}

void GridSource::start() {
    if (thread_.joinable()) {
        throw DeviceError(name_ + ": already running");
    }
    if (!board_) {
        throw DeviceError(name_ + ": a grid source needs the studio's [grid] board");
    }
    if (!input_) {
        std::lock_guard<std::mutex> lock(mutex_);
        state_ = "no video input";
        return;
    }
    tracker_ = std::make_unique<tracking::GridTracker>(*board_, format_, settings_.tracker, matte_);
    publisher_.restart_timing();
    {
        std::lock_guard<std::mutex> lock(mutex_);
        state_ = "waiting for video";
    }
    stop_ = false;
    thread_ = std::thread([this] { run(); });
}

void GridSource::stop() {
    stop_ = true;
    if (thread_.joinable()) {
        thread_.join();
        std::lock_guard<std::mutex> lock(mutex_);
        state_ = "stopped";
    }
}

void GridSource::run() {
    std::int64_t last = -1;
    while (!stop_.load(std::memory_order_relaxed)) {
        const std::int64_t newest = input_->latest_index();
        if (newest <= last) {
            std::this_thread::sleep_for(kPollInterval);
            continue;
        }
        if (last >= 0 && newest > last + 1) {
            std::lock_guard<std::mutex> lock(mutex_);
            events_["fields skipped (tracker behind)"] += static_cast<std::uint64_t>(newest - last - 1);
        }
        last = newest;
        if (!input_->take_field(newest, field_)) {
            std::lock_guard<std::mutex> lock(mutex_);
            ++events_["video missing"];
            continue;
        }
        measure(field_);
    }
}

void GridSource::measure(const VideoField& field) {
    tracking::GridResult r = tracker_->track(field, settings_.lens);
    const MonoInstant done = now_monotonic();
    tracking::TrackingSample s;
    if (r.lost) {
        s.lost = r.lost;
    } else {
        s.pose = r.camera.pose;
        s.hfov = r.camera.hfov;
        s.covariance = r.covariance;
        s.hfov_sigma = r.hfov_sigma;
    }
    measured_.fetch_add(1, std::memory_order_relaxed);
    {
        std::lock_guard<std::mutex> lock(mutex_);
        state_ = r.lost ? std::string("lost: ") + r.lost : "tracking";
        if (r.lost) {
            ++events_[state_];
        }
        last_ = r;
    }
    // The field's own capture instant: the grid is perfectly synchronous with the video.
    publisher_.publish(s, done, field.capture);
}

SourceHealth GridSource::health() const {
    SourceHealth h;
    publisher_.fill_health(h);
    h.frames_received = measured_.load(std::memory_order_relaxed);
    std::lock_guard<std::mutex> lock(mutex_);
    h.state = state_;
    h.events.insert(events_.begin(), events_.end());
    return h;
}

tracking::GridResult GridSource::last_result() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return last_;
}

GridSourceSettings grid_source_settings_from(config::Table& t) {
    skip_source_identity(t);
    GridSourceSettings g;
    tracking::GridTrackerSettings& s = g.tracker;
    const double hfov_deg = t.number("hfov_deg", 0.0, 0.0, 150.0);
    if (hfov_deg != 0.0) {
        if (hfov_deg < 0.5) {
            t.fail("hfov_deg", "a fixed lens's field of view in degrees (0.5..150), or 0 to estimate it");
        }
        g.lens.hfov = tracking::deg_to_rad(hfov_deg);
    }
    if (t.has("distortion")) {
        const auto d = t.numbers("distortion", 2, 2, -10.0, 10.0);
        g.lens.k1 = d[0];
        g.lens.k2 = d[1];
    }
    s.scale = t.number("scale", s.scale, 0.25, 1.0);
    s.auto_scale = t.boolean("auto_scale", s.auto_scale);
    s.subpixel = t.boolean("subpixel", s.subpixel);
    s.refine_full_res = t.boolean("refine_full_res", s.refine_full_res);
    s.subpixel_window = static_cast<int>(t.integer("subpixel_window", s.subpixel_window, 2, 50));
    s.opencv_interpolation = t.boolean("opencv_interpolation", s.opencv_interpolation);
    s.max_hfov_rel_sigma = t.number("max_hfov_rel_sigma", s.max_hfov_rel_sigma, 0.001, 1.0);
    s.threshold_windows = static_cast<int>(t.integer("threshold_windows", s.threshold_windows, 1, 3));
    s.aruco3 = t.boolean("aruco3", s.aruco3);
    s.min_marker_fraction = t.number("min_marker_fraction", s.min_marker_fraction, 0.001, 0.5);
    s.roi_margin = t.number("roi_margin", s.roi_margin, -1.0, 1.0);
    s.max_points = static_cast<int>(t.integer("max_points", s.max_points, 0, 100000));
    s.refine_iterations = static_cast<int>(t.integer("refine_iterations", s.refine_iterations, 0, 200));
    s.min_points = static_cast<int>(t.integer("min_points", s.min_points, 4, 1000));
    if (s.max_points != 0 && s.max_points < s.min_points) {
        t.fail("max_points", "must be 0 (all) or at least min_points (" + std::to_string(s.min_points) + ")");
    }
    s.ransac_px = t.number("ransac_px", s.ransac_px, 0.1, 50.0);
    s.matte_max = t.number("matte_max", s.matte_max, 0.0, 1.0);
    s.max_rms_px = t.number("max_rms_px", s.max_rms_px, 0.01, 50.0);
    g.use_matte = t.boolean("use_matte", g.use_matte);
    t.finish();
    return g;
}

std::unique_ptr<TrackingSource> make_grid_source(const std::string& name, config::Table& t) {
    return std::make_unique<GridSource>(name, grid_source_settings_from(t));
}

}  // namespace vset::drivers
