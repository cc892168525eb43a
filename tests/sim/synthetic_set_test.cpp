#include "sim/synthetic_set.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "config/reader.hpp"
#include "render/light_field.hpp"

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

TEST(SyntheticSet, ACaptureWritesImagesAndAnIndexThatLoadsBack) {
    const auto dir = std::filesystem::temp_directory_path() / "vset-synthetic-set-capture";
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
