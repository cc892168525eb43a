#include "render/shadow_modes.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <glm/geometric.hpp>

#include "polygon_test_util.hpp"
#include "render/pipeline.hpp"
#include "render/scene.hpp"
#include "render/shadow.hpp"
#include "sim/synthetic_set.hpp"
#include "tests/support/temp_dir.hpp"

namespace vset::render {
namespace {

// The angle between two directions, degrees.
double angle_deg(const glm::dvec3& a, const glm::dvec3& b) {
    return tracking::rad_to_deg(std::acos(std::clamp(glm::dot(glm::normalize(a), glm::normalize(b)), -1.0, 1.0)));
}

double elevation_deg(const glm::dvec3& d) {
    return tracking::rad_to_deg(std::asin(-glm::normalize(d).z));
}

double azimuth_deg(const glm::dvec3& d) {
    return tracking::rad_to_deg(std::atan2(d.x, d.y));
}

TEST(CylinderHit, SideTopAndMiss) {
    const TestCylinder c{{0.0, 3.0}, 0.5, 2.0};
    EXPECT_NEAR(cylinder_hit(c, {0.0, 0.0, 1.0}, {0.0, 1.0, 0.0}), 2.5, 1e-12);   // the side
    EXPECT_NEAR(cylinder_hit(c, {0.0, 3.0, 5.0}, {0.0, 0.0, -1.0}), 3.0, 1e-12);  // the top
    EXPECT_TRUE(std::isinf(cylinder_hit(c, {0.0, 0.0, 2.5}, {0.0, 1.0, 0.0})));   // above it
    EXPECT_TRUE(std::isinf(cylinder_hit(c, {0.0, 0.0, 1.0}, {0.0, -1.0, 0.0})));  // behind the origin
    EXPECT_TRUE(std::isinf(cylinder_hit(c, {1.0, 0.0, 1.0}, {0.0, 1.0, 0.0})));   // beside it
}

// The estimates against the synthetic set's lights, in memory (linear) and through the 8-bit
// files vset-sim writes.
void expect_matches_truth(const std::vector<ShadowModeEstimate>& estimates, const sim::StillCapture& capture,
                          const char* what) {
    ASSERT_EQ(estimates.size(), capture.lights.size());
    for (std::size_t i = 0; i < estimates.size(); ++i) {
        const ShadowModeEstimate& e = estimates[i];
        const glm::dvec3 truth = capture.lights[i].direction;
        ASSERT_TRUE(e.visible) << what << " mode " << i << ": " << e.problem;
        EXPECT_FALSE(e.clipped) << what << " mode " << i;
        // Direction on the floor within 2 degrees, elevation within 3, strength within 0.03.
        EXPECT_NEAR(azimuth_deg(e.light_direction), azimuth_deg(truth), 2.0) << what << " mode " << i;
        EXPECT_NEAR(elevation_deg(e.light_direction), elevation_deg(truth), 3.0) << what << " mode " << i;
        EXPECT_LT(angle_deg(e.light_direction, truth), 3.5) << what << " mode " << i;
        EXPECT_NEAR(e.strength, capture.lights[i].strength, 0.03) << what << " mode " << i;
        EXPECT_GT(e.shadowed_pixels, 200) << what << " mode " << i;
        // The attenuation map: the strength's complement in the shadow, 1 elsewhere.
        double lo = 1.0;
        double hi = 0.0;
        cv::minMaxLoc(e.attenuation, &lo, &hi);
        EXPECT_NEAR(lo, 1.0 - capture.lights[i].strength, 0.05) << what;
        EXPECT_DOUBLE_EQ(hi, 1.0) << what;
    }
}

TEST(ShadowModes, EstimatesMatchTheSyntheticLights) {
    sim::StillCapture capture;
    capture.width = 320;
    capture.height = 180;
    const sim::StillCaptureImages images = sim::capture_still_images(sim::SyntheticSet{}, capture);
    std::vector<ShadowModeEstimate> estimates;
    for (const cv::Mat& with : images.with_object) {
        estimates.push_back(estimate_shadow_mode(images.still.linear_rgb, with, images.still.pose, images.still.hfov,
                                                 capture.cylinder));
    }
    expect_matches_truth(estimates, capture, "linear");
}

TEST(ShadowModes, TheCaptureWritesFilesTheSceneReads) {
    sim::StillCapture capture;
    capture.width = 320;
    capture.height = 180;
    const std::filesystem::path dir = test_support::process_temp_dir("vset_still_capture_test");
    std::filesystem::remove_all(dir);
    const std::vector<ShadowModeEstimate> estimates = sim::capture_still(sim::SyntheticSet{}, capture, dir.string());
    expect_matches_truth(estimates, capture, "8-bit files");
    for (const char* f : {"still.png", "index.toml", "object_000.png", "object_001.png", "modes.toml",
                          "attenuation_000.png", "attenuation_001.png"}) {
        EXPECT_TRUE(std::filesystem::is_regular_file(dir / f)) << f;
    }
    const std::vector<ShadowModeLight> modes = read_shadow_modes((dir / "modes.toml").string());
    ASSERT_EQ(modes.size(), 2u);
    EXPECT_LT(angle_deg(modes[0].light_direction, estimates[0].light_direction), 1e-6);
    EXPECT_NEAR(modes[1].strength, estimates[1].strength, 1e-6);
    EXPECT_EQ(modes[0].attenuation, (dir / "attenuation_000.png").lexically_normal().string());

    // A still-image scene with its captured modes: both lights, the shared keys from [shadow].
    std::ofstream(dir / "scene.toml") << "[scene]\neffects = [\"shadow\"]\n"
                                         "[background]\ntype = \"still\"\nstill = \"index.toml\"\ndepth_m = 3.5\n"
                                         "[shadow]\nmodes = \"modes.toml\"\nsoftness = 0.1\n";
    const Scene scene = load_scene((dir / "scene.toml").string());
    ASSERT_EQ(scene.shadow_modes.size(), 2u);
    ASSERT_TRUE(scene.shadow.has_value());
    EXPECT_LT(angle_deg(scene.shadow->light_direction, estimates[0].light_direction), 1e-6);
    EXPECT_NEAR(scene.shadow_modes[1].strength, estimates[1].strength, 1e-6);
    EXPECT_DOUBLE_EQ(scene.shadow_modes[1].softness, 0.1);
    const RowPasses passes = build_row_passes(scene, test::test_format(64, 36, false));
    ASSERT_EQ(passes.size(), 1u);
    const auto* multi = dynamic_cast<const ShadowModesPass*>(passes[0].get());
    ASSERT_NE(multi, nullptr);
    EXPECT_EQ(multi->modes().size(), 2u);
    EXPECT_NE(multi->describe().find("2 captured modes"), std::string::npos);
    std::filesystem::remove_all(dir);
}

TEST(ShadowModes, IdenticalImagesShowNoShadowAndNoNaN) {
    sim::StillCapture capture;
    capture.width = 96;
    capture.height = 54;
    const sim::StillCaptureImages images = sim::capture_still_images(sim::SyntheticSet{}, capture);
    const ShadowModeEstimate e = estimate_shadow_mode(images.still.linear_rgb, images.still.linear_rgb,
                                                      images.still.pose, images.still.hfov, capture.cylinder);
    EXPECT_FALSE(e.visible);
    EXPECT_NE(e.problem.find("no shadow visible"), std::string::npos) << e.problem;
    EXPECT_EQ(e.shadowed_pixels, 0);
    EXPECT_EQ(e.strength, 0.0);
    EXPECT_TRUE(std::isfinite(e.light_direction.x + e.light_direction.y + e.light_direction.z));
    double lo = 0.0;
    double hi = 0.0;
    cv::minMaxLoc(e.attenuation, &lo, &hi);
    EXPECT_EQ(lo, 1.0);  // all 1
    EXPECT_EQ(hi, 1.0);
    // Written: a comment saying why, and a modes file with nothing in it is refused by the reader.
    const std::filesystem::path dir = test_support::process_temp_dir("vset_no_shadow_test");
    std::filesystem::create_directories(dir);
    write_shadow_modes((dir / "modes.toml").string(), {e});
    try {
        read_shadow_modes((dir / "modes.toml").string());
        ADD_FAILURE() << "an empty modes file was accepted";
    } catch (const config::ConfigError& err) {
        EXPECT_EQ(err.key, "mode");
        EXPECT_NE(std::string(err.what()).find("modes.toml"), std::string::npos);
    }
    std::filesystem::remove_all(dir);
}

TEST(ShadowModes, AShadowOutOfViewIsReportedNotInvented) {
    // The light in front of the object: its shadow falls away from the camera, behind the
    // cylinder and off the bottom of a photo tilted up.
    sim::StillCapture capture;
    capture.width = 160;
    capture.height = 90;
    capture.tilt_deg = 10.0;
    capture.lights = {{{0.0, 1.0, -1.0}, 0.6}};
    const sim::StillCaptureImages images = sim::capture_still_images(sim::SyntheticSet{}, capture);
    const ShadowModeEstimate e = estimate_shadow_mode(images.still.linear_rgb, images.with_object[0], images.still.pose,
                                                      images.still.hfov, capture.cylinder);
    EXPECT_FALSE(e.visible);
    EXPECT_FALSE(e.problem.empty());
    EXPECT_TRUE(std::isfinite(e.strength));
}

TEST(ShadowModes, BadInputIsAClearError) {
    const cv::Mat a(36, 64, CV_32FC3, cv::Scalar(0.5, 0.5, 0.5));
    const cv::Mat b(36, 63, CV_32FC3, cv::Scalar(0.5, 0.5, 0.5));
    const tracking::Pose pose;
    try {
        estimate_shadow_mode(a, b, pose, 1.0, TestCylinder{});
        ADD_FAILURE() << "mismatched sizes accepted";
    } catch (const std::invalid_argument& e) {
        EXPECT_NE(std::string(e.what()).find("64 x 36"), std::string::npos) << e.what();
        EXPECT_NE(std::string(e.what()).find("63 x 36"), std::string::npos) << e.what();
    }
    EXPECT_THROW(estimate_shadow_mode(a, cv::Mat(), pose, 1.0, TestCylinder{}), std::invalid_argument);
    EXPECT_THROW(estimate_shadow_mode(a, cv::Mat(36, 64, CV_8UC3), pose, 1.0, TestCylinder{}), std::invalid_argument);
    EXPECT_THROW(estimate_shadow_mode(a, a, pose, 1.0, TestCylinder{{0.0, 3.0}, 0.0, 1.0}), std::invalid_argument);
    EXPECT_THROW(estimate_shadow_mode(a, a, pose, 1.0, TestCylinder{}, 0.0), std::invalid_argument);
}

TEST(ShadowModes, EstimatingFromFilesNamesTheImageThatDoesNotFit) {
    sim::StillCapture capture;
    capture.width = 64;
    capture.height = 36;
    const std::filesystem::path dir = test_support::process_temp_dir("vset_modes_files_test");
    std::filesystem::remove_all(dir);
    sim::capture_still(sim::SyntheticSet{}, capture, dir.string());
    cv::imwrite((dir / "small.png").string(), cv::Mat(10, 10, CV_8UC3, cv::Scalar(0, 0, 0)));
    const std::string index = (dir / "index.toml").string();
    const std::string out = (dir / "new" / "modes.toml").string();  // the folder is created
    EXPECT_EQ(estimate_shadow_modes(index, {(dir / "object_000.png").string()}, capture.cylinder, out).size(), 1u);
    EXPECT_TRUE(std::filesystem::is_regular_file(dir / "new" / "attenuation_000.png"));
    try {
        estimate_shadow_modes(index, {(dir / "small.png").string()}, capture.cylinder, out);
        ADD_FAILURE() << "a 10 x 10 image against a 64 x 36 still was accepted";
    } catch (const std::runtime_error& e) {
        EXPECT_NE(std::string(e.what()).find("small.png"), std::string::npos) << e.what();
        EXPECT_NE(std::string(e.what()).find("10 x 10"), std::string::npos) << e.what();
    }
    EXPECT_THROW(estimate_shadow_modes(index, {(dir / "gone.png").string()}, capture.cylinder, out),
                 std::runtime_error);
    std::filesystem::remove_all(dir);
}

TEST(ShadowModes, ABrokenModesFileNamesFileAndKey) {
    const std::filesystem::path dir = test_support::process_temp_dir("vset_modes_file_test");
    std::filesystem::create_directories(dir);
    const auto key = [&](const std::string& text) {
        std::ofstream(dir / "modes.toml") << text;
        try {
            read_shadow_modes((dir / "modes.toml").string());
        } catch (const config::ConfigError& e) {
            EXPECT_NE(std::string(e.what()).find("modes.toml"), std::string::npos) << e.what();
            return e.key;
        }
        return std::string("(no error)");
    };
    EXPECT_EQ(key("[[mode]]\nlight_direction = [0, -1, -1]\nstrength = 0.5\n"), "(no error)");
    EXPECT_EQ(key("[[mode]]\nstrength = 0.5\n"), "mode[0].light_direction");
    EXPECT_EQ(key("[[mode]]\nlight_direction = [0, -1, 1]\nstrength = 0.5\n"), "mode[0].light_direction");
    EXPECT_EQ(key("[[mode]]\nlight_direction = [0, -1, -1]\n"), "mode[0].strength");
    EXPECT_EQ(key("[[mode]]\nlight_direction = [0, -1, -1]\nstrength = 1.5\n"), "mode[0].strength");
    EXPECT_EQ(key("[[mode]]\nlight_direction = [0, -1, -1]\nstrength = 0.5\nattenuation = \"gone.png\"\n"),
              "mode[0].attenuation");
    EXPECT_EQ(key("[[mode]]\nlight_direction = [0, -1, -1]\nstrength = 0.5\nlight = 1\n"), "mode[0].light");
    // The scene: modes or a light, not both; a missing modes file is named at the scene's key.
    std::ofstream(dir / "modes.toml") << "[[mode]]\nlight_direction = [0, -1, -1]\nstrength = 0.5\n";
    const auto scene_key = [&](const std::string& shadow) {
        std::ofstream(dir / "scene.toml") << "[shadow]\n" << shadow;
        return test::config_error_key([&] { load_scene((dir / "scene.toml").string()); });
    };
    EXPECT_EQ(scene_key("modes = \"modes.toml\"\n"), "(no error)");
    EXPECT_EQ(scene_key("modes = \"modes.toml\"\nstrength = 0.4\n"), "shadow.strength");
    EXPECT_EQ(scene_key("modes = \"modes.toml\"\nlight_direction = [0, 0, -1]\n"), "shadow.light_direction");
    EXPECT_EQ(scene_key("modes = \"missing.toml\"\n"), "shadow.modes");
    EXPECT_EQ(scene_key("modes = \"\"\n"), "shadow.modes");
    std::filesystem::remove_all(dir);
}

TEST(ShadowModes, OneModeIsThePlainShadowPassAndTwoAreAppliedInTurn) {
    const std::filesystem::path dir = test_support::process_temp_dir("vset_modes_pass_test");
    std::filesystem::create_directories(dir);
    std::ofstream(dir / "one.toml") << "[[mode]]\nlight_direction = [0.3, -1, -1.2]\nstrength = 0.6\n";
    std::ofstream(dir / "two.toml") << "[[mode]]\nlight_direction = [0.3, -1, -1.2]\nstrength = 0.6\n"
                                       "[[mode]]\nlight_direction = [-0.5, -0.6, -1.5]\nstrength = 0.3\n";
    std::ofstream(dir / "one_scene.toml") << "[scene]\neffects = [\"shadow\"]\n[shadow]\nmodes = \"one.toml\"\n";
    std::ofstream(dir / "two_scene.toml") << "[scene]\neffects = [\"shadow\"]\n[shadow]\nmodes = \"two.toml\"\n";
    const VideoFormat format = test::test_format(96, 54, false);
    const Scene one = load_scene((dir / "one_scene.toml").string());
    const Scene two = load_scene((dir / "two_scene.toml").string());
    const RowPasses one_passes = build_row_passes(one, format);
    ASSERT_NE(dynamic_cast<const ShadowPass*>(one_passes[0].get()), nullptr);
    RowPasses two_passes = build_row_passes(two, format);
    auto* multi = dynamic_cast<ShadowModesPass*>(two_passes[0].get());
    ASSERT_NE(multi, nullptr);

    // The talent's matte, cast by each mode's own ShadowPass and by the pair.
    const tracking::CameraState cam = test::look_at({0.0, -1.0, 1.6}, {0.0, 3.5, 1.0}, tracking::deg_to_rad(60.0));
    cv::Mat matte(format.field_height(), format.width, CV_8UC1, cv::Scalar(0));
    cv::rectangle(matte, cv::Rect(40, 10, 16, 40), cv::Scalar(255), cv::FILLED);
    const cv::Mat no_foreground;
    const PreviousField previous{matte, no_foreground, 0};
    ShadowPass first(two.shadow_modes[0], two.talent, format);
    ShadowPass second(two.shadow_modes[1], two.talent, format);
    for (int field = 0; field < 2; ++field) {  // the first field only keeps the matte
        first.begin_field(cam, 0, previous);
        second.begin_field(cam, 0, previous);
        multi->begin_field(cam, 0, previous);
    }
    ASSERT_TRUE(first.active());
    ASSERT_TRUE(second.active());
    const int w = format.width;
    double darkest = 1.0;
    for (int r = 0; r < format.field_height(); ++r) {
        std::vector<float> a(7 * static_cast<std::size_t>(w), 0.f);
        std::fill(a.begin() + 4 * w, a.end(), 1.f);  // a white background, no foreground
        std::vector<float> b = a;
        const auto row = [&](std::vector<float>& v) {
            return KeyedRow{r,
                            w,
                            v.data(),
                            v.data() + w,
                            v.data() + 2 * w,
                            v.data() + 3 * w,
                            v.data() + 4 * w,
                            v.data() + 5 * w,
                            v.data() + 6 * w};
        };
        first.run(row(a));
        second.run(row(a));
        multi->run(row(b));
        for (int i = 4 * w; i < 7 * w; ++i) {
            ASSERT_EQ(a[static_cast<std::size_t>(i)], b[static_cast<std::size_t>(i)]) << "row " << r;
            darkest = std::min(darkest, static_cast<double>(b[static_cast<std::size_t>(i)]));
        }
    }
    EXPECT_LT(darkest, 0.75);  // some shadow was applied
    std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace vset::render
