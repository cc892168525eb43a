// The pattern-grid tracker against ground-truth views (tests/tracking/grid_test_view.hpp): its
// pose, field of view and covariance against the true camera, and every hard case of issue 4
// either measured within a stated bound or lost with the expected reason.
#include "tracking/grid_tracker.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <string>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>

#include "tests/tracking/grid_test_view.hpp"

namespace vset::tracking {
namespace {

using grid_test::Occluder;
using grid_test::View;

VideoFormat small_progressive() {
    return VideoFormat{"360p50", 640, 360, Rational{50, 1}, Scan::progressive, FieldOrder::none, Matrix::bt709};
}

struct Errors {
    double angle_deg = 0.0;
    double position_mm = 0.0;
    double hfov_deg = 0.0;
    double truth_rms_px = 0.0;  // inliers against the true projection of their corners
    // Each error over the standard deviation the tracker reported for it (the largest over the
    // three rotation and three position axes).
    double rotation_sigmas = 0.0;
    double position_sigmas = 0.0;
};

// The rotation vector (world axes) taking `from` to `to`: to = exp(v) * from.
glm::dvec3 rotation_vector(const glm::dquat& from, const glm::dquat& to) {
    glm::dquat d = to * glm::conjugate(from);
    if (d.w < 0.0) {
        d = -d;
    }
    const glm::dvec3 axis(d.x, d.y, d.z);
    const double s = glm::length(axis);
    return s < 1e-15 ? 2.0 * axis : axis * (2.0 * std::atan2(s, d.w) / s);
}

Errors errors_of(const GridBoard& board, const VideoFormat& fmt, const GridTracker& tracker, const GridResult& r,
                 const View& view, const CameraState* truth = nullptr) {
    const CameraState& t = truth ? *truth : view.camera;
    Errors e;
    e.angle_deg = rad_to_deg(grid_test::angle_between(r.camera.pose.orientation, t.pose.orientation));
    e.position_mm = 1000.0 * glm::length(r.camera.pose.position - t.pose.position);
    e.hfov_deg = rad_to_deg(r.camera.hfov - t.hfov);
    const glm::dvec3 dr = rotation_vector(r.camera.pose.orientation, t.pose.orientation);
    const glm::dvec3 dp = t.pose.position - r.camera.pose.position;
    for (int k = 0; k < 3; ++k) {
        const double sr = std::sqrt(r.covariance[static_cast<std::size_t>(k * 6 + k)]);
        const double sp = std::sqrt(r.covariance[static_cast<std::size_t>((k + 3) * 6 + k + 3)]);
        e.rotation_sigmas = std::max(e.rotation_sigmas, std::abs(dr[k]) / sr);
        e.position_sigmas = std::max(e.position_sigmas, std::abs(dp[k]) / sp);
    }
    double ss = 0.0;
    int n = 0;
    for (const GridPoint& p : tracker.points()) {
        if (p.use != GridPoint::Use::inlier) {
            continue;
        }
        const auto q = grid_test::project_distorted(fmt, t, view.k1, view.k2, board.corner_world(p.id));
        if (q) {
            ss += glm::dot(p.image - *q, p.image - *q);
            ++n;
        }
    }
    e.truth_rms_px = n ? std::sqrt(ss / n) : 0.0;
    return e;
}

void print(const char* what, const GridResult& r, const Errors& e) {
    std::printf(
        "%s: %s markers %d corners %d masked %d inliers %d rms %.3f px (truth %.3f) | %.4f deg %.2f mm hfov %+.4f "
        "deg (sigma %.4f) | %.1f / %.1f sigma%s\n",
        what, r.lost ? r.lost : "measured", r.markers, r.corners, r.masked, r.inliers, r.rms_px, e.truth_rms_px,
        e.angle_deg, e.position_mm, e.hfov_deg, rad_to_deg(r.hfov_sigma), e.rotation_sigmas, e.position_sigmas,
        r.ambiguous ? " ambiguous" : "");
}

bool all_finite(const GridResult& r) {
    const auto& p = r.camera.pose;
    bool ok = std::isfinite(p.position.x) && std::isfinite(p.position.y) && std::isfinite(p.position.z) &&
              std::isfinite(p.orientation.w) && std::isfinite(p.orientation.x) && std::isfinite(p.orientation.y) &&
              std::isfinite(p.orientation.z) && std::isfinite(r.camera.hfov) && std::isfinite(r.hfov_sigma) &&
              std::isfinite(r.rms_px);
    for (double c : r.covariance) {
        ok = ok && std::isfinite(c);
    }
    return ok;
}

struct Outcome {
    GridResult result;
    Errors errors;
};

Outcome track_view(const GridBoard& board, const VideoFormat& fmt, const View& view,
                   const GridTrackerSettings& settings, bool known_hfov, MatteFunction matte = {}, int parity = 0,
                   const char* label = "view") {
    VideoField field;
    grid_test::render(board, fmt, parity, view, field);
    GridTracker tracker(board, fmt, settings, std::move(matte));
    GridLens lens;
    if (known_hfov) {
        lens.hfov = view.camera.hfov;
    }
    lens.k1 = view.k1;
    lens.k2 = view.k2;
    Outcome run;
    run.result = tracker.track(field, lens);
    EXPECT_TRUE(all_finite(run.result));
    run.errors = errors_of(board, fmt, tracker, run.result, view);
    print(label, run.result, run.errors);
    return run;
}

const GridBoard& default_board() {
    static const GridBoard board(GridBoardSettings{});
    return board;
}

// The default board seen at 3 m, 40 degrees, turned 15 degrees to the side.
View oblique_view() {
    View v;
    v.camera = grid_test::camera_looking_at(default_board(), 3.0, 1.5, 3.0, deg_to_rad(15.0), deg_to_rad(-5.0),
                                            deg_to_rad(2.0), deg_to_rad(40.0));
    v.noise_sigma = 1.2;
    return v;
}

void expect_measured(const Outcome& run, double max_deg, double max_mm) {
    ASSERT_EQ(run.result.lost, nullptr) << run.result.lost;
    EXPECT_LT(run.errors.angle_deg, max_deg);
    EXPECT_LT(run.errors.position_mm, max_mm);
    EXPECT_LT(run.result.rms_px, 0.6);
}

TEST(GridTracker, ObliqueViewMeasuredWithKnownLens) {
    const Outcome run = track_view(default_board(), small_progressive(), oblique_view(), {}, true);
    expect_measured(run, 0.05, 3.0);
    EXPECT_EQ(run.result.camera.hfov, oblique_view().camera.hfov);
    EXPECT_EQ(run.result.hfov_sigma, 0.0);
    EXPECT_GT(run.result.inliers, 25);
    // The reported covariance covers the error.
    EXPECT_LT(run.errors.rotation_sigmas, 5.0);
    EXPECT_LT(run.errors.position_sigmas, 5.0);
}

TEST(GridTracker, InterlacedFieldsOfEitherParityShareTheFrameCamera) {
    // 486i: 720 x 486, bottom field first, 10:11 pixels.
    const VideoFormat fmt = *find_format("486i59.94");
    for (int parity : {0, 1}) {
        const Outcome run = track_view(default_board(), fmt, oblique_view(), {}, true, {}, parity,
                                       parity ? "486i bottom field" : "486i top field");
        // A field samples every other frame row through a one-row aperture: sharp horizontal
        // edges alias, about 0.4 frame rows RMS.
        expect_measured(run, 0.2, 10.0);
        EXPECT_LT(run.errors.rotation_sigmas, 5.0);
        EXPECT_LT(run.errors.position_sigmas, 5.0);
    }
}

TEST(GridTracker, FrontoParallelViewWithoutPreviousPose) {
    View view;
    view.camera = grid_test::camera_looking_at(default_board(), 3.0, 1.5, 3.0, 0.0, 0.0, 0.0, deg_to_rad(40.0));
    view.noise_sigma = 1.2;
    const Outcome run = track_view(default_board(), small_progressive(), view, {}, true, {}, 0, "fronto-parallel");
    expect_measured(run, 0.1, 5.0);
    // Zoom and distance cannot be told apart square-on: an estimate is refused, not guessed.
    const Outcome est = track_view(default_board(), small_progressive(), view, {}, false, {}, 0, "fronto, hfov est.");
    ASSERT_NE(est.result.lost, nullptr);
    EXPECT_STREQ(est.result.lost, "field of view not measurable");
}

// A small patch of the board (3 x 3 squares) seen through a narrow lens nearly square-on: weak
// perspective, where the two planar solutions (the patch tilted towards or away from the camera)
// fit about equally well.
View ambiguous_view(double tilt_deg) {
    View v;
    v.camera = grid_test::camera_looking_at(default_board(), 3.0, 1.6, 13.0, deg_to_rad(1.0), deg_to_rad(tilt_deg), 0.0,
                                            deg_to_rad(7.0));
    v.board_window = std::array<double, 4>{2.58, 1.18, 3.42, 2.02};
    v.noise_sigma = 1.2;
    return v;
}

TEST(GridTracker, FrontoParallelAmbiguityResolvedByThePreviousPose) {
    const VideoFormat fmt = small_progressive();
    GridTrackerSettings s;
    s.scale = 1.0;
    GridTracker tracker(default_board(), fmt, s);
    GridLens lens;
    lens.hfov = deg_to_rad(7.0);
    int ambiguous = 0;
    // The camera tilts slowly through square-on; every field must follow the truth, not the mirror.
    for (int k = 0; k <= 8; ++k) {
        const double tilt = 4.0 - 1.0 * k;
        View view = ambiguous_view(tilt);
        view.seed = static_cast<std::uint64_t>(k + 1);
        VideoField field;
        grid_test::render(default_board(), fmt, 0, view, field);
        const GridResult r = tracker.track(field, lens);
        ASSERT_TRUE(all_finite(r));
        const Errors e = errors_of(default_board(), fmt, tracker, r, view);
        print(("tilt " + std::to_string(tilt)).c_str(), r, e);
        ASSERT_EQ(r.lost, nullptr) << r.lost;
        ambiguous += r.ambiguous ? 1 : 0;
        // The mirrored solution is about twice the tilt away; near square-on the two coincide
        // and the error is the (large) noise of a weak-perspective view, where the linearised
        // covariance is optimistic (up to ~6 sigma seen with 9 points).
        if (std::abs(tilt) >= 2.0) {
            EXPECT_LT(e.angle_deg, 1.5);
            EXPECT_LT(e.rotation_sigmas, 5.0);
        } else {
            EXPECT_LT(e.angle_deg, 4.0);
        }
    }
    EXPECT_GT(ambiguous, 0);
}

TEST(GridTracker, GrazingViewAt75Degrees) {
    const VideoFormat fmt = *find_format("720p50");
    View view;
    view.camera =
        grid_test::camera_looking_at(default_board(), 3.0, 1.5, 2.5, deg_to_rad(75.0), 0.0, 0.0, deg_to_rad(40.0));
    view.noise_sigma = 1.2;
    GridTrackerSettings s;
    s.scale = 1.0;
    const Outcome run = track_view(default_board(), fmt, view, s, true, {}, 0, "grazing 75");
    expect_measured(run, 0.2, 20.0);
    const Outcome est = track_view(default_board(), fmt, view, s, false, {}, 0, "grazing 75, hfov est.");
    ASSERT_EQ(est.result.lost, nullptr) << est.result.lost;
    EXPECT_LT(std::abs(est.errors.hfov_deg), 5.0 * rad_to_deg(est.result.hfov_sigma) + 0.05);
}

TEST(GridTracker, NarrowZoomOf5Degrees) {
    View view;
    // Far enough (12 m) that 5 degrees still spans about five squares.
    view.camera = grid_test::camera_looking_at(default_board(), 3.1, 1.5, 12.0, deg_to_rad(8.0), deg_to_rad(3.0), 0.0,
                                               deg_to_rad(5.0));
    view.noise_sigma = 1.2;
    GridTrackerSettings s;
    s.scale = 1.0;
    const Outcome run = track_view(default_board(), small_progressive(), view, s, true, {}, 0, "narrow 5");
    expect_measured(run, 0.3, 100.0);
    // Weak perspective: the estimated field of view is either within its stated uncertainty or refused.
    const Outcome est = track_view(default_board(), small_progressive(), view, s, false, {}, 0, "narrow 5, est.");
    if (est.result.lost) {
        EXPECT_STREQ(est.result.lost, "field of view not measurable");
    } else {
        EXPECT_LT(std::abs(est.errors.hfov_deg), 5.0 * rad_to_deg(est.result.hfov_sigma));
    }
}

TEST(GridTracker, WideZoomOf70Degrees) {
    const VideoFormat fmt = *find_format("720p50");
    View view;
    view.camera = grid_test::camera_looking_at(default_board(), 3.0, 1.5, 2.0, deg_to_rad(20.0), deg_to_rad(-8.0), 0.0,
                                               deg_to_rad(70.0));
    view.noise_sigma = 1.2;
    const Outcome run = track_view(default_board(), fmt, view, {}, true, {}, 0, "wide 70");
    expect_measured(run, 0.05, 3.0);
    const Outcome est = track_view(default_board(), fmt, view, {}, false, {}, 0, "wide 70, hfov est.");
    ASSERT_EQ(est.result.lost, nullptr) << est.result.lost;
    EXPECT_LT(std::abs(est.errors.hfov_deg), 0.1);
}

// A board window of cols x rows whole squares from square (x0, y0), with a little paper around.
std::array<double, 4> squares_window(int x0, int y0, int cols, int rows) {
    const double q = GridBoardSettings{}.square_m;
    return {x0 * q - 0.01, y0 * q - 0.01, (x0 + cols) * q + 0.01, (y0 + rows) * q + 0.01};
}

TEST(GridTracker, ExactlyMinPointsMeasuredOneFewerLost) {
    // 4 x 3 squares visible: 3 x 2 = 6 corners (each needs both its markers).
    View view;
    view.camera = grid_test::camera_looking_at(default_board(), 3.0, 1.5, 2.2, deg_to_rad(10.0), deg_to_rad(-5.0), 0.0,
                                               deg_to_rad(40.0));
    view.board_window = squares_window(13, 6, 4, 3);
    view.noise_sigma = 1.2;
    GridTrackerSettings s;
    s.min_points = 6;
    const Outcome at_min = track_view(default_board(), small_progressive(), view, s, true, {}, 0, "6 corners, min 6");
    ASSERT_EQ(at_min.result.lost, nullptr) << at_min.result.lost;
    EXPECT_EQ(at_min.result.inliers, 6);
    EXPECT_LT(at_min.errors.angle_deg, 0.5);
    EXPECT_LT(at_min.errors.position_mm, 20.0);
    EXPECT_LT(at_min.errors.rotation_sigmas, 5.0);
    s.min_points = 7;
    const Outcome below = track_view(default_board(), small_progressive(), view, s, true, {}, 0, "6 corners, min 7");
    ASSERT_NE(below.result.lost, nullptr);
    EXPECT_STREQ(below.result.lost, "too few points");
    EXPECT_EQ(below.result.camera.pose.position, glm::dvec3(0.0));  // no half-made pose
}

TEST(GridTracker, OneRowOfCornersIsNearlyCollinear) {
    // 9 x 2 squares: the markers of two rows name the single row of 8 corners between them.
    View view;
    view.camera =
        grid_test::camera_looking_at(default_board(), 3.0, 1.4, 3.0, deg_to_rad(10.0), 0.0, 0.0, deg_to_rad(40.0));
    view.board_window = squares_window(10, 6, 9, 2);
    view.noise_sigma = 1.2;
    const Outcome run = track_view(default_board(), small_progressive(), view, {}, true, {}, 0, "one row");
    ASSERT_NE(run.result.lost, nullptr);
    EXPECT_STREQ(run.result.lost, "points nearly collinear");
    EXPECT_GE(run.result.corners, 6);
}

// A thin horizontal arm through the board point (x, y): narrower than the paper margin, so the
// markers on either side of the corner there still show.
Occluder arm_across(const VideoFormat& fmt, const View& view, double x_m, double y_m) {
    const auto c = grid_test::project_distorted(fmt, view.camera, 0.0, 0.0, default_board().board_to_world(x_m, y_m));
    return Occluder{c->x, c->y, 40.0, 3.0};
}

TEST(GridTracker, TalentCoveringMostOfTheGridIsMasked) {
    // A wide view (many squares), more than half of it covered by two figures.
    const VideoFormat fmt = *find_format("720p50");
    View view;
    view.camera = grid_test::camera_looking_at(default_board(), 3.0, 1.5, 2.0, deg_to_rad(20.0), deg_to_rad(-8.0), 0.0,
                                               deg_to_rad(70.0));
    view.noise_sigma = 1.2;
    view.supersample = 3;
    view.talent = {Occluder{330, 380, 205, 470}, Occluder{950, 360, 205, 470}};
    // A thin arm across a corner between two visible markers (which still name it).
    view.talent.push_back(arm_across(fmt, view, 3.0, 1.6));
    VideoField field;
    grid_test::render(default_board(), fmt, 0, view, field);
    GridTracker tracker(default_board(), fmt, {}, grid_test::test_matte());
    GridLens lens;
    lens.hfov = view.camera.hfov;
    const GridResult r = tracker.track(field, lens);
    const Errors e = errors_of(default_board(), fmt, tracker, r, view);
    print("talent", r, e);
    ASSERT_EQ(r.lost, nullptr) << r.lost;
    EXPECT_GT(r.masked, 0);
    EXPECT_LT(e.angle_deg, 0.1);
    EXPECT_LT(e.position_mm, 5.0);
    EXPECT_LT(e.rotation_sigmas, 5.0);
    // No corner in the fit lies on (or within a few pixels of) the talent.
    int inliers = 0;
    for (const GridPoint& p : tracker.points()) {
        if (p.use != GridPoint::Use::inlier) {
            continue;
        }
        ++inliers;
        for (const Occluder& o : view.talent) {
            const Occluder grown{o.u, o.v, o.ru + 2.0, o.rv + 2.0};
            EXPECT_FALSE(grown.covers(p.image.x, p.image.y)) << "corner " << p.id << " on the talent";
        }
    }
    EXPECT_GE(inliers, 6);
    // More than half the picture is talent.
    int covered = 0;
    for (int y = 0; y < fmt.height; y += 4) {
        for (int x = 0; x < fmt.width; x += 4) {
            covered += (view.talent[0].covers(x, y) || view.talent[1].covers(x, y)) ? 1 : 0;
        }
    }
    EXPECT_GT(covered, (fmt.width / 4) * (fmt.height / 4) / 2);
}

TEST(GridTracker, DecoyGridOnTheTalentIsRejected) {
    // The talent wears a print of another part of the board: green, so the matte keys it out, and
    // its markers name corners in the wrong place (shifted 2.4 m: out of view) or name corners
    // also seen on the wall (shifted 1 m: the same ids twice). None may enter the fit.
    for (const glm::dvec2 shift : {glm::dvec2(2.4, 0.4), glm::dvec2(1.0, 0.4)}) {
        View view = oblique_view();
        const Occluder shirt{200, 200, 95, 130, shift};
        view.talent = {shirt};
        VideoField field;
        grid_test::render(default_board(), small_progressive(), 0, view, field);
        GridTracker tracker(default_board(), small_progressive(), {}, grid_test::test_matte());
        GridLens lens;
        lens.hfov = view.camera.hfov;
        const GridResult r = tracker.track(field, lens);
        const Errors e = errors_of(default_board(), small_progressive(), tracker, r, view);
        print(shift.x > 2.0 ? "decoy out of view" : "decoy with ids in view", r, e);
        ASSERT_EQ(r.lost, nullptr) << r.lost;
        EXPECT_LT(e.angle_deg, 0.1);
        EXPECT_LT(e.position_mm, 5.0);
        int decoys = 0;
        for (const GridPoint& p : tracker.points()) {
            if (Occluder{shirt.u, shirt.v, shirt.ru - 2.0, shirt.rv - 2.0}.covers(p.image.x, p.image.y)) {
                ++decoys;
                EXPECT_EQ(p.use, GridPoint::Use::outlier) << "decoy corner " << p.id;
            }
            // Every corner in the fit is where the truth puts it.
            if (p.use == GridPoint::Use::inlier) {
                const auto t = grid_test::project_distorted(small_progressive(), view.camera, 0, 0,
                                                            default_board().corner_world(p.id));
                EXPECT_LT(glm::length(p.image - *t), 1.0) << "corner " << p.id;
            }
        }
        if (shift.x > 2.0) {
            EXPECT_GE(decoys, 3);
        }
    }
}

TEST(GridTracker, MotionBlurredPanMeasuresTheMidShutterPose) {
    View view = oblique_view();
    CameraState start = view.camera, end = view.camera;
    // 0.3 degrees of pan while the shutter is open, about 5 pixels (most of a marker cell) of
    // blur: 30 degrees per second at a 1/100 s shutter.
    start.pose.orientation = orientation_from_ptr({deg_to_rad(14.85), deg_to_rad(-5.0), deg_to_rad(2.0)});
    end.pose.orientation = orientation_from_ptr({deg_to_rad(15.15), deg_to_rad(-5.0), deg_to_rad(2.0)});
    view.camera = start;
    view.camera_end = end;
    VideoField field;
    grid_test::render(default_board(), small_progressive(), 0, view, field);
    GridTrackerSettings s;
    s.scale = 1.0;  // marker cells are 6 pixels across in this small picture
    GridTracker tracker(default_board(), small_progressive(), s);
    GridLens lens;
    lens.hfov = view.camera.hfov;
    const GridResult r = tracker.track(field, lens);
    ASSERT_TRUE(all_finite(r));
    const CameraState mid = grid_test::lerp_camera(start, end, 0.5);
    View truth = view;
    truth.camera = mid;
    const Errors e = errors_of(default_board(), small_progressive(), tracker, r, truth);
    print("motion blur", r, e);
    ASSERT_EQ(r.lost, nullptr) << r.lost;
    EXPECT_LT(e.angle_deg, 0.3);
    EXPECT_LT(e.position_mm, 15.0);
    EXPECT_LT(e.rotation_sigmas, 5.0);
}

TEST(GridTracker, PlainBackingIsNoGridInView) {
    View view = oblique_view();
    view.grid = false;
    const Outcome run = track_view(default_board(), small_progressive(), view, {}, false, {}, 0, "plain backing");
    ASSERT_NE(run.result.lost, nullptr);
    EXPECT_STREQ(run.result.lost, "no grid in view");
    EXPECT_EQ(run.result.markers, 0);
}

TEST(GridTracker, PureNoiseIsLost) {
    const VideoFormat fmt = small_progressive();
    GridTracker tracker(default_board(), fmt, {}, grid_test::test_matte());
    std::mt19937 rng(7);
    std::uniform_int_distribution<int> code(16, 235);
    for (int k = 0; k < 3; ++k) {
        VideoField field;
        field.image.create(fmt.width, fmt.height);
        for (cv::Mat* plane : {&field.image.y, &field.image.cb, &field.image.cr}) {
            for (int y = 0; y < plane->rows; ++y) {
                for (int x = 0; x < plane->cols; ++x) {
                    plane->at<std::uint8_t>(y, x) = static_cast<std::uint8_t>(code(rng));
                }
            }
        }
        const GridResult r = tracker.track(field);
        EXPECT_TRUE(all_finite(r));
        ASSERT_NE(r.lost, nullptr);
        EXPECT_TRUE(std::string(r.lost) == "no grid in view" || std::string(r.lost) == "too few points") << r.lost;
    }
}

TEST(GridTracker, FieldOfTheWrongSizeIsLostNotACrash) {
    GridTracker tracker(default_board(), small_progressive());
    VideoField field;
    field.image.create(320, 180);
    field.image.fill(16, 128, 128);
    const GridResult r = tracker.track(field);
    ASSERT_NE(r.lost, nullptr);
    EXPECT_STREQ(r.lost, "field does not match the format");
    VideoField empty;
    EXPECT_STREQ(tracker.track(empty).lost, "field does not match the format");
}

TEST(GridTracker, SettingsOutOfRangeAreRejected) {
    const auto bad = [](auto edit) {
        GridTrackerSettings s;
        edit(s);
        EXPECT_THROW(GridTracker(default_board(), small_progressive(), s), std::invalid_argument);
    };
    bad([](GridTrackerSettings& s) { s.scale = 0.1; });
    bad([](GridTrackerSettings& s) { s.min_points = 3; });
    bad([](GridTrackerSettings& s) { s.max_points = 5; });
    bad([](GridTrackerSettings& s) { s.ransac_px = 0.0; });
    bad([](GridTrackerSettings& s) { s.threshold_windows = 4; });
    bad([](GridTrackerSettings& s) { s.subpixel_window = 1; });
}

TEST(GridTracker, EstimatedFieldOfViewMatchesTheLens) {
    View view = oblique_view();
    view.camera = grid_test::camera_looking_at(default_board(), 3.0, 1.5, 3.0, deg_to_rad(25.0), deg_to_rad(-10.0),
                                               deg_to_rad(2.0), deg_to_rad(40.0));
    VideoField field;
    grid_test::render(default_board(), small_progressive(), 0, view, field);
    GridTracker tracker(default_board(), small_progressive());
    GridLens known;
    known.hfov = view.camera.hfov;
    const GridResult k = tracker.track(field, known);
    const Errors ek = errors_of(default_board(), small_progressive(), tracker, k, view);
    print("hfov from the lens", k, ek);
    const GridResult e = tracker.track(field);
    const Errors ee = errors_of(default_board(), small_progressive(), tracker, e, view);
    print("hfov estimated", e, ee);
    ASSERT_EQ(k.lost, nullptr) << k.lost;
    ASSERT_EQ(e.lost, nullptr) << e.lost;
    EXPECT_EQ(k.camera.hfov, view.camera.hfov);
    EXPECT_EQ(k.hfov_sigma, 0.0);
    EXPECT_GT(e.hfov_sigma, 0.0);
    EXPECT_LT(std::abs(ee.hfov_deg), 0.1);
    EXPECT_LT(std::abs(ee.hfov_deg), 5.0 * rad_to_deg(e.hfov_sigma));
    // Zoom trades against distance: estimating it costs position accuracy, and the covariance says so.
    EXPECT_LT(ee.position_mm, 15.0);
    EXPECT_LT(ee.position_sigmas, 5.0);
    EXPECT_GT(e.covariance[4 * 6 + 4] + e.covariance[3 * 6 + 3] + e.covariance[5 * 6 + 5],
              k.covariance[4 * 6 + 4] + k.covariance[3 * 6 + 3] + k.covariance[5 * 6 + 5]);
}

TEST(GridTracker, LensDistortionIsModelled) {
    View view = oblique_view();
    view.k1 = -0.12;
    view.k2 = 0.02;
    VideoField field;
    grid_test::render(default_board(), small_progressive(), 0, view, field);
    GridTracker tracker(default_board(), small_progressive());
    for (bool known : {true, false}) {
        GridLens lens;
        if (known) {
            lens.hfov = view.camera.hfov;
        }
        lens.k1 = view.k1;
        lens.k2 = view.k2;
        tracker.reset();
        const GridResult r = tracker.track(field, lens);
        const Errors e = errors_of(default_board(), small_progressive(), tracker, r, view);
        print(known ? "distortion, hfov known" : "distortion, hfov estimated", r, e);
        ASSERT_EQ(r.lost, nullptr) << r.lost;
        EXPECT_LT(r.rms_px, 0.3);
        EXPECT_LT(e.angle_deg, 0.1);
        EXPECT_LT(e.position_mm, 10.0);
        EXPECT_LT(std::abs(e.hfov_deg), 0.2);
    }
    // Ignoring the distortion fits far worse (or fails outright).
    const double modelled_rms = [&] {
        GridLens lens;
        lens.hfov = view.camera.hfov;
        lens.k1 = view.k1;
        lens.k2 = view.k2;
        tracker.reset();
        return tracker.track(field, lens).rms_px;
    }();
    GridLens ignorant;
    ignorant.hfov = view.camera.hfov;
    tracker.reset();
    const GridResult r = tracker.track(field, ignorant);
    print("distortion ignored", r, errors_of(default_board(), small_progressive(), tracker, r, view));
    EXPECT_TRUE(r.lost != nullptr || r.rms_px > 3.0 * modelled_rms);
}

TEST(GridTracker, UnevenLightDoesNotBreakTheChannel) {
    View view = oblique_view();
    view.unevenness = 0.12;
    const Outcome run = track_view(default_board(), small_progressive(), view, {}, true, {}, 0, "uneven light");
    expect_measured(run, 0.05, 3.0);
    // The channel: ink near 64 and paper near 192 in even light.
    View even = oblique_view();
    even.noise_sigma = 0.0;
    even.grid = false;  // all ink
    VideoField field;
    grid_test::render(default_board(), small_progressive(), 0, even, field);
    GridTracker tracker(default_board(), small_progressive());
    (void)tracker.track(field);
    EXPECT_NEAR(cv::mean(tracker.channel())[0], 64.0, 2.0);
}

TEST(GridTracker, MaxPointsKeepsASpreadSubset) {
    GridTrackerSettings s;
    s.max_points = 12;
    const Outcome run = track_view(default_board(), small_progressive(), oblique_view(), s, true, {}, 0, "12 points");
    ASSERT_EQ(run.result.lost, nullptr) << run.result.lost;
    EXPECT_LE(run.result.inliers, 12);
    EXPECT_GE(run.result.inliers, 10);
    EXPECT_LT(run.errors.angle_deg, 0.3);
    EXPECT_LT(run.errors.rotation_sigmas, 5.0);
    // Spread: the chosen corners span most of the grid's extent in the picture.
    VideoField field;
    grid_test::render(default_board(), small_progressive(), 0, oblique_view(), field);
    GridTracker tracker(default_board(), small_progressive(), s);
    GridLens lens;
    lens.hfov = oblique_view().camera.hfov;
    ASSERT_EQ(tracker.track(field, lens).lost, nullptr);
    // Extents (min x, min y, max x, max y) of all corners and of the chosen ones.
    glm::dvec4 all(1e9, 1e9, -1e9, -1e9), chosen = all;
    const auto grow = [](glm::dvec4& box, const glm::dvec2& p) {
        box = glm::dvec4(std::min(box.x, p.x), std::min(box.y, p.y), std::max(box.z, p.x), std::max(box.w, p.y));
    };
    for (const GridPoint& p : tracker.points()) {
        grow(all, p.image);
        if (p.use == GridPoint::Use::inlier) {
            grow(chosen, p.image);
        }
    }
    EXPECT_GT(chosen.z - chosen.x, 0.7 * (all.z - all.x));
    EXPECT_GT(chosen.w - chosen.y, 0.7 * (all.w - all.y));
}

TEST(GridTracker, RegionOfInterestFollowsTheBoard) {
    // The board fills only part of a wide view: after the first field the tracker looks only
    // where the previous pose puts the board, and measures the same.
    View view;
    view.camera =
        grid_test::camera_looking_at(default_board(), 5.2, 1.5, 3.0, deg_to_rad(20.0), 0.0, 0.0, deg_to_rad(50.0));
    view.noise_sigma = 1.2;
    VideoField field;
    grid_test::render(default_board(), small_progressive(), 0, view, field);
    GridTrackerSettings with_roi;
    with_roi.scale = 1.0;
    with_roi.roi_margin = 0.05;
    GridTrackerSettings without = with_roi;
    without.roi_margin = -1.0;
    GridTracker a(default_board(), small_progressive(), with_roi), b(default_board(), small_progressive(), without);
    GridLens lens;
    lens.hfov = view.camera.hfov;
    for (int k = 0; k < 3; ++k) {
        const GridResult ra = a.track(field, lens), rb = b.track(field, lens);
        ASSERT_EQ(ra.lost, nullptr) << ra.lost;
        ASSERT_EQ(rb.lost, nullptr) << rb.lost;
        EXPECT_EQ(ra.roi, k > 0);
        EXPECT_FALSE(rb.roi);
        EXPECT_EQ(ra.inliers, rb.inliers);
        EXPECT_LT(glm::length(ra.camera.pose.position - rb.camera.pose.position), 1e-6);
        print("roi", ra, errors_of(default_board(), small_progressive(), a, ra, view));
    }
    // The board's right edge is inside the picture: there was something to leave out.
    const auto edge =
        grid_test::project_distorted(small_progressive(), view.camera, 0, 0, default_board().board_to_world(6.0, 1.5));
    ASSERT_TRUE(edge);
    EXPECT_LT(edge->x, 560.0);
}

// A camera moving over many fields: every field within 5 sigma of the truth (plus a floor), and
// no field-to-field jump in the error beyond that bound.
TEST(GridTracker, MovingCameraHasNoPoseJumps) {
    const VideoFormat fmt = *find_format("486i59.94");
    for (bool roi : {false, true}) {
        GridTrackerSettings s;
        if (roi) {
            s.roi_margin = 0.1;
        }
        GridTracker tracker(default_board(), fmt, s, grid_test::test_matte());
        GridLens lens;
        lens.hfov = deg_to_rad(40.0);
        glm::dvec3 last_error(0.0);
        double last_sigma = 0.0;
        for (int k = 0; k < 12; ++k) {
            View view;
            view.camera = grid_test::camera_looking_at(default_board(), 2.4 + 0.1 * k, 1.5, 3.0 + 0.05 * k,
                                                       deg_to_rad(5.0 + 2.0 * k), deg_to_rad(-4.0 + 0.5 * k),
                                                       deg_to_rad(1.0), lens.hfov.value());
            view.noise_sigma = 1.2;
            view.seed = static_cast<std::uint64_t>(k + 1);
            view.supersample = 3;
            // The talent walks across the picture.
            view.talent = {Occluder{150.0 + 30.0 * k, 300, 70, 200}};
            VideoField field;
            grid_test::render(default_board(), fmt, k % 2, view, field);
            const GridResult r = tracker.track(field, lens);
            ASSERT_TRUE(all_finite(r));
            ASSERT_EQ(r.lost, nullptr) << "field " << k << ": " << r.lost;
            const Errors e = errors_of(default_board(), fmt, tracker, r, view);
            if (k % 4 == 0) {
                print(roi ? "sequence (roi)" : "sequence", r, e);
            }
            const glm::dvec3 error = r.camera.pose.position - view.camera.pose.position;
            const double sigma = std::sqrt(r.covariance[3 * 6 + 3] + r.covariance[4 * 6 + 4] + r.covariance[5 * 6 + 5]);
            EXPECT_LT(glm::length(error), 5.0 * sigma + 0.002) << "field " << k;
            EXPECT_LT(e.rotation_sigmas, 5.0) << "field " << k;
            if (k > 0) {
                EXPECT_LT(glm::length(error - last_error), 5.0 * (sigma + last_sigma) + 0.002) << "field " << k;
            }
            last_error = error;
            last_sigma = sigma;
        }
    }
}

// The accuracy-versus-time table for a sharp 1080 view of the default board at 3 m, 40 degrees:
// run with --gtest_also_run_disabled_tests --gtest_filter='GridTrackerReport.*'; REPORT_FIELDS
// (8), REPORT_NOISE (1.2 code values) and REPORT_FORMAT (1080p50 or 1080i50; both) vary it.
// It prints; it asserts nothing (time belongs to benchmarks).
TEST(GridTrackerReport, DISABLED_Sharp1080AtThreeMetres) {
    const GridBoard board(GridBoardSettings{});
    struct Row {
        const char* name;
        GridTrackerSettings s;
        bool known_hfov;
    };
    std::vector<Row> rows;
    const auto add = [&](const char* name, bool known, auto edit) {
        GridTrackerSettings s;
        edit(s);
        rows.push_back({name, s, known});
    };
    // Each row: a fixed working scale (auto_scale off) and one knob changed, or the defaults.
    const auto fixed = [](double scale, auto edit) {
        return [scale, edit](GridTrackerSettings& s) {
            s.scale = scale;
            s.auto_scale = false;
            edit(s);
        };
    };
    const auto none = [](GridTrackerSettings&) {};
    add("defaults (0.5, auto_scale -> 0.25)", true, none);
    add("defaults, hfov estimated", false, none);
    add("scale 1", true, fixed(1.0, none));
    add("scale 1, hfov estimated", false, fixed(1.0, none));
    add("scale 1, no subpixel", true, fixed(1.0, [](GridTrackerSettings& s) { s.subpixel = false; }));
    add("scale 1, aruco3", true, fixed(1.0, [](GridTrackerSettings& s) { s.aruco3 = true; }));
    add("scale 0.5", true, fixed(0.5, none));
    add("scale 0.5, hfov estimated", false, fixed(0.5, none));
    add("scale 0.5, refined at half res", true, fixed(0.5, [](GridTrackerSettings& s) { s.refine_full_res = false; }));
    add("scale 0.5, no subpixel", true, fixed(0.5, [](GridTrackerSettings& s) { s.subpixel = false; }));
    add("scale 0.5, opencv interpolation", true,
        fixed(0.5, [](GridTrackerSettings& s) { s.opencv_interpolation = true; }));
    add("scale 0.5, opencv interp., no subpixel", true, fixed(0.5, [](GridTrackerSettings& s) {
            s.opencv_interpolation = true;
            s.subpixel = false;
        }));
    add("scale 0.5, 2 threshold windows", true, fixed(0.5, [](GridTrackerSettings& s) { s.threshold_windows = 2; }));
    add("scale 0.5, aruco3", true, fixed(0.5, [](GridTrackerSettings& s) { s.aruco3 = true; }));
    add("scale 0.25", true, fixed(0.25, none));
    add("scale 0.25, hfov estimated", false, fixed(0.25, none));
    add("scale 0.25, refined at quarter res", true,
        fixed(0.25, [](GridTrackerSettings& s) { s.refine_full_res = false; }));
    add("scale 0.25, roi 0.1", true, fixed(0.25, [](GridTrackerSettings& s) { s.roi_margin = 0.1; }));
    add("scale 0.25, max_points 20", true, fixed(0.25, [](GridTrackerSettings& s) { s.max_points = 20; }));
    add("scale 0.25, refine_iterations 0", true, fixed(0.25, [](GridTrackerSettings& s) { s.refine_iterations = 0; }));
    add("scale 0.25, subpixel_window 6", true, fixed(0.25, [](GridTrackerSettings& s) { s.subpixel_window = 6; }));
    add("scale 0.25, subpixel_window 20", true, fixed(0.25, [](GridTrackerSettings& s) { s.subpixel_window = 20; }));

    for (const char* format_name : {"1080p50", "1080i50"}) {
        if (std::getenv("REPORT_FORMAT") && std::string(std::getenv("REPORT_FORMAT")) != format_name) {
            continue;
        }
        const VideoFormat fmt = *find_format(format_name);
        View view;
        view.camera = grid_test::camera_looking_at(board, 3.0, 1.5, 3.0, deg_to_rad(15.0), deg_to_rad(-5.0),
                                                   deg_to_rad(2.0), deg_to_rad(40.0));
        view.noise_sigma = std::getenv("REPORT_NOISE") ? std::atof(std::getenv("REPORT_NOISE")) : 1.2;
        const int kFields = std::getenv("REPORT_FIELDS") ? std::atoi(std::getenv("REPORT_FIELDS")) : 8;
        std::vector<VideoField> fields(kFields);
        for (int k = 0; k < kFields; ++k) {
            view.seed = static_cast<std::uint64_t>(k + 1);
            grid_test::render(board, fmt, fmt.interlaced() ? k % 2 : 0, view, fields[static_cast<std::size_t>(k)]);
        }
        std::printf("\n%s, 3 m, 40 deg, noise %.1f codes; %d fields x 5 runs: errors RMS, times mean (ms) and min\n",
                    format_name, view.noise_sigma, kFields);
        std::printf("%-40s %6s %7s %7s %8s %7s %7s | %6s %6s %6s %6s\n", "knobs", "points", "rms px", "true px", "deg",
                    "mm", "hfov", "prep", "detect", "fit", "total");
        for (const Row& row : rows) {
            GridTracker tracker(board, fmt, row.s);
            GridLens lens;
            if (row.known_hfov) {
                lens.hfov = view.camera.hfov;
            }
            // Errors as RMS over the fields; times as means, and the fastest total (the machine is shared).
            double rms = 0, truth = 0, deg2 = 0, mm2 = 0, hfov2 = 0, prep = 0, mark = 0, det = 0, fit = 0, pts = 0;
            double fastest = 1e9, scale_sum = 0.0, rot_var = 0.0;
            int n = 0, lost = 0;
            for (int rep = 0; rep < 5; ++rep) {
                for (const VideoField& f : fields) {
                    const GridResult r = tracker.track(f, lens);
                    if (r.lost) {
                        ++lost;
                        continue;
                    }
                    const Errors e = errors_of(board, fmt, tracker, r, view);
                    rms += r.rms_px;
                    truth += e.truth_rms_px * e.truth_rms_px;
                    deg2 += e.angle_deg * e.angle_deg;
                    mm2 += e.position_mm * e.position_mm;
                    hfov2 += e.hfov_deg * e.hfov_deg;
                    prep += r.prepare_ns * 1e-6;
                    mark += r.markers_ns * 1e-6;
                    det += (r.detect_ns - r.markers_ns) * 1e-6;
                    fit += r.fit_ns * 1e-6;
                    fastest = std::min(fastest, (r.prepare_ns + r.detect_ns + r.fit_ns) * 1e-6);
                    pts += r.inliers;
                    scale_sum += r.scale;
                    rot_var += r.covariance[0] + r.covariance[7] + r.covariance[14];
                    ++n;
                }
            }
            if (n == 0) {
                std::printf("%-40s lost\n", row.name);
                continue;
            }
            std::printf("%-40s %5.2f %6.0f %7.3f %7.3f %8.4f %7.2f %7.4f | %6.2f %6.2f %6.2f %6.2f %6.2f %6.2f%s\n",
                        row.name, scale_sum / n, pts / n, rms / n, std::sqrt(truth / n), std::sqrt(deg2 / n),
                        std::sqrt(mm2 / n), std::sqrt(hfov2 / n), prep / n, mark / n, det / n, fit / n,
                        (prep + mark + det + fit) / n, fastest, lost ? " (some lost)" : "");
            std::printf("%-40s predicted orientation sigma %.4f deg\n", "", rad_to_deg(std::sqrt(rot_var / n)));
        }
    }
}

}  // namespace
}  // namespace vset::tracking
namespace vset::tracking {
// The joint pose + field-of-view refinement: the tracker's LM against cv::calibrateCamera on the
// single view (CALIB_USE_INTRINSIC_GUESS | FIX_PRINCIPAL_POINT | FIX_ASPECT_RATIO | ZERO_TANGENT_DIST,
// distortion fixed) from the same closed-form start (refine_iterations = 0).
TEST(GridTrackerReport, DISABLED_RefinementChoice) {
    const GridBoard& board = default_board();
    const VideoFormat fmt = *find_format("1080p50");
    View view = oblique_view();
    VideoField field;
    grid_test::render(board, fmt, 0, view, field);
    GridTrackerSettings lm;
    GridTrackerSettings closed;
    closed.refine_iterations = 0;
    GridTracker a(board, fmt, lm), b(board, fmt, closed);
    std::vector<double> t_lm, t_closed, t_calib;
    GridResult ra, rb;
    double calib_hfov = 0.0, calib_deg = 0.0, calib_mm = 0.0;
    for (int rep = 0; rep < 30; ++rep) {
        ra = a.track(field);
        rb = b.track(field);
        t_lm.push_back(ra.fit_ns * 1e-6);
        t_closed.push_back(rb.fit_ns * 1e-6);
        std::vector<cv::Point3f> obj;
        std::vector<cv::Point2f> img;
        for (const GridPoint& p : b.points()) {
            if (p.use == GridPoint::Use::inlier) {
                const glm::dvec2 q = board.corner_board(p.id);
                obj.emplace_back(static_cast<float>(q.x), static_cast<float>(q.y), 0.f);
                img.emplace_back(static_cast<float>(p.image.x - 0.5), static_cast<float>(p.image.y - 0.5));
            }
        }
        const Intrinsics k0 = Intrinsics::from_hfov(rb.camera.hfov, fmt.width, fmt.height);
        cv::Mat k = (cv::Mat_<double>(3, 3) << k0.fx, 0, k0.cx - 0.5, 0, k0.fy, k0.cy - 0.5, 0, 0, 1);
        cv::Mat dist = cv::Mat::zeros(1, 5, CV_64F);
        std::vector<cv::Mat> rv, tv;
        const auto t0 = std::chrono::steady_clock::now();
        cv::calibrateCamera(std::vector<std::vector<cv::Point3f>>{obj}, std::vector<std::vector<cv::Point2f>>{img},
                            cv::Size(fmt.width, fmt.height), k, dist, rv, tv,
                            cv::CALIB_USE_INTRINSIC_GUESS | cv::CALIB_FIX_PRINCIPAL_POINT | cv::CALIB_FIX_ASPECT_RATIO |
                                cv::CALIB_ZERO_TANGENT_DIST | cv::CALIB_FIX_K1 | cv::CALIB_FIX_K2 | cv::CALIB_FIX_K3);
        t_calib.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
        calib_hfov = 2.0 * std::atan(0.5 * fmt.width / k.at<double>(0, 0));
        // Its pose, in the world, for the error.
        cv::Matx33d rbm;
        cv::Rodrigues(rv[0], rbm);
        const cv::Vec3d cam_board = -(rbm.t() * cv::Vec3d(tv[0]));
        const glm::dvec3 pos = board.board_to_world(cam_board[0], cam_board[1]) + cam_board[2] * board.normal();
        calib_mm = 1000.0 * glm::length(pos - view.camera.pose.position);
        const cv::Matx33d bmat(1, 0, 0, 0, 0, 1, 0, -1, 0);
        const cv::Matx33d r_cw = (rbm * bmat.t()).t() * cv::Matx33d(1, 0, 0, 0, 0, -1, 0, 1, 0);
        glm::dmat3 g;
        for (int r = 0; r < 3; ++r) {
            for (int c = 0; c < 3; ++c) {
                g[c][r] = r_cw(r, c);
            }
        }
        calib_deg = rad_to_deg(grid_test::angle_between(glm::quat_cast(g), view.camera.pose.orientation));
    }
    for (auto* v : {&t_lm, &t_closed, &t_calib}) {
        std::sort(v->begin(), v->end());
    }
    const Errors ea = errors_of(board, fmt, a, ra, view), eb = errors_of(board, fmt, b, rb, view);
    std::printf("own LM (whole fit):      %.3f ms median, %.4f deg %.2f mm hfov %+.4f deg\n", t_lm[15], ea.angle_deg,
                ea.position_mm, ea.hfov_deg);
    std::printf("closed form (whole fit): %.3f ms median, %.4f deg %.2f mm hfov %+.4f deg\n", t_closed[15],
                eb.angle_deg, eb.position_mm, eb.hfov_deg);
    std::printf("+ calibrateCamera alone: %.3f ms median, %.4f deg %.2f mm hfov %+.4f deg\n", t_calib[15], calib_deg,
                calib_mm, rad_to_deg(calib_hfov - view.camera.hfov));
}
}  // namespace vset::tracking
