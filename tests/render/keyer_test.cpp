#include "render/keyer.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "config/reader.hpp"
#include "core/colour.hpp"
#include "core/row_codec.hpp"

namespace vset::render {
namespace {

struct Keyed {
    float alpha;
    float r, g, b;  // premultiplied foreground
};

Keyed key(const LinearKeyer& k, float r, float g, float b) {
    Keyed o{};
    o.alpha = k.key(r, g, b, o.r, o.g, o.b);
    return o;
}

KeyerSettings plain() {
    KeyerSettings s;
    s.black_clip = 0.f;
    s.desaturation = 0.f;
    return s;
}

TEST(Keyer, DefaultsAssumeATypicalGreenBacking) {
    const KeyerSettings s;
    EXPECT_GT(s.backing.g - std::max(s.backing.r, s.backing.b), 0.3f);
    const LinearKeyer k(s);
    EXPECT_FLOAT_EQ(k.screen_level(), s.backing.g - std::max(s.backing.r, s.backing.b));
}

TEST(Keyer, PureBackingIsTransparent) {
    const LinearKeyer k{KeyerSettings{}};
    const Rgb bk = KeyerSettings{}.backing;
    const Keyed o = key(k, bk.r, bk.g, bk.b);
    EXPECT_FLOAT_EQ(o.alpha, 0.f);
    EXPECT_FLOAT_EQ(o.r + o.g + o.b, 0.f);
    // Through 8-bit 4:2:2 with a little sensor noise, the screen still keys out.
    const ColourCodec codec(Matrix::bt709);
    const RowCodec fast(Matrix::bt709);
    const int w = 256;
    std::mt19937 rng(7);
    std::normal_distribution<float> noise(0.f, 0.002f);
    std::vector<float> rgb(3 * w);
    for (int i = 0; i < w; ++i) {
        rgb[3 * i] = bk.r + noise(rng);
        rgb[3 * i + 1] = bk.g + noise(rng);
        rgb[3 * i + 2] = bk.b + noise(rng);
    }
    std::vector<std::uint8_t> y(w), cb(w / 2), cr(w / 2);
    codec.encode_row(rgb.data(), w, y.data(), cb.data(), cr.data());
    std::vector<float> r(w), g(w), b(w);
    fast.decode(y.data(), cb.data(), cr.data(), w, r.data(), g.data(), b.data());
    float worst = 0.f;
    for (int i = 0; i < w; ++i) {
        const Keyed p = key(k, r[i], g[i], b[i]);
        worst = std::max(worst, p.alpha);
        EXPECT_LE(p.r + p.g + p.b, 3.f * p.alpha + 1e-6f);
    }
    EXPECT_LT(worst, 0.02f);
}

TEST(Keyer, ForegroundWithoutExcessGreenIsOpaqueAndUnchanged) {
    const LinearKeyer k{KeyerSettings{}};
    const float colours[][3] = {{0.5f, 0.3f, 0.2f}, {0.2f, 0.2f, 0.2f}, {0.05f, 0.04f, 0.3f}, {0.9f, 0.9f, 0.1f},
                                {0.f, 0.f, 0.f},    {1.f, 1.f, 1.f},    {0.3f, 0.1f, 0.6f},   {0.6f, 0.6f, 0.6f}};
    for (const auto& c : colours) {
        const Keyed o = key(k, c[0], c[1], c[2]);
        EXPECT_FLOAT_EQ(o.alpha, 1.f) << c[0] << " " << c[1] << " " << c[2];
        EXPECT_NEAR(o.r, c[0], 1e-6f);
        EXPECT_NEAR(o.g, c[1], 1e-6f);
        EXPECT_NEAR(o.b, c[2], 1e-6f);
    }
}

TEST(Keyer, RecoversAlphaAndForegroundOfALinearMix) {
    // Exact for colours with G = max(R, B) whose larger of R, B is the backing's (here B):
    // greys and cyans.
    const float colours[][3] = {{0.5f, 0.5f, 0.5f}, {0.1f, 0.1f, 0.1f}, {0.2f, 0.6f, 0.6f},
                                {0.1f, 0.4f, 0.4f}, {0.9f, 0.9f, 0.9f}, {0.3f, 0.5f, 0.5f}};
    for (const KeyerSettings& s : {plain(), [] {
                                       KeyerSettings d = plain();
                                       d.black_clip = 0.01f;  // the default matte level
                                       return d;
                                   }()}) {
        const LinearKeyer k(s);
        for (const auto& c : colours) {
            for (float a = 0.05f; a <= 1.0001f; a += 0.05f) {
                const float r = a * c[0] + (1.f - a) * s.backing.r;
                const float g = a * c[1] + (1.f - a) * s.backing.g;
                const float b = a * c[2] + (1.f - a) * s.backing.b;
                const Keyed o = key(k, r, g, b);
                ASSERT_NEAR(o.alpha, a, 0.02f) << c[0] << " " << c[1] << " " << c[2];
                ASSERT_GT(o.alpha, 0.f);
                EXPECT_NEAR(o.r / o.alpha, c[0], 0.01f);
                EXPECT_NEAR(o.g / o.alpha, c[1], 0.01f);
                EXPECT_NEAR(o.b / o.alpha, c[2], 0.01f);
            }
        }
    }
}

TEST(Keyer, GainAndMatteLevels) {
    KeyerSettings s = plain();
    const Rgb bk = s.backing;
    // A screen 10% darker than the reference reads as 10% opaque at gain 1, clean at gain 1.12.
    const LinearKeyer soft(s);
    EXPECT_NEAR(key(soft, 0.9f * bk.r, 0.9f * bk.g, 0.9f * bk.b).alpha, 0.1f, 1e-5f);
    s.gain = 1.12f;
    EXPECT_FLOAT_EQ(key(LinearKeyer(s), 0.9f * bk.r, 0.9f * bk.g, 0.9f * bk.b).alpha, 0.f);
    // white_clip: raw alpha 0.9 becomes opaque; the unpremultiplied colour is kept.
    s = plain();
    s.white_clip = 0.9f;
    const LinearKeyer hard(s);
    const float c = 0.4f;
    const Keyed o = key(hard, 0.9f * c + 0.1f * bk.r, 0.9f * c + 0.1f * bk.g, 0.9f * c + 0.1f * bk.b);
    EXPECT_FLOAT_EQ(o.alpha, 1.f);
    EXPECT_NEAR(o.g, c, 1e-5f);
}

TEST(Keyer, SpillSuppressionRemovesExcessGreen) {
    // A soft key (gain < 1) leaves some of a green cast on the foreground; spill suppression
    // takes the excess of G over max(R, B) out of it in proportion to its strength.
    KeyerSettings s = plain();
    s.gain = 0.5f;
    const float r = 0.3f, g = 0.38f, b = 0.3f;  // grey with green spill on it
    s.spill = 0.f;
    const Keyed none = key(LinearKeyer(s), r, g, b);
    const float excess = none.g - std::max(none.r, none.b);
    ASSERT_GT(excess, 0.02f);
    s.spill = 1.f;
    const Keyed full = key(LinearKeyer(s), r, g, b);
    EXPECT_FLOAT_EQ(full.alpha, none.alpha);
    EXPECT_NEAR(full.g, std::max(full.r, full.b), 1e-6f);
    EXPECT_FLOAT_EQ(full.r, none.r);
    s.spill = 0.5f;
    const Keyed halfway = key(LinearKeyer(s), r, g, b);
    EXPECT_NEAR(halfway.g, none.g - 0.5f * excess, 1e-6f);
}

TEST(Keyer, EdgesDesaturateInProportionToTransparency) {
    KeyerSettings s = plain();
    const Rgb bk = s.backing;
    const float c[3] = {0.1f, 0.6f, 0.6f};  // cyan: keys exactly
    const auto luma = [](const Keyed& o) { return 0.2126f * o.r + 0.7152f * o.g + 0.0722f * o.b; };
    for (float a : {0.25f, 0.5f, 1.f}) {
        const float in[3] = {a * c[0] + (1 - a) * bk.r, a * c[1] + (1 - a) * bk.g, a * c[2] + (1 - a) * bk.b};
        s.desaturation = 0.f;
        const Keyed plain_key = key(LinearKeyer(s), in[0], in[1], in[2]);
        s.desaturation = 1.f;
        const Keyed desat = key(LinearKeyer(s), in[0], in[1], in[2]);
        EXPECT_NEAR(luma(desat), luma(plain_key), 1e-5f);
        // Chroma (distance from luma) shrinks by the transparency: 1 - (1 - alpha) = alpha.
        ASSERT_NEAR(plain_key.alpha, a, 1e-4f);
        EXPECT_NEAR(desat.b - luma(desat), a * (plain_key.b - luma(plain_key)), 1e-5f) << a;
        EXPECT_NEAR(desat.r - luma(desat), a * (plain_key.r - luma(plain_key)), 1e-5f) << a;
        EXPECT_GT(std::abs(plain_key.r - luma(plain_key)), 0.05f * a);
    }
}

TEST(Keyer, ExtremesStayFinite) {
    const LinearKeyer k{KeyerSettings{}};
    const float inputs[][3] = {{0.f, 0.f, 0.f}, {1.f, 1.f, 1.f}, {4.f, 4.f, 4.f},
                               {0.f, 1.f, 0.f}, {0.f, 8.f, 0.f}, {-1.f, 0.5f, -1.f}};
    for (const auto& in : inputs) {
        const Keyed o = key(k, in[0], in[1], in[2]);
        EXPECT_TRUE(std::isfinite(o.alpha) && std::isfinite(o.r) && std::isfinite(o.g) && std::isfinite(o.b));
        EXPECT_GE(o.alpha, 0.f);
        EXPECT_LE(o.alpha, 1.f);
        EXPECT_GE(std::min({o.r, o.g, o.b}), 0.f);
    }
    EXPECT_FLOAT_EQ(key(k, 0.f, 0.f, 0.f).alpha, 1.f);
    EXPECT_FLOAT_EQ(key(k, 0.f, 1.f, 0.f).alpha, 0.f);
    // Super-white and sub-black codes decode to finite, clamped light and key as opaque.
    const RowCodec codec(Matrix::bt709);
    const std::uint8_t y[4] = {255, 255, 1, 1};
    const std::uint8_t cb[2] = {128, 128};
    const std::uint8_t cr[2] = {128, 128};
    float r[4], g[4], b[4];
    codec.decode(y, cb, cr, 4, r, g, b);
    for (int i = 0; i < 4; ++i) {
        const Keyed o = key(k, r[i], g[i], b[i]);
        EXPECT_TRUE(std::isfinite(o.r + o.g + o.b));
        EXPECT_FLOAT_EQ(o.alpha, 1.f);
    }
}

TEST(Keyer, VectorAndScalarAgree) {
    const LinearKeyer k{KeyerSettings{}};
    std::mt19937 rng(3);
    std::uniform_real_distribution<float> u(0.f, 1.f);
    for (int n = 0; n < 1000; ++n) {
        float r[4], g[4], b[4];
        for (int i = 0; i < 4; ++i) {
            r[i] = u(rng) * 0.5f;
            g[i] = u(rng);
            b[i] = u(rng) * 0.5f;
        }
        cv::v_float32x4 fr, fg, fb;
        float a[4], vr[4], vg[4], vb[4];
        cv::v_store(a, k.key(cv::v_load(r), cv::v_load(g), cv::v_load(b), fr, fg, fb));
        cv::v_store(vr, fr);
        cv::v_store(vg, fg);
        cv::v_store(vb, fb);
        for (int i = 0; i < 4; ++i) {
            const Keyed s = key(k, r[i], g[i], b[i]);
            ASSERT_NEAR(a[i], s.alpha, 1e-6f);
            ASSERT_NEAR(vr[i], s.r, 1e-6f);
            ASSERT_NEAR(vg[i], s.g, 1e-6f);
            ASSERT_NEAR(vb[i], s.b, 1e-6f);
        }
    }
}

KeyerSettings parse_keyer(const std::string& body) {
    auto doc = config::Document::parse_string("[render.keyer]\n" + body, "test.toml");
    auto keyer = doc->root().table("render")->table("keyer");
    EXPECT_TRUE(keyer.has_value());
    return keyer_settings_from(*keyer);
}

// The config error of `body`, or an empty one if it parses.
config::ConfigError parse_error(const std::string& body) {
    try {
        parse_keyer(body);
    } catch (const config::ConfigError& e) {
        return e;
    }
    ADD_FAILURE() << "accepted: " << body;
    return config::ConfigError("", 0, 0, "", "");
}

TEST(KeyerSettings, TypeAndItsSettingsDefaultToTheLinearKeyer) {
    const KeyerSettings d = parse_keyer("");
    EXPECT_EQ(d.type, KeyerType::linear);
    EXPECT_FLOAT_EQ(d.threshold, 0.5f);
    EXPECT_FLOAT_EQ(d.shadow_floor, 0.02f);
    EXPECT_EQ(KeyerSettings{}.type, KeyerType::linear);
    EXPECT_EQ(parse_keyer("type = \"linear\"\n").type, KeyerType::linear);
    const KeyerSettings b = parse_keyer("type = \"binary\"\nthreshold = 0.35\n");
    EXPECT_EQ(b.type, KeyerType::binary);
    EXPECT_FLOAT_EQ(b.threshold, 0.35f);
    const KeyerSettings c =
        parse_keyer("type = \"clean_plate\"\nshadow_floor = 0.05\ngain = 1.2\nclean_plate = \"wide.png\"\n");
    EXPECT_EQ(c.type, KeyerType::clean_plate);
    EXPECT_EQ(c.clean_plate, "wide.png");
    EXPECT_FLOAT_EQ(c.shadow_floor, 0.05f);
    EXPECT_FLOAT_EQ(c.gain, 1.2f);
    EXPECT_FLOAT_EQ(parse_keyer("threshold = 1\nshadow_floor = 0\n").threshold, 1.f);
    EXPECT_FLOAT_EQ(parse_keyer("shadow_floor = 0.5\n").shadow_floor, 0.5f);
}

TEST(KeyerSettings, RejectsAnUnknownTypeAndOutOfRangeValuesNamingTheKey) {
    const config::ConfigError type = parse_error("type = \"chroma\"\n");
    EXPECT_EQ(type.key, "render.keyer.type");
    EXPECT_EQ(type.line, 2);
    EXPECT_NE(type.what_expected.find("\"linear\", \"binary\", \"clean_plate\""), std::string::npos)
        << type.what_expected;
    EXPECT_NE(type.what_expected.find("chroma"), std::string::npos);
    EXPECT_EQ(parse_error("type = 2\n").key, "render.keyer.type");
    EXPECT_EQ(parse_error("type = \"Binary\"\n").key, "render.keyer.type");  // names are exact
    EXPECT_EQ(parse_error("threshold = 0\n").key, "render.keyer.threshold");
    EXPECT_NE(parse_error("threshold = 0\n").what_expected.find("(0, 1]"), std::string::npos);
    EXPECT_EQ(parse_error("threshold = 1.5\n").key, "render.keyer.threshold");
    EXPECT_EQ(parse_error("threshold = -0.2\n").key, "render.keyer.threshold");
    EXPECT_EQ(parse_error("shadow_floor = 0.6\n").key, "render.keyer.shadow_floor");
    EXPECT_EQ(parse_error("shadow_floor = -0.01\n").key, "render.keyer.shadow_floor");
    EXPECT_EQ(parse_error("shadow_floor = \"low\"\n").key, "render.keyer.shadow_floor");
    EXPECT_EQ(parse_error("treshold = 0.5\n").key, "render.keyer.treshold");  // unknown key
    // The same checks guard settings built in code.
    KeyerSettings s;
    s.threshold = 0.f;
    EXPECT_THROW(validate_keyer_settings(s), std::invalid_argument);
    s = KeyerSettings{};
    s.shadow_floor = 0.7f;
    EXPECT_THROW(validate_keyer_settings(s), std::invalid_argument);
    EXPECT_NO_THROW(validate_keyer_settings(KeyerSettings{}));
}

TEST(Keyer, OpaqueAndScreenAreExactAtTheMatteLevels) {
    // The matte levels map raw 1 to exactly 1 and raw 0 to exactly 0 (a field of solid talent is
    // 255 in the matte and its foreground colour is untouched).
    for (const float black_clip : {0.f, 0.01f, 0.1f}) {
        for (const float white_clip : {0.9f, 1.f}) {
            KeyerSettings s;
            s.black_clip = black_clip;
            s.white_clip = white_clip;
            const LinearKeyer k(s);
            const Keyed skin = key(k, 0.45f, 0.26f, 0.19f);
            EXPECT_EQ(skin.alpha, 1.f);
            EXPECT_EQ(skin.r, 0.45f);
            EXPECT_EQ(skin.g, 0.26f);
            EXPECT_EQ(skin.b, 0.19f);
            EXPECT_EQ(key(k, 0.f, 0.f, 0.f).alpha, 1.f);
            EXPECT_EQ(key(k, s.backing.r, s.backing.g, s.backing.b).alpha, 0.f);
        }
    }
}

TEST(Keyer, RejectsANonGreenBacking) {
    KeyerSettings s;
    s.backing = Rgb{0.2f, 0.2f, 0.5f};
    EXPECT_THROW(LinearKeyer{s}, std::invalid_argument);
    s = KeyerSettings{};
    s.white_clip = s.black_clip;
    EXPECT_THROW(LinearKeyer{s}, std::invalid_argument);
}

}  // namespace
}  // namespace vset::render
