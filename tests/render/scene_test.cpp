#include "render/scene.hpp"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>

#include "render/pipeline.hpp"
#include "render/settings.hpp"

namespace vset::render {
namespace {

Scene parse(const std::string& text, const std::string& base_dir = "/srv/sets") {
    const auto doc = config::Document::parse_string(text, "scene.toml");
    config::Table root = doc->root();
    return scene_from(root, base_dir, "fallback");
}

// A scratch directory for scene files, removed afterwards.
class SceneFiles : public ::testing::Test {
protected:
    void SetUp() override {
        dir_ = std::filesystem::temp_directory_path() /
               ("vset-scene-" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
        std::filesystem::create_directories(dir_ / "sets");
    }
    void TearDown() override { std::filesystem::remove_all(dir_); }
    std::string write(const std::string& name, const std::string& text) {
        const auto p = dir_ / name;
        std::ofstream(p) << text;
        return p.string();
    }
    RenderSettings render(const std::string& text) {
        const auto doc = config::Document::parse_string(text, "vsetd.toml");
        config::Table root = doc->root();
        auto r = root.table("render");
        return render_settings_from(*r, dir_.string());
    }
    std::filesystem::path dir_;
};

TEST(Scene, WithoutTablesIsThePlainSetWithNoEffects) {
    const Scene s = parse("");
    EXPECT_EQ(s.name, "fallback");
    EXPECT_TRUE(s.effects.empty());
    EXPECT_FALSE(s.wants(Effect::colour_match));
    EXPECT_EQ(s.background.type, "panorama");
    EXPECT_TRUE(s.background.image.empty());
}

TEST(Scene, ReadsNameEffectsAndBackgroundWithPathsRelativeToTheSceneFile) {
    const Scene s = parse(R"(
[scene]
name = "newsroom"
effects = ["colour_match"]
[background]
image = "images/newsroom.png"
transfer = "bt709"
map_step = 4
[colour]
live_black = [0, 0, 0]
live_white = [1, 1, 1]
set_black = [0, 0, 0]
set_white = [1, 1, 1]
)");
    EXPECT_EQ(s.name, "newsroom");
    ASSERT_EQ(s.effects.size(), 1u);
    EXPECT_TRUE(s.wants(Effect::colour_match));
    EXPECT_EQ(s.background.image, "/srv/sets/images/newsroom.png");
    EXPECT_EQ(s.background.transfer, Transfer::bt709);
    EXPECT_EQ(s.background.map_step, 4);
    EXPECT_EQ(parse("[background]\nimage = \"/abs/x.png\"\n").background.image, "/abs/x.png");
}

TEST(Scene, RejectsUnknownRepeatedEffectsAndUnknownKeys) {
    try {
        parse("[scene]\neffects = [\"lens_flare\"]\n");
        FAIL() << "accepted an unknown effect";
    } catch (const config::ConfigError& e) {
        EXPECT_NE(
            std::string(e.what()).find(
                "unknown effect \"lens_flare\" (known: depth_of_field, lens_distortion, garbage_matte, occlusion, "
                "shadow, reflection, colour_match)"),
            std::string::npos)
            << e.what();
    }
    EXPECT_THROW(parse("[scene]\neffects = [\"colour_match\", \"colour_match\"]\n"), config::ConfigError);
    EXPECT_THROW(parse("[scene]\nname = \"\"\n"), config::ConfigError);
    EXPECT_THROW(parse("[scene]\neffect = []\n"), config::ConfigError);
    EXPECT_THROW(parse("[lights]\n"), config::ConfigError);
    EXPECT_THROW(parse("[background]\nwidth = 1025\n"), config::ConfigError);
}

constexpr const char* kColour = R"(
[colour]
live_black = [0.03, 0.025, 0.04]
live_white = [0.85, 0.80, 0.70]
set_black = [0.01, 0.012, 0.008]
set_white = [0.90, 0.88, 0.86]
)";

TEST(Scene, ColourMatchReadsItsReferences) {
    const Scene s = parse(std::string("[scene]\neffects = [\"colour_match\"]\n") + kColour);
    ASSERT_TRUE(s.colour.has_value());
    EXPECT_FLOAT_EQ(s.colour->live_white.g, 0.80f);
    EXPECT_FLOAT_EQ(s.colour->set_black.b, 0.008f);
    // The references without the effect are kept but build nothing.
    const Scene off = parse(kColour);
    EXPECT_TRUE(off.colour.has_value());
    EXPECT_FALSE(off.wants(Effect::colour_match));
}

TEST(Scene, TheWhiteProbeIsReadWithItsDefaultsAndItsKeysNeedIt) {
    const Scene s = parse(std::string(kColour) + "white_point = [0.5, 3.0, 1.2]\nadapt = true\n");
    ASSERT_TRUE(s.colour_probe.has_value());
    EXPECT_DOUBLE_EQ(s.colour_probe->point.y, 3.0);
    EXPECT_DOUBLE_EQ(s.colour_probe->radius_m, 0.1);
    EXPECT_TRUE(s.colour_probe->adapt);
    EXPECT_FALSE(parse(kColour).colour_probe.has_value());
    const auto key_of = [](const std::string& text) {
        try {
            parse(text);
        } catch (const config::ConfigError& e) {
            return e.key;
        }
        return std::string("accepted");
    };
    EXPECT_EQ(key_of(std::string(kColour) + "probe_radius_m = 0.2\n"), "colour.probe_radius_m");
    EXPECT_EQ(key_of(std::string(kColour) + "white_point = [0, 3, 1]\nprobe_radius_m = 0\n"), "colour.probe_radius_m");
    EXPECT_EQ(key_of(std::string(kColour) + "white_point = [0, 3]\n"), "colour.white_point");
}

TEST(Scene, ColourMatchWithoutOrWithBrokenReferencesIsAConfigErrorOnTheKey) {
    const auto error = [](const std::string& text) {
        try {
            parse(text);
        } catch (const config::ConfigError& e) {
            return std::string(e.what());
        }
        return std::string("accepted");
    };
    EXPECT_NE(error("[scene]\neffects = [\"colour_match\"]\n").find("needs a [colour] table"), std::string::npos);
    // Black point = white point on one channel.
    const std::string equal = error(
        "[colour]\nlive_black = [0.1, 0.1, 0.1]\nlive_white = [0.8, 0.1, 0.8]\nset_black = [0, 0, 0]\nset_white = [1, "
        "1, "
        "1]\n");
    EXPECT_NE(equal.find("live_white"), std::string::npos) << equal;
    EXPECT_NE(equal.find("g"), std::string::npos) << equal;
    EXPECT_NE(
        error("[colour]\nlive_black = [0, 0, 0]\nlive_white = [1, 1, 1]\nset_black = [0, 0, 0]\n").find("set_white"),
        std::string::npos);
    EXPECT_NE(error("[colour]\nlive_black = [0, 0, 0]\nlive_white = [1, 1, 1]\nset_black = [0, 0, 0]\nset_white = "
                    "[1, 1, 1]\ngain = 2\n"),
              "accepted");
}

TEST(Scene, TheExampleSceneFileReads) {
    const Scene s = load_scene(std::string(VSET_SOURCE_DIR) + "/config/scenes/example.toml");
    EXPECT_EQ(s.name, "example");
    EXPECT_TRUE(s.wants(Effect::colour_match));
    EXPECT_TRUE(s.wants(Effect::shadow));
    EXPECT_TRUE(s.colour.has_value());
    ASSERT_TRUE(s.shadow.has_value());
    EXPECT_DOUBLE_EQ(s.shadow->light_direction.x, 0.6);
    EXPECT_DOUBLE_EQ(s.talent.position.y, 3.5);
    EXPECT_DOUBLE_EQ(s.reflection.opacity, 0.35);
    EXPECT_DOUBLE_EQ(s.reflection.fade_m, 1.5);
    ASSERT_EQ(s.occlusion.occluders.size(), 1u);
    EXPECT_DOUBLE_EQ(s.occlusion.occluders[0].corners[2].z, 0.9);
    EXPECT_DOUBLE_EQ(s.occlusion.bias_m, 0.15);
    // Pipeline order, whatever the order in the file.
    ASSERT_EQ(s.effects.size(), 2u);
    EXPECT_EQ(s.effects[0], Effect::shadow);
    EXPECT_EQ(s.effects[1], Effect::colour_match);
}

TEST(Scene, ShadowNeedsItsLightAndReadsTheTalent) {
    EXPECT_THROW(parse("[scene]\neffects = [\"shadow\"]\n"), config::ConfigError);
    const Scene s = parse(
        "[scene]\neffects = [\"shadow\"]\n[shadow]\nlight_direction = [0, 0, -1]\nstrength = 0.3\n[talent]\nposition "
        "= [1.0, 4.0]\nheight_m = 1.7\n");
    ASSERT_TRUE(s.shadow.has_value());
    EXPECT_DOUBLE_EQ(s.shadow->strength, 0.3);
    EXPECT_DOUBLE_EQ(s.talent.position.x, 1.0);
    EXPECT_DOUBLE_EQ(s.talent.height_m, 1.7);
    // A light that does not point down casts no shadow on the floor: refused on the key.
    EXPECT_THROW(parse("[shadow]\nlight_direction = [1, 0, 0]\n"), config::ConfigError);
    const RowPasses passes = build_row_passes(s, *find_format("720p59.94"));
    ASSERT_EQ(passes.size(), 1u);
    EXPECT_EQ(passes[0]->name(), "shadow");
    EXPECT_NE(passes[0]->describe().find("90.0 deg above the floor"), std::string::npos) << passes[0]->describe();
}

TEST_F(SceneFiles, TheDaemonConfigNamesASceneFileRelativeToItself) {
    write("sets/studio-a.toml", "[scene]\neffects = []\n[background]\nwidth = 2048\n");
    const RenderSettings r = render("[render]\nscene = \"sets/studio-a.toml\"\n");
    EXPECT_EQ(r.scene.name, "studio-a");  // the file name when [scene] has none
    EXPECT_EQ(r.scene.background.width, 2048);
    EXPECT_EQ(r.scene.file, (dir_ / "sets/studio-a.toml").lexically_normal().string());
}

TEST_F(SceneFiles, ASceneAndABackgroundTableAreOneTooMany) {
    write("a.toml", "");
    EXPECT_THROW(render("[render]\nscene = \"a.toml\"\n[render.background]\nwidth = 2048\n"), config::ConfigError);
}

TEST_F(SceneFiles, AMissingOrBrokenSceneFileIsAConfigError) {
    EXPECT_THROW(render("[render]\nscene = \"nowhere.toml\"\n"), config::ConfigError);
    write("broken.toml", "[scene\nname = 1\n");
    EXPECT_THROW(render("[render]\nscene = \"broken.toml\"\n"), config::ConfigError);
    write("typo.toml", "[scene]\neffects = [\"colour-match\"]\n");
    try {
        render("[render]\nscene = \"typo.toml\"\n");
        FAIL();
    } catch (const config::ConfigError& e) {
        EXPECT_NE(std::string(e.what()).find("typo.toml"), std::string::npos) << e.what();
    }
}

}  // namespace
}  // namespace vset::render
