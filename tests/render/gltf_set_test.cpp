#include "render/gltf_set.hpp"
#include "render/gltf_background.hpp"

#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <string>

#include <glm/geometric.hpp>

#include "gltf_builder.hpp"
#include "render/compositor.hpp"
#include "render/settings.hpp"
#include "view_helpers.hpp"

namespace vset::render {
namespace {

using testing::GltfBuilder;
using tracking::CameraState;

constexpr double kPi = 3.14159265358979323846;

std::string temp_path(const std::string& name) {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    const auto dir = std::filesystem::temp_directory_path() / ("vset_gltf_" + std::string(info->name()));
    std::filesystem::create_directories(dir);
    return (dir / name).string();
}

SetGeometry load_built(GltfBuilder& b, const std::string& name = "set.gltf") {
    const std::string path = temp_path(name);
    b.write_gltf(path);
    return load_gltf(path);
}

GltfRenderSettings linear_settings(int samples = 16) {
    GltfRenderSettings s;
    s.light_samples = samples;
    s.tone = ToneMap::clamp;
    s.exposure = 1.0;
    return s;
}

using testing::look_at;
using testing::test_format;

const glm::dvec3 kDown(0.0, 0.0, -1.0);

// A Lambert floor (albedo 0.5) and one point light of 100 cd at (1, 5, 3).
GltfBuilder lit_floor() {
    GltfBuilder b;
    b.mesh_node(b.floor(20.0, b.material({0.5, 0.5, 0.5})));
    b.light_node(b.point_light({1, 1, 1}, 100.0), {1.0, 5.0, 3.0});
    return b;
}

TEST(GltfSet, LambertFloorUnderAPointLightMatchesTheHandComputedRadiance) {
    GltfBuilder b = lit_floor();
    const GltfSet set(load_built(b), linear_settings());
    // The floor point (0, 5, 0): d^2 = 1 + 9 = 10, cos = 3 / sqrt(10).
    const glm::vec3 l = set.radiance({0.0, 5.0, 2.0}, kDown, 0);
    const double expected = 0.5 / kPi * 100.0 * (3.0 / std::sqrt(10.0)) / 10.0;
    EXPECT_NEAR(l.r, expected, 1e-5 * expected);
    EXPECT_NEAR(l.g, expected, 1e-5 * expected);
    EXPECT_NEAR(l.b, expected, 1e-5 * expected);
}

TEST(GltfSet, RenderedPixelsAreTheExposedToneMappedRadianceOfTheirCameraRay) {
    GltfBuilder b = lit_floor();
    GltfRenderSettings s = linear_settings();
    s.tone = ToneMap::reinhard;
    s.exposure = 4.0;
    const GltfSet set(load_built(b), s);
    const VideoFormat f = test_format(64, 48, true);
    const CameraState cam = look_at({0.0, 0.0, 1.6}, {0.3, 3.0, 0.0}, 0.9);
    cv::Mat out;
    for (int parity = 0; parity < 2; ++parity) {
        set.render_planar(cam, f, parity, out);
        ASSERT_EQ(out.rows, 24);
        ASSERT_EQ(out.cols, 3 * 64);
        const tracking::Intrinsics k = tracking::Intrinsics::from_hfov(cam.hfov, f.width, f.height);
        for (const auto& [col, row] : {std::pair{5, 3}, std::pair{40, 20}, std::pair{63, 23}}) {
            // The ray of this field pixel, independently: frame row 2 r + parity.
            const glm::dvec3 d = tracking::ray_direction(k, cam.pose.orientation, col + 0.5, 2.0 * row + parity + 0.5);
            ASSERT_LT(d.z, 0.0);
            const glm::dvec3 p = cam.pose.position + d * (-cam.pose.position.z / d.z);  // on the floor
            const glm::dvec3 to_light = glm::dvec3(1.0, 5.0, 3.0) - p;
            const double d2 = glm::dot(to_light, to_light);
            const double radiance = 0.5 / kPi * 100.0 * (to_light.z / std::sqrt(d2)) / d2;
            const double x = 4.0 * radiance;
            EXPECT_NEAR(out.at<float>(row, col), x / (1.0 + x), 1e-4) << col << "," << row << " parity " << parity;
            EXPECT_NEAR(out.at<float>(row, 64 + col), x / (1.0 + x), 1e-4);
        }
    }
}

TEST(GltfSet, ToneMappersFollowTheirFormulas) {
    for (const float x : {0.f, 0.1f, 0.5f, 1.f, 2.f, 8.f, 100.f}) {
        EXPECT_FLOAT_EQ(tone_map(ToneMap::clamp, x), std::min(x, 1.f));
        EXPECT_FLOAT_EQ(tone_map(ToneMap::reinhard, x), x / (1.f + x));
        const double aces = x * (2.51 * x + 0.03) / (x * (2.43 * x + 0.59) + 0.14);
        EXPECT_NEAR(tone_map(ToneMap::aces, x), std::min(aces, 1.0), 1e-6);
    }
    EXPECT_NEAR(tone_map(ToneMap::aces, 1.f), 2.54 / 3.16, 1e-6);
    EXPECT_EQ(tone_map(ToneMap::reinhard, -1.f), 0.f);  // negative light does not exist
    EXPECT_EQ(tone_map(ToneMap::aces, -1.f), 0.f);
}

// Where along the floor line y = 0 (x in [lo, hi]) the downward view ray's radiance crosses
// `level`, by bisection (the radiance grows with x there).
double crossing(const GltfSet& set, double lo, double hi, float level) {
    for (int i = 0; i < 40; ++i) {
        const double mid = 0.5 * (lo + hi);
        (set.radiance({mid, 0.0, 3.0}, kDown, 7).r < level ? lo : hi) = mid;
    }
    return 0.5 * (lo + hi);
}

TEST(GltfSet, ABoxCastsAHardShadowWhereTheLightProjectsItsEdge) {
    GltfBuilder b;
    b.mesh_node(b.floor(20.0, b.material({0.5, 0.5, 0.5})));
    b.mesh_node(b.box({-0.5, -0.5, 0.0}, {0.5, 0.5, 1.0}, b.material({0.8, 0.2, 0.2})));
    b.light_node(b.point_light({1, 1, 1}, 50.0), {0.3, 0.0, 4.0});
    const GltfSet set(load_built(b), linear_settings());
    // The box's top edge x = 0.5, z = 1 seen from the light at x = 0.3, z = 4 lands on the floor at
    // x = 0.3 + 0.2 * 4 / 3.
    const double edge = 0.3 + 0.2 * 4.0 / 3.0;
    EXPECT_EQ(set.radiance({edge - 0.01, 0.0, 3.0}, kDown, 0).r, 0.f);  // no ambient: black
    EXPECT_GT(set.radiance({edge + 0.01, 0.0, 3.0}, kDown, 0).r, 0.1f);
    EXPECT_NEAR(crossing(set, 0.52, 1.0, 0.05f), edge, 1e-3);
    // Sideways too: the edge y = 0.5 lands at y = 0.5 * 4 / 3 (the light is at y = 0).
    EXPECT_EQ(set.radiance({0.0, 0.5 * 4.0 / 3.0 - 0.01, 3.0}, kDown, 0).r, 0.f);
    EXPECT_GT(set.radiance({0.0, 0.5 * 4.0 / 3.0 + 0.01, 3.0}, kDown, 0).r, 0.1f);
}

// A 1 m x 1 m area light at height 4 (centred at x = 0) above a box of height 1 whose edge is
// x = 0.5: along y = 0 a light point at x_l is hidden from the floor point x while x_l < 2 - 3x,
// so the visible share of the light's width is 3x - 1.5 for x in [0.5, 5/6]: a penumbra 1/3 m
// wide (light width * occluder height / (light height - occluder height)).
GltfBuilder penumbra_set(bool with_box, double light_size) {
    GltfBuilder b;
    b.mesh_node(b.floor(20.0, b.material({0.5, 0.5, 0.5})));
    if (with_box) {
        b.mesh_node(b.box({-0.5, -0.5, 0.0}, {0.5, 0.5, 1.0}, b.material({0.8, 0.2, 0.2})));
    }
    b.light_node(b.area_light({1, 1, 1}, 50.0, light_size, light_size), {0.0, 0.0, 4.0});
    return b;
}

TEST(GltfSet, AreaLightPenumbraHasTheWidthTheGeometryGivesIt) {
    GltfBuilder with = penumbra_set(true, 1.0);
    GltfBuilder without = penumbra_set(false, 1.0);
    const GltfSet shadowed(load_built(with, "with.gltf"), linear_settings(1024));
    const GltfSet open(load_built(without, "without.gltf"), linear_settings(1024));
    ASSERT_TRUE(shadowed.geometry().lights.at(0).is_area());
    for (double x = 0.52; x < 0.82; x += 0.03) {
        const float lit = shadowed.radiance({x, 0.0, 3.0}, kDown, 3).r;
        const float full = open.radiance({x, 0.0, 3.0}, kDown, 3).r;
        // The share is weighted by cos / d^2 over the light, which varies by a few percent.
        EXPECT_NEAR(lit / full, 3.0 * x - 1.5, 0.04) << "x = " << x;
    }
    // Next to the box all but the light's far edge is hidden.
    EXPECT_LT(shadowed.radiance({0.505, 0.0, 3.0}, kDown, 3).r / open.radiance({0.505, 0.0, 3.0}, kDown, 3).r, 0.03f);
    const double fully_lit = 5.0 / 6.0 + 0.005;
    EXPECT_FLOAT_EQ(shadowed.radiance({fully_lit, 0.0, 3.0}, kDown, 3).r,
                    open.radiance({fully_lit, 0.0, 3.0}, kDown, 3).r);
}

double rms(const cv::Mat& a, const cv::Mat& b) {
    return cv::norm(a, b, cv::NORM_L2) / std::sqrt(static_cast<double>(a.total()));
}

TEST(GltfSet, AreaLightNoiseFallsWithTheNumberOfSamples) {
    GltfBuilder b = penumbra_set(true, 1.0);
    const SetGeometry g = load_built(b);
    const VideoFormat f = test_format(48, 32, false);
    const CameraState cam = look_at({0.7, -2.0, 2.5}, {0.7, 0.0, 0.0}, 0.6);  // on the penumbra
    cv::Mat converged;
    GltfSet(g, linear_settings(1024)).render_planar(cam, f, 0, converged);
    double previous = std::numeric_limits<double>::infinity();
    double first = 0.0;
    for (const int n : {1, 4, 16, 64}) {
        cv::Mat img;
        GltfSet(g, linear_settings(n)).render_planar(cam, f, 0, img);
        const double e = rms(img, converged);
        EXPECT_LT(e, previous) << n << " samples";
        if (n == 1) {
            first = e;
            EXPECT_GT(e, 1e-3);  // one sample is visibly noisy in the penumbra
        }
        previous = e;
    }
    // Stratified samples: at least the 1/sqrt(N) of independent ones (64 samples: 8x less).
    EXPECT_LT(previous, first / 8.0);
}

TEST(GltfSet, AZeroAreaLightIsThePointLight) {
    GltfBuilder point = penumbra_set(true, 0.0);
    GltfBuilder tiny = penumbra_set(true, 1e-6);
    GltfBuilder plain;
    plain.mesh_node(plain.floor(20.0, plain.material({0.5, 0.5, 0.5})));
    plain.mesh_node(plain.box({-0.5, -0.5, 0.0}, {0.5, 0.5, 1.0}, plain.material({0.8, 0.2, 0.2})));
    plain.light_node(plain.point_light({1, 1, 1}, 50.0), {0.0, 0.0, 4.0});
    const GltfSet zero(load_built(point, "zero.gltf"), linear_settings(16));
    const GltfSet small(load_built(tiny, "tiny.gltf"), linear_settings(16));
    const GltfSet reference(load_built(plain, "point.gltf"), linear_settings(16));
    EXPECT_FALSE(zero.geometry().lights.at(0).is_area());
    EXPECT_TRUE(small.geometry().lights.at(0).is_area());
    const VideoFormat f = test_format(32, 24, false);
    const CameraState cam = look_at({2.0, -3.0, 2.5}, {0.5, 0.0, 0.0}, 0.9);
    cv::Mat a;
    cv::Mat b;
    cv::Mat c;
    reference.render_planar(cam, f, 0, a);
    zero.render_planar(cam, f, 0, b);
    small.render_planar(cam, f, 0, c);
    EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);
    // A micron-wide light: the same picture but for pixels whose shadow edge it straddles.
    cv::Mat diff = cv::abs(a - c) > 1e-4f;
    EXPECT_LE(cv::countNonZero(diff), 3);
    EXPECT_GT(cv::countNonZero(a), 100);  // the picture is not empty
}

TEST(GltfSet, DegenerateTrianglesAreSkippedAndCounted) {
    GltfBuilder b;
    const float nan = std::numeric_limits<float>::quiet_NaN();
    b.mesh_node(b.mesh({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}, {2, 0, 0}, {nan, 0, 0}},
                       {0, 1, 2,   // fine
                        0, 0, 1,   // a repeated corner
                        0, 1, 3,   // collinear corners
                        0, 4, 2,   // a non-finite corner
                        2, 1, 0},  // fine (the other side)
                       -1));
    const SetGeometry g = load_built(b);
    EXPECT_EQ(g.degenerate_triangles, 3);
    EXPECT_EQ(g.triangle_count(), 2u);
    const GltfSet set(g, linear_settings());
    EXPECT_NEAR(set.hit_distance({0.2, 0.2, 1.0}, kDown), 1.0, 1e-6);
    EXPECT_TRUE(std::isinf(set.hit_distance({1.5, 0.2, 1.0}, kDown)));
}

TEST(GltfSet, AMirrorFloorShowsTheBoxWhereTheMirrorGeometryPutsIt) {
    GltfBuilder b;
    b.mesh_node(b.floor(20.0, b.material({0.5, 0.5, 0.5}, 1.0, 0.0)));                   // metallic, smooth: a mirror
    b.mesh_node(b.box({-0.5, 2.0, 0.5}, {0.5, 2.1, 1.5}, b.material({0.8, 0.2, 0.2})));  // a panel 0.5 m up
    b.light_node(b.point_light({1, 1, 1}, 50.0), {0.0, -2.0, 3.0});
    GltfRenderSettings s = linear_settings();
    s.sky = {0.f, 0.f, 0.25f};
    const GltfSet set(load_built(b), s);
    ASSERT_FLOAT_EQ(set.geometry().materials.at(0).reflectivity, 1.f);
    const glm::dvec3 eye(0.0, -4.0, 1.0);
    // A point on the box's front face (y = 2) and its mirror image below the floor.
    const glm::dvec3 face(0.1, 2.0, 1.0);
    const glm::dvec3 image(face.x, face.y, -face.z);
    const glm::dvec3 dir = image - eye;
    const double t_floor = eye.z / -dir.z;
    const glm::dvec3 on_floor = eye + t_floor * dir;
    EXPECT_NEAR(set.hit_distance(eye, dir), t_floor * glm::length(dir), 1e-4);
    // What the mirror shows is what is seen from the floor point toward the face.
    const glm::vec3 seen = set.radiance(eye, dir, 0);
    const glm::vec3 direct = set.radiance(on_floor + glm::dvec3(0, 0, 1e-4), face - on_floor, 0);
    EXPECT_GT(direct.r, 0.05f);
    EXPECT_NEAR(seen.r, direct.r, 1e-4);
    EXPECT_NEAR(seen.g, direct.g, 1e-4);
    // The image of a point just above the box's lower edge is the box; just below it, the sky
    // (the box floats, so its mirror image has the sky between it and the floor's horizon).
    const auto mirrored = [&](double z) {
        const glm::dvec3 i(0.1, 2.0, -z);
        return set.radiance(eye, i - eye, 0);
    };
    EXPECT_GT(mirrored(0.55).r, 0.05f);
    EXPECT_FLOAT_EQ(mirrored(0.45).b, 0.25f);
    EXPECT_FLOAT_EQ(mirrored(0.45).r, 0.f);
    // With the mirror off the floor is its plain Lambert self.
    GltfSet off(load_built(b, "off.gltf"), s);
    off.set_mirror(false);
    const glm::dvec3 to_light = glm::dvec3(0.0, -2.0, 3.0) - on_floor;
    const double d2 = glm::dot(to_light, to_light);
    EXPECT_NEAR(off.radiance(eye, dir, 0).r, 0.5 / kPi * 50.0 * (to_light.z / std::sqrt(d2)) / d2, 1e-5);
}

TEST(GltfSet, GltfYUpMapsToTheWorldsZUp) {
    EXPECT_EQ(world_from_gltf({0, 1, 0}), glm::dvec3(0, 0, 1));   // up stays up
    EXPECT_EQ(world_from_gltf({0, 0, -1}), glm::dvec3(0, 1, 0));  // glTF forward (-Z) is world forward (+Y)
    EXPECT_EQ(world_from_gltf({1, 0, 0}), glm::dvec3(1, 0, 0));   // right stays right
    // Raw glTF values: a parent node moved by (0, 2, -3) (2 m up, 3 m forward) with a child
    // turned -90 degrees about X carrying a triangle and a spot light.
    GltfBuilder b;
    const int tri = b.raw_mesh({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {0, 1, 2}, -1);
    const int spot = b.light({{"type", "spot"}, {"intensity", 10.0}, {"spot", {{"outerConeAngle", 0.5}}}});
    const int child = b.node({{"mesh", tri},
                              {"rotation", {-0.70710678118654752, 0.0, 0.0, 0.70710678118654752}},
                              {"extensions", {{"KHR_lights_punctual", {{"light", spot}}}}}},
                             false);
    b.node({{"translation", {0.0, 2.0, -3.0}}, {"children", {child}}});
    const SetGeometry g = load_built(b);
    ASSERT_EQ(g.positions.size(), 3u);
    EXPECT_NEAR(glm::distance(glm::dvec3(g.positions[0]), glm::dvec3(0, 3, 2)), 0.0, 1e-6);
    EXPECT_NEAR(glm::distance(glm::dvec3(g.positions[1]), glm::dvec3(1, 3, 2)), 0.0, 1e-6);
    // The child's local Y, turned by -90 degrees about X, is glTF -Z: world +Y.
    EXPECT_NEAR(glm::distance(glm::dvec3(g.positions[2]), glm::dvec3(0, 4, 2)), 0.0, 1e-6);
    ASSERT_EQ(g.lights.size(), 1u);
    EXPECT_EQ(g.lights[0].kind, LightKind::spot);
    EXPECT_NEAR(glm::distance(g.lights[0].position, glm::dvec3(0, 3, 2)), 0.0, 1e-9);
    // A spot points along its local -Z: turned, glTF -Y: world down.
    EXPECT_NEAR(glm::distance(g.lights[0].direction, glm::dvec3(0, 0, -1)), 0.0, 1e-9);
    EXPECT_DOUBLE_EQ(g.lights[0].outer_cone, 0.5);
}

TEST(GltfSet, GlbAndGltfLoadTheSameSet) {
    GltfBuilder b = penumbra_set(true, 1.0);
    const SetGeometry a = load_built(b, "set.gltf");
    const std::string glb = temp_path("set.glb");
    b.write_glb(glb);
    const SetGeometry c = load_gltf(glb);
    ASSERT_EQ(a.positions.size(), c.positions.size());
    EXPECT_EQ(a.indices, c.indices);
    EXPECT_EQ(a.triangle_count(), 14u);  // the floor and a box
    for (std::size_t i = 0; i < a.positions.size(); ++i) {
        EXPECT_EQ(a.positions[i], c.positions[i]);
    }
    ASSERT_EQ(c.lights.size(), 1u);
    EXPECT_NEAR(glm::length(c.lights[0].edge_u - glm::dvec3(1, 0, 0)), 0.0, 1e-9);  // world X
    EXPECT_NEAR(glm::length(c.lights[0].edge_v - glm::dvec3(0, 1, 0)), 0.0, 1e-9);  // world Y
}

// The error names the file and the object.
void expect_load_error(const std::string& path, const std::string& needle) {
    try {
        load_gltf(path);
        ADD_FAILURE() << path << " loaded";
    } catch (const std::runtime_error& e) {
        EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
        EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
}

TEST(GltfSet, ABrokenFileIsALocatedError) {
    expect_load_error(temp_path("missing.gltf"), "missing.gltf");
    const std::string garbage = temp_path("garbage.gltf");
    std::ofstream(garbage) << "{ \"asset\": { \"version\": \"2.0\" }, \"nodes\": [ {";
    expect_load_error(garbage, "garbage.gltf");

    GltfBuilder b;
    b.mesh_node(b.mesh({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {0, 1, 7}, -1));
    const std::string bad_index = temp_path("bad_index.gltf");
    b.write_gltf(bad_index);
    expect_load_error(bad_index, "meshes[0].primitives[0]: index 7");

    GltfBuilder l;
    l.light_node(l.light({{"type", "point"}, {"extras", {{"vset_area_size", {1.0}}}}}), {0, 0, 3});
    const std::string bad_area = temp_path("bad_area.gltf");
    l.write_gltf(bad_area);
    expect_load_error(bad_area, "lights[0]: extras.vset_area_size");

    GltfBuilder m;
    m.mesh_node(m.mesh({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {0, 1, 2}, 0));  // no material 0
    const std::string bad_material = temp_path("bad_material.gltf");
    m.write_gltf(bad_material);
    expect_load_error(bad_material, "material 0 does not exist");
}

// The example set under config/scenes is the builder's studio_set(); VSET_WRITE_STUDIO_SET=1
// (re)writes it there.
TEST(GltfSet, TheCheckedInStudioSetIsTheBuildersStudio) {
    GltfBuilder b = testing::studio_set();
    const std::string checked_in = std::string(VSET_SOURCE_DIR) + "/config/scenes/studio_set.gltf";
    if (std::getenv("VSET_WRITE_STUDIO_SET") != nullptr) {
        b.write_gltf(checked_in);
    }
    const SetGeometry built = load_built(b);
    const SetGeometry file = load_gltf(checked_in);
    EXPECT_EQ(file.triangle_count(), 2u + 3u * 12u);
    EXPECT_EQ(file.degenerate_triangles, 0);
    EXPECT_EQ(file.indices, built.indices);
    ASSERT_EQ(file.positions.size(), built.positions.size());
    for (std::size_t i = 0; i < file.positions.size(); ++i) {
        EXPECT_EQ(file.positions[i], built.positions[i]);
    }
    ASSERT_EQ(file.lights.size(), 2u);
    EXPECT_FALSE(file.lights[0].is_area());
    EXPECT_TRUE(file.lights[1].is_area());
    EXPECT_NEAR(file.materials.at(0).reflectivity, 0.3f, 1e-6);
}

TEST(GltfSet, TheCompositorOfAGltfSceneComposesOverTheRayTracedSet) {
    RenderSettings settings = default_render_settings();
    settings.scene = load_scene(std::string(VSET_SOURCE_DIR) + "/config/scenes/studio_gltf.toml");
    const VideoFormat f = test_format(48, 32, true);
    FieldCompositor comp(settings, f);
    const auto* set = dynamic_cast<const GltfBackground*>(&comp.background_source());
    ASSERT_NE(set, nullptr);
    const VideoField live = testing::grey_live_field(f, 1);
    VideoField out;
    cv::Mat matte;
    const CameraState cam = look_at({0.0, 0.0, 1.6}, {0.0, 5.0, 0.6}, 0.9);
    comp.process(live, cam, out, matte);
    cv::Mat expected;
    set->set().render_planar(cam, f, 1, expected);
    ASSERT_EQ(comp.background().size(), expected.size());
    EXPECT_EQ(cv::norm(comp.background(), expected, cv::NORM_INF), 0.0);
    EXPECT_GT(cv::norm(expected, cv::NORM_INF), 0.1);  // the set is lit
    EXPECT_EQ(set->cache(), nullptr);

    // With a cache budget the set goes through the render cache: a still camera keeps the picture.
    settings.scene.background.cache_budget = 10;
    FieldCompositor cached(settings, f);
    const auto* cached_set = dynamic_cast<const GltfBackground*>(&cached.background_source());
    ASSERT_NE(cached_set, nullptr);
    ASSERT_NE(cached_set->cache(), nullptr);
    EXPECT_EQ(cached_set->cache()->budget(), 10);
    for (int field = 0; field < 2; ++field) {
        cached.process(live, cam, out, matte);
        EXPECT_EQ(cv::norm(cached.background(), expected, cv::NORM_INF), 0.0);
    }
    EXPECT_FALSE(cached_set->cache()->last().full);
    EXPECT_EQ(cached_set->cache()->last().traced, 10);
}

TEST(GltfSet, DepthIsTheDistanceAlongTheOpticalAxisToTheSurfaceEachPixelShows) {
    // A wall across the view 6 m ahead (its near face at y = 5 from an eye at y = -1) standing on
    // a floor, seen level from 1.2 m: the wall's pixels are 6 m deep wherever they are in the
    // picture (depth is along the axis, not along the ray), the floor's h / tan(angle below the
    // axis), and the sky above the wall is infinitely far.
    GltfBuilder b;
    const int grey = b.material({0.5, 0.5, 0.5});
    b.mesh_node(b.floor(50.0, grey));
    b.mesh_node(b.box({-2.0, 5.0, 0.0}, {2.0, 5.5, 1.5}, grey));
    const GltfSet set(load_built(b), linear_settings(1));
    CameraState cam;
    cam.pose.position = {0.0, -1.0, 1.2};
    cam.hfov = 1.0;
    const VideoFormat f = test_format(64, 48, true);
    cv::Mat picture;
    cv::Mat depth;
    set.render_planar(cam, f, 1, picture, &depth);
    ASSERT_EQ(depth.rows, f.field_height());
    ASSERT_EQ(depth.cols, f.width);
    ASSERT_EQ(depth.type(), CV_32FC1);
    const tracking::Intrinsics k = tracking::Intrinsics::from_hfov(1.0, f.width, f.height);
    int wall = 0, floor = 0, sky = 0;
    for (int r = 0; r < depth.rows; ++r) {
        const double v = 2.0 * r + 1 + 0.5;     // parity 1
        const double down = (v - k.cy) / k.fy;  // tan of the angle below the axis, per unit forward
        for (int c = 0; c < depth.cols; ++c) {
            const double right = (c + 0.5 - k.cx) / k.fx;
            const float z = depth.at<float>(r, c);
            // Where the ray meets the wall's plane (6 m ahead): on the wall; else the floor when it
            // descends (within the floor), else nothing. Rays near an edge are not judged.
            const double x_at_wall = 6.0 * right;
            const double z_at_wall = 1.2 - 6.0 * down;
            if (std::abs(x_at_wall) < 1.95 && z_at_wall > 0.05 && z_at_wall < 1.45) {
                EXPECT_NEAR(z, 6.0, 1e-4) << r << "," << c;
                ++wall;
            } else if (std::abs(x_at_wall) > 2.05 || z_at_wall < -0.05 || z_at_wall > 1.55) {
                const double to_floor = down > 0.0 ? 1.2 / down : std::numeric_limits<double>::infinity();
                if (to_floor < 45.0 && std::abs(right * to_floor) < 45.0) {
                    EXPECT_NEAR(z, to_floor, 1e-4 * to_floor) << r << "," << c;
                    ++floor;
                } else if (down < 0.0) {
                    EXPECT_TRUE(std::isinf(z)) << r << "," << c;
                    ++sky;
                }
            }
        }
    }
    EXPECT_GT(wall, 100);
    EXPECT_GT(floor, 100);
    EXPECT_GT(sky, 100);
    // Asking for depth changes nothing of the picture.
    cv::Mat plain;
    set.render_planar(cam, f, 1, plain);
    EXPECT_EQ(cv::norm(plain, picture, cv::NORM_INF), 0.0);
}

// Keeps the set depth each row was given (rows are run concurrently, each writes its own row).
class DepthProbe : public RowPass {
public:
    DepthProbe(bool wants, int rows, int width) : wants_(wants), seen(rows, width, CV_32FC1, cv::Scalar(-1.f)) {}
    std::string_view name() const override { return "depth probe"; }
    bool wants_set_depth() const override { return wants_; }
    void run(const KeyedRow& row) const override {
        if (row.set_depth == nullptr) {
            nulls.fetch_add(1);
            return;
        }
        std::copy(row.set_depth, row.set_depth + row.width, seen.ptr<float>(row.row));
    }
    bool wants_;
    mutable cv::Mat seen;
    mutable std::atomic<int> nulls{0};
};

TEST(GltfSet, APassThatAsksForTheSetsDepthGetsTheRayTracedDepthAndOthersGetNone) {
    GltfBuilder b;
    const int grey = b.material({0.5, 0.5, 0.5});
    b.mesh_node(b.floor(50.0, grey));
    b.mesh_node(b.box({-2.0, 5.0, 0.0}, {2.0, 5.5, 1.5}, grey));
    const VideoFormat f = test_format(48, 32, true);
    const CameraState cam = look_at({0.0, -1.0, 1.6}, {0.0, 5.0, 0.6}, 0.9);
    const VideoField live = testing::grey_live_field(f, 0);
    VideoField out;
    cv::Mat matte;
    for (const bool wants : {true, false}) {
        auto set = std::make_unique<GltfSet>(load_built(b), linear_settings(1));
        cv::Mat picture, expected;
        set->render_planar(cam, f, 0, picture, &expected);
        RowPasses passes;
        auto probe = std::make_unique<DepthProbe>(wants, f.field_height(), f.width);
        const DepthProbe* seen = probe.get();
        passes.push_back(std::move(probe));
        FieldCompositor comp(default_render_settings(), f, std::make_unique<GltfBackground>(std::move(set), 0),
                             std::move(passes));
        comp.process(live, cam, out, matte);
        if (wants) {
            EXPECT_EQ(seen->nulls.load(), 0);
            EXPECT_EQ(cv::norm(seen->seen, expected, cv::NORM_INF), 0.0);
            EXPECT_GT(cv::countNonZero(expected < 100.f), f.width * f.field_height() / 2);
        } else {
            EXPECT_EQ(seen->nulls.load(), f.field_height());
        }
    }
}

TEST(GltfSet, BadRenderSettingsAreRefused) {
    GltfBuilder b = lit_floor();
    const SetGeometry g = load_built(b);
    GltfRenderSettings s;
    s.light_samples = 0;
    EXPECT_THROW(GltfSet(g, s), std::invalid_argument);
    s.light_samples = 16;
    s.exposure = 0.0;
    EXPECT_THROW(GltfSet(g, s), std::invalid_argument);
}

}  // namespace
}  // namespace vset::render
