// The pattern-grid tracker on the simulated camera's pictures (sim::SyntheticCamera with the
// [grid] board on the wall behind the talent): the talent occluding, sensor noise, uneven light,
// lens distortion, defocus and motion blur, each measured against the ground-truth camera. The
// tracker's own tests (tests/tracking/grid_tracker_test.cpp) use an independent renderer.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <memory>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>

#include "core/time.hpp"
#include "core/video_format.hpp"
#include "sim/camera_script.hpp"
#include "sim/synthetic_camera.hpp"
#include "tests/support/studio_keyer.hpp"
#include "tracking/grid_board.hpp"
#include "tracking/grid_tracker.hpp"

namespace vset {
namespace {

using tracking::CameraState;
using tracking::deg_to_rad;
using tracking::GridLens;
using tracking::GridResult;
using tracking::GridTracker;
using tracking::GridTrackerSettings;
using tracking::rad_to_deg;

std::shared_ptr<const tracking::GridBoard> default_board() {
    static const auto board = std::make_shared<const tracking::GridBoard>(tracking::GridBoardSettings{});
    return board;
}

using test_support::studio_keyer_matte;

sim::SceneSettings grid_scene() {
    sim::SceneSettings s;  // noise 1.2 code values, +-12% uneven light, the talent at y = 3.5 m
    s.grid = default_board();
    return s;
}

// A camera 6 m from the wall, beside and above the talent, looking past it at the board.
CameraState studio_camera() {
    CameraState c;
    c.pose.position = glm::dvec3(0.8, 0.5, 1.7);
    c.pose.orientation = tracking::orientation_from_ptr({deg_to_rad(-10.0), deg_to_rad(3.0), deg_to_rad(1.0)});
    c.hfov = deg_to_rad(40.0);
    return c;
}

struct Errors {
    double angle_deg = 0.0;
    double position_mm = 0.0;
    double hfov_deg = 0.0;
};

Errors errors_of(const GridResult& r, const CameraState& truth) {
    Errors e;
    const double d = std::abs(glm::dot(glm::normalize(r.camera.pose.orientation), truth.pose.orientation));
    e.angle_deg = rad_to_deg(2.0 * std::acos(std::min(1.0, d)));
    e.position_mm = 1000.0 * glm::length(r.camera.pose.position - truth.pose.position);
    e.hfov_deg = rad_to_deg(r.camera.hfov - truth.hfov);
    return e;
}

void print(const char* what, const GridResult& r, const Errors& e) {
    std::printf("%s: %s markers %d corners %d masked %d inliers %d rms %.3f px | %.4f deg %.2f mm hfov %+.4f deg\n",
                what, r.lost ? r.lost : "measured", r.markers, r.corners, r.masked, r.inliers, r.rms_px, e.angle_deg,
                e.position_mm, e.hfov_deg);
}

// Renders `camera` with `scene` and tracks the field; `alpha` receives the true matte and
// `points` the tracker's corners.
GridResult track_still(const VideoFormat& fmt, const sim::SceneSettings& scene, const CameraState& camera,
                       const GridLens& lens, int parity = 0, cv::Mat* alpha = nullptr,
                       std::vector<tracking::GridPoint>* points = nullptr) {
    sim::SyntheticCamera cam(fmt, scene);
    VideoField field;
    cam.render(camera, parity, 1, field.image, alpha);
    field.interlaced = fmt.interlaced();
    field.parity = parity;
    GridTracker tracker(*default_board(), fmt, {}, studio_keyer_matte());
    const GridResult r = tracker.track(field, lens);
    if (points) {
        *points = tracker.points();
    }
    return r;
}

void expect_near_truth(const GridResult& r, const Errors& e, double max_deg, double max_mm) {
    ASSERT_EQ(r.lost, nullptr) << r.lost;
    EXPECT_LT(e.angle_deg, max_deg);
    EXPECT_LT(e.position_mm, max_mm);
    EXPECT_LT(r.rms_px, 0.6);
}

TEST(GridTrackingOnSim, TalentInFrontOfTheGridWithNoiseAndUnevenLight) {
    const VideoFormat fmt = *find_format("720p50");
    const CameraState truth = studio_camera();
    GridLens lens;
    lens.hfov = truth.hfov;
    cv::Mat alpha;
    std::vector<tracking::GridPoint> points;
    const GridResult known = track_still(fmt, grid_scene(), truth, lens, 0, &alpha, &points);
    const Errors ek = errors_of(known, truth);
    print("talent, hfov known", known, ek);
    expect_near_truth(known, ek, 0.05, 5.0);
    // The talent is in the picture, and no corner in the fit is within 3 pixels of it.
    EXPECT_GT(cv::countNonZero(alpha > 0.5f), alpha.total() / 50);
    int inliers = 0;
    for (const tracking::GridPoint& p : points) {
        if (p.use != tracking::GridPoint::Use::inlier) {
            continue;
        }
        ++inliers;
        const cv::Rect near(static_cast<int>(p.image.x) - 3, static_cast<int>(p.image.y) - 3, 7, 7);
        double amax = 0.0;
        cv::minMaxLoc(alpha(near & cv::Rect(0, 0, alpha.cols, alpha.rows)), nullptr, &amax);
        EXPECT_EQ(amax, 0.0) << "corner " << p.id << " at " << p.image.x << ", " << p.image.y << " on the talent";
    }
    EXPECT_EQ(inliers, known.inliers);
    const GridResult est = track_still(fmt, grid_scene(), truth, GridLens{});
    const Errors ee = errors_of(est, truth);
    print("talent, hfov estimated", est, ee);
    std::printf("  hfov sigma %.4f deg, position sigma %.2f mm\n", rad_to_deg(est.hfov_sigma),
                1000.0 * std::sqrt(est.covariance[21] + est.covariance[28] + est.covariance[35]));
    // A view this square-on to the board ties zoom to distance: the estimate is as good as its
    // stated uncertainty.
    expect_near_truth(est, ee, 0.05, 5000.0);
    EXPECT_LT(std::abs(ee.hfov_deg), 5.0 * rad_to_deg(est.hfov_sigma));
    EXPECT_LT(ee.position_mm, 5000.0 * std::sqrt(est.covariance[21] + est.covariance[28] + est.covariance[35]) + 2.0);
}

TEST(GridTrackingOnSim, TalentCloseToTheCameraCoversMuchOfTheGrid) {
    const VideoFormat fmt = *find_format("720p50");
    CameraState truth;
    truth.pose.position = glm::dvec3(0.2, 2.3, 1.3);
    truth.pose.orientation = tracking::orientation_from_ptr({deg_to_rad(-4.0), deg_to_rad(4.0), 0.0});
    truth.hfov = deg_to_rad(40.0);
    GridLens lens;
    lens.hfov = truth.hfov;
    cv::Mat alpha;
    std::vector<tracking::GridPoint> points;
    const GridResult r = track_still(fmt, grid_scene(), truth, lens, 0, &alpha, &points);
    const Errors e = errors_of(r, truth);
    const double covered = static_cast<double>(cv::countNonZero(alpha > 0.5f)) / static_cast<double>(alpha.total());
    std::printf("  talent covers %.0f%% of the picture\n", 100.0 * covered);
    print("close talent", r, e);
    EXPECT_GT(covered, 0.35);
    expect_near_truth(r, e, 0.1, 5.0);
    for (const tracking::GridPoint& p : points) {
        if (p.use == tracking::GridPoint::Use::inlier) {
            EXPECT_EQ(alpha.at<float>(static_cast<int>(p.image.y), static_cast<int>(p.image.x)), 0.f) << p.id;
        }
    }
}

TEST(GridTrackingOnSim, InterlacedFieldsOfBothParities) {
    const VideoFormat fmt = *find_format("576i50");  // 12:11 pixels
    const CameraState truth = studio_camera();
    GridLens lens;
    lens.hfov = truth.hfov;
    for (int parity : {0, 1}) {
        const GridResult r = track_still(fmt, grid_scene(), truth, lens, parity);
        const Errors e = errors_of(r, truth);
        print(parity ? "576i bottom field" : "576i top field", r, e);
        expect_near_truth(r, e, 0.2, 20.0);
    }
}

TEST(GridTrackingOnSim, LensDistortion) {
    const VideoFormat fmt = *find_format("720p50");
    sim::SceneSettings scene = grid_scene();
    scene.distortion_k1 = -0.1;
    scene.distortion_k2 = 0.02;
    const CameraState truth = studio_camera();
    GridLens lens;
    lens.hfov = truth.hfov;
    lens.k1 = scene.distortion_k1;
    lens.k2 = scene.distortion_k2;
    const GridResult r = track_still(fmt, scene, truth, lens);
    const Errors e = errors_of(r, truth);
    print("distortion", r, e);
    expect_near_truth(r, e, 0.05, 5.0);
}

TEST(GridTrackingOnSim, Defocus) {
    const VideoFormat fmt = *find_format("720p50");
    sim::SceneSettings scene = grid_scene();
    scene.defocus_px = 1.5;
    const CameraState truth = studio_camera();
    GridLens lens;
    lens.hfov = truth.hfov;
    const GridResult r = track_still(fmt, scene, truth, lens);
    const Errors e = errors_of(r, truth);
    print("defocus 1.5 px", r, e);
    expect_near_truth(r, e, 0.1, 8.0);
}

// A pan script from -16 to `to_deg` degrees in 1 s and back.
sim::CameraScript pan_script(double to_deg) {
    const CameraState base = studio_camera();
    sim::Keyframe a;
    a.pan_deg = -16.0, a.tilt_deg = 3.0, a.roll_deg = 1.0, a.hfov_deg = 40.0;
    a.x_m = base.pose.position.x, a.y_m = base.pose.position.y, a.z_m = base.pose.position.z;
    sim::Keyframe b = a;
    b.t_s = 1.0, b.pan_deg = to_deg;
    return sim::CameraScript({a, b}, 2.0);
}

// Tracks fields 20, 25 and 30 (mid-pan) of the script with the shutter open half the field
// period; returns the fastest angular speed seen (degrees per second).
double track_pan(const sim::CameraScript& script, bool expect_measured) {
    const VideoFormat fmt = *find_format("720p50");
    sim::SceneSettings scene = grid_scene();
    scene.shutter = 0.5;
    sim::SyntheticCamera cam(fmt, scene);
    GridTracker tracker(*default_board(), fmt, {}, studio_keyer_matte());
    GridLens lens;
    lens.hfov = deg_to_rad(40.0);
    const TickClock clock(fmt.field_rate());
    double fastest = 0.0;
    for (std::int64_t n : {20, 25, 30}) {
        VideoField field;
        const MonoInstant capture{clock.instant_ns(n)};
        cam.render_field(script, n, capture, field);
        const GridResult r = tracker.track(field, lens);
        const CameraState truth = script.at(capture);
        const Errors e = errors_of(r, truth);
        const double speed = rad_to_deg(script.angular_speed(capture));
        fastest = std::max(fastest, speed);
        std::printf("  %.1f deg/s, blur %.2f deg: ", speed, speed * 0.5 / 50.0);
        print("motion blur", r, e);
        if (expect_measured || !r.lost) {
            expect_near_truth(r, e, 0.1, 8.0);
        } else {
            // Blurred past reading the markers' bits: lost, never a guess.
            EXPECT_TRUE(std::string(r.lost) == "no grid in view" || std::string(r.lost) == "too few points") << r.lost;
        }
    }
    return fastest;
}

TEST(GridTrackingOnSim, MotionBlurOfASlowPanIsMeasured) {
    // About 6 degrees per second: 0.06 degrees (2 pixels, a third of a marker cell) of blur.
    EXPECT_GT(track_pan(pan_script(-12.0), true), 4.0);
}

TEST(GridTrackingOnSim, MotionBlurOfAFastPanIsMeasuredOrLost) {
    // About 30 degrees per second: 0.3 degrees (9 pixels, more than a marker cell) of blur.
    EXPECT_GT(track_pan(pan_script(4.0), false), 20.0);
}

}  // namespace
}  // namespace vset
