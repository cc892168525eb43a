// The garbage matte against an independent per-pixel reference: rays through each pixel (4 x 4
// per pixel), intersected with the screen's quads by plain ray-plane geometry, give the coverage
// the matte must have; the pass multiplies the live element by it.
#include "render/garbage_matte.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include <glm/geometric.hpp>

#include "config/reader.hpp"
#include "polygon_test_util.hpp"
#include "render/pipeline.hpp"
#include "render/scene.hpp"

namespace vset::render {
namespace {

using test::frame_v;
using test::look_at;
using test::test_format;

// A studio corner: a back wall 6 m wide, 3 m high at y = 6, and the floor in front of it to y = 1.
GarbageMatteSettings corner_screen(double feather = 0.0) {
    GarbageMatteSettings s;
    s.feather_px = feather;
    s.screens.push_back({{glm::dvec3(-3.0, 6.0, 0.0), glm::dvec3(3.0, 6.0, 0.0), glm::dvec3(3.0, 6.0, 3.0),
                          glm::dvec3(-3.0, 6.0, 3.0)}});
    s.screens.push_back({{glm::dvec3(-3.0, 1.0, 0.0), glm::dvec3(3.0, 1.0, 0.0), glm::dvec3(3.0, 6.0, 0.0),
                          glm::dvec3(-3.0, 6.0, 0.0)}});
    return s;
}

// The reference, 4 x 4 rays a pixel. Its field-row mapping is checked against the test's own
// frame_v on one pixel, so a shared mistake there cannot hide.
cv::Mat reference_coverage(const GarbageMatteSettings& s, const VideoFormat& f, const tracking::CameraState& c,
                           int parity) {
    return reference_screen_coverage(s, f, c, parity, 4);
}

struct Agreement {
    double mean = 0.0;
    double max = 0.0;
    double coverage = 0.0;  // the reference's mean
};

Agreement compare(const GarbageMattePass& pass, const cv::Mat& reference) {
    Agreement a;
    double sum = 0.0, cover = 0.0;
    for (int r = 0; r < reference.rows; ++r) {
        for (int x = 0; x < reference.cols; ++x) {
            const double e = std::abs(pass.matte().at<std::uint8_t>(r, x) / 255.0 - reference.at<float>(r, x));
            sum += e;
            a.max = std::max(a.max, e);
            cover += reference.at<float>(r, x);
        }
    }
    a.mean = sum / static_cast<double>(reference.total());
    a.coverage = cover / static_cast<double>(reference.total());
    return a;
}

TEST(GarbageMatte, TheReferenceCastsTheRaysOfTheFieldsOwnRows) {
    // One ray a pixel: the pixel is on the screen exactly when the ray through its centre (frame
    // row from the test's own frame_v) meets the wall's plane between its edges.
    const VideoFormat f = test_format(96, 54, true);
    const tracking::CameraState c = look_at({0.8, -3.0, 2.2}, {0.0, 6.0, 1.0}, tracking::deg_to_rad(70.0));
    const tracking::Intrinsics k = test::intrinsics(f, c);
    GarbageMatteSettings wall = corner_screen();
    wall.screens.resize(1);
    for (int parity = 0; parity < 2; ++parity) {
        const cv::Mat ref = reference_screen_coverage(wall, f, c, parity, 1);
        int on = 0;
        for (int r = 0; r < ref.rows; ++r) {
            for (int x = 0; x < ref.cols; ++x) {
                const glm::dvec3 d =
                    tracking::ray_direction(k, c.pose.orientation, x + 0.5, frame_v(f, parity, r + 0.5));
                const double t = (6.0 - c.pose.position.y) / d.y;
                const glm::dvec3 p = c.pose.position + t * d;
                const bool expected = t > 0.0 && std::abs(p.x) <= 3.0 && p.z >= 0.0 && p.z <= 3.0;
                ASSERT_EQ(ref.at<float>(r, x) == 1.f, expected) << r << " " << x;
                on += expected ? 1 : 0;
            }
        }
        EXPECT_GT(on, 500);
        EXPECT_LT(on, 96 * 27 - 500);
    }
}

TEST(GarbageMatte, TheMatteIsTheScreenAsThePixelsRaysSeeIt) {
    // A camera high and wide enough to see over the wall and past both ends of it.
    for (const bool interlaced : {false, true}) {
        const VideoFormat f = test_format(192, 108, interlaced);
        const tracking::CameraState c = look_at({0.8, -3.0, 2.2}, {0.0, 6.0, 1.0}, tracking::deg_to_rad(70.0));
        GarbageMattePass pass(corner_screen(), f);
        for (int parity = 0; parity < (interlaced ? 2 : 1); ++parity) {
            SCOPED_TRACE(std::to_string(interlaced) + " parity " + std::to_string(parity));
            pass.begin_field(c, parity, PreviousField{cv::Mat(), cv::Mat(), 0});
            const Agreement a = compare(pass, reference_coverage(corner_screen(), f, c, parity));
            EXPECT_GT(a.coverage, 0.2);  // a real mix of screen and studio
            EXPECT_LT(a.coverage, 0.8);
            // A hard edge through the pixel centres against 16 rays a pixel: only edge pixels differ,
            // by at most their coverage on the other side of the centre.
            EXPECT_LT(a.mean, 0.01);
            EXPECT_LT(a.max, 0.76);
        }
    }
}

TEST(GarbageMatte, AFloorReachingBehindTheCameraIsClippedNotMirrored) {
    // The camera stands on the floor quad and looks along it, slightly down: the floor runs from
    // behind the camera to the wall. A projection without clipping would fold the part behind
    // into the sky.
    const VideoFormat f = test_format(160, 90, false);
    GarbageMatteSettings s = corner_screen();
    s.screens[1].corners[0].y = s.screens[1].corners[1].y = -4.0;
    const tracking::CameraState c = look_at({0.0, 0.0, 1.6}, {0.0, 6.0, 2.0}, tracking::deg_to_rad(60.0));
    GarbageMattePass pass(s, f);
    pass.begin_field(c, 0, PreviousField{cv::Mat(), cv::Mat(), 0});
    const Agreement a = compare(pass, reference_coverage(s, f, c, 0));
    EXPECT_LT(a.mean, 0.01);
    EXPECT_LT(a.max, 0.76);
    // The top row looks over the 3 m wall from 1.6 m at 6 m: above it is the studio.
    EXPECT_EQ(pass.matte().at<std::uint8_t>(0, 80), 0);
    EXPECT_EQ(pass.matte().at<std::uint8_t>(89, 80), 255);
}

TEST(GarbageMatte, OnlyTheStudioPartOfTheLiveElementIsCut) {
    const VideoFormat f = test_format(160, 90, false);
    const tracking::CameraState c = look_at({0.8, -3.0, 2.2}, {0.0, 6.0, 1.0}, tracking::deg_to_rad(70.0));
    GarbageMattePass pass(corner_screen(), f);
    pass.begin_field(c, 0, PreviousField{cv::Mat(), cv::Mat(), 0});
    // Every pixel keyed opaque (the keyer keeps the studio's walls): premultiplied 0.5 grey.
    std::vector<float> r(160, 0.5f), g(160, 0.5f), b(160, 0.5f), alpha(160, 1.f), shadow(160, 0.3f);
    std::vector<float> bg(160, 0.f);
    int cut = 0, kept = 0;
    for (int row = 0; row < 90; ++row) {
        std::fill(r.begin(), r.end(), 0.5f);
        std::fill(alpha.begin(), alpha.end(), 1.f);
        std::fill(shadow.begin(), shadow.end(), 0.3f);
        pass.run(KeyedRow{row, 160, r.data(), g.data(), b.data(), alpha.data(), bg.data(), bg.data(), bg.data(),
                          shadow.data()});
        for (int x = 0; x < 160; ++x) {
            const float m = pass.matte().at<std::uint8_t>(row, x) / 255.f;
            ASSERT_FLOAT_EQ(alpha[static_cast<std::size_t>(x)], m);
            ASSERT_FLOAT_EQ(r[static_cast<std::size_t>(x)], 0.5f * m);  // premultiplied: scaled alike
            ASSERT_FLOAT_EQ(shadow[static_cast<std::size_t>(x)], 0.3f * m);
            cut += m == 0.f ? 1 : 0;
            kept += m == 1.f ? 1 : 0;
        }
    }
    EXPECT_GT(cut, 1000);
    EXPECT_GT(kept, 1000);
}

TEST(GarbageMatte, AllScreenLeavesTheKeyAloneAndAllStudioCutsEverything) {
    const VideoFormat f = test_format(64, 36, true);
    GarbageMattePass pass(corner_screen(1.5), f);
    // Close to the wall, looking straight at its middle: nothing but screen.
    pass.begin_field(look_at({0.0, 4.5, 1.5}, {0.0, 6.0, 1.5}, tracking::deg_to_rad(40.0)), 1,
                     PreviousField{cv::Mat(), cv::Mat(), 0});
    EXPECT_EQ(cv::countNonZero(pass.matte() != 255), 0);
    EXPECT_EQ(pass.stats().all_screen, 1u);
    std::vector<float> v(64, 0.7f);
    std::vector<float> alpha(64, 0.25f);
    pass.run(KeyedRow{3, 64, v.data(), v.data(), v.data(), alpha.data(), v.data(), v.data(), v.data(), nullptr});
    EXPECT_EQ(alpha, std::vector<float>(64, 0.25f));  // bit for bit
    // Turned round: the screen is behind the camera.
    pass.begin_field(look_at({0.0, 4.5, 1.5}, {0.0, 0.0, 1.5}, tracking::deg_to_rad(40.0)), 0,
                     PreviousField{cv::Mat(), cv::Mat(), 0});
    EXPECT_EQ(cv::countNonZero(pass.matte()), 0);
}

TEST(GarbageMatte, AnUnusableCameraLeavesTheKeyAloneAndIsCounted) {
    const VideoFormat f = test_format(64, 36, false);
    GarbageMattePass pass(corner_screen(), f);
    tracking::CameraState c = look_at({0.0, -3.0, 2.0}, {0.0, 6.0, 1.0}, std::nan(""));
    pass.begin_field(c, 0, PreviousField{cv::Mat(), cv::Mat(), 0});
    EXPECT_EQ(cv::countNonZero(pass.matte() != 255), 0);
    EXPECT_EQ(pass.stats().unusable_camera, 1u);
}

TEST(GarbageMatte, FeatheringSoftensTheEdgeOnly) {
    const VideoFormat f = test_format(192, 108, false);
    const tracking::CameraState c = look_at({0.8, -3.0, 2.2}, {0.0, 6.0, 1.0}, tracking::deg_to_rad(70.0));
    GarbageMattePass hard(corner_screen(0.0), f), soft(corner_screen(3.0), f);
    hard.begin_field(c, 0, PreviousField{cv::Mat(), cv::Mat(), 0});
    soft.begin_field(c, 0, PreviousField{cv::Mat(), cv::Mat(), 0});
    int partial_hard = 0, partial_soft = 0;
    for (int r = 0; r < 108; ++r) {
        for (int x = 0; x < 192; ++x) {
            const int h = hard.matte().at<std::uint8_t>(r, x), s = soft.matte().at<std::uint8_t>(r, x);
            partial_hard += h > 0 && h < 255 ? 1 : 0;
            partial_soft += s > 0 && s < 255 ? 1 : 0;
        }
    }
    EXPECT_GT(partial_soft, 3 * partial_hard);
    // Far from the edges the two agree: the wall's middle and the studio above its top.
    EXPECT_EQ(hard.matte().at<std::uint8_t>(80, 96), 255);
    EXPECT_EQ(soft.matte().at<std::uint8_t>(80, 96), 255);
    EXPECT_EQ(hard.matte().at<std::uint8_t>(2, 96), 0);
    EXPECT_EQ(soft.matte().at<std::uint8_t>(2, 96), 0);
}

TEST(GarbageMatte, TheSceneTableIsReadAndBadQuadsAreNamed) {
    const auto parse = [](const std::string& text) {
        const auto doc = config::Document::parse_string(text, "scene.toml");
        config::Table root = doc->root();
        return scene_from(root, "", "test");
    };
    const std::string good =
        "[scene]\neffects = [\"garbage_matte\"]\n[garbage_matte]\nfeather_px = 2.0\n"
        "[[garbage_matte.screen]]\na = [-3, 6, 0]\nb = [3, 6, 0]\nc = [3, 6, 3]\nd = [-3, 6, 3]\n";
    const Scene s = parse(good);
    ASSERT_TRUE(s.garbage_matte.has_value());
    EXPECT_EQ(s.garbage_matte->screens.size(), 1u);
    EXPECT_DOUBLE_EQ(s.garbage_matte->feather_px, 2.0);
    EXPECT_EQ(build_row_passes(s, test_format(64, 36, false)).front()->name(), "garbage_matte");
    // A scene without it builds no such pass.
    EXPECT_TRUE(build_row_passes(parse("[scene]\n"), test_format(64, 36, false)).empty());

    EXPECT_EQ(test::config_error_key([&] { parse("[scene]\neffects = [\"garbage_matte\"]\n"); }), "garbage_matte");
    const std::string head = "[garbage_matte]\n[[garbage_matte.screen]]\na = [-3, 6, 0]\nb = [3, 6, 0]\n";
    EXPECT_EQ(test::config_error_key([&] { parse(head + "c = [3, 6, 3]\n"); }), "garbage_matte.screen[0].d");
    // Not planar, not convex (a bow tie), degenerate (all on a line).
    EXPECT_EQ(test::config_error_key([&] { parse(head + "c = [3, 6, 3]\nd = [-3, 7, 3]\n"); }),
              "garbage_matte.screen[0].d");
    EXPECT_EQ(test::config_error_key([&] { parse(head + "c = [-3, 6, 3]\nd = [3, 6, 3]\n"); }),
              "garbage_matte.screen[0].d");
    EXPECT_EQ(test::config_error_key([&] { parse(head + "c = [4, 6, 0]\nd = [5, 6, 0]\n"); }),
              "garbage_matte.screen[0].d");
    EXPECT_EQ(test::config_error_key([&] { parse("[garbage_matte]\nfeather_px = 1.0\n"); }), "garbage_matte.screen");
}

}  // namespace
}  // namespace vset::render
