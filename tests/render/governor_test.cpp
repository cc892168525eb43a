#include "render/governor.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <memory>
#include <string>

#include "gltf_builder.hpp"
#include "render/compositor.hpp"
#include "render/gltf_background.hpp"
#include "render/settings.hpp"
#include "render/shadow.hpp"
#include "tests/support/temp_dir.hpp"
#include "view_helpers.hpp"

namespace vset::render {
namespace {

constexpr Duration kPeriod{16'683'350};  // 1080i59.94

BudgetSettings quick() {
    BudgetSettings b;
    b.enabled = true;
    b.window_fields = 20;
    b.settle_fields = 60;
    return b;
}

// Feeds `n` fields of `cost`; returns the decisions that changed the level.
std::vector<FieldBudgetGovernor::Decision> feed(FieldBudgetGovernor& g, int n, Duration cost) {
    std::vector<FieldBudgetGovernor::Decision> changes;
    for (int i = 0; i < n; ++i) {
        const auto d = g.record(cost);
        if (d.changed) {
            changes.push_back(d);
        }
    }
    return changes;
}

TEST(FieldBudgetGovernor, StepsDownOneLevelPerWindowWhileOverBudgetAndStopsAtTheBottom) {
    FieldBudgetGovernor g(quick(), kPeriod, 3);
    EXPECT_EQ(g.budget().ns, static_cast<std::int64_t>(kPeriod.ns * 0.8));
    EXPECT_TRUE(feed(g, 19, Duration::from_ms(15.0)).empty());  // a window is not full yet
    const auto first = feed(g, 1, Duration::from_ms(15.0));
    ASSERT_EQ(first.size(), 1u);
    EXPECT_EQ(first[0].level, 1);
    EXPECT_GE(first[0].p99.ms(), 15.0);
    EXPECT_EQ(feed(g, 20, Duration::from_ms(15.0)).size(), 1u);
    EXPECT_EQ(g.level(), 2);
    EXPECT_TRUE(feed(g, 200, Duration::from_ms(15.0)).empty());  // no level 3
    EXPECT_EQ(g.steps_down(), 2u);
}

TEST(FieldBudgetGovernor, ARareSlowFieldBelowTheP99DoesNotMoveIt) {
    // 1 slow field in 200: under the 99th percentile of a 200-field window.
    BudgetSettings b = quick();
    b.window_fields = 200;
    FieldBudgetGovernor wide(b, kPeriod, 3);
    for (int i = 0; i < 2000; ++i) {
        wide.record(i % 200 == 7 ? Duration::from_ms(30.0) : Duration::from_ms(8.0));
    }
    EXPECT_EQ(wide.level(), 0);
    EXPECT_EQ(wide.steps_down(), 0u);
}

TEST(FieldBudgetGovernor, StepsBackUpOnlyWithHeadroomAndAfterSettling) {
    FieldBudgetGovernor g(quick(), kPeriod, 3);
    feed(g, 40, Duration::from_ms(15.0));
    ASSERT_EQ(g.level(), 2);
    // Just under the budget but not under the headroom (0.6 of it): stays.
    EXPECT_TRUE(feed(g, 400, Duration::from_ms(12.0)).empty());
    // Well under: back up one level after settle_fields at the level, then the next.
    const auto ups = feed(g, 200, Duration::from_ms(4.0));
    ASSERT_EQ(ups.size(), 2u);
    EXPECT_EQ(ups[0].level, 1);
    EXPECT_EQ(ups[1].level, 0);
    EXPECT_EQ(g.steps_up(), 2u);
    EXPECT_TRUE(feed(g, 200, Duration::from_ms(4.0)).empty());  // never above level 0
}

TEST(FieldBudgetGovernor, OffItNeverMoves) {
    BudgetSettings b = quick();
    b.enabled = false;
    FieldBudgetGovernor g(b, kPeriod, 4);
    EXPECT_TRUE(feed(g, 1000, Duration::from_ms(40.0)).empty());
    EXPECT_EQ(g.level(), 0);
    EXPECT_THROW(FieldBudgetGovernor(quick(), kPeriod, 0), std::invalid_argument);
}

TEST(QualityLadder, APlainSceneGivesUpOnlyThePanoramaGridAndAShadowSceneItsShadowToo) {
    RenderSettings plain = default_render_settings();
    const auto ladder = quality_ladder(plain);
    ASSERT_EQ(ladder.size(), 3u);
    EXPECT_EQ(ladder[0].map_step, 8);
    EXPECT_EQ(ladder[1].map_step, 16);
    EXPECT_EQ(ladder[2].map_step, 32);

    RenderSettings shadowed = plain;
    shadowed.scene.effects = {Effect::shadow};
    shadowed.scene.shadow = ShadowSettings{};
    const auto rungs = quality_ladder(shadowed);
    ASSERT_EQ(rungs.size(), 6u);
    EXPECT_EQ(rungs[1].shadow_levels, 2);
    EXPECT_EQ(rungs[2].map_step, 16);
    EXPECT_EQ(rungs[3].shadow_resolution, 8);
    EXPECT_EQ(rungs[5].shadow_levels, 1);
    // Each rung gives up something: no two are the same.
    for (std::size_t i = 1; i < rungs.size(); ++i) {
        const bool same = rungs[i].map_step == rungs[i - 1].map_step &&
                          rungs[i].shadow_resolution == rungs[i - 1].shadow_resolution &&
                          rungs[i].shadow_levels == rungs[i - 1].shadow_levels;
        EXPECT_FALSE(same) << i;
    }
}

TEST(QualityLadder, TheCompositorAppliesALevelToTheGridAndRebuildsTheShadow) {
    RenderSettings s = default_render_settings();
    s.scene.effects = {Effect::shadow};
    s.scene.shadow = ShadowSettings{};
    s.scene.shadow->light_direction = {0.6, -1.0, -1.1};
    cv::Mat tex(64, 128, CV_32FC3, cv::Scalar(0.2, 0.2, 0.2));
    FieldCompositor comp(s, *find_format("720p59.94"), Panorama(tex));
    const auto ladder = quality_ladder(s);
    comp.set_quality(ladder[3]);
    EXPECT_EQ(comp.background_source().map_step(), 16);
    const auto* shadow = dynamic_cast<const ShadowPass*>(comp.passes().at(0).get());
    ASSERT_NE(shadow, nullptr);
    EXPECT_EQ(shadow->settings().resolution, 8);
    EXPECT_EQ(shadow->settings().levels, 2);
    comp.set_quality(ladder[0]);
    shadow = dynamic_cast<const ShadowPass*>(comp.passes().at(0).get());
    EXPECT_EQ(shadow->settings().resolution, 4);
    EXPECT_EQ(comp.background_source().map_step(), 8);
}

RenderSettings ray_traced(int light_samples, int indirect_samples, int cache_budget) {
    RenderSettings s = default_render_settings();
    s.scene.background.type = "gltf";
    s.scene.background.gltf.light_samples = light_samples;
    s.scene.background.gltf.indirect_samples = indirect_samples;
    s.scene.background.cache_budget = cache_budget;
    return s;
}

TEST(QualityLadder, ARayTracedSetGivesUpItsOwnSamplesInOrderAndNotTheGridItHasNot) {
    const auto ladder = quality_ladder(ray_traced(16, 16, 51840));
    ASSERT_EQ(ladder.size(), 7u);
    struct Rung {
        int light;
        int indirect;
        int budget;
    };
    const Rung expected[] = {{16, 16, 51840}, {16, 4, 51840}, {4, 4, 51840}, {4, 0, 51840},
                             {1, 0, 51840},   {1, 0, 25920},  {1, 0, 12960}};
    for (std::size_t i = 0; i < ladder.size(); ++i) {
        EXPECT_EQ(ladder[i].light_samples, expected[i].light) << i << " " << ladder[i].name;
        EXPECT_EQ(ladder[i].indirect_samples, expected[i].indirect) << i << " " << ladder[i].name;
        EXPECT_EQ(ladder[i].cache_budget, expected[i].budget) << i << " " << ladder[i].name;
        EXPECT_EQ(ladder[i].map_step, ladder[0].map_step) << i;  // no grid to coarsen
    }
    EXPECT_EQ(ladder[1].name, "indirect samples 4");
    EXPECT_EQ(ladder[6].name, "cache budget 12960");

    // Without indirect light or cache: only the light samples; already at 1: nothing to give up.
    const auto plain = quality_ladder(ray_traced(16, 0, 0));
    ASSERT_EQ(plain.size(), 3u);
    EXPECT_EQ(plain[1].light_samples, 4);
    EXPECT_EQ(plain[2].light_samples, 1);
    EXPECT_EQ(quality_ladder(ray_traced(1, 0, 0)).size(), 1u);
    // Fewer than 4 indirect rays are noisier than none (section 10): 8 go to 4, 3 only off.
    EXPECT_EQ(quality_ladder(ray_traced(16, 8, 0))[1].indirect_samples, 4);
    const auto few = quality_ladder(ray_traced(2, 3, 0));
    ASSERT_EQ(few.size(), 3u);
    EXPECT_EQ(few[1].indirect_samples, 0);
    EXPECT_EQ(few[1].light_samples, 2);
    EXPECT_EQ(few[2].light_samples, 1);
    // A panorama's levels carry no ray-tracing knobs.
    EXPECT_EQ(quality_ladder(default_render_settings()).back().light_samples, 0);
}

TEST(QualityLadder, ALevelAppliedToTheRayTracedSetRendersAsThatManySamples) {
    testing::GltfBuilder b = testing::studio_set();
    const auto dir = test_support::process_temp_dir("vset_governor_gltf");
    std::filesystem::create_directories(dir);
    const std::string path = (dir / "studio.gltf").string();
    b.write_gltf(path);
    const SetGeometry g = load_gltf(path);
    GltfRenderSettings configured;
    configured.light_samples = 16;
    configured.indirect_samples = 8;
    const auto ladder = quality_ladder(ray_traced(16, 8, 0));
    ASSERT_EQ(ladder.size(), 5u);

    GltfBackground traced(std::make_unique<GltfSet>(g, configured), 0);
    Background& background = traced;    // as the field loop holds it
    background.set_quality(ladder[2]);  // light samples 4, indirect 4
    EXPECT_EQ(traced.set().settings().light_samples, 4);
    EXPECT_EQ(traced.set().settings().indirect_samples, 4);
    // What it renders is what a set configured so renders.
    GltfRenderSettings four = configured;
    four.light_samples = 4;
    four.indirect_samples = 4;
    const VideoFormat f = testing::test_format(32, 20, false);
    const tracking::CameraState cam = testing::look_at({0.3, -1.0, 1.7}, {0.0, 5.0, 0.6}, 1.0);
    cv::Mat expected;
    GltfSet(g, four).render_planar(cam, f, 0, expected);
    cv::Mat out;
    std::vector<float> scratch;
    render_background_planar(background, cam, f, 0, out, scratch);
    EXPECT_EQ(cv::norm(out, expected, cv::NORM_INF), 0.0);
    // Back to the top of the ladder; a panorama's level changes nothing.
    background.set_quality(ladder[0]);
    EXPECT_EQ(traced.set().settings().light_samples, 16);
    EXPECT_EQ(traced.set().settings().indirect_samples, 8);
    background.set_quality(quality_ladder(default_render_settings()).back());
    EXPECT_EQ(traced.set().settings().light_samples, 16);

    // With the cache its budget follows the level.
    GltfBackground cached(std::make_unique<GltfSet>(g, configured), 400);
    cached.set_quality(quality_ladder(ray_traced(16, 0, 400)).back());
    ASSERT_NE(cached.cache(), nullptr);
    EXPECT_EQ(cached.cache()->budget(), 100);
    EXPECT_EQ(cached.set().settings().light_samples, 1);
}

TEST(BudgetSettings, ReadsAndRejects) {
    const auto parse = [](const std::string& text) {
        const auto doc = config::Document::parse_string(text, "t.toml");
        auto root = doc->root();
        auto r = root.table("render");
        return render_settings_from(*r).budget;
    };
    const BudgetSettings b = parse("[render.budget]\nshare = 0.7\nwindow_fields = 60\nenabled = true\n");
    EXPECT_DOUBLE_EQ(b.share, 0.7);
    EXPECT_EQ(b.window_fields, 60);
    EXPECT_TRUE(b.enabled);
    EXPECT_FALSE(parse("[render]\n").enabled);
    EXPECT_THROW(parse("[render.budget]\nshare = 1.5\n"), config::ConfigError);
    EXPECT_THROW(parse("[render.budget]\nheadroom = 1.0\n"), config::ConfigError);
    EXPECT_THROW(parse("[render.budget]\nwindow = 10\n"), config::ConfigError);
}

}  // namespace
}  // namespace vset::render
