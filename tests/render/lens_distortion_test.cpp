#include "render/lens_distortion.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include <opencv2/calib3d.hpp>

#include "polygon_test_util.hpp"
#include "render/compositor.hpp"
#include "render/scene.hpp"

namespace vset::render {
namespace {

LensDistortionSettings constant(double k1, double k2, int map_step = 8) {
    LensDistortionSettings s;
    s.points = {DistortionPoint{0.0, k1, k2}};
    s.map_step = map_step;
    return s;
}

tracking::CameraState camera_with(double hfov) {
    tracking::CameraState c;
    c.hfov = hfov;
    return c;
}

// The undistorted (pinhole) field of a straight frame line v = v0 + slope (u - u0): a soft stripe
// 2 frame rows wide, in every channel; field row r of parity p is frame row 2r + p.
cv::Mat stripe_field(const VideoFormat& f, int parity, double v0, double slope) {
    cv::Mat set(f.field_height(), 3 * f.width, CV_32FC1);
    for (int r = 0; r < set.rows; ++r) {
        const double v = test::frame_v(f, parity, r) + 0.5;
        for (int x = 0; x < f.width; ++x) {
            const double line_v = v0 + slope * (x + 0.5 - 0.5 * f.width);
            const float value = static_cast<float>(std::exp(-0.5 * (v - line_v) * (v - line_v) / 4.0));
            for (int c = 0; c < 3; ++c) {
                set.at<float>(r, c * f.width + x) = value;
            }
        }
    }
    return set;
}

TEST(LensDistortion, ZeroCoefficientsAreTheIdentity) {
    const VideoFormat f = test::test_format(160, 90, true);
    LensDistortionPass pass(constant(0.0, 0.0), f);
    const cv::Mat original = stripe_field(f, 1, 40.0, 0.1);
    cv::Mat set = original.clone();
    cv::Mat depth(f.field_height(), f.width, CV_32FC1, cv::Scalar(3.0));
    pass.run(set, depth, camera_with(0.8), 1);
    EXPECT_EQ(cv::norm(set, original, cv::NORM_INF), 0.0);
    EXPECT_EQ(pass.pixels_outside(), 0);
}

// The distorted stripe's centre, column by column, against OpenCV's projectPoints of the straight
// line's points with the same K and coefficients.
void expect_line_matches_project_points(const VideoFormat& f, int parity, double k1, double k2, int map_step,
                                        double tolerance_px) {
    const double hfov = 0.9;
    LensDistortionPass pass(constant(k1, k2, map_step), f);
    const double v0 = 0.22 * f.height;  // a line well off the centre: it bends
    const double slope = 0.05;
    cv::Mat set = stripe_field(f, parity, v0, slope);
    cv::Mat no_depth;
    pass.run(set, no_depth, camera_with(hfov), parity);
    const tracking::Intrinsics k = test::intrinsics(f, camera_with(hfov));
    const cv::Matx33d K(k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0);
    std::vector<cv::Point3d> points;
    for (double u = -0.2 * f.width; u <= 1.2 * f.width; u += 0.25) {
        const double v = v0 + slope * (u - 0.5 * f.width);
        points.emplace_back((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
    }
    std::vector<cv::Point2d> image;
    cv::projectPoints(points, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K, cv::Vec4d(k1, k2, 0, 0), image);
    int checked = 0;
    double worst = 0.0;
    for (int x = f.width / 8; x < f.width - f.width / 8; x += 7) {
        const double u = x + 0.5;
        // The projected curve's v at this column: between the two projected points around u.
        double expected_v = -1.0;
        for (std::size_t i = 0; i + 1 < image.size(); ++i) {
            if (image[i].x <= u && image[i + 1].x > u) {
                const double t = (u - image[i].x) / (image[i + 1].x - image[i].x);
                expected_v = image[i].y + t * (image[i + 1].y - image[i].y);
            }
        }
        ASSERT_GT(expected_v, 0.0);
        // The stripe's centroid down this column, in frame rows.
        double sum = 0.0, moment = 0.0;
        for (int r = 0; r < set.rows; ++r) {
            const double w = set.at<float>(r, x);
            if (w > 0.05) {
                sum += w;
                moment += w * (test::frame_v(f, parity, r) + 0.5);
            }
        }
        ASSERT_GT(sum, 0.0);
        worst = std::max(worst, std::abs(moment / sum - expected_v));
        ++checked;
    }
    EXPECT_GT(checked, 10);
    EXPECT_LT(worst, tolerance_px);
}

TEST(LensDistortion, AStraightLineBendsAsProjectPointsSays) {
    // Barrel and pincushion, progressive and both fields of an interlaced frame.
    expect_line_matches_project_points(test::test_format(640, 360, false), 0, -0.12, 0.02, 8, 0.1);
    expect_line_matches_project_points(test::test_format(640, 360, false), 0, 0.08, 0.0, 1, 0.1);
    expect_line_matches_project_points(test::test_format(640, 360, true), 1, -0.12, 0.02, 8, 0.15);
    expect_line_matches_project_points(test::test_format(640, 360, true), 0, -0.12, 0.02, 8, 0.15);
}

TEST(LensDistortion, TheTableInterpolatesOverTheFieldOfView) {
    LensDistortionSettings s;
    s.points = {{10.0, -0.02, 0.0}, {40.0, -0.2, 0.05}};
    const auto [a1, a2] = s.coefficients(tracking::deg_to_rad(20.0));
    EXPECT_NEAR(a1, -0.02 + (-0.18) / 3.0, 1e-12);
    EXPECT_NEAR(a2, 0.05 / 3.0, 1e-12);
    EXPECT_EQ(s.coefficients(tracking::deg_to_rad(5.0)).first, -0.02);  // held beyond the ends
    EXPECT_EQ(s.coefficients(tracking::deg_to_rad(60.0)).first, -0.2);
    // The pass at 20 deg draws what constant coefficients of the interpolated values draw.
    const VideoFormat f = test::test_format(320, 180, false);
    LensDistortionPass table(s, f), fixed(constant(a1, a2), f);
    const cv::Mat original = stripe_field(f, 0, 30.0, 0.1);
    cv::Mat a = original.clone(), b = original.clone(), no_depth;
    table.run(a, no_depth, camera_with(tracking::deg_to_rad(20.0)), 0);
    fixed.run(b, no_depth, camera_with(tracking::deg_to_rad(20.0)), 0);
    EXPECT_GT(cv::norm(a, original, cv::NORM_INF), 0.01);
    EXPECT_LT(cv::norm(a, b, cv::NORM_INF), 1e-6);
}

TEST(LensDistortion, TheMapIsRebuiltOnlyWhenTheFieldOfViewMoves) {
    const VideoFormat f = test::test_format(160, 90, true);
    LensDistortionSettings s = constant(-0.1, 0.0);
    s.hfov_tolerance_deg = 0.01;
    LensDistortionPass pass(s, f);
    cv::Mat set = stripe_field(f, 0, 30.0, 0.0), no_depth;
    pass.run(set, no_depth, camera_with(0.8), 0);
    pass.run(set, no_depth, camera_with(0.8), 1);  // the other field's own map
    pass.run(set, no_depth, camera_with(0.8 + tracking::deg_to_rad(0.005)), 0);
    EXPECT_EQ(pass.maps_built(), 2u);
    pass.run(set, no_depth, camera_with(0.8 + tracking::deg_to_rad(0.02)), 0);
    EXPECT_EQ(pass.maps_built(), 3u);
}

TEST(LensDistortion, BarrelDistortionReachesPastThePinholeRenderAndSaysHowFar) {
    const VideoFormat f = test::test_format(320, 180, false);
    cv::Mat no_depth;
    LensDistortionPass barrel(constant(-0.2, 0.0), f), pincushion(constant(0.2, 0.0), f);
    cv::Mat a = stripe_field(f, 0, 30.0, 0.0), b = a.clone();
    barrel.run(a, no_depth, camera_with(1.0), 0);
    pincushion.run(b, no_depth, camera_with(1.0), 0);
    EXPECT_GT(barrel.pixels_outside(), 0);  // the corners, edge-clamped
    EXPECT_EQ(pincushion.pixels_outside(), 0);
    // The corner's source lies outside; the centre's is the centre.
    EXPECT_LT(barrel.map_x(0).at<float>(0, 0), -0.5f);
    EXPECT_NEAR(barrel.map_x(0).at<float>(90, 160), 160.0f, 0.05f);
}

TEST(LensDistortion, TheDepthMovesWithTheSet) {
    const VideoFormat f = test::test_format(160, 90, false);
    LensDistortionPass pass(constant(0.3, 0.0), f);
    cv::Mat set(f.field_height(), 3 * f.width, CV_32FC1, cv::Scalar(0.5));
    cv::Mat depth(f.field_height(), f.width, CV_32FC1);
    for (int x = 0; x < f.width; ++x) {
        depth.col(x).setTo(static_cast<double>(x));
    }
    pass.run(set, depth, camera_with(1.2), 0);
    // Pincushion pulls the corner's source inwards: its depth is that of a nearer column.
    EXPECT_GT(depth.at<float>(0, 0), 2.0f);
    EXPECT_NEAR(depth.at<float>(45, 80), 80.0f, 1.0f);
}

TEST(LensDistortion, AFoldingLensIsRefusedAtConfigTimeAndLeftAloneAtRunTime) {
    // r (1 + k1 r^2) peaks at r = 1 / sqrt(-3 k1): 1.217 for k1 = -0.1, 0.544 for k1 = -0.5.
    EXPECT_TRUE(distortion_is_fold_free(-0.1, 0.0, 1.2));
    EXPECT_FALSE(distortion_is_fold_free(-0.1, 0.0, 1.23));
    EXPECT_FALSE(distortion_is_fold_free(-0.5, 0.0, 0.6));
    EXPECT_TRUE(distortion_is_fold_free(0.5, 0.3, 5.0));  // pincushion never folds
    const auto error = [](const char* text) {
        std::string message;
        const std::string key = test::config_error_key([&] {
            const auto d = config::Document::parse_string(text, "lens.toml");
            config::Table t = d->root();
            scene_from(t, "", "lens");
        });
        return key;
    };
    EXPECT_EQ(error("[lens_distortion]\nk1 = -1.5\n"), "lens_distortion.k1");
    EXPECT_EQ(error("[lens_distortion]\nk1 = -0.3\nk2 = -0.5\n"), "lens_distortion.k2");
    EXPECT_EQ(error("[lens_distortion]\n[[lens_distortion.point]]\nhfov_deg = 20\nk1 = -0.1\n"
                    "[[lens_distortion.point]]\nhfov_deg = 10\nk1 = -0.1\n"),
              "lens_distortion.point[1].hfov_deg");
    EXPECT_EQ(error("[lens_distortion]\nk1 = 0.1\n[[lens_distortion.point]]\nhfov_deg = 20\n"), "lens_distortion.k1");
    EXPECT_EQ(error("[scene]\neffects = [\"lens_distortion\"]\n"), "lens_distortion");
    // The message says what is wrong.
    try {
        const auto d = config::Document::parse_string("[lens_distortion]\nk1 = -1.5\n", "lens.toml");
        config::Table t = d->root();
        scene_from(t, "", "lens");
        FAIL();
    } catch (const config::ConfigError& e) {
        EXPECT_NE(std::string(e.what()).find("fold"), std::string::npos) << e.what();
    }
    // A field wider than the table was checked for: the corners past the fold are held there and
    // counted (render/lens_grid.hpp), the rest distorted.
    const VideoFormat f = test::test_format(160, 90, false);
    LensDistortionPass pass(constant(-0.3, 0.0), f);
    const cv::Mat original = stripe_field(f, 0, 30.0, 0.0);
    cv::Mat set = original.clone(), no_depth;
    pass.run(set, no_depth, camera_with(tracking::deg_to_rad(150.0)), 0);
    EXPECT_EQ(pass.grid().fields_clamped(), 1u);
    EXPECT_GT(pass.grid().nodes_clamped(), 0);
    EXPECT_NE(pass.status().find("fold"), std::string::npos) << pass.status();
    EXPECT_GT(cv::norm(set, original, cv::NORM_INF), 0.01);
    EXPECT_TRUE(cv::checkRange(set));
}

TEST(LensDistortion, ASceneWithATableBuildsThePass) {
    const auto doc = config::Document::parse_string(
        "[scene]\neffects = [\"lens_distortion\", \"depth_of_field\"]\n[lens_distortion]\nmap_step = 4\n"
        "[[lens_distortion.point]]\nhfov_deg = 8\nk1 = 0.01\n[[lens_distortion.point]]\nhfov_deg = 55\n"
        "k1 = -0.09\nk2 = 0.012\n",
        "lens.toml");
    config::Table root = doc->root();
    const Scene scene = scene_from(root, "", "lens");
    EXPECT_EQ(scene.effects, (std::vector<Effect>{Effect::depth_of_field, Effect::lens_distortion}));
    ASSERT_TRUE(scene.lens_distortion.has_value());
    EXPECT_EQ(scene.lens_distortion->points.size(), 2u);
    EXPECT_EQ(scene.lens_distortion->map_step, 4);
    EXPECT_EQ(scene.lens_distortion->points[1].k2, 0.012);
    const SetPasses passes = build_set_passes(scene, test::test_format(64, 36, false));
    ASSERT_EQ(passes.size(), 2u);
    EXPECT_EQ(passes[0]->name(), "depth_of_field");
    EXPECT_EQ(passes[1]->name(), "lens_distortion");
    EXPECT_FALSE(passes[1]->wants_set_depth());
}

TEST(LensDistortion, TheExampleSceneDocumentsItsKeys) {
    const Scene s = load_scene(std::string(VSET_SOURCE_DIR) + "/config/scenes/example.toml");
    ASSERT_TRUE(s.lens_distortion.has_value());
    EXPECT_EQ(s.lens_distortion->points[0].k1, -0.05);
    EXPECT_EQ(s.depth_of_field.f_number, 2.8);
    EXPECT_FALSE(s.wants(Effect::lens_distortion));
}

}  // namespace
}  // namespace vset::render
