// Section 5 of the accuracy-versus-time table: pattern-grid tracking, each knob of the "grid"
// source against the simulator's ground truth, with its time per field.
#include <algorithm>
#include <cmath>
#include <ostream>
#include <random>
#include <string>
#include <vector>

#include <glm/gtc/quaternion.hpp>

#include "bench/accuracy/report.hpp"
#include "core/image.hpp"
#include "core/video_format.hpp"
#include "render/keyer.hpp"
#include "sim/synthetic_camera.hpp"
#include "tracking/camera.hpp"
#include "tracking/grid_board.hpp"
#include "tracking/grid_tracker.hpp"

namespace vset::bench {

namespace {

struct View {
    tracking::CameraState truth;
    VideoField field;
};

// How far the cameras turn from looking square-on at the board: pans of pan_lo..pan_hi degrees
// either way, tilts of tilt_lo..tilt_hi degrees either way, rolls within +-1 degree.
struct Spread {
    double pan_lo = 0.0, pan_hi = 8.0;
    double tilt_lo = 0.0, tilt_hi = 4.0;
};

// Cameras about `distance_m` in front of the default board (y = 6.5), looking at it with random
// turns within `spread` and offsets, every one seeing only the board.
std::vector<tracking::CameraState> cameras(int n, double distance_m, double hfov_deg, std::uint32_t seed,
                                           const Spread& spread = {}) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<double> u(-1.0, 1.0);
    auto turn = [&](double lo, double hi) {
        const double x = u(rng);
        return (x < 0.0 ? -1.0 : 1.0) * (lo + (hi - lo) * std::abs(x));
    };
    std::vector<tracking::CameraState> out;
    for (int i = 0; i < n; ++i) {
        tracking::CameraState c;
        c.pose.position = glm::dvec3(0.4 * u(rng), 6.5 - distance_m + 0.1 * u(rng), 1.7 + 0.2 * u(rng));
        const double pan = turn(spread.pan_lo, spread.pan_hi);
        const double tilt = turn(spread.tilt_lo, spread.tilt_hi);
        c.pose.orientation = tracking::orientation_from_ptr(
            {tracking::deg_to_rad(pan), tracking::deg_to_rad(tilt), tracking::deg_to_rad(1.0 * u(rng))});
        c.hfov = tracking::deg_to_rad(hfov_deg);
        out.push_back(c);
    }
    return out;
}

std::vector<View> render_views(const VideoFormat& fmt, const sim::SceneSettings& scene,
                               const std::vector<tracking::CameraState>& cams) {
    sim::SyntheticCamera cam(fmt, scene);
    std::vector<View> views;
    for (std::size_t i = 0; i < cams.size(); ++i) {
        View v;
        v.truth = cams[i];
        v.field.index = static_cast<std::int64_t>(i);
        v.field.interlaced = fmt.interlaced();
        v.field.parity = fmt.parity_of_field(v.field.index);
        cam.render(cams[i], v.field.parity, i, v.field.image);
        views.push_back(std::move(v));
    }
    return views;
}

struct Knobs {
    std::string label;
    tracking::GridTrackerSettings settings;
    bool known_hfov = false;
    std::string note;
};

struct Scores {
    int lost = 0;
    std::vector<double> rms, angle_deg, position_mm, hfov_deg, total_ns, prepare_ns, detect_ns, fit_ns, points;
};

// Each view as a steady camera: reset, one untimed field (it gives the tracker the previous pose
// that continuity and auto_scale use, as the field before would), then `passes` timed fields.
Scores score(const tracking::GridBoard& board, const VideoFormat& fmt, const std::vector<View>& views, const Knobs& k,
             const tracking::MatteFunction& matte, int passes) {
    Scores s;
    tracking::GridTracker tracker(board, fmt, k.settings, matte);
    for (const View& v : views) {
        tracking::GridLens lens;
        if (k.known_hfov) {
            lens.hfov = v.truth.hfov;
        }
        tracker.reset();
        (void)tracker.track(v.field, lens);
        tracking::GridResult r;
        for (int pass = 0; pass < passes; ++pass) {
            const auto t0 = SteadyClock::now();
            r = tracker.track(v.field, lens);
            const auto t1 = SteadyClock::now();
            s.total_ns.push_back(elapsed_ns(t0, t1));
            s.prepare_ns.push_back(static_cast<double>(r.prepare_ns));
            s.detect_ns.push_back(static_cast<double>(r.detect_ns));
            s.fit_ns.push_back(static_cast<double>(r.fit_ns));
        }
        if (r.lost) {
            ++s.lost;
            continue;
        }
        const double dot = std::min(1.0, std::abs(glm::dot(r.camera.pose.orientation, v.truth.pose.orientation)));
        s.rms.push_back(r.rms_px);
        s.angle_deg.push_back(tracking::rad_to_deg(2.0 * std::acos(dot)));
        s.position_mm.push_back(1000.0 * glm::length(r.camera.pose.position - v.truth.pose.position));
        s.hfov_deg.push_back(tracking::rad_to_deg(std::abs(r.camera.hfov - v.truth.hfov)));
        s.points.push_back(r.inliers);
    }
    return s;
}

void table(std::ostream& md, const tracking::GridBoard& board, const VideoFormat& fmt, const std::vector<View>& views,
           const std::vector<Knobs>& rows, const tracking::MatteFunction& matte, int passes) {
    md << "| setting | views | lost | points median | RMS reprojection median (px) | p90 (px) | orientation error "
          "median (deg) | p90 (deg) | position error median (mm) | p90 (mm) | hfov error median (deg) | time median "
          "(ms) | p99 (ms) | prepare / detect / fit median (ms) | notes |\n"
       << "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---|\n";
    for (const Knobs& k : rows) {
        progress("grid tracking: " + fmt.name + " " + k.label);
        const Scores s = score(board, fmt, views, k, matte, passes);
        const Stats rms = summarize(s.rms), ang = summarize(s.angle_deg), pos = summarize(s.position_mm);
        const Stats fov = summarize(s.hfov_deg), t = summarize(s.total_ns), pts = summarize(s.points);
        md << "| " << k.label << " | " << views.size() << " | " << s.lost << " | " << fixed(pts.median, 0) << " | "
           << fixed(rms.median, 3) << " | " << fixed(rms.p90, 3) << " | " << fixed(ang.median, 4) << " | "
           << fixed(ang.p90, 4) << " | " << fixed(pos.median, 2) << " | " << fixed(pos.p90, 2) << " | "
           << (k.known_hfov ? std::string("(given)") : fixed(fov.median, 4)) << " | " << ms(t.median) << " | "
           << ms(t.p99) << " | " << ms(summarize(s.prepare_ns).median) << " / " << ms(summarize(s.detect_ns).median)
           << " / " << ms(summarize(s.fit_ns).median) << " | " << k.note << " |\n";
    }
    md << "\n";
}

}  // namespace

void grid_table(std::ostream& md) {
    const tracking::GridBoard board{tracking::GridBoardSettings{}};
    const tracking::GridTrackerSettings defaults;
    auto with = [&](auto change) {
        tracking::GridTrackerSettings s = defaults;
        change(s);
        return s;
    };
    const std::vector<Knobs> rows = {
        {"defaults: scale 0.5, auto_scale, sub-pixel at full resolution, all points, 20 LM iterations, hfov "
         "estimated",
         defaults, false, "the source's defaults"},
        {"defaults, hfov from the lens", defaults, true, "zoom known from encoders"},
        {"scale 1", with([](auto& s) { s.scale = 1.0, s.auto_scale = false; }), false, ""},
        {"scale 1, sub-pixel off", with([](auto& s) { s.scale = 1.0, s.auto_scale = false, s.subpixel = false; }),
         false, ""},
        {"scale 0.5 fixed", with([](auto& s) { s.auto_scale = false; }), false, ""},
        {"scale 0.5 fixed, sub-pixel off", with([](auto& s) { s.auto_scale = false, s.subpixel = false; }), false, ""},
        {"scale 0.25, refined at that scale",
         with([](auto& s) { s.scale = 0.25, s.auto_scale = false, s.refine_full_res = false; }), false, ""},
        {"refine_full_res off", with([](auto& s) { s.refine_full_res = false; }), false, ""},
        {"max_points 40", with([](auto& s) { s.max_points = 40; }), false, ""},
        {"max_points 12", with([](auto& s) { s.max_points = 12; }), false, ""},
        {"refine_iterations 0", with([](auto& s) { s.refine_iterations = 0; }), false, "closed-form pose only"},
        {"refine_iterations 5", with([](auto& s) { s.refine_iterations = 5; }), false, ""},
        {"aruco3", with([](auto& s) { s.aruco3 = true; }), false, "OpenCV's fast marker detection"},
        {"opencv_interpolation", with([](auto& s) { s.opencv_interpolation = true; }), false,
         "cv::aruco::interpolateCornersCharuco"},
    };
    constexpr int kViews = 24;
    constexpr int kPasses = 4;

    md << "## 5. Pattern-grid tracking (`[[source]] type = \"grid\"`)\n\n"
       << "The default `[grid]` board (" << board.settings().squares_x << " x " << board.settings().squares_y
       << " squares of " << fixed(board.settings().square_m * 1000.0, 0) << " mm, markers "
       << fixed(board.settings().marker_m * 1000.0, 0) << " mm, dictionary " << board.settings().dictionary
       << ", in two greens) rendered by `sim::SyntheticCamera` from " << kViews
       << " ground-truth cameras 3 m from it (40 deg hfov; pans within +-8 deg, tilts +-4, rolls +-1, offsets of "
          "0.4 m), sensor noise 1.2 code values, uneven light 1 +- 0.12, each view tracked as a steady camera "
          "(`reset()`, one untimed field that gives the tracker its previous pose, then the timed fields). Errors "
          "against the ground truth: the angle between the "
          "measured and true orientation, the distance between positions, |hfov error|, and the tracker's own RMS "
          "reprojection error of its inliers. Time: one `GridTracker::track` (decode, detection channel, matte, "
          "markers, corners, fit), wall clock, "
       << kPasses
       << " timed fields per view, on the calling thread with OpenCV's pool. The issue's "
          "goal for a sharp 1080 view at 3 m: under 0.2 px RMS, under 0.01 deg, under 5 ms per field.\n\n";

    sim::SceneSettings scene;
    scene.grid = std::make_shared<const tracking::GridBoard>(board.settings());
    // The talent behind the cameras: only the board in view, as the goal states.
    scene.talent_position = glm::dvec3(0.0, 0.0, 0.0);  // y = 0 < 3.5: behind every camera

    const VideoFormat progressive = *find_format("1080p59.94");
    md << "### 1080p59.94 frames, board only\n\n";
    progress("grid tracking: rendering 1080p views");
    const auto views_p = render_views(progressive, scene, cameras(kViews, 3.0, 40.0, 7));
    table(md, board, progressive, views_p, rows, {}, kPasses);

    // The daemon's format, with the talent in front of the board, masked by the keyer's matte.
    render::KeyerSettings ks;
    ks.backing = Rgb{0.06f, 0.42f, 0.09f};
    ks.gain = 1.2f;
    ks.black_clip = 0.02f;
    const tracking::MatteFunction matte = render::matte_function(std::make_shared<const render::LinearKeyer>(ks));
    scene.talent_position = glm::dvec3(0.3, 5.0, 0.0);
    const VideoFormat interlaced = *find_format("1080i59.94");
    md << "### 1080i59.94 fields, talent in front of the board (masked by the keyer's matte)\n\n"
       << "The same cameras; the talent stands 1.5 m in front of the board, and each field has half the rows of a "
          "frame.\n\n";
    progress("grid tracking: rendering 1080i views");
    const auto views_i = render_views(interlaced, scene, cameras(kViews, 3.0, 40.0, 7));
    const std::vector<Knobs> field_rows = {rows[0], rows[1], rows[2], rows[4], rows[7]};
    table(md, board, interlaced, views_i, field_rows, matte, kPasses);

    // One view of a plane tells the zoom from the perspective of the plane: seen obliquely.
    scene.talent_position = glm::dvec3(0.0, 0.0, 0.0);
    md << "### 1080p59.94 frames, oblique views (pans 15 to 30 deg, tilts 4 to 10 deg either way), board only\n\n"
       << "Where the zoom can be told from the grid: the board's perspective shows the focal length.\n\n";
    progress("grid tracking: rendering oblique 1080p views");
    const Spread oblique{15.0, 30.0, 4.0, 10.0};
    const auto views_o = render_views(progressive, scene, cameras(kViews, 3.0, 40.0, 11, oblique));
    table(md, board, progressive, views_o, {rows[0], rows[1], rows[2]}, {}, kPasses);

    // Four times the corners in the same view: the noise limit of the orientation halves.
    tracking::GridBoardSettings fine_settings;
    fine_settings.squares_x = 60, fine_settings.squares_y = 30;
    fine_settings.square_m = 0.1, fine_settings.marker_m = 0.075;
    fine_settings.dictionary = "5x5_1000";
    const tracking::GridBoard fine{fine_settings};
    scene.grid = std::make_shared<const tracking::GridBoard>(fine_settings);
    md << "### 1080p59.94 frames, a finer board (60 x 30 squares of 100 mm, markers 75 mm, dictionary 5x5_1000), "
          "board only\n\n"
       << "The same square-on cameras as the first table, four times the corners in view.\n\n";
    progress("grid tracking: rendering 1080p views of the fine board");
    const auto views_f = render_views(progressive, scene, cameras(kViews, 3.0, 40.0, 7));
    table(md, fine, progressive, views_f, {rows[0], rows[1], rows[2]}, {}, kPasses);
}

}  // namespace vset::bench
