// The lens distortion cast through the backgrounds' lookup grids (render/lens_grid.hpp).
#include "render/lens_grid.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <vector>

#include <opencv2/calib3d.hpp>

#include "polygon_test_util.hpp"
#include "render/compositor.hpp"
#include "render/lens_distortion.hpp"
#include "render/light_field.hpp"
#include "render/panorama.hpp"
#include "render/scene.hpp"
#include "render/still_image.hpp"
#include "view_helpers.hpp"

namespace vset::render {
namespace {

LensDistortionSettings constant(double k1, double k2, int map_step = 8) {
    LensDistortionSettings s;
    s.points = {DistortionPoint{0.0, k1, k2}};
    s.map_step = map_step;
    return s;
}

tracking::CameraState camera_with(double hfov_deg, double pan_deg = 20.0, double tilt_deg = 5.0) {
    tracking::CameraState c;
    c.pose.orientation =
        tracking::orientation_from_ptr({tracking::deg_to_rad(pan_deg), tracking::deg_to_rad(tilt_deg), 0.0});
    c.hfov = tracking::deg_to_rad(hfov_deg);
    return c;
}

struct NodeCheck {
    double worst_px = 0.0;    // round trip of the nodes with an inverse
    double worst_fold = 0.0;  // |r_u - r_fold| of the nodes past the fold
    std::int64_t past = 0;    // nodes whose distorted radius is past the fold's
};

// Every node of a grid every `step` pixels: its ray distorted by cv::projectPoints (an independent
// forward model) must land on the node's pixel; nodes past the fold must sit on the fold.
NodeCheck check_nodes(const VideoFormat& f, int parity, double hfov_deg, double k1, double k2, int step,
                      GridDistortion* out = nullptr) {
    const FieldLens l = field_lens(camera_with(hfov_deg), f, parity, "test");
    const int cols = (l.width - 1 + step - 1) / step + 1, rows = (l.rows - 1 + step - 1) / step + 1;
    GridDistortion g(constant(k1, k2));
    g.prepare(l, tracking::deg_to_rad(hfov_deg), step, cols, rows);
    const double r_fold = fold_radius(k1, k2);
    const double rd_fold = r_fold * (1.0 + k1 * r_fold * r_fold + k2 * std::pow(r_fold, 4));
    std::vector<cv::Point3d> rays;
    std::vector<cv::Point2d> pixels;
    NodeCheck c;
    for (int i = 0; i < rows; ++i) {
        for (int j = 0; j < cols; ++j) {
            const glm::dvec2 n = g.node(i, j);
            const cv::Point2d px(j * step + 0.5, l.frame_v(i * step));
            const double rd = std::hypot((px.x - l.k.cx) / l.k.fx, (px.y - l.k.cy) / l.k.fy);
            if (std::isfinite(rd_fold) && rd >= rd_fold) {
                ++c.past;
                c.worst_fold = std::max(c.worst_fold, std::abs(std::hypot(n.x, n.y) - r_fold));
                continue;
            }
            rays.emplace_back(n.x, -n.y, 1.0);  // OpenCV's camera: y down
            pixels.push_back(px);
        }
    }
    std::vector<cv::Point2d> projected;
    const cv::Matx33d K(l.k.fx, 0.0, l.k.cx, 0.0, l.k.fy, l.k.cy, 0.0, 0.0, 1.0);
    cv::projectPoints(rays, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K, cv::Vec4d(k1, k2, 0, 0), projected);
    for (std::size_t i = 0; i < projected.size(); ++i) {
        c.worst_px = std::max(c.worst_px, cv::norm(projected[i] - pixels[i]));
    }
    EXPECT_EQ(g.nodes_clamped(), c.past);
    if (out != nullptr) {
        *out = g;
    }
    return c;
}

TEST(LensGrid, EveryNodeIsWhereProjectPointsDistortsItsRayFromOneToNinetyDegrees) {
    const VideoFormat f = test::test_format(1920, 1080, true);
    for (const double hfov : {1.0, 20.0, 55.0, 90.0}) {
        for (const int parity : {0, 1}) {
            // Barrel with a k2 that keeps it fold-free, and pincushion.
            const NodeCheck barrel = check_nodes(f, parity, hfov, -0.1, 0.02, 8);
            const NodeCheck pin = check_nodes(f, parity, hfov, 0.08, 0.0, 8);
            EXPECT_EQ(barrel.past, 0);
            EXPECT_EQ(pin.past, 0);
            EXPECT_LT(barrel.worst_px, 1e-6) << hfov << " deg";
            EXPECT_LT(pin.worst_px, 1e-6) << hfov << " deg";
        }
    }
}

TEST(LensGrid, TheFoldIsWhereTheDistortedRadiusStopsGrowing) {
    EXPECT_NEAR(fold_radius(-0.3, 0.0), 1.0 / std::sqrt(0.9), 1e-12);
    EXPECT_TRUE(std::isinf(fold_radius(0.1, 0.0)));
    EXPECT_TRUE(std::isinf(fold_radius(-0.1, 0.02)));  // 1 - 0.3 s + 0.1 s^2 has no real root
    for (const auto& [k1, k2] : {std::pair{-0.5, 0.0}, std::pair{-0.3, 0.01}, std::pair{0.1, -0.2}}) {
        const double r = fold_radius(k1, k2);
        EXPECT_NEAR(1.0 + 3.0 * k1 * r * r + 5.0 * k2 * std::pow(r, 4), 0.0, 1e-12);
        EXPECT_TRUE(distortion_is_fold_free(k1, k2, 0.999 * (r * (1 + k1 * r * r + k2 * std::pow(r, 4)))));
    }
}

TEST(LensGrid, NodesWithNoInverseAreHeldAtTheFoldAndReported) {
    // k1 = -0.5 at 90 deg: the distorted radius peaks at 0.544 (r_u = 0.816), the 16:9 corner is at 1.147.
    const VideoFormat f = test::test_format(1920, 1080, true);
    GridDistortion g(constant(-0.5, 0.0));
    const NodeCheck c = check_nodes(f, 1, 90.0, -0.5, 0.0, 8, &g);
    EXPECT_GT(c.past, 100);
    EXPECT_LT(c.worst_fold, 1e-12);
    EXPECT_LT(c.worst_px, 1e-6);  // the others still invert exactly (bisection where the iteration stalls)
    EXPECT_EQ(g.fields_clamped(), 1u);
    EXPECT_NE(g.status().find("fold"), std::string::npos) << g.status();
    // The panorama says so in its status.
    Panorama p = make_builtin_panorama(1024);
    p.set_lens_distortion(constant(-0.5, 0.0));
    cv::Mat out;
    p.render_planar(camera_with(90.0), f, 1, out);
    EXPECT_TRUE(cv::checkRange(out));
    EXPECT_NE(p.status().find("fold"), std::string::npos) << p.status();
}

TEST(LensGrid, ZeroCoefficientsRenderExactlyThePinhole) {
    const VideoFormat f = test::test_format(320, 180, true);
    for (const double hfov : {1.0, 55.0, 90.0}) {
        Panorama plain = make_builtin_panorama(1024), zero = plain;
        zero.set_lens_distortion(constant(0.0, 0.0));
        cv::Mat a, b;
        plain.render_planar(camera_with(hfov), f, 1, a);
        zero.render_planar(camera_with(hfov), f, 1, b);
        EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0) << hfov << " deg";
        EXPECT_TRUE(zero.status().empty());
    }
}

TEST(LensGrid, ThePanoramaShowsWhatTheExactPerPixelMapSays) {
    // The exact map (an inversion at every pixel, the remap pass at map_step 1) says which pinhole
    // point each output pixel shows; the panorama's lookup must sample that point's direction.
    const VideoFormat f = test::test_format(640, 360, true);
    for (const double hfov : {1.0, 55.0, 90.0}) {
        const LensDistortionSettings s = constant(-0.1, 0.02, 1);
        LensDistortionPass exact(s, f);
        cv::Mat set(f.field_height(), 3 * f.width, CV_32FC1, cv::Scalar(0.5)), no_depth;
        const tracking::CameraState cam = camera_with(hfov);
        exact.run(set, no_depth, cam, 1);
        Panorama p = make_builtin_panorama(2048);
        p.set_lens_distortion(s);
        const LookupError fine = measure_lookup_error(p, cam, f, 1, 1, &exact.map_x(1), &exact.map_y(1));
        const LookupError coarse = measure_lookup_error(p, cam, f, 1, 8, &exact.map_x(1), &exact.map_y(1));
        // The panorama's own lookup error (float texel coordinates; at map_step 8 its grid's) for scale.
        Panorama plain = make_builtin_panorama(2048);
        const LookupError own_fine = measure_lookup_error(plain, cam, f, 1, 1);
        const LookupError own_coarse = measure_lookup_error(plain, cam, f, 1, 8);
        // The distortion in the grid adds next to nothing to it.
        EXPECT_LT(fine.max_px, own_fine.max_px + 2e-4) << hfov << " deg";
        EXPECT_LT(coarse.max_px, own_coarse.max_px + 0.01) << hfov << " deg";
        // Against the pinhole's own pixel centres the distorted lookup is far off at the edges.
        const LookupError pinhole = measure_lookup_error(p, cam, f, 1, 1);
        if (hfov > 10.0) {
            EXPECT_GT(pinhole.max_px, 5.0) << hfov << " deg";
        }
    }
}

TEST(LensGrid, TheSceneBuildsTheRemapPassOnlyForABackgroundThatCannotTakeIt) {
    const VideoFormat f = test::test_format(320, 180, true);
    RenderSettings r = default_render_settings();
    r.scene.effects = {Effect::lens_distortion};
    r.scene.lens_distortion = constant(-0.1, 0.02);
    const Panorama pano = make_builtin_panorama(1024);
    FieldCompositor grid(r, f, pano);
    EXPECT_TRUE(grid.set_pass_names().empty());
    ASSERT_NE(grid.background_source().lens_distortion(), nullptr);
    FieldCompositor remap(r, f, std::make_unique<testing::PinholeOnlyBackground>(pano));
    EXPECT_EQ(remap.set_pass_names(), std::vector<std::string>{"lens_distortion"});
    EXPECT_EQ(remap.background_source().lens_distortion(), nullptr);
    // The grid compositor's set is the distorted panorama; the remap's differs from it only where
    // the barrel reaches past the pinhole render (the corners, edge-repeated) and by resampling.
    const VideoField live = testing::grey_live_field(f, 1);
    VideoField out;
    cv::Mat matte;
    const tracking::CameraState cam = camera_with(55.0);
    grid.process(live, cam, out, matte);
    remap.process(live, cam, out, matte);
    Panorama direct = pano;
    direct.set_map_step(r.scene.background.map_step);
    direct.set_lens_distortion(*r.scene.lens_distortion);
    cv::Mat expected;
    direct.render_planar(cam, f, 1, expected);
    EXPECT_EQ(cv::norm(expected, grid.background(), cv::NORM_INF), 0.0);
    const cv::Rect centre(f.width / 4, f.field_height() / 4, f.width / 2, f.field_height() / 2);
    for (int c = 0; c < 3; ++c) {
        const cv::Rect roi = centre + cv::Point(c * f.width, 0);
        EXPECT_LT(cv::norm(grid.background()(roi), remap.background()(roi), cv::NORM_L1) / roi.area(), 0.01);
    }
    // Without the effect, neither.
    RenderSettings none = r;
    none.scene.effects.clear();
    FieldCompositor plain(none, f, pano);
    EXPECT_EQ(plain.background_source().lens_distortion(), nullptr);
    EXPECT_THROW(testing::PinholeOnlyBackground(pano).set_lens_distortion(constant(-0.1, 0.0)), std::logic_error);
}

// A picture of ramps (R = its column, G = its row: bilinear-exact) at the camera's own pose and
// lens.
cv::Mat ramp_picture(const VideoFormat& f) {
    cv::Mat m(f.height, f.width, CV_32FC3);
    for (int r = 0; r < f.height; ++r) {
        for (int x = 0; x < f.width; ++x) {
            m.at<cv::Vec3f>(r, x) = cv::Vec3f((x + 0.5f) / f.width, (r + 0.5f) / f.height, 0.5f);
        }
    }
    return m;
}

// Each output pixel of `background` (rendering the ramps from their own pose) must show the
// picture's texel the exact per-pixel map names; returns the worst distance (pixels).
double worst_against_exact_map(Background& background, const VideoFormat& f, const tracking::CameraState& cam,
                               const LensDistortionSettings& s) {
    cv::Mat out;
    std::vector<float> scratch;
    render_background_planar(background, cam, f, 0, out, scratch);
    LensDistortionPass exact(s, f);
    cv::Mat set(f.field_height(), 3 * f.width, CV_32FC1, cv::Scalar(0.5)), no_depth;
    exact.run(set, no_depth, cam, 0);
    double worst = 0.0, moved = 0.0;
    int checked = 0;
    for (int r = 0; r < f.height; ++r) {
        for (int x = 0; x < f.width; ++x) {
            const double ex = exact.map_x(0).at<float>(r, x), ey = exact.map_y(0).at<float>(r, x);
            if (ex < 0.0 || ex > f.width - 1.0 || ey < 0.0 || ey > f.height - 1.0) {
                continue;  // barrel: past the picture's edge
            }
            const double u = out.at<float>(r, x) * f.width - 0.5, v = out.at<float>(r, f.width + x) * f.height - 0.5;
            worst = std::max(worst, std::hypot(u - ex, v - ey));
            moved = std::max(moved, std::hypot(ex - x, ey - r));
            ++checked;
        }
    }
    EXPECT_GT(checked, f.width * f.height / 2);
    EXPECT_GT(moved, 3.0);  // the distortion is there to see
    return worst;
}

TEST(LensGrid, TheStillImageAndTheLightFieldShowTheirPicturesThroughTheExactMap) {
    const VideoFormat f = test::test_format(320, 180, false);
    const tracking::CameraState cam = camera_with(60.0);
    const LensDistortionSettings s = constant(-0.1, 0.02, 1);
    for (const int step : {1, 8}) {
        StillPhoto photo;
        photo.pose = cam.pose;
        photo.hfov = cam.hfov;
        photo.linear_rgb = ramp_picture(f);
        StillImage still(photo, step);
        still.set_lens_distortion(s);
        EXPECT_LT(worst_against_exact_map(still, f, cam, s), step == 1 ? 0.02 : 0.05) << "still, map_step " << step;
        // Two images of the ramps on a track through the camera; the camera at the first.
        std::vector<LightFieldImage> images(2);
        for (std::size_t i = 0; i < images.size(); ++i) {
            images[i].linear_rgb = photo.linear_rgb;
            images[i].pose = cam.pose;
            images[i].pose.position.x = static_cast<double>(i);
            images[i].hfov = cam.hfov;
        }
        LightField field(images, LightFieldInterpolation::nearest, step);
        field.set_lens_distortion(s);
        EXPECT_LT(worst_against_exact_map(field, f, cam, s), step == 1 ? 0.02 : 0.05)
            << "light field, map_step " << step;
    }
}

TEST(LensGrid, ASteadyLensInvertsOncePerParity) {
    const VideoFormat f = test::test_format(320, 180, true);
    LensDistortionSettings s = constant(-0.1, 0.0);
    s.hfov_tolerance_deg = 0.01;
    Panorama p = make_builtin_panorama(1024);
    p.set_lens_distortion(s);
    cv::Mat out;
    for (int n = 0; n < 6; ++n) {
        p.render_planar(camera_with(40.0 + 0.001 * n), f, n % 2, out);
    }
    EXPECT_EQ(p.lens_distortion()->builds(), 2u);
    p.render_planar(camera_with(40.1), f, 0, out);
    EXPECT_EQ(p.lens_distortion()->builds(), 3u);
    p.set_map_step(4);  // the governor's knob: a new grid
    p.render_planar(camera_with(40.1), f, 0, out);
    EXPECT_EQ(p.lens_distortion()->builds(), 4u);
}

}  // namespace
}  // namespace vset::render
