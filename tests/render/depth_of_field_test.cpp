#include "render/depth_of_field.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include <opencv2/imgproc.hpp>

#include "polygon_test_util.hpp"
#include "render/compositor.hpp"
#include "render/scene.hpp"
#include "view_helpers.hpp"

namespace vset::render {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// The field of view at which a 9.59 mm wide sensor sees through a 20 mm lens.
double hfov_of_20mm() {
    return 2.0 * std::atan(9.59 / 40.0);
}

tracking::CameraState camera_at(double hfov, double focus_m) {
    tracking::CameraState c;
    c.hfov = hfov;
    c.focus_m = focus_m;
    return c;
}

// A planar set with structure in every channel: checks of 6 px and a gradient, values in 0..1.
cv::Mat textured_set(const VideoFormat& f) {
    cv::Mat set(f.field_height(), 3 * f.width, CV_32FC1);
    for (int r = 0; r < set.rows; ++r) {
        for (int x = 0; x < f.width; ++x) {
            const bool check = ((x / 6) + (r / 6)) % 2 == 0;
            set.at<float>(r, x) = check ? 0.9f : 0.1f;
            set.at<float>(r, f.width + x) = static_cast<float>(x) / static_cast<float>(f.width);
            set.at<float>(r, 2 * f.width + x) = check ? 0.2f : 0.6f;
        }
    }
    return set;
}

TEST(DepthOfField, TheCircleOfConfusionIsTheThinLensFormula) {
    DepthOfFieldSettings s;
    s.f_number = 2.0;
    // Hand computed: f = 20 mm, N = 2, s = 3 m; c = f^2 |z - s| / (N z (s - f)) / 9.59 mm * 1920 px.
    EXPECT_NEAR(circle_of_confusion_px(s, hfov_of_20mm(), 3.0, 6.0, 1920), 6.7184077, 1e-5);
    EXPECT_NEAR(circle_of_confusion_px(s, hfov_of_20mm(), 3.0, 1.5, 1920), 13.4368155, 1e-5);
    EXPECT_NEAR(circle_of_confusion_px(s, hfov_of_20mm(), 3.0, kInf, 1920), 13.4368155, 1e-5);
    EXPECT_EQ(circle_of_confusion_px(s, hfov_of_20mm(), 3.0, 3.0, 1920), 0.0);
    // In pixels it scales with the raster's width.
    EXPECT_NEAR(circle_of_confusion_px(s, hfov_of_20mm(), 3.0, 6.0, 960), 6.7184077 / 2.0, 1e-5);
}

TEST(DepthOfField, FocusedAtInfinityTheFarSetIsSharpAndTheNearIsNot) {
    DepthOfFieldSettings s;
    EXPECT_NEAR(circle_of_confusion_px(s, hfov_of_20mm(), kInf, kInf, 1920), 0.0, 1e-12);
    EXPECT_NEAR(circle_of_confusion_px(s, hfov_of_20mm(), 1e9, kInf, 1920), 0.0, 1e-6);
    // f^2 / (N z) for a near point with the lens at infinity: 0.02^2 / (2.8 * 2) m.
    EXPECT_NEAR(circle_of_confusion_px(s, hfov_of_20mm(), kInf, 2.0, 1920), 0.0004 / 5.6 / 9.59e-3 * 1920, 1e-6);
}

TEST(DepthOfField, UnknownDepthIsNotBlurred) {
    DepthOfFieldSettings s;
    for (const double z : {0.0, -1.0, -kInf, std::nan("")}) {
        EXPECT_EQ(circle_of_confusion_px(s, hfov_of_20mm(), 3.0, z, 1920), 0.0) << z;
    }
    const BlurGeometry g = blur_geometry(s, camera_at(hfov_of_20mm(), 3.0), test::test_format(64, 36, false));
    EXPECT_EQ(g.sigma(std::nanf("")), 0.f);
    EXPECT_EQ(g.sigma(0.f), 0.f);
    EXPECT_EQ(g.sigma(-2.f), 0.f);
}

TEST(DepthOfField, TheIrisScalesTheBlurInverselyAtItsExtremes) {
    DepthOfFieldSettings wide, shut;
    wide.f_number = 0.7;
    shut.f_number = 64.0;
    const double a = circle_of_confusion_px(wide, hfov_of_20mm(), 3.0, 10.0, 1920);
    const double b = circle_of_confusion_px(shut, hfov_of_20mm(), 3.0, 10.0, 1920);
    EXPECT_NEAR(a / b, 64.0 / 0.7, 1e-9);
    // A focus nearer than the focal length is taken just beyond it: finite, large.
    const double near = circle_of_confusion_px(wide, hfov_of_20mm(), 0.001, kInf, 1920);
    EXPECT_TRUE(std::isfinite(near));
    EXPECT_GT(near, 1000.0);
    // The pass caps it.
    const BlurGeometry g = blur_geometry(wide, camera_at(hfov_of_20mm(), 0.001), test::test_format(1920, 1080, false));
    EXPECT_FLOAT_EQ(g.sigma(std::numeric_limits<float>::infinity()), static_cast<float>(wide.max_blur_px / 4.0));
}

TEST(DepthOfField, ASetInFocusIsUnchanged) {
    const VideoFormat f = test::test_format(160, 90, true);
    DepthOfFieldSettings s;
    s.focus_m = 4.0;
    DepthOfFieldPass pass(s, f);
    const cv::Mat original = textured_set(f);
    for (const double camera_focus : {0.0, 4.0}) {  // 0: the lens reports none, the fallback is used
        cv::Mat set = original.clone();
        cv::Mat depth(f.field_height(), f.width, CV_32FC1, cv::Scalar(4.0));
        pass.run(set, depth, camera_at(0.7, camera_focus), 0);
        EXPECT_EQ(cv::norm(set, original, cv::NORM_INF), 0.0);
        EXPECT_EQ(pass.last_levels_used(), 0);
    }
}

// Uniform depth (here a picture without geometry: no depth plane, everything at infinity) is one
// Gaussian of the thin lens's CoC / 4, computed here from the formula and blurred by OpenCV.
void expect_uniform_blur(int resolution, double tolerance_max, double tolerance_mean) {
    const VideoFormat f = test::test_format(320, 180, true);
    DepthOfFieldSettings s;
    s.f_number = 2.0;
    s.resolution = resolution;
    DepthOfFieldPass pass(s, f);
    cv::Mat set = textured_set(f);
    const cv::Mat original = set.clone();
    cv::Mat no_depth;
    const double hfov = hfov_of_20mm();
    pass.run(set, no_depth, camera_at(hfov, 0.5), 1);
    const double coc = (0.02 * 0.02 / (2.0 * (0.5 - 0.02))) / 9.59e-3 * 320.0;  // diameter, px
    const double sigma = coc / 4.0;
    ASSERT_LT(coc, s.max_blur_px);
    EXPECT_EQ(pass.last_levels_used(), 1);
    EXPECT_NEAR(pass.last_max_sigma(), sigma, 1e-4);
    for (int c = 0; c < 3; ++c) {
        const cv::Rect roi(c * f.width, 0, f.width, f.field_height());
        cv::Mat expected;
        // An interlaced field's rows are two frame rows apart: half the sigma in rows.
        // (A copy: OpenCV's filters read past an ROI's edges into the next channel.)
        cv::GaussianBlur(original(roi).clone(), expected, cv::Size(0, 0), sigma, sigma / 2.0, cv::BORDER_REPLICATE);
        const cv::Rect inner(12, 8, f.width - 24, f.field_height() - 16);
        const cv::Mat diff = cv::abs(set(roi)(inner) - expected(inner));
        double worst = 0.0;
        cv::minMaxLoc(diff, nullptr, &worst);
        EXPECT_LT(worst, tolerance_max) << "channel " << c;
        EXPECT_LT(cv::mean(diff)[0], tolerance_mean) << "channel " << c;
    }
}

TEST(DepthOfField, UniformDepthIsTheGaussianOfTheCircleOfConfusion) {
    expect_uniform_blur(1, 2e-6, 2e-7);
}

TEST(DepthOfField, AUniformFiniteDepthIsOneGaussianToo) {
    const VideoFormat f = test::test_format(320, 180, false);
    DepthOfFieldSettings s;
    s.f_number = 1.4;
    s.resolution = 1;
    DepthOfFieldPass pass(s, f);
    cv::Mat set = textured_set(f);
    const cv::Mat original = set.clone();
    cv::Mat depth(f.field_height(), f.width, CV_32FC1, cv::Scalar(0.8));
    pass.run(set, depth, camera_at(hfov_of_20mm(), 3.0), 0);
    // Nearer than the focus: c = f^2 (s - z) / (N z (s - f)).
    const double sigma = 0.02 * 0.02 * (3.0 - 0.8) / (1.4 * 0.8 * (3.0 - 0.02)) / 9.59e-3 * 320.0 / 4.0;
    EXPECT_NEAR(pass.last_max_sigma(), sigma, 1e-4);
    for (int c = 0; c < 3; ++c) {
        const cv::Rect roi(c * f.width, 0, f.width, f.field_height());
        cv::Mat expected;
        cv::GaussianBlur(original(roi).clone(), expected, cv::Size(0, 0), sigma, sigma, cv::BORDER_REPLICATE);
        EXPECT_LT(cv::norm(set(roi), expected, cv::NORM_INF), 2e-6) << c;
    }
}

TEST(DepthOfField, UniformDepthAtHalfResolutionIsCloseToIt) {
    expect_uniform_blur(2, 0.08, 0.01);
}

TEST(DepthOfField, ASharpObjectNeitherBleedsIntoTheBlurredSetNorIsWashedOver) {
    const VideoFormat f = test::test_format(200, 120, false);
    DepthOfFieldSettings s;
    s.f_number = 0.7;
    s.resolution = 1;
    DepthOfFieldPass pass(s, f);
    // Black far set, a white square in focus at 0.6 m in the middle.
    cv::Mat set(f.field_height(), 3 * f.width, CV_32FC1, cv::Scalar(0.0));
    cv::Mat depth(f.field_height(), f.width, CV_32FC1, cv::Scalar(std::numeric_limits<float>::infinity()));
    const cv::Rect square(80, 40, 40, 40);
    for (int c = 0; c < 3; ++c) {
        set(square + cv::Point(c * f.width, 0)).setTo(1.0);
    }
    depth(square).setTo(0.6);
    pass.run(set, depth, camera_at(hfov_of_20mm(), 0.6), 0);
    ASSERT_GT(pass.last_max_sigma(), 3.f);  // the far set is well blurred
    for (int c = 0; c < 3; ++c) {
        const cv::Mat inside = set(square + cv::Point(c * f.width, 0));
        double lo = 0.0;
        cv::minMaxLoc(inside, &lo, nullptr);
        EXPECT_EQ(lo, 1.0) << "the sharp square stays sharp to its edge";
        // Two pixels out from its edge the blurred black set is still black (a plain blur: ~0.3).
        EXPECT_LT(set.at<float>(60, c * f.width + 77), 0.02f);
        EXPECT_LT(set.at<float>(37, c * f.width + 100), 0.02f);
    }
}

TEST(DepthOfField, VaryingDepthFollowsThePerPixelReference) {
    const VideoFormat f = test::test_format(240, 135, true);
    DepthOfFieldSettings s;
    s.f_number = 0.7;
    s.resolution = 1;
    s.levels = 8;
    const cv::Mat original = textured_set(f);
    // A floor receding from 0.5 m (bottom) to 20 m (top), focused at 1 m.
    cv::Mat depth(f.field_height(), f.width, CV_32FC1);
    for (int r = 0; r < depth.rows; ++r) {
        depth.row(r).setTo(20.0 - 19.5 * r / (depth.rows - 1.0));
    }
    const tracking::CameraState cam = camera_at(hfov_of_20mm(), 1.0);
    const cv::Mat reference = reference_depth_of_field(s, f, cam, original, depth, 1);
    double err_levels[2] = {0.0, 0.0};
    for (const int levels : {2, 8}) {
        s.levels = levels;
        DepthOfFieldPass pass(s, f);
        cv::Mat set = original.clone();
        cv::Mat d = depth.clone();
        pass.run(set, d, cam, 0);
        const cv::Rect inner(10, 10, 3 * f.width - 20, f.field_height() - 20);
        err_levels[levels == 2 ? 0 : 1] = cv::mean(cv::abs(set(inner) - reference(inner)))[0];
    }
    const double blurred = cv::mean(cv::abs(original - reference))[0];
    EXPECT_LT(err_levels[1], 0.1 * blurred);  // much nearer the reference than the sharp set is
    EXPECT_LT(err_levels[1], err_levels[0]);  // more levels, nearer
}

TEST(DepthOfField, TheFirstFieldAllocatesAndTheNextDoNot) {
    const VideoFormat f = test::test_format(160, 90, false);
    DepthOfFieldPass pass(DepthOfFieldSettings{}, f);
    cv::Mat set = textured_set(f);
    // Varying depth: the pass swaps the set with its own buffer, two buffers take turns.
    cv::Mat depth(f.field_height(), f.width, CV_32FC1);
    for (int x = 0; x < f.width; ++x) {
        depth.col(x).setTo(0.5 + 0.1 * x);
    }
    pass.run(set, depth, camera_at(0.5, 1.0), 0);
    const float* first = set.ptr<float>();
    pass.run(set, depth, camera_at(0.5, 1.0), 0);
    const float* second = set.ptr<float>();
    pass.run(set, depth, camera_at(0.5, 1.0), 0);
    EXPECT_NE(first, second);
    EXPECT_EQ(set.ptr<float>(), first);
    EXPECT_EQ(pass.last_levels_used(), DepthOfFieldSettings{}.levels);
    // No depth (everything at infinity): blurred where it lies.
    cv::Mat no_depth;
    pass.run(set, no_depth, camera_at(0.5, 1.0), 0);
    EXPECT_EQ(set.ptr<float>(), first);
    EXPECT_EQ(pass.last_levels_used(), 1);
}

TEST(DepthOfField, ASceneAsksForTheEffectAndTheCompositorRendersDepthForIt) {
    const VideoFormat f = *find_format("720p59.94");
    RenderSettings r = default_render_settings();
    EXPECT_TRUE(build_set_passes(r.scene, f).empty());
    FieldCompositor plain(r, f, Panorama(cv::Mat(64, 128, CV_32FC3, cv::Scalar(0.2, 0.3, 0.4))));
    EXPECT_TRUE(plain.set_pass_names().empty());
    EXPECT_TRUE(plain.pass_names().empty());
    r.scene.effects = {Effect::depth_of_field};
    FieldCompositor comp(r, f, Panorama(cv::Mat(64, 128, CV_32FC3, cv::Scalar(0.2, 0.3, 0.4))));
    EXPECT_EQ(comp.set_pass_names(), std::vector<std::string>{"depth_of_field"});
    EXPECT_TRUE(comp.pass_names().empty());  // still the fused key-and-over
    ASSERT_TRUE(comp.set_passes()[0]->wants_set_depth());
}

// The compositor runs the scene's set passes on the rendered set before the key: its background()
// is the plain compositor's with the passes applied in order.
TEST(DepthOfField, TheCompositorRunsTheSetPassesOnTheRenderedSet) {
    const VideoFormat f = *find_format("720p59.94");
    cv::Mat tex(64, 128, CV_32FC3);
    cv::randu(tex, 0.0, 1.0);
    RenderSettings plain_settings = default_render_settings();
    FieldCompositor plain(plain_settings, f, Panorama(tex));
    RenderSettings r = plain_settings;
    r.scene.effects = {Effect::depth_of_field, Effect::lens_distortion};
    r.scene.depth_of_field.focus_m = 0.5;
    r.scene.lens_distortion = LensDistortionSettings{};
    r.scene.lens_distortion->points[0].k1 = -0.1;
    // A background that cannot take the distortion in its grid: the remap pass runs after the blur.
    FieldCompositor comp(r, f, std::make_unique<testing::PinholeOnlyBackground>(Panorama(tex)));
    ASSERT_EQ(comp.set_pass_names(), (std::vector<std::string>{"depth_of_field", "lens_distortion"}));
    VideoField live;
    live.image.create(f.width, f.field_height());
    live.image.y.setTo(16);
    live.image.cb.setTo(128);
    live.image.cr.setTo(128);
    VideoField out;
    cv::Mat matte;
    tracking::CameraState cam = camera_at(0.9, 0.0);
    plain.process(live, cam, out, matte);
    comp.process(live, cam, out, matte);
    cv::Mat expected = plain.background().clone();
    cv::Mat no_depth(f.field_height(), f.width, CV_32FC1, cv::Scalar(std::numeric_limits<float>::infinity()));
    for (const auto& pass : build_set_passes(r.scene, f)) {
        pass->run(expected, no_depth, cam, 0);
    }
    EXPECT_GT(cv::norm(expected, plain.background(), cv::NORM_INF), 0.05);
    EXPECT_LT(cv::norm(expected, comp.background(), cv::NORM_INF), 1e-6);
}

TEST(DepthOfField, TheQualityLadderGivesUpLevelsThenResolutionAndTheCompositorRebuildsThePass) {
    RenderSettings r = default_render_settings();
    r.scene.effects = {Effect::depth_of_field};
    const auto ladder = quality_ladder(r);
    // map_step 16, 32 and three depth-of-field rungs.
    ASSERT_EQ(ladder.size(), 6u);
    EXPECT_EQ(ladder[0].dof_levels, 3);
    EXPECT_EQ(ladder[0].dof_resolution, 2);
    EXPECT_EQ(ladder[1].name, "depth_of_field levels 2");
    EXPECT_EQ(ladder[1].dof_levels, 2);
    EXPECT_EQ(ladder[3].name, "depth_of_field resolution 1/4");
    EXPECT_EQ(ladder[3].dof_resolution, 4);
    EXPECT_EQ(ladder[5].dof_levels, 1);
    // A scene without the effect has none of its rungs.
    EXPECT_EQ(quality_ladder(default_render_settings()).size(), 3u);

    const VideoFormat f = *find_format("720p59.94");
    FieldCompositor comp(r, f, Panorama(cv::Mat(64, 128, CV_32FC3, cv::Scalar(0.2, 0.3, 0.4))));
    const SetPass* before = comp.set_passes()[0].get();
    comp.set_quality(ladder[0]);
    EXPECT_EQ(comp.set_passes()[0].get(), before);  // as configured: nothing rebuilt
    comp.set_quality(ladder[3]);
    const auto* pass = dynamic_cast<const DepthOfFieldPass*>(comp.set_passes()[0].get());
    ASSERT_NE(pass, nullptr);
    EXPECT_EQ(pass->settings().levels, 2);
    EXPECT_EQ(pass->settings().resolution, 4);
    comp.set_quality(ladder[0]);
    EXPECT_EQ(dynamic_cast<const DepthOfFieldPass*>(comp.set_passes()[0].get())->settings().levels, 3);
}

TEST(DepthOfField, SceneKeysAreReadAndBadOnesRefused) {
    const auto doc = config::Document::parse_string(
        "[scene]\neffects = [\"depth_of_field\"]\n[depth_of_field]\nf_number = 4.0\nsensor_width_mm = 23.5\n"
        "focus_m = 2.5\nmax_blur_px = 16\nlevels = 5\nresolution = 4\n",
        "dof.toml");
    config::Table root = doc->root();
    const Scene scene = scene_from(root, "", "dof");
    EXPECT_EQ(scene.effects, std::vector<Effect>{Effect::depth_of_field});
    EXPECT_EQ(scene.depth_of_field.f_number, 4.0);
    EXPECT_EQ(scene.depth_of_field.sensor_width_mm, 23.5);
    EXPECT_EQ(scene.depth_of_field.focus_m, 2.5);
    EXPECT_EQ(scene.depth_of_field.max_blur_px, 16.0);
    EXPECT_EQ(scene.depth_of_field.levels, 5);
    EXPECT_EQ(scene.depth_of_field.resolution, 4);
    const auto key_of = [](const char* text) {
        return test::config_error_key([&] {
            const auto d = config::Document::parse_string(text, "bad.toml");
            config::Table t = d->root();
            scene_from(t, "", "bad");
        });
    };
    EXPECT_EQ(key_of("[depth_of_field]\nresolution = 3\n"), "depth_of_field.resolution");
    EXPECT_EQ(key_of("[depth_of_field]\nf_number = 0.1\n"), "depth_of_field.f_number");
    EXPECT_EQ(key_of("[depth_of_field]\niris = 2\n"), "depth_of_field.iris");
}

}  // namespace
}  // namespace vset::render
