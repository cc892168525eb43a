#include "render/compositor.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdlib>
#include <functional>
#include <limits>
#include <vector>

#include "core/colour.hpp"
#include "render/colour_match.hpp"
#include "render/colour_match_pass.hpp"

namespace vset::render {
namespace {

constexpr float kBg[3] = {0.2f, 0.1f, 0.05f};
constexpr float kSkin[3] = {0.5f, 0.3f, 0.2f};
constexpr float kGrey[3] = {0.5f, 0.5f, 0.5f};

VideoFormat fmt(const char* name) {
    return *find_format(name);
}

Panorama flat_background() {
    cv::Mat tex(64, 128, CV_32FC3, cv::Scalar(kBg[0], kBg[1], kBg[2]));
    return Panorama(tex);
}

tracking::CameraState any_camera() {
    tracking::CameraState c;
    c.pose.orientation = tracking::orientation_from_ptr({0.4, 0.1, 0.0});
    c.hfov = 0.8;
    return c;
}

// A live field: backing everywhere, an opaque skin square, a half-transparent grey square.
using Painter = std::function<void(int row, int col, float* rgb)>;
VideoField live_field(const VideoFormat& f, int parity, const Painter& paint) {
    const ColourCodec codec(f.matrix);
    VideoField v;
    v.index = 1234 + parity;
    v.parity = parity;
    v.interlaced = f.interlaced();
    v.capture = MonoInstant{987654321};
    v.image.create(f.width, f.field_height());
    std::vector<float> rgb(3 * static_cast<std::size_t>(f.width));
    for (int r = 0; r < f.field_height(); ++r) {
        for (int c = 0; c < f.width; ++c) {
            paint(r, c, &rgb[3 * static_cast<std::size_t>(c)]);
        }
        codec.encode_row(rgb.data(), f.width, v.image.y.ptr<std::uint8_t>(r), v.image.cb.ptr<std::uint8_t>(r),
                         v.image.cr.ptr<std::uint8_t>(r));
    }
    return v;
}

Painter squares(const KeyerSettings& k) {
    return [k](int r, int c, float* p) {
        const Rgb& bk = k.backing;
        p[0] = bk.r;
        p[1] = bk.g;
        p[2] = bk.b;
        if (r >= 100 && r < 300 && c >= 400 && c < 800) {
            std::copy(kSkin, kSkin + 3, p);
        } else if (r >= 100 && r < 300 && c >= 1000 && c < 1400) {
            p[0] = 0.5f * kGrey[0] + 0.5f * bk.r;
            p[1] = 0.5f * kGrey[1] + 0.5f * bk.g;
            p[2] = 0.5f * kGrey[2] + 0.5f * bk.b;
        }
    };
}

TEST(Compositor, MatchesTheLinearLightReferenceFormula) {
    const VideoFormat f = fmt("1080i59.94");
    const RenderSettings s = default_render_settings();
    FieldCompositor comp(s, f, flat_background());
    const VideoField live = live_field(f, 1, squares(s.keyer));
    VideoField out;
    cv::Mat matte;
    comp.process(live, any_camera(), out, matte);

    EXPECT_EQ(out.index, live.index);
    EXPECT_EQ(out.parity, 1);
    EXPECT_TRUE(out.interlaced);
    EXPECT_EQ(out.capture, live.capture);
    ASSERT_EQ(out.image.width(), f.width);
    ASSERT_EQ(out.image.height(), f.field_height());
    ASSERT_EQ(matte.type(), CV_8UC1);
    ASSERT_EQ(matte.size(), cv::Size(f.width, f.field_height()));

    // Reference: core's codec decodes, the keyer keys, over in linear light, core's codec encodes.
    const ColourCodec codec(f.matrix);
    const LinearKeyer keyer(s.keyer, f.matrix);
    const int w = f.width;
    std::vector<float> in(3 * w), ref(3 * w), got(3 * w);
    std::vector<std::uint8_t> y(w), cb(w / 2), cr(w / 2);
    int worst_y = 0;
    int worst_c = 0;
    double worst_linear = 0.0;
    for (int r = 0; r < f.field_height(); ++r) {
        codec.decode_row(live.image.y.ptr<std::uint8_t>(r), live.image.cb.ptr<std::uint8_t>(r),
                         live.image.cr.ptr<std::uint8_t>(r), w, in.data());
        for (int i = 0; i < w; ++i) {
            float fg[3];
            const float a = keyer.key(in[3 * i], in[3 * i + 1], in[3 * i + 2], fg[0], fg[1], fg[2]);
            for (int ch = 0; ch < 3; ++ch) {
                ref[3 * i + ch] = fg[ch] + (1.f - a) * kBg[ch];
            }
            ASSERT_LE(
                std::abs(static_cast<int>(matte.at<std::uint8_t>(r, i)) - static_cast<int>(std::lround(a * 255.f))), 1);
        }
        codec.encode_row(ref.data(), w, y.data(), cb.data(), cr.data());
        codec.decode_row(out.image.y.ptr<std::uint8_t>(r), out.image.cb.ptr<std::uint8_t>(r),
                         out.image.cr.ptr<std::uint8_t>(r), w, got.data());
        for (int i = 0; i < w; ++i) {
            worst_y = std::max(worst_y, std::abs(y[i] - out.image.y.at<std::uint8_t>(r, i)));
            // In linear light away from edges, where 4:2:2 itself leaves the colour alone.
            bool flat = i >= 3 && i + 3 < w;
            for (int d = -3; flat && d <= 3; ++d) {
                for (int ch = 0; ch < 3; ++ch) {
                    flat = flat && std::abs(ref[3 * (i + d) + ch] - ref[3 * i + ch]) < 1e-3f;
                }
            }
            for (int ch = 0; flat && ch < 3; ++ch) {
                worst_linear = std::max(worst_linear, std::abs(static_cast<double>(got[3 * i + ch] - ref[3 * i + ch])) /
                                                          (0.01 + 0.03 * ref[3 * i + ch]));
            }
        }
        for (int c = 0; c < w / 2; ++c) {
            worst_c = std::max(worst_c, std::abs(cb[c] - out.image.cb.at<std::uint8_t>(r, c)));
            worst_c = std::max(worst_c, std::abs(cr[c] - out.image.cr.at<std::uint8_t>(r, c)));
        }
    }
    EXPECT_LE(worst_y, 1);
    EXPECT_LE(worst_c, 1);
    EXPECT_LE(worst_linear, 1.0);  // within the 8-bit tolerance of the core codec's own round trip

    // The picture itself: background where the screen was, talent where it stood, a 50% mix.
    const auto decoded = [&](int r, int c) {
        return codec.decode_pixel(out.image.y.at<std::uint8_t>(r, c), out.image.cb.at<std::uint8_t>(r, c / 2),
                                  out.image.cr.at<std::uint8_t>(r, c / 2));
    };
    const Rgb bg = decoded(20, 20);
    EXPECT_NEAR(bg.r, kBg[0], 0.01f);
    EXPECT_NEAR(bg.g, kBg[1], 0.01f);
    EXPECT_NEAR(bg.b, kBg[2], 0.01f);
    const Rgb skin = decoded(200, 600);
    EXPECT_NEAR(skin.r, kSkin[0], 0.02f);
    EXPECT_NEAR(skin.g, kSkin[1], 0.02f);
    EXPECT_NEAR(skin.b, kSkin[2], 0.02f);
    const Rgb mix = decoded(200, 1200);
    EXPECT_NEAR(mix.r, 0.5f * kGrey[0] + 0.5f * kBg[0], 0.02f);
    EXPECT_NEAR(mix.g, 0.5f * kGrey[1] + 0.5f * kBg[1], 0.02f);
    EXPECT_EQ(matte.at<std::uint8_t>(20, 20), 0);
    EXPECT_EQ(matte.at<std::uint8_t>(200, 600), 255);
    EXPECT_NEAR(matte.at<std::uint8_t>(200, 1200), 127, 4);
    const StageTimes t = comp.last_times();
    EXPECT_GT(t.background_ns, 0);
    EXPECT_GT(t.key_composite_ns, 0);
}

// Output chroma is co-sited with even luma samples: a one-pixel talent at an even column shows
// up in the chroma sample of that column, one at an odd column equally in its two neighbours.
TEST(Compositor, OutputChromaIsCoSitedWithEvenPixels) {
    const VideoFormat f = fmt("720p59.94");
    const RenderSettings s = default_render_settings();
    FieldCompositor comp(s, f, flat_background());
    const VideoField background_only = live_field(f, 0, squares(KeyerSettings{}));
    for (int col : {600, 601}) {
        const VideoField live = live_field(f, 0, [&](int r, int c, float* p) {
            const Rgb& bk = s.keyer.backing;
            p[0] = bk.r;
            p[1] = bk.g;
            p[2] = bk.b;
            if (c == col && r > 50) {
                // Blue talent: far from the background's chroma.
                p[0] = 0.05f;
                p[1] = 0.05f;
                p[2] = 0.9f;
            }
        });
        VideoField out;
        cv::Mat matte;
        comp.process(live, any_camera(), out, matte);
        const int r = 200;
        const auto dev = [&](int c) {
            return std::abs(out.image.cb.at<std::uint8_t>(r, c) - out.image.cb.at<std::uint8_t>(r, 10));
        };
        const int k = col / 2;
        if (col % 2 == 0) {
            EXPECT_GT(dev(k), 0);
            EXPECT_GT(dev(k), dev(k - 1) + 2) << "even talent pixel";
            EXPECT_GT(dev(k), dev(k + 1) + 2) << "even talent pixel";
        } else {
            EXPECT_GT(dev(k), 2);
            EXPECT_LE(std::abs(dev(k) - dev(k + 1)), 1) << "odd talent pixel";
            EXPECT_GT(dev(k), dev(k - 1) + 2);
        }
    }
}

// Each field is rendered for its own parity: bottom-field rows are frame rows 2r + 1.
TEST(Compositor, RendersTheBackgroundForTheFieldsParity) {
    const VideoFormat f = fmt("1080i59.94");
    // A background that changes quickly with latitude, so half a frame line shows.
    const int w = 1024;
    const int h = 512;
    cv::Mat tex(h, w, CV_32FC3);
    for (int j = 0; j < h; ++j) {
        const float v = 0.5f + 0.4f * std::sin(1.2f * static_cast<float>(j));
        tex.row(j).setTo(cv::Scalar(v, v, v));
    }
    RenderSettings s = default_render_settings();
    s.scene.background.map_step = 1;
    FieldCompositor comp(s, f, Panorama(tex));
    tracking::CameraState cam;
    cam.hfov = 1.2;  // a texel spans a few frame lines
    const ColourCodec codec(f.matrix);
    cv::Mat expect[2];
    Image422 got[2];
    for (int parity : {0, 1}) {
        const VideoField live = live_field(f, parity, squares(KeyerSettings{}));  // screen only where no squares
        VideoField out;
        cv::Mat matte;
        comp.process(live, cam, out, matte);
        EXPECT_EQ(out.parity, parity);
        Panorama p(tex, 1);
        p.render(cam, f, parity, expect[parity]);
        got[parity] = Image422{};
        out.image.copy_to(got[parity]);
    }
    // Where the live field was pure screen, the output is the parity's own background.
    int checked = 0;
    std::vector<float> ref(3 * f.width);
    std::vector<std::uint8_t> y(f.width), cb(f.width / 2), cr(f.width / 2);
    for (int parity : {0, 1}) {
        for (int r = 0; r < 90; r += 3) {
            codec.encode_row(expect[parity].ptr<float>(r), f.width, y.data(), cb.data(), cr.data());
            for (int c = 0; c < f.width; c += 13) {
                ASSERT_LE(std::abs(y[c] - got[parity].y.at<std::uint8_t>(r, c)), 1)
                    << "parity " << parity << " row " << r;
                ++checked;
            }
        }
    }
    EXPECT_GT(checked, 1000);
    // And the two fields really differ (the test background resolves half lines).
    double diff = 0.0;
    for (int r = 0; r < 90; ++r) {
        diff += std::abs(got[0].y.at<std::uint8_t>(r, 960) - got[1].y.at<std::uint8_t>(r, 960));
    }
    EXPECT_GT(diff / 90.0, 2.0);
}

TEST(Compositor, RejectsAFieldOfTheWrongSize) {
    const VideoFormat f = fmt("720p59.94");
    FieldCompositor comp(default_render_settings(), f, flat_background());
    VideoField live;
    live.image.create(640, 360);
    VideoField out;
    cv::Mat matte;
    EXPECT_THROW(comp.process(live, any_camera(), out, matte), std::invalid_argument);
}

TEST(Compositor, SteadyStateReusesItsBuffers) {
    const VideoFormat f = fmt("1080i59.94");
    FieldCompositor comp(default_render_settings(), f, flat_background());
    const VideoField live = live_field(f, 0, squares(KeyerSettings{}));
    VideoField out;
    cv::Mat matte;
    comp.process(live, any_camera(), out, matte);
    const void* y = out.image.y.data;
    const void* m = matte.data;
    const void* bg = comp.background().data;
    for (int i = 0; i < 3; ++i) {
        comp.process(live, any_camera(), out, matte);
    }
    EXPECT_EQ(out.image.y.data, y);
    EXPECT_EQ(matte.data, m);
    EXPECT_EQ(comp.background().data, bg);
}

// A pass that only counts the rows it saw (and checks what it is given).
class CountingPass : public RowPass {
public:
    std::string_view name() const override { return "counting"; }
    void begin_field(const tracking::CameraState&, int, const PreviousField&) override { ++fields; }
    void run(const KeyedRow& row) const override {
        rows_seen.fetch_add(1);
        for (int i = 0; i < row.width; ++i) {
            // The keyer's alpha and a foreground no brighter than its alpha allows (premultiplied).
            if (!(row.alpha[i] >= 0.f && row.alpha[i] <= 1.f) || row.fg_g[i] > row.alpha[i] + 1e-6f) {
                bad.fetch_add(1);
            }
        }
    }
    int fields = 0;
    mutable std::atomic<int> rows_seen{0};
    mutable std::atomic<int> bad{0};
};

// A pass that removes the talent: what is left is the set.
class ClearTalentPass : public RowPass {
public:
    std::string_view name() const override { return "clear"; }
    void run(const KeyedRow& row) const override {
        std::fill(row.alpha, row.alpha + row.width, 0.f);
        std::fill(row.fg_r, row.fg_r + row.width, 0.f);
        std::fill(row.fg_g, row.fg_g + row.width, 0.f);
        std::fill(row.fg_b, row.fg_b + row.width, 0.f);
    }
};

TEST(CompositorPipeline, APictureSetWithoutGeometryIsInfinitelyFarEverywhere) {
    Panorama pano = flat_background();
    EXPECT_FALSE(pano.has_depth());
    const VideoFormat f = fmt("720p59.94");
    cv::Mat planar;
    cv::Mat depth(2, 2, CV_32FC1, cv::Scalar(1.f));
    std::vector<float> scratch;
    render_background_planar(pano, any_camera(), f, 0, planar, scratch, &depth);
    ASSERT_EQ(depth.size(), cv::Size(f.width, f.field_height()));
    EXPECT_EQ(cv::countNonZero(depth < std::numeric_limits<float>::infinity()), 0);
}

TEST(CompositorPipeline, ASceneWithoutEffectsBuildsNoPasses) {
    const VideoFormat f = fmt("1080i59.94");
    FieldCompositor comp(default_render_settings(), f, flat_background());
    EXPECT_TRUE(comp.pass_names().empty());
    EXPECT_TRUE(build_row_passes(Scene{}, f).empty());
}

TEST(CompositorPipeline, TheGeneralPathWithAPassThatChangesNothingEqualsTheFusedPath) {
    const VideoFormat f = fmt("1080i59.94");
    const RenderSettings s = default_render_settings();
    FieldCompositor fused(s, f, flat_background());
    RowPasses passes;
    auto counting = std::make_unique<CountingPass>();
    CountingPass* seen = counting.get();
    passes.push_back(std::move(counting));
    FieldCompositor general(s, f, flat_background(), std::move(passes));
    ASSERT_EQ(general.pass_names(), std::vector<std::string>{"counting"});
    const VideoField live = live_field(f, 1, squares(s.keyer));
    VideoField a, b;
    cv::Mat ma, mb;
    fused.process(live, any_camera(), a, ma);
    general.process(live, any_camera(), b, mb);
    EXPECT_EQ(seen->fields, 1);
    EXPECT_EQ(seen->rows_seen.load(), f.field_height());
    EXPECT_EQ(seen->bad.load(), 0);
    EXPECT_EQ(cv::norm(a.image.y, b.image.y, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(a.image.cb, b.image.cb, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(a.image.cr, b.image.cr, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(ma, mb, cv::NORM_INF), 0.0);
}

TEST(CompositorPipeline, APassActsBeforeTheComposite) {
    const VideoFormat f = fmt("720p59.94");
    const RenderSettings s = default_render_settings();
    RowPasses passes;
    passes.push_back(std::make_unique<ClearTalentPass>());
    FieldCompositor comp(s, f, flat_background(), std::move(passes));
    const VideoField live = live_field(f, 0, squares(s.keyer));
    VideoField out;
    cv::Mat matte;
    comp.process(live, any_camera(), out, matte);
    EXPECT_EQ(cv::countNonZero(matte), 0);
    // Every pixel is the flat set: the skin square is gone.
    const ColourCodec codec(f.matrix);
    std::vector<float> rgb(3 * static_cast<std::size_t>(f.width));
    codec.decode_row(out.image.y.ptr<std::uint8_t>(200), out.image.cb.ptr<std::uint8_t>(200),
                     out.image.cr.ptr<std::uint8_t>(200), f.width, rgb.data());
    for (int c : {10, 500, 1100}) {
        for (int k = 0; k < 3; ++k) {
            EXPECT_NEAR(rgb[3 * static_cast<std::size_t>(c) + static_cast<std::size_t>(k)], kBg[k], 0.01f) << c;
        }
    }
}

TEST(CompositorPipeline, AColourMatchSceneMapsTheOpaqueTalentOntoTheSetsReferences) {
    const VideoFormat f = fmt("720p59.94");
    RenderSettings s = default_render_settings();
    // The camera sees the set's white 10 % warmer and its black lifted; the map undoes exactly that.
    const ColourReferences refs{{0.02f, 0.02f, 0.02f}, {0.99f, 0.9f, 0.81f}, {0.f, 0.f, 0.f}, {0.9f, 0.9f, 0.9f}};
    s.scene.effects = {Effect::colour_match};
    s.scene.colour = refs;
    FieldCompositor comp(s, f, flat_background());
    ASSERT_EQ(comp.pass_names(), std::vector<std::string>{"colour_match"});
    const VideoField live = live_field(f, 0, squares(s.keyer));
    VideoField out;
    cv::Mat matte;
    comp.process(live, any_camera(), out, matte);
    const ColourCodec codec(f.matrix);
    std::vector<float> in(3 * static_cast<std::size_t>(f.width)), got(in.size());
    codec.decode_row(live.image.y.ptr<std::uint8_t>(200), live.image.cb.ptr<std::uint8_t>(200),
                     live.image.cr.ptr<std::uint8_t>(200), f.width, in.data());
    codec.decode_row(out.image.y.ptr<std::uint8_t>(200), out.image.cb.ptr<std::uint8_t>(200),
                     out.image.cr.ptr<std::uint8_t>(200), f.width, got.data());
    const ColourMatch match(refs);
    // Inside the opaque skin square (the keyer leaves skin as it is): the matched colour. 8-bit
    // 4:2:2 in and out: within a few codes.
    for (int c : {450, 600, 750}) {
        const auto i = 3 * static_cast<std::size_t>(c);
        const Rgb want = match.map(Rgb{in[i], in[i + 1], in[i + 2]});
        EXPECT_NEAR(got[i], want.r, 0.01f) << c;
        EXPECT_NEAR(got[i + 1], want.g, 0.01f) << c;
        EXPECT_NEAR(got[i + 2], want.b, 0.01f) << c;
        EXPECT_GT(std::abs(got[i] - in[i]), 0.02f) << "the map must have changed the skin";
    }
    // The set is untouched.
    for (int k = 0; k < 3; ++k) {
        EXPECT_NEAR(got[static_cast<std::size_t>(30 + k)], kBg[k], 0.01f);
    }
}

// The white probe's fixture: a neutral grey set, a live field that is one opaque white card, and
// the probe three metres in front of the camera.
struct ProbeRun {
    RealismStats stats;
    Rgb map_of_card;  // where the map took the card's white after the run
};
ProbeRun run_probe(float set_white_scale, bool adapt, bool behind = false, int fields = 5) {
    const VideoFormat f = fmt("720p59.94");
    RenderSettings s = default_render_settings();
    const Rgb card{0.8f, 0.8f, 0.8f};
    const Rgb set{0.5f, 0.5f, 0.5f};
    // The references say the camera sees the set's white as the card: a correct map takes the card
    // onto the set's grey; `set_white_scale` makes the configured set white wrong by that much.
    s.scene.effects = {Effect::colour_match};
    s.scene.colour = ColourReferences{{0.f, 0.f, 0.f},
                                      card,
                                      {0.f, 0.f, 0.f},
                                      {set.r * set_white_scale, set.g * set_white_scale, set.b * set_white_scale}};
    const tracking::CameraState cam = any_camera();
    const glm::dvec3 forward = cam.pose.orientation * glm::dvec3(0.0, 1.0, 0.0);
    s.scene.colour_probe = ColourProbe{cam.pose.position + (behind ? -3.0 : 3.0) * forward, 0.1, adapt};
    cv::Mat tex(64, 128, CV_32FC3, cv::Scalar(set.r, set.g, set.b));
    FieldCompositor comp(s, f, Panorama(tex));
    const VideoField live = live_field(f, 0, [&](int, int, float* p) {
        p[0] = card.r;
        p[1] = card.g;
        p[2] = card.b;
    });
    VideoField out;
    cv::Mat matte;
    for (int i = 0; i < fields; ++i) {
        comp.process(live, cam, out, matte);
    }
    const auto* pass = dynamic_cast<const ColourMatchPass*>(comp.passes().at(0).get());
    EXPECT_NE(pass, nullptr);
    return {pass->realism_stats(), pass->match().map(card)};
}

TEST(CompositorPipeline, TheWhiteProbeJudgesEveryFieldsMatchedWhiteAgainstTheSetsThere) {
    // Correct references: the matched card is the set's grey within 8-bit coding; not detectable.
    const ProbeRun right = run_probe(1.0f, false);
    EXPECT_EQ(right.stats.judged, 4u);  // every field but the last, judged at the next one's start
    EXPECT_EQ(right.stats.unmeasured, 0u);
    EXPECT_EQ(right.stats.intensity_detectable, 0u);
    EXPECT_EQ(right.stats.chromaticity_detectable, 0u);
    EXPECT_NEAR(right.stats.last.intensity_error_percent, 0.0, 1.0);
    EXPECT_NEAR(right.stats.last.mired_shift, 0.0, 3.0);
    // A set white configured 10 % too bright maps the card 10 % brighter than the set shows:
    // past the thesis's +3.9 %, in every judged field.
    const ProbeRun bright = run_probe(1.1f, false);
    EXPECT_EQ(bright.stats.judged, 4u);
    EXPECT_EQ(bright.stats.intensity_detectable, 4u);
    EXPECT_NEAR(bright.stats.last.intensity_error_percent, 10.0, 1.0);
    EXPECT_TRUE(bright.stats.last.intensity_detectable);
    // 5 % too dark is inside the -11.7 % the thesis's observers needed.
    const ProbeRun dark = run_probe(0.95f, false);
    EXPECT_EQ(dark.stats.intensity_detectable, 0u);
    EXPECT_NEAR(dark.stats.last.intensity_error_percent, -5.0, 1.0);
}

TEST(CompositorPipeline, WithAdaptTheMeasuredWhitesBecomeTheMapAndTheErrorGoes) {
    const ProbeRun run = run_probe(1.1f, true);
    EXPECT_EQ(run.stats.judged, 4u);
    EXPECT_EQ(run.stats.adopted, 4u);
    EXPECT_EQ(run.stats.intensity_detectable, 0u);  // judged with the map it adopted
    EXPECT_NEAR(run.stats.last.intensity_error_percent, 0.0, 1.0);
    EXPECT_NEAR(run.map_of_card.g, 0.5f, 0.01f);  // the card now maps onto the set's grey
}

TEST(CompositorPipeline, AProbeBehindTheCameraJudgesNothingAndCountsEveryField) {
    const ProbeRun run = run_probe(1.1f, true, true);
    EXPECT_EQ(run.stats.judged, 0u);
    EXPECT_EQ(run.stats.unmeasured, 4u);
    EXPECT_EQ(run.stats.adopted, 0u);
    EXPECT_NEAR(run.map_of_card.g, 0.55f, 1e-4f);  // the configured map, untouched
}

TEST(CompositorPipeline, TheBinaryKeyerCutsTheMatteToZeroOrOne) {
    const VideoFormat f = fmt("720p59.94");
    RenderSettings s = default_render_settings();
    s.keyer.type = KeyerType::binary;
    FieldCompositor comp(s, f, flat_background());
    const VideoField live = live_field(f, 0, squares(s.keyer));
    VideoField out;
    cv::Mat matte;
    comp.process(live, any_camera(), out, matte);
    const cv::Mat partial = (matte > 0) & (matte < 255);
    EXPECT_EQ(cv::countNonZero(partial), 0);
    EXPECT_EQ(matte.at<std::uint8_t>(200, 600), 255);  // skin
    EXPECT_EQ(matte.at<std::uint8_t>(20, 20), 0);      // screen
    // The half-transparent grey has half the screen's colour difference: at the default threshold
    // (0.5 of the screen level) it is on the cut; either way it is all or nothing.
    const std::uint8_t grey = matte.at<std::uint8_t>(200, 1200);
    EXPECT_TRUE(grey == 0 || grey == 255);
}

// set_keyer (the daemon's live adjustment): from the next field the compositor keys exactly as
// one built with the new settings, bit for bit.
void expect_same_field(FieldCompositor& changed, const RenderSettings& built_with, const VideoField& live) {
    FieldCompositor fresh(built_with, fmt("720p59.94"), flat_background());
    VideoField out_a, out_b;
    cv::Mat matte_a, matte_b;
    changed.process(live, any_camera(), out_a, matte_a);
    fresh.process(live, any_camera(), out_b, matte_b);
    EXPECT_EQ(cv::norm(matte_a, matte_b, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(out_a.image.y, out_b.image.y, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(out_a.image.cb, out_b.image.cb, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(out_a.image.cr, out_b.image.cr, cv::NORM_INF), 0.0);
}

TEST(CompositorPipeline, ALiveLinearKeyerChangeKeysLikeACompositorBuiltWithIt) {
    const VideoFormat f = fmt("720p59.94");
    RenderSettings s = default_render_settings();
    FieldCompositor comp(s, f, flat_background());
    const VideoField live = live_field(f, 0, squares(s.keyer));
    VideoField out;
    cv::Mat matte;
    comp.process(live, any_camera(), out, matte);
    const std::uint8_t grey_before = matte.at<std::uint8_t>(200, 1200);
    EXPECT_NEAR(grey_before, 128, 3);  // half transparent
    // Matte levels that make the half-transparent grey opaque (its raw alpha 0.5 >= white_clip).
    RenderSettings changed = s;
    changed.keyer.black_clip = 0.3f;
    changed.keyer.white_clip = 0.5f;
    changed.keyer.spill = 0.25f;
    comp.set_keyer(changed.keyer);
    comp.process(live, any_camera(), out, matte);
    EXPECT_EQ(matte.at<std::uint8_t>(200, 1200), 255);
    expect_same_field(comp, changed, live);
}

TEST(CompositorPipeline, ALiveBinaryThresholdChangeMovesTheCut) {
    const VideoFormat f = fmt("720p59.94");
    RenderSettings s = default_render_settings();
    s.keyer.type = KeyerType::binary;
    s.keyer.threshold = 0.3f;  // the grey's colour difference (half the screen's) is past it: screen
    FieldCompositor comp(s, f, flat_background());
    const VideoField live = live_field(f, 0, squares(s.keyer));
    VideoField out;
    cv::Mat matte;
    comp.process(live, any_camera(), out, matte);
    EXPECT_EQ(matte.at<std::uint8_t>(200, 1200), 0);
    RenderSettings changed = s;
    changed.keyer.threshold = 0.7f;  // now it is short of it: talent
    comp.set_keyer(changed.keyer);
    comp.process(live, any_camera(), out, matte);
    EXPECT_EQ(matte.at<std::uint8_t>(200, 1200), 255);
    EXPECT_EQ(matte.at<std::uint8_t>(20, 20), 0);
    expect_same_field(comp, changed, live);
}

TEST(CompositorPipeline, TheCleanPlateKeyerNeedsAPlate) {
    RenderSettings s = default_render_settings();
    s.keyer.type = KeyerType::clean_plate;
    EXPECT_THROW(FieldCompositor(s, fmt("720p59.94"), flat_background()), std::invalid_argument);
}

}  // namespace
}  // namespace vset::render
