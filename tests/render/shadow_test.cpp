#include "render/shadow.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>
#include <optional>
#include <random>
#include <vector>

#include <glm/geometric.hpp>

#include "core/colour.hpp"
#include "render/compositor.hpp"
#include "tests/render/polygon_test_util.hpp"

namespace vset::render {
namespace {

using tracking::CameraState;

using test::field_y_of;
using test::frame_v;
using test::intrinsics;
using test::look_at;
using test::test_format;

// The talent's polygon for a camera, derived here on its own: normal towards the camera, `along`
// to the camera's right.
struct Polygon {
    glm::dvec3 base, normal, along;
};
Polygon polygon_for(const TalentSettings& t, const glm::dvec3& eye) {
    Polygon p;
    p.base = glm::dvec3(t.position, 0.0);
    const glm::dvec2 n = glm::normalize(glm::dvec2(eye) - t.position);
    p.normal = glm::dvec3(n, 0.0);
    p.along = glm::dvec3(-n.y, n.x, 0.0);
    return p;
}

// A matte of the rectangle s in [s0, s1], h in [h0, h1] of the talent's polygon, as `camera` sees
// it: every pixel's coverage by 4 x 4 view rays that meet the polygon's plane.
cv::Mat rectangle_matte(const VideoFormat& f, const CameraState& camera, int parity, const TalentSettings& t, double s0,
                        double s1, double h0, double h1) {
    const Polygon poly = polygon_for(t, camera.pose.position);
    const tracking::Intrinsics k = intrinsics(f, camera);
    cv::Mat m(f.field_height(), f.width, CV_8UC1);
    for (int r = 0; r < m.rows; ++r) {
        for (int c = 0; c < m.cols; ++c) {
            int hits = 0;
            for (int j = 0; j < 4; ++j) {
                for (int i = 0; i < 4; ++i) {
                    const double u = c + (i + 0.5) / 4.0;
                    const double v = frame_v(f, parity, r + (j + 0.5) / 4.0);
                    const glm::dvec3 d = tracking::ray_direction(k, camera.pose.orientation, u, v);
                    const double den = glm::dot(d, poly.normal);
                    if (std::abs(den) < 1e-12) {
                        continue;
                    }
                    const double along_ray = glm::dot(poly.base - camera.pose.position, poly.normal) / den;
                    if (along_ray <= 0.0) {
                        continue;
                    }
                    const glm::dvec3 x = camera.pose.position + along_ray * d;
                    const double s = glm::dot(x - poly.base, poly.along);
                    hits += s >= s0 && s <= s1 && x.z >= h0 && x.z <= h1 ? 1 : 0;
                }
            }
            m.at<std::uint8_t>(r, c) = static_cast<std::uint8_t>((hits * 255 + 8) / 16);
        }
    }
    return m;
}

cv::Mat uniform_matte(const VideoFormat& f, std::uint8_t v) {
    return cv::Mat(f.field_height(), f.width, CV_8UC1, cv::Scalar(v));
}

// What the pass does to a white background: 1 - result, per field pixel.
cv::Mat darkening(const ShadowPass& pass, const VideoFormat& f) {
    const auto w = static_cast<std::size_t>(f.width);
    std::vector<float> rgb(3 * w), other(4 * w, 0.f);
    cv::Mat out(f.field_height(), f.width, CV_32FC1);
    for (int r = 0; r < f.field_height(); ++r) {
        std::fill(rgb.begin(), rgb.end(), 1.f);
        pass.run(KeyedRow{r, f.width, other.data(), other.data() + w, other.data() + 2 * w, other.data() + 3 * w,
                          rgb.data(), rgb.data() + w, rgb.data() + 2 * w});
        for (int c = 0; c < f.width; ++c) {
            out.at<float>(r, c) = 1.f - rgb[static_cast<std::size_t>(c)];
            EXPECT_FLOAT_EQ(rgb[static_cast<std::size_t>(c)], rgb[w + static_cast<std::size_t>(c)]);
        }
    }
    return out;
}

// A light `elevation` above the horizon, shining horizontally along `heading` (x, y).
ShadowSettings light(double heading_x, double heading_y, double elevation_deg) {
    ShadowSettings s;
    const glm::dvec2 h = glm::normalize(glm::dvec2(heading_x, heading_y));
    const double e = tracking::deg_to_rad(elevation_deg);
    s.light_direction = {h.x * std::cos(e), h.y * std::cos(e), -std::sin(e)};
    s.strength = 1.0;
    s.softness = 0.0;
    return s;
}

// Where a world point lands on the pass's low-res raster (continuous, pixel centres at + 0.5).
std::optional<cv::Point2d> to_low_res(const ShadowPass& pass, const VideoFormat& f, const CameraState& c, int parity,
                                      const glm::dvec3& world) {
    const auto p = tracking::project_point(intrinsics(f, c), c.pose, world);
    if (!p) {
        return std::nullopt;
    }
    const cv::Size low = pass.low_res_size();
    return cv::Point2d(p->x * low.width / f.width, field_y_of(f, parity, p->y) * low.height / f.field_height());
}

// Signed distance from a convex polygon's boundary (negative inside), in its own units.
double signed_distance(const std::vector<cv::Point2d>& poly, const cv::Point2d& p) {
    double dist = 1e300;
    bool inside = true;
    double orientation = 0.0;
    for (std::size_t i = 0; i < poly.size(); ++i) {
        const cv::Point2d a = poly[i], b = poly[(i + 1) % poly.size()];
        const cv::Point2d ab = b - a, ap = p - a;
        const double t = std::clamp(ap.dot(ab) / ab.dot(ab), 0.0, 1.0);
        dist = std::min(dist, cv::norm(ap - t * ab));
        const double cross = ab.x * ap.y - ab.y * ap.x;
        if (orientation == 0.0) {
            orientation = cross;
        } else if (cross * orientation < 0.0) {
            inside = false;
        }
    }
    return inside ? -dist : dist;
}

// Every low-res pixel is shadowed (> 0.5) exactly where its centre is inside `quad`, except
// within `tolerance` low-res pixels of its boundary. Returns the count of shadowed pixels.
int expect_footprint(const ShadowPass& pass, const std::vector<cv::Point2d>& quad, double tolerance) {
    const cv::Mat& map = pass.low_res_shadow();
    int shadowed = 0, wrong = 0;
    for (int j = 0; j < map.rows; ++j) {
        for (int i = 0; i < map.cols; ++i) {
            const bool lit = map.at<float>(j, i) > 0.5f;
            shadowed += lit ? 1 : 0;
            const double d = signed_distance(quad, {i + 0.5, j + 0.5});
            if (std::abs(d) > tolerance && lit != (d < 0.0)) {
                ++wrong;
                ADD_FAILURE() << "low-res pixel (" << i << ", " << j << ") shadow " << map.at<float>(j, i)
                              << " but distance to the footprint " << d;
                if (wrong > 5) {
                    return shadowed;
                }
            }
        }
    }
    return shadowed;
}

// The floor point seen through frame coordinates (u, v).
glm::dvec3 floor_at(const VideoFormat& f, const CameraState& c, double u, double v) {
    const glm::dvec3 d = tracking::ray_direction(intrinsics(f, c), c.pose.orientation, u, v);
    return c.pose.position + d * (-c.pose.position.z / d.z);
}

// ---- Settings ------------------------------------------------------------------------------------

ShadowSettings parse_shadow(const std::string& text) {
    auto doc = config::Document::parse_string(text, "scene.toml");
    auto t = doc->root().table("shadow");
    EXPECT_TRUE(t.has_value());
    return shadow_settings_from(*t);
}
TalentSettings parse_talent(const std::string& text) {
    auto doc = config::Document::parse_string(text, "scene.toml");
    auto t = doc->root().table("talent");
    EXPECT_TRUE(t.has_value());
    return talent_settings_from(*t);
}
using test::config_error_key;

TEST(ShadowSettings, DefaultsAndEveryKey) {
    const ShadowSettings d = parse_shadow("[shadow]\nlight_direction = [0, 0, -1]\n");
    EXPECT_DOUBLE_EQ(d.strength, 0.5);
    EXPECT_DOUBLE_EQ(d.softness, 0.05);
    EXPECT_DOUBLE_EQ(d.max_sigma_m, 0.5);
    EXPECT_EQ(d.resolution, 4);
    EXPECT_EQ(d.levels, 4);
    const ShadowSettings s = parse_shadow(
        "[shadow]\nlight_direction = [0.5, -1, -2]\nstrength = 0.3\nsoftness = 0.1\nmax_sigma_m = 0.25\n"
        "resolution = 8\nlevels = 6\n");
    EXPECT_DOUBLE_EQ(s.light_direction.x, 0.5);
    EXPECT_DOUBLE_EQ(s.light_direction.y, -1.0);
    EXPECT_DOUBLE_EQ(s.light_direction.z, -2.0);
    EXPECT_DOUBLE_EQ(s.strength, 0.3);
    EXPECT_DOUBLE_EQ(s.softness, 0.1);
    EXPECT_DOUBLE_EQ(s.max_sigma_m, 0.25);
    EXPECT_EQ(s.resolution, 8);
    EXPECT_EQ(s.levels, 6);

    const TalentSettings td = parse_talent("[talent]\n");
    EXPECT_DOUBLE_EQ(td.position.x, 0.0);
    EXPECT_DOUBLE_EQ(td.position.y, 3.5);
    EXPECT_DOUBLE_EQ(td.width_m, 1.0);
    EXPECT_DOUBLE_EQ(td.height_m, 2.0);
    EXPECT_DOUBLE_EQ(td.depth_m, 0.3);
    const TalentSettings t =
        parse_talent("[talent]\nposition = [1, 4]\nwidth_m = 0.8\nheight_m = 1.9\ndepth_m = 0.4\n");
    EXPECT_DOUBLE_EQ(t.position.x, 1.0);
    EXPECT_DOUBLE_EQ(t.position.y, 4.0);
    EXPECT_DOUBLE_EQ(t.width_m, 0.8);
    EXPECT_DOUBLE_EQ(t.height_m, 1.9);
    EXPECT_DOUBLE_EQ(t.depth_m, 0.4);
}

TEST(ShadowSettings, RejectsBadValuesNamingTheKey) {
    const auto shadow = [](const std::string& body) {
        return config_error_key([&] { parse_shadow("[shadow]\n" + body); });
    };
    const std::string ok = "light_direction = [0, 1, -1]\n";
    EXPECT_EQ(shadow("light_direction = [1, 0, 0]\n"), "shadow.light_direction");       // parallel to the floor
    EXPECT_EQ(shadow("light_direction = [0, 0, 1]\n"), "shadow.light_direction");       // upwards
    EXPECT_EQ(shadow("light_direction = [1, 0, -0.001]\n"), "shadow.light_direction");  // 0.06 degree
    EXPECT_EQ(shadow("light_direction = [0, 0, 0]\n"), "shadow.light_direction");
    EXPECT_EQ(shadow("light_direction = [0, -1]\n"), "shadow.light_direction");
    EXPECT_EQ(shadow("strength = 0.5\n"), "shadow.light_direction");  // required
    EXPECT_EQ(shadow(ok + "strength = 1.5\n"), "shadow.strength");
    EXPECT_EQ(shadow(ok + "softness = -0.1\n"), "shadow.softness");
    EXPECT_EQ(shadow(ok + "max_sigma_m = 11\n"), "shadow.max_sigma_m");
    EXPECT_EQ(shadow(ok + "resolution = 3\n"), "shadow.resolution");
    EXPECT_EQ(shadow(ok + "resolution = 16\n"), "shadow.resolution");
    EXPECT_EQ(shadow(ok + "levels = 0\n"), "shadow.levels");
    EXPECT_EQ(shadow(ok + "levels = 9\n"), "shadow.levels");
    EXPECT_EQ(shadow(ok + "colour = 1\n"), "shadow.colour");  // unknown key

    const auto talent = [](const std::string& body) {
        return config_error_key([&] { parse_talent("[talent]\n" + body); });
    };
    EXPECT_EQ(talent("width_m = 0\n"), "talent.width_m");  // degenerate size
    EXPECT_EQ(talent("height_m = 0\n"), "talent.height_m");
    EXPECT_EQ(talent("depth_m = -1\n"), "talent.depth_m");
    EXPECT_EQ(talent("position = [1, 2, 3]\n"), "talent.position");
    EXPECT_EQ(talent("hight_m = 2\n"), "talent.hight_m");

    try {
        parse_shadow("[shadow]\nlight_direction = [1, 0, 0]\n");
        ADD_FAILURE() << "no error";
    } catch (const config::ConfigError& e) {
        EXPECT_NE(std::string(e.what()).find("downwards"), std::string::npos) << e.what();
    }
}

TEST(ShadowSettings, ConstructorRejectsWhatTheReaderWould) {
    const VideoFormat f = test_format(64, 36, false);
    ShadowSettings s;
    TalentSettings t;
    EXPECT_NO_THROW(ShadowPass(s, t, f));
    s.light_direction = {1, 0, 0};
    EXPECT_THROW(ShadowPass(s, t, f), std::invalid_argument);
    s = {};
    s.resolution = 3;
    EXPECT_THROW(ShadowPass(s, t, f), std::invalid_argument);
    s = {};
    s.levels = 0;
    EXPECT_THROW(ShadowPass(s, t, f), std::invalid_argument);
    s = {};
    t.width_m = 0.0;
    EXPECT_THROW(ShadowPass(s, t, f), std::invalid_argument);
    t = {};
    t.height_m = std::nan("");
    EXPECT_THROW(ShadowPass(s, t, f), std::invalid_argument);
}

// ---- Geometry ------------------------------------------------------------------------------------

// Overhead light: the flat polygon would cast a line; the shadow is the talent's depth deep,
// centred on the base line, under the rectangle's width. Interlaced, both parities.
TEST(ShadowPass, OverheadLightLandsAtTheFeet) {
    const VideoFormat f = test_format(640, 360, true);
    TalentSettings t;
    t.depth_m = 0.6;
    ShadowSettings s = light(0, 1, 90);
    s.light_direction = {0, 0, -1};
    const CameraState cam = look_at({0.5, 0.0, 3.0}, {0.0, 3.5, 0.0}, 1.0);
    for (int parity : {0, 1}) {
        ShadowPass pass(s, t, f);
        pass.set_matte(rectangle_matte(f, cam, parity, t, -0.3, 0.3, 0.0, 1.8), cam, parity);
        pass.begin_field(cam, parity);
        ASSERT_TRUE(pass.active());
        EXPECT_EQ(pass.stats().widened, 1u);
        const Polygon poly = polygon_for(t, cam.pose.position);
        // The rectangle's h in [0, 1.8] of 2 m maps to depth_m * (h / H - 1/2) across the base line.
        std::vector<cv::Point2d> quad;
        for (const auto& [sv, hv] : {std::pair{-0.3, 0.0}, {0.3, 0.0}, {0.3, 1.8}, {-0.3, 1.8}}) {
            const glm::dvec3 floor = poly.base + sv * poly.along + t.depth_m * (hv / t.height_m - 0.5) * poly.normal;
            quad.push_back(to_low_res(pass, f, cam, parity, floor).value());
        }
        const int shadowed = expect_footprint(pass, quad, 1.0);
        EXPECT_GT(shadowed, 40);
        // Nothing falls outside the band at the feet.
        const cv::Mat& map = pass.low_res_shadow();
        for (int j = 0; j < map.rows; ++j) {
            for (int i = 0; i < map.cols; ++i) {
                if (map.at<float>(j, i) > 0.f) {
                    EXPECT_LE(signed_distance(quad, {i + 0.5, j + 0.5}), 1.5) << i << ", " << j;
                }
            }
        }
    }
}

// A low light from behind the talent: the shadow falls towards the camera and is as long as the
// rectangle's height over tan(elevation); its footprint is the corners' projection along the light.
TEST(ShadowPass, LowLightFromBehindCastsTowardsTheCameraAtTheAnalyticLength) {
    const VideoFormat f = test_format(480, 270, false);
    const TalentSettings t;
    const double elevation = 35.0;
    const ShadowSettings s = light(0.0, -1.0, elevation);  // shining towards -Y, the camera's side
    const CameraState cam = look_at({0.0, -3.5, 2.5}, {0.0, 2.0, 0.5}, 1.1);
    ShadowPass pass(s, t, f);
    const double top = 1.8;
    pass.set_matte(rectangle_matte(f, cam, 0, t, -0.35, 0.35, 0.0, top), cam, 0);
    pass.begin_field(cam, 0);
    ASSERT_TRUE(pass.active());
    EXPECT_EQ(pass.stats().widened, 0u);

    const Polygon poly = polygon_for(t, cam.pose.position);
    std::vector<cv::Point2d> quad;
    for (const auto& [sv, hv] : {std::pair{-0.35, 0.0}, {0.35, 0.0}, {0.35, top}, {-0.35, top}}) {
        const glm::dvec3 corner = poly.base + sv * poly.along + glm::dvec3(0, 0, hv);
        const glm::dvec3 floor = corner + s.light_direction * (-corner.z / s.light_direction.z);
        quad.push_back(to_low_res(pass, f, cam, 0, floor).value());
    }
    EXPECT_GT(expect_footprint(pass, quad, 1.0), 100);

    // Length along the centre line (the image column of x = 0): the 50 % crossing nearest the camera.
    const cv::Mat dark = darkening(pass, f);
    const auto feet = tracking::project_point(intrinsics(f, cam), cam.pose, poly.base);
    ASSERT_TRUE(feet.has_value());
    const int col = static_cast<int>(feet->x);
    int tip_row = -1;
    for (int r = f.field_height() - 1; r > 0; --r) {
        if (dark.at<float>(r - 1, col) >= 0.5f && dark.at<float>(r, col) < 0.5f) {
            tip_row = r;
            break;
        }
    }
    ASSERT_GT(tip_row, 0);
    const float a = dark.at<float>(tip_row - 1, col), b = dark.at<float>(tip_row, col);
    const double v_tip = tip_row - 1 + 0.5 + (a - 0.5) / (a - b);
    const glm::dvec3 tip = floor_at(f, cam, col + 0.5, v_tip);
    const double length = t.position.y - tip.y;
    const double expected = top / std::tan(tracking::deg_to_rad(elevation));
    // One low-res pixel (4 field rows) of floor at the tip.
    const double pixel_m =
        std::abs(floor_at(f, cam, col + 0.5, v_tip + 2.0).y - floor_at(f, cam, col + 0.5, v_tip - 2.0).y);
    EXPECT_NEAR(length, expected, pixel_m) << "pixel " << pixel_m << " m";
    EXPECT_GT(length, 2.0);  // towards the camera, and long
}

// The matte of the previous field was keyed with the previous camera; the shadow is cast for the
// current one, so it stays on the floor under a moving camera.
TEST(ShadowPass, PreviousMatteIsUnprojectedWithItsOwnCamera) {
    const VideoFormat f = test_format(480, 270, true);
    const TalentSettings t;
    const ShadowSettings s = light(1.0, -0.5, 40.0);
    const CameraState before = look_at({-0.5, -1.5, 2.5}, {0.0, 3.0, 0.0}, 1.1);
    const CameraState after = look_at({0.3, -1.2, 2.6}, {0.3, 3.2, 0.0}, 1.0);
    ShadowPass pass(s, t, f);
    pass.begin_field(before, 0);  // no matte yet: counted, nothing cast
    EXPECT_EQ(pass.stats().no_matte, 1u);
    EXPECT_FALSE(pass.active());
    pass.set_matte(rectangle_matte(f, before, 0, t, -0.4, 0.4, 0.0, 1.7));  // keyed with `before`, parity 0
    pass.begin_field(after);                                                // the next field: parity 1
    ASSERT_TRUE(pass.active());
    const Polygon poly = polygon_for(t, before.pose.position);
    std::vector<cv::Point2d> quad;
    for (const auto& [sv, hv] : {std::pair{-0.4, 0.0}, {0.4, 0.0}, {0.4, 1.7}, {-0.4, 1.7}}) {
        const glm::dvec3 corner = poly.base + sv * poly.along + glm::dvec3(0, 0, hv);
        const glm::dvec3 floor = corner + s.light_direction * (-corner.z / s.light_direction.z);
        quad.push_back(to_low_res(pass, f, after, 1, floor).value());
    }
    EXPECT_GT(expect_footprint(pass, quad, 1.0), 50);
}

TEST(ShadowPass, APassRebuiltForAQualityStepUnprojectsTheNextMatteWithTheCameraItWasKeyedWith) {
    const VideoFormat f = test_format(480, 270, true);
    const TalentSettings t;
    ShadowSettings s = light(1.0, -0.5, 40.0);
    s.resolution = 2;
    const CameraState before = look_at({-0.5, -1.5, 2.5}, {0.0, 3.0, 0.0}, 1.1);
    const CameraState after = look_at({0.3, -1.2, 2.6}, {0.3, 3.2, 0.0}, 1.0);
    const cv::Mat matte = rectangle_matte(f, before, 0, t, -0.4, 0.4, 0.0, 1.7);
    ShadowPass coarse(s, t, f);
    coarse.begin_field(before, 0);
    // A quality step between the fields: the rebuilt pass against one that ran at that quality all along.
    QualityLevel level;
    level.shadow_resolution = 4;
    level.shadow_levels = s.levels;
    level.reflection_resolution = 0;
    std::unique_ptr<RowPass> rebuilt = coarse.at_quality(level);
    ASSERT_NE(rebuilt, nullptr);
    auto* stepped = dynamic_cast<ShadowPass*>(rebuilt.get());
    ASSERT_NE(stepped, nullptr);
    ShadowSettings s4 = s;
    s4.resolution = 4;
    ShadowPass steady(s4, t, f);
    steady.begin_field(before, 0);
    stepped->begin_field(after, -1, matte);
    steady.begin_field(after, -1, matte);
    ASSERT_TRUE(steady.active());
    EXPECT_EQ(cv::norm(darkening(*stepped, f), darkening(steady, f), cv::NORM_INF), 0.0);
}

// ---- What is darkened ----------------------------------------------------------------------------

std::vector<float> random_rows(int width, unsigned seed) {
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> u(0.f, 1.2f);
    std::vector<float> v(7 * static_cast<std::size_t>(width));
    for (float& x : v) {
        x = u(rng);
    }
    return v;
}

// Runs every row on random backgrounds; returns the backgrounds before and after.
std::pair<std::vector<std::vector<float>>, std::vector<std::vector<float>>> run_rows(const ShadowPass& pass,
                                                                                     const VideoFormat& f) {
    std::vector<std::vector<float>> before, after;
    const auto w = static_cast<std::size_t>(f.width);
    for (int r = 0; r < f.field_height(); ++r) {
        std::vector<float> row = random_rows(f.width, static_cast<unsigned>(r));
        before.push_back(row);
        pass.run(KeyedRow{r, f.width, row.data(), row.data() + w, row.data() + 2 * w, row.data() + 3 * w,
                          row.data() + 4 * w, row.data() + 5 * w, row.data() + 6 * w});
        after.push_back(row);
    }
    return {before, after};
}

bool bit_identical(const std::vector<std::vector<float>>& a, const std::vector<std::vector<float>>& b) {
    for (std::size_t i = 0; i < a.size(); ++i) {
        if (std::memcmp(a[i].data(), b[i].data(), a[i].size() * sizeof(float)) != 0) {
            return false;
        }
    }
    return true;
}

struct Scene1 {
    VideoFormat f = test_format(480, 270, false);
    TalentSettings t;
    CameraState cam = look_at({0.4, -3.0, 2.2}, {0.0, 2.5, 0.6}, 1.1);  // all of the polygon in view
};

TEST(ShadowPass, StrengthZeroLeavesTheBackgroundBitIdentical) {
    Scene1 sc;
    ShadowSettings s = light(0.3, -1.0, 40.0);
    s.strength = 0.0;
    s.softness = 0.1;
    ShadowPass pass(s, sc.t, sc.f);
    pass.set_matte(uniform_matte(sc.f, 255), sc.cam, 0);
    pass.begin_field(sc.cam, 0);
    EXPECT_FALSE(pass.active());
    const auto [before, after] = run_rows(pass, sc.f);
    EXPECT_TRUE(bit_identical(before, after));
}

TEST(ShadowPass, TransparentMatteDarkensNothing) {
    Scene1 sc;
    ShadowSettings s = light(0.3, -1.0, 40.0);
    s.softness = 0.1;
    ShadowPass pass(s, sc.t, sc.f);
    pass.set_matte(uniform_matte(sc.f, 0), sc.cam, 0);
    pass.begin_field(sc.cam, 0);
    EXPECT_FALSE(pass.active());
    EXPECT_EQ(pass.stats().shadowed, 0u);
    EXPECT_EQ(pass.stats().nothing_cast, 1u);
    const auto [before, after] = run_rows(pass, sc.f);
    EXPECT_TRUE(bit_identical(before, after));
}

// Hard shadow of an opaque matte: exactly `strength` inside the polygon's projection, nothing
// (bit-identical) outside it, transitions only within a low-res pixel of its edges.
TEST(ShadowPass, OpaqueMatteDarkensExactlyTheProjectedRegionByStrength) {
    Scene1 sc;
    ShadowSettings s = light(0.3, -1.0, 40.0);
    s.strength = 0.6;
    ShadowPass pass(s, sc.t, sc.f);
    pass.set_matte(uniform_matte(sc.f, 255), sc.cam, 0);
    pass.begin_field(sc.cam, 0);
    ASSERT_TRUE(pass.active());
    const Polygon poly = polygon_for(sc.t, sc.cam.pose.position);
    std::vector<cv::Point2d> quad;  // in field pixels
    const double hw = 0.5 * sc.t.width_m;
    for (const auto& [sv, hv] : {std::pair{-hw, 0.0}, {hw, 0.0}, {hw, sc.t.height_m}, {-hw, sc.t.height_m}}) {
        const glm::dvec3 corner = poly.base + sv * poly.along + glm::dvec3(0, 0, hv);
        const glm::dvec3 floor = corner + s.light_direction * (-corner.z / s.light_direction.z);
        const auto p = tracking::project_point(intrinsics(sc.f, sc.cam), sc.cam.pose, floor);
        ASSERT_TRUE(p.has_value());
        quad.emplace_back(p->x, p->y);
    }
    const auto [before, after] = run_rows(pass, sc.f);
    const double edge = 1.5 * s.resolution;  // a low-res pixel and the bilinear taps
    int inside = 0, outside = 0;
    for (int r = 0; r < sc.f.field_height(); ++r) {
        for (int c = 0; c < sc.f.width; ++c) {
            const double d = signed_distance(quad, {c + 0.5, r + 0.5});
            for (int ch = 4; ch < 7; ++ch) {
                const std::size_t i = static_cast<std::size_t>(ch * sc.f.width + c);
                if (d < -edge) {
                    ASSERT_NEAR(after[r][i], before[r][i] * 0.4f, 1e-5f) << c << ", " << r;
                    ++inside;
                } else if (d > edge) {
                    ASSERT_EQ(after[r][i], before[r][i]) << c << ", " << r;
                    ++outside;
                }
            }
            for (int ch = 0; ch < 4; ++ch) {  // the live element is not the pass's business
                const std::size_t i = static_cast<std::size_t>(ch * sc.f.width + c);
                ASSERT_EQ(after[r][i], before[r][i]);
            }
        }
    }
    EXPECT_GT(inside, 3 * 2000);
    EXPECT_GT(outside, 3 * 50000);
}

// 10-90 % width of a rising or falling edge along a row, field pixels (-1: no clean edge).
double edge_width(const cv::Mat& dark, int row, int from, int to, double level) {
    std::vector<double> v;
    for (int c = from; c != to; c += (to > from ? 1 : -1)) {
        v.push_back(dark.at<float>(row, c) / level);
    }
    const auto crossing = [&](double x) {
        for (std::size_t i = 1; i < v.size(); ++i) {
            if (v[i - 1] < x && v[i] >= x) {
                return static_cast<double>(i) - 1 + (x - v[i - 1]) / (v[i] - v[i - 1]);
            }
        }
        return -1.0;
    };
    const double a = crossing(0.1), b = crossing(0.9);
    return a < 0 || b < 0 ? -1.0 : b - a;
}

// Hard near the contact line, soft far from it: the side edge's 10-90 % width grows with the
// height of the point casting it, as 2.563 sigma (the Gaussian's) with sigma = softness * h on
// the floor, through the floor's scale in the picture (computed here from view rays).
TEST(ShadowPass, PenumbraGrowsWithHeightAboveTheContactLine) {
    const VideoFormat f = test_format(480, 270, false);
    const TalentSettings t;
    ShadowSettings s = light(0.0, -1.0, 45.0);  // towards the camera: floor y = 3.5 - h
    s.softness = 0.15;
    s.levels = 8;
    s.resolution = 2;
    // The camera on the line x = 0.5 of the shadow's right edge: that edge is a vertical image line.
    const CameraState cam = look_at({0.5, -3.0, 2.6}, {0.5, 2.5, 0.3}, 1.2);
    ShadowPass pass(s, t, f);
    pass.set_matte(uniform_matte(f, 255), cam, 0);
    pass.begin_field(cam, 0);
    ASSERT_TRUE(pass.active());
    const cv::Mat dark = darkening(pass, f);
    const tracking::Intrinsics k = intrinsics(f, cam);
    const int edge_col = static_cast<int>(k.cx);
    std::vector<double> widths;
    for (double h : {0.2, 0.6, 1.0, 1.4}) {
        const auto p = tracking::project_point(k, cam.pose, {0.5, t.position.y - h, 0.0});
        ASSERT_TRUE(p.has_value());
        const int row = static_cast<int>(p->y);
        // Expected: sigma_m through the area-equivalent scale of the floor at this pixel.
        const glm::dvec3 fl = floor_at(f, cam, edge_col - 0.5, row + 0.5),
                         fr = floor_at(f, cam, edge_col + 1.5, row + 0.5);
        const glm::dvec3 fu = floor_at(f, cam, edge_col + 0.5, row), fd = floor_at(f, cam, edge_col + 0.5, row + 1.0);
        const double m_per_px = std::sqrt(std::abs(glm::cross(fr - fl, fd - fu).z) / 2.0);
        const double sigma_px = s.softness * h / m_per_px;
        const double w = edge_width(dark, row, edge_col + 60, edge_col - 60, 1.0);
        ASSERT_GT(w, 0.0) << "h " << h;
        // The low-res sampling adds about one low-res pixel to a hard edge.
        const double expected = std::sqrt(std::pow(2.563 * sigma_px, 2) + std::pow(0.8 * s.resolution, 2));
        EXPECT_NEAR(w, expected, 0.15 * expected + 1.0) << "h " << h << " sigma " << sigma_px << " px";
        std::printf("h %.1f m: sigma %.2f px, 10-90 %% width %.2f px (expected %.2f)\n", h, sigma_px, w, expected);
        widths.push_back(w);
    }
    for (std::size_t i = 1; i < widths.size(); ++i) {
        EXPECT_GT(widths[i], widths[i - 1] + 2.0);
    }
    // The contact line itself (the shadow's edge at the feet, rising along the column) is hard.
    const auto feet = tracking::project_point(k, cam.pose, {0.0, t.position.y, 0.0});
    ASSERT_TRUE(feet.has_value());
    std::vector<double> column;
    for (int r = static_cast<int>(feet->y) - 12; r < static_cast<int>(feet->y) + 12; ++r) {
        column.push_back(dark.at<float>(r, static_cast<int>(feet->x)));
    }
    cv::Mat col_mat(1, static_cast<int>(column.size()), CV_32FC1);
    for (std::size_t i = 0; i < column.size(); ++i) {
        col_mat.at<float>(0, static_cast<int>(i)) = static_cast<float>(column[i]);
    }
    const double contact = edge_width(col_mat, 0, 0, col_mat.cols, 1.0);
    ASSERT_GT(contact, 0.0);
    EXPECT_LT(contact, 1.5 * s.resolution);
    EXPECT_LT(contact * 3.0, widths.back());
}

// ---- Hard cases ----------------------------------------------------------------------------------

void expect_untouched(const ShadowPass& pass, const VideoFormat& f) {
    const auto [before, after] = run_rows(pass, f);
    EXPECT_TRUE(bit_identical(before, after));
    for (const auto& row : after) {
        for (float v : row) {
            ASSERT_TRUE(std::isfinite(v));
        }
    }
}

// The camera straight above the talent is in the plane of any vertical polygon through its base:
// no homography; the field is skipped and counted.
TEST(ShadowPass, EdgeOnPolygonSkipsTheFieldAndCountsIt) {
    const VideoFormat f = test_format(320, 180, true);
    const TalentSettings t;
    const ShadowSettings s = light(0.5, -1.0, 50.0);
    for (const double off : {0.0, 0.0004}) {
        CameraState cam;
        cam.pose.position = {t.position.x + off, t.position.y, 6.0};
        cam.pose.orientation = tracking::orientation_from_ptr({0.0, -1.5707963267948966, 0.0});
        cam.hfov = 1.0;
        ShadowPass pass(s, t, f);
        pass.set_matte(uniform_matte(f, 255), cam, 0);
        pass.begin_field(cam, 0);
        EXPECT_EQ(pass.stats().skipped_edge_on, 1u) << off;
        EXPECT_FALSE(pass.active());
        expect_untouched(pass, f);
        const cv::Mat& map = pass.low_res_shadow();
        EXPECT_EQ(cv::countNonZero(map), 0);
    }
    // 2 cm off: a valid (steep) homography; finite, and the shadow is where the light puts it.
    CameraState cam;
    cam.pose.position = {t.position.x + 0.02, t.position.y, 6.0};
    cam.pose.orientation = tracking::orientation_from_ptr({0.0, -1.5707963267948966, 0.0});
    cam.hfov = 1.0;
    ShadowPass pass(s, t, f);
    pass.set_matte(uniform_matte(f, 255), cam, 0);
    pass.begin_field(cam, 0);
    EXPECT_EQ(pass.stats().skipped_edge_on, 0u);
    const cv::Mat dark = darkening(pass, f);
    EXPECT_TRUE(cv::checkRange(dark, true, nullptr, -1e-6, 1.0 + 1e-6));
}

TEST(ShadowPass, CameraLookingAwayDarkensNothing) {
    const VideoFormat f = test_format(320, 180, false);
    const TalentSettings t;
    ShadowSettings s = light(0.0, -1.0, 30.0);  // the shadow falls towards (and under) the camera
    s.softness = 0.1;
    const CameraState cam = look_at({0.0, -1.0, 1.6}, {0.0, -6.0, 0.5}, 1.2);  // talent behind it
    ShadowPass pass(s, t, f);
    pass.set_matte(uniform_matte(f, 255), cam, 0);  // even an all-opaque matte
    pass.begin_field(cam, 0);
    EXPECT_FALSE(pass.active());
    EXPECT_GE(pass.stats().out_of_view, 1u);
    expect_untouched(pass, f);
}

TEST(ShadowPass, DegenerateCamerasAreSkippedNotCrashed) {
    const VideoFormat f = test_format(320, 180, false);
    const TalentSettings t;
    const ShadowSettings s = light(0.0, -1.0, 30.0);
    CameraState on_floor = look_at({0.0, -1.0, 1.0}, {0.0, 3.5, 0.0}, 1.0);
    on_floor.pose.position.z = 0.0;  // every floor point on the horizon line
    CameraState no_fov = look_at({0.0, -1.0, 1.6}, {0.0, 3.5, 0.0}, 1.0);
    no_fov.hfov = 0.0;
    CameraState nan_pos = no_fov;
    nan_pos.hfov = 1.0;
    nan_pos.pose.position.x = std::nan("");
    CameraState zero_q = nan_pos;
    zero_q.pose.position.x = 0.0;
    zero_q.pose.orientation = glm::dquat(0, 0, 0, 0);
    for (const CameraState& cam : {on_floor, no_fov, nan_pos, zero_q}) {
        ShadowPass pass(s, t, f);
        pass.set_matte(uniform_matte(f, 255), cam, 0);
        pass.begin_field(cam, 0);
        EXPECT_FALSE(pass.active());
        EXPECT_EQ(pass.stats().skipped_degenerate + pass.stats().skipped_edge_on, 1u);
        expect_untouched(pass, f);
    }
}

TEST(ShadowPass, BadMattesAndRowsAreRejectedOrIgnored) {
    const VideoFormat f = test_format(320, 180, false);
    ShadowPass pass(light(0.0, -1.0, 30.0), TalentSettings{}, f);
    EXPECT_THROW(pass.set_matte(cv::Mat(10, 10, CV_8UC1)), std::invalid_argument);
    EXPECT_THROW(pass.set_matte(cv::Mat(180, 320, CV_32FC1)), std::invalid_argument);
    const CameraState cam = look_at({0.0, -1.0, 2.0}, {0.0, 3.5, 0.0}, 1.1);
    pass.set_matte(uniform_matte(f, 255), cam, 0);
    pass.set_matte(cv::Mat());  // clears it
    pass.begin_field(cam, 0);
    EXPECT_EQ(pass.stats().no_matte, 1u);
    pass.set_matte(uniform_matte(f, 255), cam, 0);
    pass.begin_field(cam, 0);
    ASSERT_TRUE(pass.active());
    std::vector<float> row(7 * 100, 0.5f);
    const std::vector<float> copy = row;
    // A row of another width, or out of range: ignored.
    pass.run(KeyedRow{10, 100, row.data(), row.data() + 100, row.data() + 200, row.data() + 300, row.data() + 400,
                      row.data() + 500, row.data() + 600});
    EXPECT_EQ(row, copy);
    pass.run(KeyedRow{-1, 100, row.data(), row.data() + 100, row.data() + 200, row.data() + 300, row.data() + 400,
                      row.data() + 500, row.data() + 600});
    EXPECT_EQ(row, copy);
}

// ---- Accuracy ------------------------------------------------------------------------------------

// The progressive blur against a direct per-pixel variable-sigma convolution: more levels come
// closer, and four levels are within a few per cent of the shadow's depth.
TEST(ShadowAccuracy, ProgressiveBlurApproachesTheReferenceConvolution) {
    const VideoFormat f = test_format(256, 144, false);
    TalentSettings t;
    ShadowSettings s = light(0.6, -1.0, 40.0);
    s.softness = 0.08;
    const CameraState cam = look_at({0.6, -2.5, 2.4}, {0.2, 2.4, 0.4}, 1.2);
    const cv::Mat matte = rectangle_matte(f, cam, 0, t, -0.3, 0.3, 0.0, 1.8);
    const cv::Mat reference = reference_shadow(s, t, f, cam, 0, matte);
    ASSERT_GT(cv::countNonZero(reference > 0.5f), 200);
    std::vector<double> mae;
    for (int levels : {1, 2, 4, 8}) {
        s.levels = levels;
        s.resolution = 1;  // the blur's own error; the resolution's is the bench's table
        const ShadowError e = shadow_error(s, t, f, cam, 0, matte, reference);
        ASSERT_GT(e.pixels, 500);
        mae.push_back(e.mean_abs);
        std::printf("levels %d resolution %d: mean %.4f rms %.4f max %.4f over %ld pixels\n", levels, s.resolution,
                    e.mean_abs, e.rms, e.max_abs, e.pixels);
    }
    // Progressive beats one uniform blur, and each doubling of the levels halves the error at least.
    EXPECT_LT(mae[1], mae[0]);
    EXPECT_LT(mae[2], 0.5 * mae[1]);
    EXPECT_LT(mae[3], 0.5 * mae[2]);
    EXPECT_LT(mae[2], 0.015);
    EXPECT_LT(mae[3], 0.005);
}

// ---- In the compositor -----------------------------------------------------------------------------

// The pass in the real compositor, which feeds each field's matte to the next field's pass:
// field 1 has no shadow, field 2 has it, on the set only, where the light puts it.
TEST(ShadowPass, InTheCompositorTheNextFieldCarriesTheShadow) {
    const VideoFormat f = test_format(320, 180, false);
    const TalentSettings t;
    ShadowSettings s = light(0.0, -1.0, 40.0);
    s.strength = 0.5;
    const CameraState cam = look_at({0.0, -1.5, 2.2}, {0.0, 2.5, 0.5}, 1.2);
    RenderSettings settings = default_render_settings();
    auto owned = std::make_unique<ShadowPass>(s, t, f);
    ShadowPass* pass = owned.get();
    RowPasses passes;
    passes.push_back(std::move(owned));
    cv::Mat tex(64, 128, CV_32FC3, cv::Scalar(0.4, 0.4, 0.4));
    FieldCompositor comp(settings, f, Panorama(tex), std::move(passes));
    ASSERT_EQ(comp.pass_names(), std::vector<std::string>{"shadow"});

    // Live: an opaque grey rectangle on the polygon, backing elsewhere.
    const cv::Mat truth = rectangle_matte(f, cam, 0, t, -0.3, 0.3, 0.0, 1.8);
    const ColourCodec codec(f.matrix);
    VideoField live;
    live.image.create(f.width, f.field_height());
    std::vector<float> rgb(3 * static_cast<std::size_t>(f.width));
    const Rgb& bk = settings.keyer.backing;
    for (int r = 0; r < f.field_height(); ++r) {
        for (int c = 0; c < f.width; ++c) {
            const float a = truth.at<std::uint8_t>(r, c) / 255.f;
            float* p = &rgb[3 * static_cast<std::size_t>(c)];
            p[0] = a * 0.3f + (1 - a) * bk.r;
            p[1] = a * 0.3f + (1 - a) * bk.g;
            p[2] = a * 0.3f + (1 - a) * bk.b;
        }
        codec.encode_row(rgb.data(), f.width, live.image.y.ptr<std::uint8_t>(r), live.image.cb.ptr<std::uint8_t>(r),
                         live.image.cr.ptr<std::uint8_t>(r));
    }
    VideoField first, second;
    cv::Mat matte;
    comp.process(live, cam, first, matte);
    EXPECT_EQ(pass->stats().no_matte, 1u);
    comp.process(live, cam, second, matte);
    EXPECT_EQ(pass->stats().shadowed, 1u);

    // Where the floor is in shadow and no talent covers it: luma of 0.4 * (1 - 0.5 * shadow).
    const Polygon poly = polygon_for(t, cam.pose.position);
    const glm::dvec3 mid = poly.base + glm::dvec3(0, -0.9 / std::tan(tracking::deg_to_rad(40.0)), 0);
    const auto p = tracking::project_point(intrinsics(f, cam), cam.pose, mid);
    ASSERT_TRUE(p.has_value());
    const int r = static_cast<int>(p->y), c = static_cast<int>(p->x);
    ASSERT_EQ(truth.at<std::uint8_t>(r, c), 0);
    const Rgb lit = codec.decode_pixel(first.image.y.at<std::uint8_t>(r, c), first.image.cb.at<std::uint8_t>(r, c / 2),
                                       first.image.cr.at<std::uint8_t>(r, c / 2));
    const Rgb dark =
        codec.decode_pixel(second.image.y.at<std::uint8_t>(r, c), second.image.cb.at<std::uint8_t>(r, c / 2),
                           second.image.cr.at<std::uint8_t>(r, c / 2));
    EXPECT_NEAR(lit.g, 0.4f, 0.01f);
    EXPECT_NEAR(dark.g, 0.2f, 0.01f);
    // Far from the shadow nothing changed; the talent itself is not darkened.
    EXPECT_EQ(first.image.y.at<std::uint8_t>(5, 5), second.image.y.at<std::uint8_t>(5, 5));
    const auto chest = tracking::project_point(intrinsics(f, cam), cam.pose, poly.base + glm::dvec3(0, 0, 1.2));
    ASSERT_TRUE(chest.has_value());
    EXPECT_EQ(first.image.y.at<std::uint8_t>(static_cast<int>(chest->y), static_cast<int>(chest->x)),
              second.image.y.at<std::uint8_t>(static_cast<int>(chest->y), static_cast<int>(chest->x)));
}

}  // namespace
}  // namespace vset::render
