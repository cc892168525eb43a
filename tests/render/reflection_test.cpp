#include "render/reflection.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <glm/geometric.hpp>

#include <opencv2/imgproc.hpp>

#include "core/colour.hpp"
#include "render/compositor.hpp"
#include "render/scene.hpp"
#include "sim/synthetic_camera.hpp"
#include "tests/render/polygon_test_util.hpp"
#include "tests/support/simd_paths.hpp"

namespace vset::render {
namespace {

using tracking::CameraState;

using test::field_y_of;
using test::frame_v;
using test::intrinsics;
using test::look_at;
using test::test_format;

// The mirror chain traced on its own: the view ray through field point (x, y) meets the floor,
// is mirrored, meets the polygon (normal towards `keyed`, derived here) and is projected into the
// keyed camera. Empty when the ray misses any of these.
std::optional<cv::Point2d> traced(const VideoFormat& f, const TalentSettings& t, const CameraState& cam, int parity,
                                  const CameraState& keyed, int keyed_parity, double x, double y) {
    const glm::dvec3 d = tracking::ray_direction(intrinsics(f, cam), cam.pose.orientation, x, frame_v(f, parity, y));
    if (!(d.z < 0.0)) {
        return std::nullopt;
    }
    const glm::dvec3 floor = cam.pose.position + d * (-cam.pose.position.z / d.z);
    const glm::dvec3 base(t.position, 0.0);
    const glm::dvec3 n = glm::normalize(glm::dvec3(glm::dvec2(keyed.pose.position) - t.position, 0.0));
    const glm::dvec3 m(d.x, d.y, -d.z);
    const double along = glm::dot(base - floor, n) / glm::dot(m, n);
    if (!(along > 0.0)) {
        return std::nullopt;
    }
    const glm::dvec3 p = floor + along * m;
    const auto q = tracking::project_point(intrinsics(f, keyed), keyed.pose, p);
    if (!q) {
        return std::nullopt;
    }
    return cv::Point2d(q->x, field_y_of(f, keyed_parity, q->y));
}

// The pass on one background row per field row; returns the result (CV_32FC3).
cv::Mat apply(const ReflectionPass& pass, const VideoFormat& f, const cv::Vec3f& background) {
    const auto w = static_cast<std::size_t>(f.width);
    std::vector<float> rgb(3 * w), live(4 * w, 0.f);
    cv::Mat out(f.field_height(), f.width, CV_32FC3);
    for (int r = 0; r < f.field_height(); ++r) {
        for (std::size_t c = 0; c < w; ++c) {
            rgb[c] = background[0];
            rgb[w + c] = background[1];
            rgb[2 * w + c] = background[2];
        }
        pass.run(KeyedRow{r, f.width, live.data(), live.data() + w, live.data() + 2 * w, live.data() + 3 * w,
                          rgb.data(), rgb.data() + w, rgb.data() + 2 * w});
        for (std::size_t c = 0; c < w; ++c) {
            out.at<cv::Vec3f>(r, static_cast<int>(c)) = {rgb[c], rgb[w + c], rgb[2 * w + c]};
        }
    }
    return out;
}

bool all_finite(const cv::Mat& m) {
    return cv::checkRange(m, true, nullptr, -1e30, 1e30);
}

struct Truth {
    cv::Mat foreground;  // CV_32FC3 premultiplied
    cv::Mat alpha;       // CV_32FC1
};
Truth simulate(const VideoFormat& f, const CameraState& cam, int parity) {
    sim::SyntheticCamera sim_camera(f);
    Image422 image;
    Truth t;
    sim_camera.render(cam, parity, 1, image, &t.alpha, &t.foreground);
    return t;
}

// The simulator's talent as the video polygon.
TalentSettings sim_talent() {
    TalentSettings t;
    t.position = {0.0, 3.5};
    t.width_m = 1.4;
    t.height_m = 2.0;
    return t;
}

const CameraState kCamera = look_at({0.6, -2.5, 1.9}, {0.2, 3.0, 0.4}, 1.1);
// The camera of the field before: a little to the left and lower.
const CameraState kBefore = look_at({0.55, -2.5, 1.88}, {0.2, 3.0, 0.42}, 1.1);

// ---- Settings ------------------------------------------------------------------------------------

ReflectionSettings parse(const std::string& text) {
    auto doc = config::Document::parse_string(text, "scene.toml");
    auto t = doc->root().table("reflection");
    EXPECT_TRUE(t.has_value());
    return reflection_settings_from(*t);
}
std::string config_error_key(const std::string& text) {
    return test::config_error_key([&] { parse(text); });
}

TEST(ReflectionSettings, DefaultsAndEveryKey) {
    const ReflectionSettings d = parse("[reflection]\n");
    EXPECT_DOUBLE_EQ(d.opacity, 0.35);
    EXPECT_DOUBLE_EQ(d.fade_m, 0.0);
    EXPECT_DOUBLE_EQ(d.extent_m, 0.0);
    EXPECT_DOUBLE_EQ(d.blur_px, 0.0);
    EXPECT_EQ(d.resolution, 2);
    const ReflectionSettings s =
        parse("[reflection]\nopacity = 0.6\nfade_m = 1.5\nextent_m = 2.5\nblur_px = 3\nresolution = 4\n");
    EXPECT_DOUBLE_EQ(s.opacity, 0.6);
    EXPECT_DOUBLE_EQ(s.fade_m, 1.5);
    EXPECT_DOUBLE_EQ(s.extent_m, 2.5);
    EXPECT_DOUBLE_EQ(s.blur_px, 3.0);
    EXPECT_EQ(s.resolution, 4);
}

TEST(ReflectionSettings, RejectsBadValuesNamingTheKey) {
    EXPECT_EQ(config_error_key("[reflection]\nopacity = 1.5\n"), "reflection.opacity");
    EXPECT_EQ(config_error_key("[reflection]\nfade_m = -1\n"), "reflection.fade_m");
    EXPECT_EQ(config_error_key("[reflection]\nextent_m = 1000\n"), "reflection.extent_m");
    EXPECT_EQ(config_error_key("[reflection]\nblur_px = 40\n"), "reflection.blur_px");
    EXPECT_EQ(config_error_key("[reflection]\nresolution = 3\n"), "reflection.resolution");
    EXPECT_EQ(config_error_key("[reflection]\nopacty = 0.3\n"), "reflection.opacty");
    ReflectionSettings bad;
    bad.opacity = std::numeric_limits<double>::quiet_NaN();
    EXPECT_THROW(ReflectionPass(bad, TalentSettings{}, test_format(64, 36, false)), std::invalid_argument);
    bad = {};
    bad.resolution = 3;
    EXPECT_THROW(ReflectionPass(bad, TalentSettings{}, test_format(64, 36, false)), std::invalid_argument);
    TalentSettings tiny;
    tiny.height_m = 0.0;
    EXPECT_THROW(ReflectionPass(ReflectionSettings{}, tiny, test_format(64, 36, false)), std::invalid_argument);
}

TEST(ReflectionScene, OnlyAsceneThatAsksBuildsThePassInPipelineOrder) {
    const auto load = [](const std::string& text) {
        auto doc = config::Document::parse_string(text, "scene.toml");
        config::Table root = doc->root();
        return scene_from(root, "", "test");
    };
    const VideoFormat f = test_format(64, 36, false);
    const Scene plain = load("[scene]\neffects = []\n[reflection]\nopacity = 0.5\n");
    EXPECT_TRUE(build_row_passes(plain, f).empty());
    const Scene asked = load(
        "[scene]\neffects = [\"colour_match\", \"reflection\", \"shadow\"]\n[reflection]\nopacity = 0.5\n"
        "[shadow]\nlight_direction = [0.6, -1.0, -1.1]\n"
        "[colour]\nlive_black = [0.03, 0.025, 0.04]\nlive_white = [0.85, 0.8, 0.7]\n"
        "set_black = [0.01, 0.012, 0.008]\nset_white = [0.9, 0.88, 0.86]\n");
    EXPECT_DOUBLE_EQ(asked.reflection.opacity, 0.5);
    const RowPasses passes = build_row_passes(asked, f);
    ASSERT_EQ(passes.size(), 3u);
    EXPECT_EQ(passes[0]->name(), "shadow");
    EXPECT_EQ(passes[1]->name(), "reflection");
    EXPECT_EQ(passes[2]->name(), "colour_match");
    EXPECT_EQ(passes[1]->previous_foreground_step(), 2);
    EXPECT_EQ(passes[0]->previous_foreground_step(), 0);
    // Without a [reflection] table: the defaults.
    const Scene defaults = load("[scene]\neffects = [\"reflection\"]\n");
    EXPECT_EQ(build_row_passes(defaults, f).size(), 1u);
    EXPECT_DOUBLE_EQ(defaults.reflection.opacity, 0.35);
}

TEST(ReflectionScene, TheLadderCoarsensTheReflectionAndTheCompositorRebuildsIt) {
    RenderSettings s = default_render_settings();
    s.scene.effects = {Effect::reflection};
    const auto ladder = quality_ladder(s);
    ASSERT_EQ(ladder.size(), 5u);  // as configured, map_step 16, reflection 1/4, map_step 32, reflection 1/8
    EXPECT_EQ(ladder[0].reflection_resolution, 2);
    EXPECT_EQ(ladder[2].reflection_resolution, 4);
    EXPECT_EQ(ladder[4].reflection_resolution, 8);
    cv::Mat tex(64, 128, CV_32FC3, cv::Scalar(0.2, 0.2, 0.2));
    FieldCompositor comp(s, test_format(160, 90, false), Panorama(tex));
    comp.set_quality(ladder[4]);
    const auto* pass = dynamic_cast<const ReflectionPass*>(comp.passes().at(0).get());
    ASSERT_NE(pass, nullptr);
    EXPECT_EQ(pass->settings().resolution, 8);
    EXPECT_EQ(pass->previous_foreground_step(), 8);
}

// ---- Geometry ------------------------------------------------------------------------------------

// The one homography per field against the chain traced per pixel on a small raster, for a
// moving camera and both parities.
TEST(ReflectionGeometry, HomographyMatchesTheTracedMirrorChain) {
    const VideoFormat f = test_format(96, 54, true);
    const TalentSettings t = sim_talent();
    for (int parity = 0; parity < 2; ++parity) {
        const auto h = reflection_homography(t, f, kCamera, parity, kBefore, 1 - parity);
        ASSERT_TRUE(h.has_value());
        int compared = 0;
        double worst = 0.0;
        for (int r = 0; r < f.field_height(); ++r) {
            for (int c = 0; c < f.width; ++c) {
                const double x = c + 0.5, y = r + 0.5;
                const auto want = traced(f, t, kCamera, parity, kBefore, 1 - parity, x, y);
                if (!want) {
                    continue;
                }
                const cv::Vec3d q = *h * cv::Vec3d(x, y, 1.0);
                worst = std::max(worst, std::hypot(q[0] / q[2] - want->x, q[1] / q[2] - want->y));
                ++compared;
            }
        }
        EXPECT_GT(compared, f.width * f.field_height() / 3);  // the floor fills much of the picture
        EXPECT_LT(worst, 1e-6) << "parity " << parity;
    }
}

// The simulator's talent, keyed one field before, mirrored where the traced geometry puts it:
// the pass against the per-pixel reference (which samples the full-resolution ground truth).
TEST(ReflectionPass, ReflectedTalentMatchesTheTracedReferenceOnTheSimulatorsTruth) {
    const VideoFormat f = test_format(320, 180, true);
    const TalentSettings t = sim_talent();
    const Truth truth = simulate(f, kBefore, 1);
    for (const int resolution : {1, 2}) {
        ReflectionSettings s;
        s.opacity = 0.5;
        s.fade_m = 1.6;
        s.extent_m = 4.0;
        s.resolution = resolution;
        const cv::Mat reference = reference_reflection(s, t, f, kCamera, 0, kBefore, 1, truth.foreground, truth.alpha);
        // The reference shows the talent's reflection: below the picture's middle, opaque enough.
        double max_alpha = 0.0;
        cv::Point at;
        std::vector<cv::Mat> channels;
        cv::split(reference, channels);
        cv::minMaxLoc(channels[3], nullptr, &max_alpha, nullptr, &at);
        EXPECT_GT(max_alpha, 0.45);
        EXPECT_GT(at.y, f.field_height() / 2);
        const ReflectionError e =
            reflection_error(s, t, f, kCamera, 0, kBefore, 1, truth.foreground, truth.alpha, reference);
        EXPECT_GT(e.pixels, 400);
        // Full resolution: bilinear of the same samples; half: a reduced source and a bilinear way back.
        EXPECT_LT(e.mean_abs, resolution == 1 ? 0.001 : 0.02) << resolution;
        EXPECT_LT(e.max_abs, resolution == 1 ? 0.01 : 0.2) << resolution;
        if (resolution == 1) {
            // The control: the same foreground taken as keyed by this field's camera is visibly off.
            const ReflectionError wrong =
                reflection_error(s, t, f, kCamera, 0, kCamera, 1, truth.foreground, truth.alpha, reference);
            EXPECT_GT(wrong.mean_abs, 5.0 * e.mean_abs);
        }
    }
}

// The talent's chest (opaque shirt, on the polygon's centre line) mirrored in the floor: at the
// image of its mirror point the pass adds opacity * shirt over the set.
TEST(ReflectionPass, TheChestsMirrorImageShowsTheShirtAtOpacity) {
    const VideoFormat f = test_format(320, 180, false);
    const TalentSettings t = sim_talent();
    const Truth truth = simulate(f, kBefore, 0);
    ReflectionSettings s;
    s.opacity = 0.4;
    s.resolution = 1;
    ReflectionPass pass(s, t, f);
    pass.set_foreground(pack_foreground(truth.foreground, truth.alpha, 1), 1, kBefore, 0);
    pass.begin_field(kCamera, 0);
    ASSERT_TRUE(pass.active());
    const sim::SyntheticCamera sim_camera(f);
    glm::dvec3 chest = sim_camera.talent_anchor();
    chest.z = -chest.z;
    const auto p = tracking::project_point(intrinsics(f, kCamera), kCamera.pose, chest);
    ASSERT_TRUE(p.has_value());
    const int r = static_cast<int>(p->y), c = static_cast<int>(p->x);
    ASSERT_TRUE(r >= 0 && r < f.field_height() && c >= 0 && c < f.width);
    const cv::Mat out = apply(pass, f, {0.8f, 0.8f, 0.8f});
    const cv::Vec3f got = out.at<cv::Vec3f>(r, c);
    const Rgb& shirt = sim::TalentColours::shirt;
    EXPECT_NEAR(got[0], 0.8f * 0.6f + 0.4f * shirt.r, 0.01f);
    EXPECT_NEAR(got[1], 0.8f * 0.6f + 0.4f * shirt.g, 0.01f);
    EXPECT_NEAR(got[2], 0.8f * 0.6f + 0.4f * shirt.b, 0.01f);
    // Above the horizon and on the talent itself (above the floor line): nothing.
    const auto head = tracking::project_point(intrinsics(f, kCamera), kCamera.pose, glm::dvec3(0.0, 3.5, 1.5));
    ASSERT_TRUE(head.has_value());
    EXPECT_EQ(out.at<cv::Vec3f>(static_cast<int>(head->y), static_cast<int>(head->x)), cv::Vec3f(0.8f, 0.8f, 0.8f));
    EXPECT_EQ(out.at<cv::Vec3f>(0, 0), cv::Vec3f(0.8f, 0.8f, 0.8f));
}

TEST(ReflectionPass, OpacityZeroLeavesTheBackgroundBitIdentical) {
    const VideoFormat f = test_format(160, 90, false);
    ReflectionSettings s;
    s.opacity = 0.0;
    ReflectionPass pass(s, sim_talent(), f);
    const cv::Mat fg(f.field_height(), f.width, CV_32FC3, cv::Scalar::all(0.7));
    const cv::Mat alpha(f.field_height(), f.width, CV_32FC1, cv::Scalar(1.0));
    pass.set_foreground(pack_foreground(fg, alpha, 2), 2, kBefore, 0);
    pass.begin_field(kCamera, 0);
    EXPECT_FALSE(pass.active());
    const cv::Mat out = apply(pass, f, {0.3f, 0.4f, 0.5f});
    EXPECT_EQ(cv::norm(out, cv::Mat(out.size(), CV_32FC3, cv::Scalar(0.3f, 0.4f, 0.5f)), cv::NORM_INF), 0.0);
}

// An all-opaque uniform foreground: exactly bg (1 - k) + k fg inside the mirrored polygon, the
// set untouched outside it (away from the bilinear edge); an all-transparent one changes nothing.
TEST(ReflectionPass, OpaqueAndTransparentMattes) {
    const VideoFormat f = test_format(160, 90, false);
    const TalentSettings t = sim_talent();
    ReflectionSettings s;
    s.opacity = 0.3;
    s.resolution = 2;
    const cv::Mat fg(f.field_height(), f.width, CV_32FC3, cv::Scalar::all(0.9));
    const cv::Mat opaque(f.field_height(), f.width, CV_32FC1, cv::Scalar(1.0));
    ReflectionPass pass(s, t, f);
    pass.set_foreground(pack_foreground(fg, opaque, 2), 2, kBefore, 0);
    pass.begin_field(kCamera, 0);
    ASSERT_TRUE(pass.active());
    const cv::Mat out = apply(pass, f, {0.2f, 0.2f, 0.2f});
    ASSERT_TRUE(all_finite(out));
    // Per pixel centre: does the traced mirror ray meet the polygon? Then per pixel: all of its
    // 7 x 7 neighbourhood inside (exactly the blend), all outside (untouched), or the edge band.
    const glm::dvec3 base(t.position, 0.0);
    const glm::dvec3 n = glm::normalize(glm::dvec3(glm::dvec2(kBefore.pose.position) - t.position, 0.0));
    const glm::dvec3 along(-n.y, n.x, 0.0);
    cv::Mat hit(f.field_height(), f.width, CV_8UC1);
    for (int r = 0; r < f.field_height(); ++r) {
        for (int c = 0; c < f.width; ++c) {
            const glm::dvec3 d =
                tracking::ray_direction(intrinsics(f, kCamera), kCamera.pose.orientation, c + 0.5, r + 0.5);
            bool in = false;
            if (d.z < 0.0) {
                const glm::dvec3 fl = kCamera.pose.position + d * (-kCamera.pose.position.z / d.z);
                const glm::dvec3 m(d.x, d.y, -d.z);
                const glm::dvec3 p = fl + m * (glm::dot(base - fl, n) / glm::dot(m, n));
                in = std::abs(glm::dot(p - base, along)) < 0.5 * t.width_m && p.z > 0.0 && p.z < t.height_m;
            }
            hit.at<std::uint8_t>(r, c) = in ? 255 : 0;
        }
    }
    cv::Mat all_in, any_in;
    const cv::Mat box = cv::Mat::ones(7, 7, CV_8UC1);
    cv::erode(hit, all_in, box, cv::Point(-1, -1), 1, cv::BORDER_CONSTANT, cv::Scalar(0));
    cv::dilate(hit, any_in, box, cv::Point(-1, -1), 1, cv::BORDER_CONSTANT, cv::Scalar(0));
    int in = 0, out_count = 0;
    for (int r = 0; r < f.field_height(); ++r) {
        for (int c = 0; c < f.width; ++c) {
            const cv::Vec3f v = out.at<cv::Vec3f>(r, c);
            if (all_in.at<std::uint8_t>(r, c) != 0) {
                EXPECT_NEAR(v[0], 0.2f * 0.7f + 0.3f * 0.9f, 1e-5f) << c << ", " << r;
                ++in;
            } else if (any_in.at<std::uint8_t>(r, c) == 0) {
                EXPECT_EQ(v, cv::Vec3f(0.2f, 0.2f, 0.2f)) << c << ", " << r;
                ++out_count;
            }
        }
    }
    EXPECT_GT(in, 300);
    EXPECT_GT(out_count, 1000);

    const cv::Mat transparent(f.field_height(), f.width, CV_32FC1, cv::Scalar(0.0));
    const cv::Mat black(f.field_height(), f.width, CV_32FC3, cv::Scalar::all(0.0));
    ReflectionPass clear(s, t, f);
    clear.set_foreground(pack_foreground(black, transparent, 2), 2, kBefore, 0);
    clear.begin_field(kCamera, 0);
    EXPECT_FALSE(clear.active());
    EXPECT_EQ(clear.stats().nothing_reflected, 1u);
    const cv::Mat unchanged = apply(clear, f, {0.2f, 0.2f, 0.2f});
    EXPECT_EQ(cv::norm(unchanged, cv::Mat(unchanged.size(), CV_32FC3, cv::Scalar::all(0.2f)), cv::NORM_INF), 0.0);
}

// ---- Hard cases ----------------------------------------------------------------------------------

TEST(ReflectionPass, CameraAtFloorLevelSeesNoReflectionAndNothingIsNaN) {
    const VideoFormat f = test_format(160, 90, false);
    const TalentSettings t = sim_talent();
    const cv::Mat fg(f.field_height(), f.width, CV_32FC3, cv::Scalar::all(0.9));
    const cv::Mat opaque(f.field_height(), f.width, CV_32FC1, cv::Scalar(1.0));
    ReflectionSettings s;
    s.extent_m = 2.0;  // a glossy floor 2 m deep in front of the talent
    // On the floor: the floor is edge-on.
    ReflectionPass on_floor(s, t, f);
    const CameraState level = look_at({0.3, -2.0, 0.0}, {0.0, 3.5, 0.0}, 1.0);
    on_floor.set_foreground(pack_foreground(fg, opaque, 2), 2, level, 0);
    on_floor.begin_field(level, 0);
    EXPECT_FALSE(on_floor.active());
    EXPECT_EQ(on_floor.stats().skipped_below_floor, 1u);
    EXPECT_FALSE(reflection_homography(t, f, level, 0, level, 0).has_value());
    // A hair above it: the mirror images lie at the camera's feet, far off the reflective floor.
    ReflectionPass grazing(s, t, f);
    const CameraState low = look_at({0.3, -2.0, 1e-4}, {0.0, 3.5, 0.0}, 1.0);
    grazing.set_foreground(pack_foreground(fg, opaque, 2), 2, low, 0);
    grazing.begin_field(low, 0);
    const cv::Mat out = apply(grazing, f, {0.5f, 0.5f, 0.5f});
    ASSERT_TRUE(all_finite(out));
    EXPECT_LT(cv::norm(out, cv::Mat(out.size(), CV_32FC3, cv::Scalar::all(0.5f)), cv::NORM_INF), 1e-3);
    const cv::Mat ref = reference_reflection(s, t, f, low, 0, low, 0, fg, opaque);
    ASSERT_TRUE(all_finite(ref));
    EXPECT_LT(cv::norm(ref, cv::NORM_INF), 1e-3);
}

TEST(ReflectionPass, CameraBelowTheFloorOrEdgeOnIsSkippedAndCounted) {
    const VideoFormat f = test_format(160, 90, false);
    const TalentSettings t = sim_talent();
    const cv::Mat fg(f.field_height(), f.width, CV_32FC3, cv::Scalar::all(0.9));
    const cv::Mat opaque(f.field_height(), f.width, CV_32FC1, cv::Scalar(1.0));
    const cv::Mat packed = pack_foreground(fg, opaque, 2);
    ReflectionPass pass(ReflectionSettings{}, t, f);
    const CameraState below = look_at({0.3, -2.0, -1.0}, {0.0, 3.5, 0.5}, 1.0);
    pass.set_foreground(packed, 2, below, 0);
    pass.begin_field(below, 0);
    EXPECT_EQ(pass.stats().skipped_below_floor, 1u);
    // The keyed camera straight above the talent: the polygon has no facing.
    const CameraState above = look_at({0.0, 3.5, 4.0}, {0.0, 3.6, 0.0}, 1.0);
    pass.set_foreground(packed, 2, above, 0);
    pass.begin_field(kCamera, 0);
    EXPECT_EQ(pass.stats().skipped_edge_on, 1u);
    // This camera behind the polygon the keyed one faced.
    const CameraState behind = look_at({0.0, 6.0, 1.8}, {0.0, 3.5, 0.5}, 1.0);
    pass.set_foreground(packed, 2, kCamera, 0);
    pass.begin_field(behind, 0);
    EXPECT_EQ(pass.stats().skipped_edge_on, 2u);
    // A degenerate field of view.
    CameraState bad = kCamera;
    bad.hfov = std::numeric_limits<double>::quiet_NaN();
    pass.set_foreground(packed, 2, kBefore, 0);
    pass.begin_field(bad, 0);
    EXPECT_EQ(pass.stats().skipped_degenerate, 1u);
    EXPECT_FALSE(pass.active());
    EXPECT_EQ(pass.stats().reflected, 0u);
    const cv::Mat out = apply(pass, f, {0.5f, 0.5f, 0.5f});
    EXPECT_EQ(cv::norm(out, cv::Mat(out.size(), CV_32FC3, cv::Scalar::all(0.5f)), cv::NORM_INF), 0.0);
    // Bad foregrounds are rejected, an empty one clears.
    EXPECT_THROW(pass.set_foreground(cv::Mat(90, 80, CV_32FC3), 2), std::invalid_argument);
    EXPECT_THROW(pass.set_foreground(cv::Mat(90, 79, CV_32FC4), 2), std::invalid_argument);
    EXPECT_THROW(pass.set_foreground(cv::Mat(90, 160, CV_32FC4), 3), std::invalid_argument);
    pass.set_foreground(cv::Mat(), 2);
    pass.begin_field(kCamera, 0);
    EXPECT_EQ(pass.stats().no_foreground, 1u);
}

// pack_foreground keeps what the compositor keeps: means of `step` columns, alpha clamped.
TEST(ReflectionPass, PackedForegroundIsTheMeanOfStepColumns) {
    cv::Mat fg(2, 10, CV_32FC3), alpha(2, 10, CV_32FC1);
    for (int c = 0; c < 10; ++c) {
        fg.at<cv::Vec3f>(0, c) = fg.at<cv::Vec3f>(1, c) = cv::Vec3f(0.1f * c, 0.05f, 0.f);
        alpha.at<float>(0, c) = alpha.at<float>(1, c) = c < 8 ? 1.2f : 0.5f;
    }
    const cv::Mat p = pack_foreground(fg, alpha, 4);
    ASSERT_EQ(p.cols, 3);
    EXPECT_NEAR(p.at<cv::Vec4f>(0, 0)[0], 0.15f, 1e-6f);
    EXPECT_NEAR(p.at<cv::Vec4f>(0, 1)[0], 0.55f, 1e-6f);
    EXPECT_NEAR(p.at<cv::Vec4f>(0, 2)[0], 0.85f, 1e-6f);  // the last two columns
    EXPECT_NEAR(p.at<cv::Vec4f>(1, 0)[3], 1.f, 1e-6f);
    EXPECT_NEAR(p.at<cv::Vec4f>(1, 2)[3], 0.5f, 1e-6f);
}

// Step 2 (the default) has vector paths (SSE2: eight columns a step; AVX2: sixteen): every
// output on both paths, including the tails of an odd width (37: two AVX2 steps, then four pairs
// and a single column), is the mean of its columns computed here independently, to the bit, with
// alpha clamped both ways.
TEST(ReflectionPass, PackedForegroundAtStepTwoIsThePairMeanToTheBit) {
    const int width = 37;
    cv::Mat fg(1, width, CV_32FC3), alpha(1, width, CV_32FC1);
    for (int c = 0; c < width; ++c) {
        fg.at<cv::Vec3f>(0, c) = cv::Vec3f(0.013f * static_cast<float>(c), 0.7f - 0.021f * static_cast<float>(c),
                                           static_cast<float>(c % 3) * 0.25f);
        alpha.at<float>(0, c) = c % 5 == 0 ? 1.4f : (c % 7 == 0 ? -0.3f : 0.037f * static_cast<float>(c));
    }
    for (const bool avx2 : {false, true}) {
        vset::test::Avx2Switch path(avx2);
        const cv::Mat p = pack_foreground(fg, alpha, 2);
        ASSERT_EQ(p.cols, 19);
        for (int o = 0; o < p.cols; ++o) {
            const int x0 = 2 * o;
            const int n = std::min(2, width - x0);
            for (int k = 0; k < 4; ++k) {
                float sum = 0.f;
                for (int x = x0; x < x0 + n; ++x) {
                    sum += k < 3 ? fg.at<cv::Vec3f>(0, x)[k] : alpha.at<float>(0, x);
                }
                float want = sum * (1.f / static_cast<float>(n));
                want = k < 3 ? want : std::clamp(want, 0.f, 1.f);
                EXPECT_EQ(p.at<cv::Vec4f>(0, o)[k], want) << "output " << o << " channel " << k << " avx2 " << avx2;
            }
        }
    }
}

// The compositor keeps the previous field's foreground only for a pass that asks, at its step:
// the alpha kept is the mean of `step` columns of the matte it wrote.
class RecordingPass : public RowPass {
public:
    explicit RecordingPass(int asked) : step_(asked) {}
    std::string_view name() const override { return "recording"; }
    int previous_foreground_step() const override { return step_; }
    void begin_field(const CameraState&, int, const PreviousField& previous) override {
        previous.matte.copyTo(matte);
        previous.foreground.copyTo(foreground);
        step = previous.foreground_step;
    }
    void run(const KeyedRow&) const override {}
    cv::Mat matte, foreground;
    int step = -1;

private:
    int step_;
};

TEST(ReflectionPass, TheCompositorKeepsThePreviousForegroundOnlyWhenAsked) {
    const VideoFormat f = test_format(322, 180, false);  // 322: a last column group of 2 at step 4
    RenderSettings settings = default_render_settings();
    cv::Mat tex(64, 128, CV_32FC3, cv::Scalar(0.6, 0.6, 0.6));
    sim::SyntheticCamera sim_camera(f);
    VideoField live, out;
    sim_camera.render(kCamera, 0, 1, live.image);
    for (const int asked : {0, 4}) {
        auto owned = std::make_unique<RecordingPass>(asked);
        RecordingPass* pass = owned.get();
        RowPasses passes;
        passes.push_back(std::move(owned));
        FieldCompositor comp(settings, f, Panorama(tex), std::move(passes));
        cv::Mat matte, first_matte;
        comp.process(live, kCamera, out, matte);
        EXPECT_TRUE(pass->foreground.empty());  // nothing before the first field
        matte.copyTo(first_matte);
        comp.process(live, kCamera, out, matte);
        EXPECT_EQ(pass->step, asked);
        EXPECT_EQ(cv::norm(pass->matte, first_matte, cv::NORM_INF), 0.0);
        if (asked == 0) {
            EXPECT_TRUE(pass->foreground.empty());
            continue;
        }
        ASSERT_EQ(pass->foreground.type(), CV_32FC4);
        ASSERT_EQ(pass->foreground.rows, f.field_height());
        ASSERT_EQ(pass->foreground.cols, 81);
        double worst = 0.0, opaque = 0.0;
        for (int r = 0; r < f.field_height(); ++r) {
            for (int c = 0; c < 81; ++c) {
                const int x1 = std::min(f.width, 4 * c + 4);
                double mean = 0.0;
                for (int x = 4 * c; x < x1; ++x) {
                    mean += first_matte.at<std::uint8_t>(r, x) / 255.0;
                }
                mean /= x1 - 4 * c;
                const cv::Vec4f& kept = pass->foreground.at<cv::Vec4f>(r, c);
                worst = std::max(worst, std::abs(kept[3] - mean));
                opaque = std::max(opaque, static_cast<double>(kept[3]));
                EXPECT_LE(kept[1], kept[3] + 1e-4f);  // premultiplied: no brighter than its alpha
            }
        }
        EXPECT_LT(worst, 0.5 / 255.0 + 1e-5);  // the matte is the alpha rounded to 8 bits
        EXPECT_GT(opaque, 0.99);
    }
}

// In the compositor: it keeps the composited foreground at the pass's step only because the pass
// asks; field 1 has no reflection, field 2 mirrors field 1's talent below it.
TEST(ReflectionPass, InTheCompositorTheNextFieldCarriesTheReflection) {
    const VideoFormat f = test_format(320, 180, false);
    const TalentSettings t = sim_talent();
    ReflectionSettings s;
    s.opacity = 0.5;
    RenderSettings settings = default_render_settings();
    auto owned = std::make_unique<ReflectionPass>(s, t, f);
    ReflectionPass* pass = owned.get();
    RowPasses passes;
    passes.push_back(std::move(owned));
    cv::Mat tex(64, 128, CV_32FC3, cv::Scalar(0.6, 0.6, 0.6));
    FieldCompositor comp(settings, f, Panorama(tex), std::move(passes));
    sim::SyntheticCamera sim_camera(f);
    VideoField live;
    sim_camera.render(kCamera, 0, 1, live.image);
    VideoField first, second;
    cv::Mat matte;
    comp.process(live, kCamera, first, matte);
    EXPECT_EQ(pass->stats().no_foreground, 1u);
    comp.process(live, kCamera, second, matte);
    EXPECT_EQ(pass->stats().reflected, 1u);
    // The mirrored chest darkens the light set (a dark shirt at half opacity).
    glm::dvec3 chest = sim_camera.talent_anchor();
    chest.z = -chest.z;
    const auto p = tracking::project_point(intrinsics(f, kCamera), kCamera.pose, chest);
    ASSERT_TRUE(p.has_value());
    const int r = static_cast<int>(p->y), c = static_cast<int>(p->x);
    // Off the talent (the live matte there is the keyer's residue on the backing, if any).
    const float live_alpha = matte.at<std::uint8_t>(r, c) / 255.f;
    ASSERT_LT(live_alpha, 0.15f);
    const ColourCodec codec(f.matrix);
    const Rgb before =
        codec.decode_pixel(first.image.y.at<std::uint8_t>(r, c), first.image.cb.at<std::uint8_t>(r, c / 2),
                           first.image.cr.at<std::uint8_t>(r, c / 2));
    const Rgb after =
        codec.decode_pixel(second.image.y.at<std::uint8_t>(r, c), second.image.cb.at<std::uint8_t>(r, c / 2),
                           second.image.cr.at<std::uint8_t>(r, c / 2));
    // The set behind the live element: bg -> bg (1 - 0.5) + 0.5 shirt, seen through 1 - alpha.
    const float behind = (1.f - live_alpha) * 0.6f;
    EXPECT_NEAR(after.g - before.g, (1.f - live_alpha) * 0.5f * (sim::TalentColours::shirt.g - 0.6f), 0.03f);
    EXPECT_GT(before.g, behind - 0.02f);
    // The talent itself is composited over, unchanged.
    const auto face = tracking::project_point(intrinsics(f, kCamera), kCamera.pose, sim_camera.talent_anchor());
    ASSERT_TRUE(face.has_value());
    EXPECT_EQ(first.image.y.at<std::uint8_t>(static_cast<int>(face->y), static_cast<int>(face->x)),
              second.image.y.at<std::uint8_t>(static_cast<int>(face->y), static_cast<int>(face->x)));
}

}  // namespace
}  // namespace vset::render
