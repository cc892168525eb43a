#include "render/settings.hpp"

#include <gtest/gtest.h>

#include <string>

namespace vset::render {
namespace {

RenderSettings parse(const std::string& text) {
    auto doc = config::Document::parse_string(text, "test.toml");
    auto root = doc->root();
    auto render = root.table("render");
    EXPECT_TRUE(render.has_value());
    return render_settings_from(*render);
}

TEST(RenderSettings, DefaultsWhenTablesAreAbsent) {
    const RenderSettings s = parse("[render]\n");
    const RenderSettings d = default_render_settings();
    EXPECT_EQ(s.scene.background.type, "panorama");
    EXPECT_TRUE(s.scene.background.image.empty());
    EXPECT_EQ(s.scene.background.width, 4096);
    EXPECT_EQ(s.scene.background.map_step, 8);
    EXPECT_EQ(s.scene.background.column_step, 1);
    EXPECT_EQ(s.scene.background.width, d.scene.background.width);
    EXPECT_FLOAT_EQ(s.keyer.backing.g, d.keyer.backing.g);
    EXPECT_FLOAT_EQ(s.keyer.gain, 1.f);
}

TEST(RenderSettings, FilesOfAnInlineBackgroundAreRelativeToTheConfig) {
    const auto doc = config::Document::parse_string(
        "[render.background]\ntype = \"light_field\"\nlight_field = \"track/index.toml\"\n", "test.toml");
    auto root = doc->root();
    auto render = root.table("render");
    EXPECT_EQ(render_settings_from(*render, "/etc/vset").scene.background.light_field, "/etc/vset/track/index.toml");
    const auto abs = config::Document::parse_string("[render.background]\nimage = \"/srv/p.png\"\n", "test.toml");
    auto root2 = abs->root();
    auto render2 = root2.table("render");
    EXPECT_EQ(render_settings_from(*render2, "/etc/vset").scene.background.image, "/srv/p.png");
}

TEST(RenderSettings, ReadsEveryKey) {
    const RenderSettings s = parse(R"(
[render.background]
type = "panorama"
image = "/srv/sets/studio.png"
transfer = "bt709"
width = 2048
map_step = 4

[render.keyer]
backing = [0.1, 0.5, 0.12]
gain = 1.1
black_clip = 0.02
white_clip = 0.95
spill = 0.7
desaturation = 0.25
)");
    EXPECT_EQ(s.scene.background.image, "/srv/sets/studio.png");
    EXPECT_EQ(s.scene.background.transfer, Transfer::bt709);
    EXPECT_EQ(s.scene.background.width, 2048);
    EXPECT_EQ(s.scene.background.map_step, 4);
    EXPECT_FLOAT_EQ(s.keyer.backing.r, 0.1f);
    EXPECT_FLOAT_EQ(s.keyer.backing.g, 0.5f);
    EXPECT_FLOAT_EQ(s.keyer.backing.b, 0.12f);
    EXPECT_FLOAT_EQ(s.keyer.gain, 1.1f);
    EXPECT_FLOAT_EQ(s.keyer.black_clip, 0.02f);
    EXPECT_FLOAT_EQ(s.keyer.white_clip, 0.95f);
    EXPECT_FLOAT_EQ(s.keyer.spill, 0.7f);
    EXPECT_FLOAT_EQ(s.keyer.desaturation, 0.25f);
}

TEST(RenderSettings, RejectsBadValues) {
    EXPECT_THROW(parse("[render.background]\nmap_step = 0\n"), config::ConfigError);
    EXPECT_THROW(parse("[render.background]\nmap_step = 65\n"), config::ConfigError);
    EXPECT_THROW(parse("[render.background]\nwidth = 1025\n"), config::ConfigError);
    EXPECT_THROW(parse("[render.background]\ncolumn_step = 3\n"), config::ConfigError);
    EXPECT_THROW(parse("[render.background]\ncolumn_step = 0\n"), config::ConfigError);
    // Only the panorama samples every other column: the other sets refuse the key.
    EXPECT_THROW(parse("[render.background]\ntype = \"gltf\"\nfile = \"a.glb\"\ncolumn_step = 2\n"),
                 config::ConfigError);
    EXPECT_THROW(parse("[render.background]\ntype = \"still\"\nstill = \"i.toml\"\ncolumn_step = 2\n"),
                 config::ConfigError);
    EXPECT_EQ(parse("[render.background]\ncolumn_step = 2\n").scene.background.column_step, 2);
    EXPECT_THROW(parse("[render.background]\ntype = \"cube\"\n"), config::ConfigError);
    EXPECT_THROW(parse("[render.background]\nmapstep = 4\n"), config::ConfigError);           // unknown key
    EXPECT_THROW(parse("[render.keyer]\nbacking = [0.3, 0.3, 0.3]\n"), config::ConfigError);  // not green
    EXPECT_THROW(parse("[render.keyer]\nbacking = [0.1, 0.5]\n"), config::ConfigError);
    EXPECT_THROW(parse("[render.keyer]\nwhite_clip = 0.6\nblack_clip = 0.58\n"), config::ConfigError);
    EXPECT_THROW(parse("[render.keyer]\nspil = 0.5\n"), config::ConfigError);
    EXPECT_THROW(parse("[render]\nkeyr = 1\n"), config::ConfigError);
    try {
        parse("[render.keyer]\nbacking = [0.3, 0.3, 0.3]\n");
    } catch (const config::ConfigError& e) {
        EXPECT_EQ(e.key, "render.keyer.backing");
        EXPECT_EQ(e.line, 2);
    }
}

}  // namespace
}  // namespace vset::render
