// One-bounce diffuse interreflection of the ray-traced set (GltfRenderSettings::indirect_samples).
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <stdexcept>
#include <string>

#include "config/reader.hpp"
#include "gltf_builder.hpp"
#include "render/gltf_set.hpp"
#include "render/scene.hpp"
#include "tests/support/temp_dir.hpp"
#include "view_helpers.hpp"

namespace vset::render {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr float kFloorAlbedo = 0.5f;
constexpr double kSun = 10.0;  // lux on the wall

void quad(SetGeometry& g, const glm::vec3& a, const glm::vec3& b, const glm::vec3& c, const glm::vec3& d,
          std::uint32_t material) {
    const auto base = static_cast<std::uint32_t>(g.positions.size());
    for (const glm::vec3& p : {a, b, c, d}) {
        g.positions.push_back(p);
        g.normals.emplace_back(0.f);  // none in the file: the face normal
    }
    for (std::uint32_t i : {0u, 1u, 2u, 0u, 2u, 3u}) {
        g.indices.push_back(base + i);
    }
    g.triangle_material.insert(g.triangle_material.end(), {material, material});
}

// A diffuse floor (z = 0, y up to 1) meeting a diffuse wall (y = 1, x in [-2, 2], z in [0, 2],
// facing -y) at a right angle. A directional light along +y lights the wall square on and grazes
// the floor (cos 0): the floor gets no direct light, only what the wall sends it.
SetGeometry floor_and_wall(float wall_albedo) {
    SetGeometry g;
    g.materials = {SetMaterial{glm::vec3(kFloorAlbedo), 0.f}, SetMaterial{glm::vec3(wall_albedo), 0.f}};
    quad(g, {-6.f, -6.f, 0.f}, {6.f, -6.f, 0.f}, {6.f, 1.f, 0.f}, {-6.f, 1.f, 0.f}, 0);
    quad(g, {-2.f, 1.f, 0.f}, {2.f, 1.f, 0.f}, {2.f, 1.f, 2.f}, {-2.f, 1.f, 2.f}, 1);
    SetLight sun;
    sun.kind = LightKind::directional;
    sun.direction = {0.0, 1.0, 0.0};
    sun.intensity = glm::vec3(static_cast<float>(kSun));
    g.lights.push_back(sun);
    return g;
}

GltfRenderSettings linear(int indirect) {
    GltfRenderSettings s;
    s.indirect_samples = indirect;
    s.tone = ToneMap::clamp;
    s.mirror = false;
    return s;
}

// The floor point `d` metres in front of the wall, seen from straight above, averaged over
// `seeds` pixel seeds (each its own stratified, jittered set of rays).
double floor_radiance(const GltfSet& set, double d, int seeds) {
    double sum = 0.0;
    for (int k = 0; k < seeds; ++k) {
        sum += set.radiance({0.0, 1.0 - d, 1.0}, {0.0, 0.0, -1.0}, static_cast<std::uint32_t>(1000 + 7919 * k)).r;
    }
    return sum / seeds;
}

// Independently: the wall's radiance rho_w E / pi (uniform), integrated over the wall by the
// midpoint rule: E_floor = L_w * int cos(floor) cos(wall) / r^2 dA, and the floor shows
// rho_f / pi * E_floor.
double floor_radiance_reference(double d, double wall_albedo) {
    const double wall_radiance = wall_albedo * kSun / kPi;
    constexpr int kNx = 1600;
    constexpr int kNz = 800;
    const double dx = 4.0 / kNx;
    const double dz = 2.0 / kNz;
    double e = 0.0;
    for (int i = 0; i < kNx; ++i) {
        const double x = -2.0 + (i + 0.5) * dx;
        for (int j = 0; j < kNz; ++j) {
            const double z = (j + 0.5) * dz;
            const double r2 = x * x + d * d + z * z;
            e += (z / std::sqrt(r2)) * (d / std::sqrt(r2)) / r2 * dx * dz;  // cos at the floor, at the wall
        }
    }
    return kFloorAlbedo / kPi * wall_radiance * e;
}

TEST(GltfIndirect, TheFloorBesideALitWallGetsTheWallsLightByTheFormFactor) {
    const GltfSet off(floor_and_wall(0.8f), linear(0));
    const GltfSet on(floor_and_wall(0.8f), linear(256));
    for (const double d : {0.3, 1.0, 3.0}) {
        EXPECT_EQ(floor_radiance(off, d, 1), 0.0) << d;  // no direct light on the floor
        const double expected = floor_radiance_reference(d, 0.8);
        EXPECT_NEAR(floor_radiance(on, d, 128), expected, 0.02 * expected) << d << " m from the wall";
    }
    // Brighter near the wall: the wall fills more of the floor's hemisphere.
    EXPECT_GT(floor_radiance(on, 0.3, 4), 2.0 * floor_radiance(on, 3.0, 4));
}

TEST(GltfIndirect, ABlackWallSendsNoLightAndABlackFloorTakesNone) {
    const GltfSet black_wall(floor_and_wall(0.f), linear(64));
    EXPECT_EQ(floor_radiance(black_wall, 0.3, 4), 0.0);
    SetGeometry g = floor_and_wall(0.8f);
    g.materials[0].albedo = glm::vec3(0.f);
    const GltfSet black_floor(std::move(g), linear(64));
    EXPECT_EQ(floor_radiance(black_floor, 0.3, 4), 0.0);
}

testing::GltfBuilder lone_floor() {
    testing::GltfBuilder b;
    b.mesh_node(b.floor(20.0, b.material({0.5, 0.5, 0.5})));
    b.light_node(b.area_light({1, 1, 1}, 100.0, 1.0, 0.5), {1.0, 5.0, 3.0});
    return b;
}

SetGeometry built(testing::GltfBuilder& b, const std::string& name) {
    const auto dir = test_support::process_temp_dir("vset_gltf_indirect");
    std::filesystem::create_directories(dir);
    const std::string path = (dir / name).string();
    b.write_gltf(path);
    return load_gltf(path);
}

TEST(GltfIndirect, OffOrWithNothingToBounceOffThePictureIsBitIdentical) {
    testing::GltfBuilder b = lone_floor();
    const SetGeometry g = built(b, "floor.gltf");
    const VideoFormat f = testing::test_format(40, 24, false);
    const tracking::CameraState cam = testing::look_at({0.0, -2.0, 2.0}, {0.5, 4.0, 0.0}, 1.0);
    GltfRenderSettings s;
    s.sky = {0.2f, 0.3f, 0.4f};  // the sky shows, but lights nothing
    cv::Mat reference;
    GltfSet set(g, s);
    set.render_planar(cam, f, 0, reference);
    EXPECT_GT(cv::countNonZero(reference), 100);
    // A lone floor: every indirect ray goes up into the sky, which is not a light.
    set.set_indirect_samples(16);
    cv::Mat img;
    set.render_planar(cam, f, 0, img);
    EXPECT_EQ(cv::norm(img, reference, cv::NORM_INF), 0.0);
    // On a set with something to bounce off it changes the picture, and back at 0 it is as before.
    testing::GltfBuilder studio = testing::studio_set();
    GltfSet studio_set(built(studio, "studio.gltf"), s);
    const tracking::CameraState view = testing::look_at({0.3, -1.0, 1.7}, {0.0, 5.0, 0.6}, 1.0);
    cv::Mat direct;
    studio_set.render_planar(view, f, 0, direct);
    studio_set.set_indirect_samples(4);
    studio_set.render_planar(view, f, 0, img);
    EXPECT_GT(cv::norm(img, direct, cv::NORM_INF), 1e-3);
    studio_set.set_indirect_samples(0);
    studio_set.render_planar(view, f, 0, img);
    EXPECT_EQ(cv::norm(img, direct, cv::NORM_INF), 0.0);
}

TEST(GltfIndirect, IndirectLightOnlyAddsAndIsRepeatable) {
    testing::GltfBuilder studio = testing::studio_set();
    const SetGeometry g = built(studio, "studio.gltf");
    const VideoFormat f = testing::test_format(40, 24, false);
    const tracking::CameraState view = testing::look_at({0.3, -1.0, 1.7}, {0.0, 5.0, 0.6}, 1.0);
    GltfRenderSettings s = linear(0);
    cv::Mat direct;
    GltfSet(g, s).render_planar(view, f, 0, direct);
    s.indirect_samples = 16;
    const GltfSet set(g, s);
    cv::Mat a;
    cv::Mat b;
    set.render_planar(view, f, 0, a);
    set.render_planar(view, f, 0, b);
    EXPECT_EQ(cv::norm(a, b, cv::NORM_INF), 0.0);  // seeded from the pixel: the same every field
    // Linear, unclamped light: the same direct light (same jitter) plus a share that is never negative.
    cv::Mat below = a < direct - 1e-6f;
    EXPECT_EQ(cv::countNonZero(below), 0);
    EXPECT_GT(cv::sum(a)[0], 1.01 * cv::sum(direct)[0]);
}

TEST(GltfIndirect, ASetWithoutLightsStaysBlack) {
    testing::GltfBuilder studio = testing::studio_set();
    SetGeometry g = built(studio, "studio.gltf");
    g.lights.clear();
    GltfRenderSettings s = linear(64);
    const GltfSet set(std::move(g), s);
    cv::Mat img;
    set.render_planar(testing::look_at({0.3, -1.0, 1.7}, {0.0, 5.0, 0.6}, 1.0), testing::test_format(40, 24, false), 0,
                      img);
    EXPECT_EQ(cv::countNonZero(img), 0);
}

TEST(GltfIndirect, TheSampleCountIsCheckedAndReadFromTheScene) {
    GltfRenderSettings s;
    s.indirect_samples = 257;
    EXPECT_THROW(GltfSet(floor_and_wall(0.5f), s), std::invalid_argument);
    s.indirect_samples = -1;
    EXPECT_THROW(GltfSet(floor_and_wall(0.5f), s), std::invalid_argument);
    GltfSet set(floor_and_wall(0.5f), GltfRenderSettings{});
    EXPECT_EQ(set.settings().indirect_samples, 0);
    EXPECT_THROW(set.set_indirect_samples(300), std::invalid_argument);
    set.set_indirect_samples(256);
    EXPECT_EQ(set.settings().indirect_samples, 256);

    const auto read = [](const std::string& text) {
        const auto doc = config::Document::parse_string(text, "scene.toml");
        config::Table root = doc->root();
        auto bg = root.table("background");
        return background_settings_from(*bg);
    };
    EXPECT_EQ(read("[background]\ntype = \"gltf\"\nfile = \"s.gltf\"\nindirect_samples = 8\n").gltf.indirect_samples,
              8);
    EXPECT_EQ(read("[background]\ntype = \"gltf\"\nfile = \"s.gltf\"\n").gltf.indirect_samples, 0);
    EXPECT_THROW(read("[background]\ntype = \"gltf\"\nfile = \"s.gltf\"\nindirect_samples = 257\n"),
                 config::ConfigError);
    EXPECT_THROW(read("[background]\nindirect_samples = 4\n"), config::ConfigError);  // not a panorama key
}

}  // namespace
}  // namespace vset::render
