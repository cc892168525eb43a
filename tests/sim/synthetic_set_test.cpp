#include "sim/synthetic_set.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "config/reader.hpp"
#include "render/light_field.hpp"
#include "tests/support/temp_dir.hpp"

namespace vset::sim {
namespace {

TEST(SyntheticSet, AnImageIsTheRadianceAlongEachPixelsRay) {
    const SyntheticSet set;
    tracking::Pose pose;
    pose.position = {0.4, -0.5, 1.4};
    pose.orientation = tracking::orientation_from_ptr({0.3, -0.1, 0.05});
    const double hfov = 1.1;
    const cv::Mat image = set.render_image(pose, hfov, 40, 24);
    ASSERT_EQ(image.type(), CV_32FC3);
    const tracking::Intrinsics k = tracking::Intrinsics::from_hfov(hfov, 40, 24);
    for (const auto& [col, row] : {std::pair{0, 0}, std::pair{39, 23}, std::pair{17, 9}, std::pair{5, 20}}) {
        // The ray through the pixel centre, by the tracking module's own formula.
        const glm::dvec3 d = tracking::ray_direction(k, pose.orientation, col + 0.5, row + 0.5);
        const glm::vec3 expected = set.radiance(pose.position, d);
        const auto got = image.at<cv::Vec3f>(row, col);
        for (int c = 0; c < 3; ++c) {
            EXPECT_NEAR(got[c], expected[c], 1e-5) << col << ", " << row;
        }
    }
}

TEST(SyntheticSet, NearerSurfacesHideFartherOnesAndEveryRayIsFinite) {
    const SyntheticSet set;
    const glm::dvec3 eye{-1.1, 0.0, 0.5};
    // Straight ahead: the first box's front face (y = 2) stands between the eye and the back wall;
    // from just above the box, the ray reaches the wall.
    const glm::vec3 box = set.radiance(eye, {0.0, 1.0, 0.0});
    const glm::vec3 wall = set.radiance({-1.1, 0.0, 1.2}, {0.0, 1.0, 0.0});
    EXPECT_GT(glm::length(box - wall), 0.05f);
    // The first box is orange.
    EXPECT_GT(box.r, box.b);
    for (const glm::dvec3 d :
         {glm::dvec3{0, 0, -1}, glm::dvec3{0, 0, 1}, glm::dvec3{1, 0, 0}, glm::dvec3{0, -1, 0}, glm::dvec3{0, 0, 0}}) {
        const glm::vec3 v = set.radiance(eye, d);
        EXPECT_TRUE(std::isfinite(v.r) && std::isfinite(v.g) && std::isfinite(v.b));
        EXPECT_GE(std::min({v.r, v.g, v.b}), 0.f);
    }
}

TEST(SyntheticSet, CaptureSettingsAreChecked) {
    const auto parse = [](const std::string& text) {
        const auto doc = config::Document::parse_string(text, "sim.toml");
        config::Table root = doc->root();
        return light_field_capture_from(root);
    };
    const LightFieldCapture c = parse("start = [-1, 0, 1.5]\nend = [1, 0.5, 1.5]\nimages = 5\nwidth = 64\n");
    EXPECT_EQ(c.images, 5);
    EXPECT_EQ(c.width, 64);
    EXPECT_DOUBLE_EQ(c.end.y, 0.5);
    try {
        parse("start = [-1, 0, 1.5]\nend = [1, 0, 1.6]\n");
        FAIL() << "accepted a sloping track";
    } catch (const config::ConfigError& e) {
        EXPECT_EQ(e.key, "end") << e.what();
    }
    EXPECT_THROW(parse("images = 1\n"), config::ConfigError);
    EXPECT_THROW(parse("start = [0, 0, 1.5]\nend = [0, 0, 1.5]\n"), config::ConfigError);
    EXPECT_THROW(parse("fov = 90\n"), config::ConfigError);
}

TEST(SyntheticSet, StillCaptureSettingsAreChecked) {
    const auto parse = [](const std::string& text) {
        const auto doc = config::Document::parse_string(text, "sim.toml");
        config::Table root = doc->root();
        return still_capture_from(root);
    };
    const auto key = [&](const std::string& text) {
        try {
            parse(text);
        } catch (const config::ConfigError& e) {
            return e.key;
        }
        return std::string("(no error)");
    };
    const StillCapture c = parse(
        "width = 64\nheight = 36\ncylinder = [0.5, 3.0]\n"
        "[[light]]\ndirection = [0, -1, -1]\nstrength = 0.4\n");
    EXPECT_EQ(c.width, 64);
    EXPECT_DOUBLE_EQ(c.cylinder.base.x, 0.5);
    ASSERT_EQ(c.lights.size(), 1u);
    EXPECT_DOUBLE_EQ(c.lights[0].strength, 0.4);
    EXPECT_EQ(parse("").lights.size(), 2u);  // the defaults
    EXPECT_EQ(key("position = [0, 0, 4]\n"), "position");
    EXPECT_EQ(key("[[light]]\ndirection = [0, -1, 1]\n"), "light[0].direction");
    EXPECT_EQ(key("[[light]]\ndirection = [0, -1, -1]\nstrength = 2\n"), "light[0].strength");
    EXPECT_EQ(key("cylinder_radius_m = 0\n"), "cylinder_radius_m");
    EXPECT_EQ(key("fov = 90\n"), "fov");
}

TEST(SyntheticSet, TheTestObjectHidesWhatIsBehindItAndShadowsWhereItsLightIsBlocked) {
    const SyntheticSet set;
    TestObjectLight object;
    object.cylinder = {{0.0, 3.5}, 0.2, 1.8};
    object.light_direction = glm::normalize(glm::dvec3(0.0, -1.0, -1.0));  // 45 degrees, toward -Y
    object.strength = 0.6;
    const glm::dvec3 eye{0.0, 0.0, 1.0};
    // Looking at the cylinder: its colour.
    const glm::vec3 seen = set.radiance(eye, {0.0, 1.0, 0.0}, &object);
    EXPECT_EQ(seen, object.colour);
    // A floor point 1 m in front of its base (1 m of shadow per metre of height, 1.8 m long) is
    // shadowed; 2 m in front (past the tip) and 1 m to the side are not.
    const auto floor_at = [&](double x, double y) {
        const glm::dvec3 p{x, y, 0.0};
        return std::pair{set.radiance(eye, p - eye, &object), set.radiance(eye, p - eye)};
    };
    const auto [shadowed, lit] = floor_at(0.0, 2.5);
    for (int k = 0; k < 3; ++k) {
        EXPECT_NEAR(shadowed[k], 0.4f * lit[k], 1e-6f);
    }
    EXPECT_EQ(floor_at(0.0, 1.4).first, floor_at(0.0, 1.4).second);
    EXPECT_EQ(floor_at(1.0, 2.5).first, floor_at(1.0, 2.5).second);
}

TEST(SyntheticSet, ACaptureWritesImagesAndAnIndexThatLoadsBack) {
    const auto dir = test_support::process_temp_dir("vset-synthetic-set-capture");
    std::filesystem::remove_all(dir);
    LightFieldCapture c;
    c.width = 32;
    c.height = 18;
    c.images = 3;
    c.pan_deg = 15.0;
    const std::string index = capture_light_field(SyntheticSet{}, c, dir.string());
    EXPECT_EQ(index, (dir / "index.toml").string());
    for (const char* name : {"lf_000.png", "lf_001.png", "lf_002.png"}) {
        EXPECT_TRUE(std::filesystem::is_regular_file(dir / name)) << name;
    }
    const render::LightField lf = render::LightField::from_index(index, render::LightFieldInterpolation::linear);
    EXPECT_EQ(lf.images(), 3);
    EXPECT_EQ(lf.image_width(), 32);
    EXPECT_EQ(lf.image_height(), 18);
    // The middle image sits halfway along the track: a ray from there maps to index 1.
    EXPECT_NEAR(lf.image_index_of({0.0, 0.0, 1.6}, {0.2, 1.0, 0.0}), 1.0, 1e-9);
    std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace vset::sim
