// The compositor's AVX2 kernels (core/simd.hpp: row codec, key, over, panorama sampling) against
// its SSE2 path, end to end: the same live fields give the same program and matte, byte for byte.
#include <gtest/gtest.h>

#include <cstdint>
#include <vector>

#include "render/compositor.hpp"
#include "sim/synthetic_camera.hpp"
#include "tests/render/polygon_test_util.hpp"
#include "tests/support/simd_paths.hpp"

namespace vset::render {
namespace {

// Three fields of the simulated talent (soft edges, hair, a sheer scarf, sensor noise) on the
// built-in studio, so the later fields also cast and mirror the ones before; every output byte.
std::vector<std::uint8_t> three_fields(const RenderSettings& settings, const VideoFormat& f) {
    static const Panorama studio = make_builtin_panorama(1024);
    const tracking::CameraState camera = test::look_at({0.6, -2.5, 1.9}, {0.2, 3.0, 0.4}, 1.1);
    sim::SyntheticCamera sim_camera(f);
    FieldCompositor comp(settings, f, studio);
    std::vector<std::uint8_t> bytes;
    VideoField live, out;
    cv::Mat matte;
    for (int n = 0; n < 3; ++n) {
        live.parity = n % 2;
        live.interlaced = f.interlaced();
        sim_camera.render(camera, live.parity, static_cast<std::uint64_t>(n), live.image);
        comp.process(live, camera, out, matte);
        for (const cv::Mat* plane : {&out.image.y, &out.image.cb, &out.image.cr, &matte}) {
            for (int r = 0; r < plane->rows; ++r) {
                const auto* p = plane->ptr<std::uint8_t>(r);
                bytes.insert(bytes.end(), p, p + plane->cols);
            }
        }
    }
    return bytes;
}

TEST(SimdPaths, Avx2AndSse2CompositeTheSameFields) {
    if (!simd::avx2_available()) {
        GTEST_SKIP() << "this CPU or build has no AVX2 kernels: only the SSE2 path runs";
    }
    RenderSettings plain = default_render_settings();
    // The goal configuration: the row passes' general path (key_row, passes, over_row).
    RenderSettings goal = plain;
    goal.scene.effects = {Effect::shadow, Effect::reflection, Effect::colour_match};
    ShadowSettings light;
    light.light_direction = {0.6, -1.0, -1.1};
    goal.scene.shadow = light;
    goal.scene.colour =
        ColourReferences{{0.03f, 0.025f, 0.04f}, {0.85f, 0.80f, 0.70f}, {0.01f, 0.012f, 0.008f}, {0.90f, 0.88f, 0.86f}};
    // 1918: every kernel's last pixels fall to the SSE2 and scalar tails.
    for (const VideoFormat& f : {*find_format("1080i59.94"), test::test_format(1918, 300, true)}) {
        for (const RenderSettings* s : {&plain, &goal}) {
            const auto both = vset::test::on_both_paths([&] { return three_fields(*s, f); });
            ASSERT_EQ(both.baseline.size(), both.avx2.size());
            std::size_t differ = 0;
            for (std::size_t i = 0; i < both.avx2.size(); ++i) {
                differ += both.baseline[i] != both.avx2[i] ? 1 : 0;
            }
            EXPECT_EQ(differ, 0u) << f.name << (s == &goal ? ", goal scene" : ", plain scene");
        }
    }
}

}  // namespace
}  // namespace vset::render
