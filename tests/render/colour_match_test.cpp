#include "render/colour_match.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

#include "core/row_codec.hpp"

namespace vset::render {
namespace {

// ---- Independent references for the colour science ------------------------------------------------

struct Xyz {
    double x, y, z;
};

// Wyman, Sloan & Shirley, "Simple Analytic Approximations to the CIE XYZ Color Matching
// Functions", JCGT 2(2), 2013: the multi-lobe piecewise-Gaussian fit of the CIE 1931 2-degree
// observer (eq. 2), accurate to well under 0.001 in chromaticity for smooth spectra.
double lobe(double nm, double mu, double sigma_below, double sigma_above) {
    const double t = (nm - mu) / (nm < mu ? sigma_below : sigma_above);
    return std::exp(-0.5 * t * t);
}
Xyz cie1931(double nm) {
    return {
        1.056 * lobe(nm, 599.8, 37.9, 31.0) + 0.362 * lobe(nm, 442.0, 16.0, 26.7) - 0.065 * lobe(nm, 501.1, 20.4, 26.2),
        0.821 * lobe(nm, 568.8, 46.9, 40.5) + 0.286 * lobe(nm, 530.9, 16.3, 31.1),
        1.217 * lobe(nm, 437.0, 11.8, 36.0) + 0.681 * lobe(nm, 459.0, 26.0, 13.8)};
}

// Chromaticity of a blackbody at `kelvin`: Planck's law integrated against the CMFs, 360-830 nm.
Chromaticity planck_xy(double kelvin) {
    constexpr double c2 = 1.4388e-2;  // second radiation constant, m K
    double x = 0, y = 0, z = 0;
    for (double nm = 360.0; nm <= 830.0; nm += 0.5) {
        const double m = nm * 1e-9;
        const double radiance = 1.0 / (std::pow(m, 5) * (std::exp(c2 / (m * kelvin)) - 1.0));
        const Xyz cmf = cie1931(nm);
        x += radiance * cmf.x;
        y += radiance * cmf.y;
        z += radiance * cmf.z;
    }
    return {x / (x + y + z), y / (x + y + z)};
}

// Kim et al., "Design of Advanced Color Temperature Control System for HDTV Applications",
// J. Korean Physical Society 41(6), 2002: the published cubic-spline fit of the Planckian locus,
// 1667-4000 K (x) and 2222-4000 K (y).
Chromaticity kim_planck_xy(double t) {
    const double x = -0.2661239e9 / (t * t * t) - 0.2343589e6 / (t * t) + 0.8776956e3 / t + 0.179910;
    const double y = -0.9549476 * x * x * x - 1.37418593 * x * x + 2.09137015 * x - 0.16748867;
    return {x, y};
}

// Linear sRGB (BT.709 primaries, D65) of a chromaticity at luminance 1: XYZ -> RGB with the
// inverse matrix of IEC 61966-2-1.
Rgb srgb_linear_of(const Chromaticity& c) {
    const double x = c.x / c.y;
    const double y = 1.0;
    const double z = (1.0 - c.x - c.y) / c.y;
    return {static_cast<float>(3.2406 * x - 1.5372 * y - 0.4986 * z),
            static_cast<float>(-0.9689 * x + 1.8758 * y + 0.0415 * z),
            static_cast<float>(0.0557 * x - 0.2040 * y + 1.0570 * z)};
}

Rgb blackbody_white(double kelvin) {
    return srgb_linear_of(planck_xy(kelvin));
}

Rgb scaled(const Rgb& c, float k) {
    return {c.r * k, c.g * k, c.b * k};
}
Rgb times(const Rgb& c, const Rgb& k) {
    return {c.r * k.r, c.g * k.g, c.b * k.b};
}

// Planar rows of `n` copies of one premultiplied pixel, matched; returns the first pixel (all
// are checked equal, so the SIMD body and the scalar tail agree).
Rgb match_row(const ColourMatch& m, const Rgb& fg, float alpha, int n = 11) {
    std::vector<float> r(n, fg.r), g(n, fg.g), b(n, fg.b), a(n, alpha);
    m.apply(r.data(), g.data(), b.data(), a.data(), n);
    for (int i = 1; i < n; ++i) {
        EXPECT_EQ(r[i], r[0]);
        EXPECT_EQ(g[i], g[0]);
        EXPECT_EQ(b[i], b[0]);
    }
    return {r[0], g[0], b[0]};
}

ColourReferences studio_references() {
    // A camera with a lifted, slightly blue black and a warm white; a set with a deep black.
    return {{0.030f, 0.025f, 0.040f}, {0.85f, 0.80f, 0.70f}, {0.010f, 0.012f, 0.008f}, {0.90f, 0.88f, 0.86f}};
}

// ---- References ------------------------------------------------------------------------------------

TEST(ColourReferences, EqualBlackAndWhiteAreRejectedWithAClearMessage) {
    ColourReferences refs = studio_references();
    refs.live_white = refs.live_black;
    try {
        ColourMatch m(refs);
        FAIL() << "accepted a black point equal to the white point";
    } catch (const std::invalid_argument& e) {
        const std::string what = e.what();
        EXPECT_NE(what.find("live_white.r"), std::string::npos) << what;
        EXPECT_NE(what.find("live_black.r"), std::string::npos) << what;
        EXPECT_NE(what.find("black point = white point"), std::string::npos) << what;
    }
    ReferenceCheck why;
    EXPECT_FALSE(ColourMatch::try_make(refs, &why).has_value());
    EXPECT_EQ(why.fault, ReferenceCheck::Fault::range_too_small);
    EXPECT_STREQ(why.reference, "live_white");
    EXPECT_STREQ(why.channel, "r");

    // The set's pair too.
    refs = studio_references();
    refs.set_black = refs.set_white;
    EXPECT_THROW(ColourMatch{refs}, std::invalid_argument);
    EXPECT_FALSE(ColourMatch::try_make(refs, &why).has_value());
    EXPECT_STREQ(why.reference, "set_white");
}

TEST(ColourReferences, AWhiteBelowTheBlackOnOneChannelIsRejectedNamingIt) {
    ColourReferences refs = studio_references();
    refs.live_white.g = refs.live_black.g - 0.01f;
    try {
        ColourMatch m(refs);
        FAIL() << "accepted an inverted green channel";
    } catch (const std::invalid_argument& e) {
        const std::string what = e.what();
        EXPECT_NE(what.find("live_white.g"), std::string::npos) << what;
        EXPECT_NE(what.find("inverted"), std::string::npos) << what;
    }
    refs = studio_references();
    refs.set_white.b = 0.005f;  // below set_black.b = 0.008
    ReferenceCheck why;
    EXPECT_FALSE(ColourMatch::try_make(refs, &why).has_value());
    EXPECT_STREQ(why.reference, "set_white");
    EXPECT_STREQ(why.channel, "b");
    EXPECT_NE(why.message(refs).find("inverted"), std::string::npos);

    // A white a hair above its black (below kMinReferenceRange) is as meaningless.
    refs = studio_references();
    refs.live_white.r = refs.live_black.r + 0.5f * kMinReferenceRange;
    EXPECT_FALSE(ColourMatch::try_make(refs, &why).has_value());
    EXPECT_STREQ(why.channel, "r");
}

TEST(ColourReferences, ZeroChannelsAreFineInABlackAndFatalInAWhiteOverIt) {
    ColourReferences refs{{0, 0, 0}, {0.8f, 0.7f, 0.6f}, {0, 0, 0}, {0.9f, 0.9f, 0.9f}};
    const ColourMatch m(refs);
    const Rgb black = match_row(m, {0, 0, 0}, 1.f);
    EXPECT_EQ(black.r, 0.f);
    EXPECT_EQ(black.g, 0.f);
    EXPECT_EQ(black.b, 0.f);
    const Rgb white = match_row(m, refs.live_white, 1.f);
    EXPECT_NEAR(white.r, 0.9f, 1e-6f);
    EXPECT_NEAR(white.g, 0.9f, 1e-6f);
    EXPECT_NEAR(white.b, 0.9f, 1e-6f);

    refs.live_white.b = 0.f;  // a white patch that reads no blue at all
    ReferenceCheck why;
    EXPECT_FALSE(ColourMatch::try_make(refs, &why).has_value());
    EXPECT_STREQ(why.reference, "live_white");
    EXPECT_STREQ(why.channel, "b");
}

TEST(ColourReferences, NonFiniteAndNegativeValuesAreRejected) {
    const float nan = std::numeric_limits<float>::quiet_NaN();
    const float inf = std::numeric_limits<float>::infinity();
    ReferenceCheck why;

    ColourReferences refs = studio_references();
    refs.set_white.g = nan;
    EXPECT_FALSE(ColourMatch::try_make(refs, &why).has_value());
    EXPECT_EQ(why.fault, ReferenceCheck::Fault::not_finite);
    EXPECT_STREQ(why.reference, "set_white");
    EXPECT_STREQ(why.channel, "g");
    EXPECT_NE(why.message(refs).find("set_white.g is not a finite number"), std::string::npos);

    refs = studio_references();
    refs.live_white.b = inf;
    EXPECT_FALSE(ColourMatch::try_make(refs, &why).has_value());
    EXPECT_EQ(why.fault, ReferenceCheck::Fault::not_finite);
    EXPECT_STREQ(why.reference, "live_white");

    refs = studio_references();
    refs.live_black.r = -0.01f;
    try {
        ColourMatch m(refs);
        FAIL() << "accepted a negative black";
    } catch (const std::invalid_argument& e) {
        EXPECT_NE(std::string(e.what()).find("live_black.r is negative"), std::string::npos) << e.what();
    }
}

// ---- Matching --------------------------------------------------------------------------------------

TEST(ColourMatch, OpaqueLiveReferencesLandExactlyOnTheSets) {
    const ColourReferences refs = studio_references();
    const ColourMatch m(refs);
    // Alternating black and white pixels, 4-lane body and scalar tail.
    const int n = 15;
    std::vector<float> r(n), g(n), b(n), a(n, 1.f);
    for (int i = 0; i < n; ++i) {
        const Rgb& c = i % 2 == 0 ? refs.live_black : refs.live_white;
        r[i] = c.r, g[i] = c.g, b[i] = c.b;
    }
    m.apply(r.data(), g.data(), b.data(), a.data(), n);
    for (int i = 0; i < n; ++i) {
        const Rgb& want = i % 2 == 0 ? refs.set_black : refs.set_white;
        EXPECT_NEAR(r[i], want.r, 1e-6f) << i;
        EXPECT_NEAR(g[i], want.g, 1e-6f) << i;
        EXPECT_NEAR(b[i], want.b, 1e-6f) << i;
    }
    // And the opaque helper agrees; the gain is the ratio of the ranges (hand-computed).
    EXPECT_NEAR(m.map(refs.live_white).g, refs.set_white.g, 1e-6f);
    EXPECT_NEAR(m.gain().r, (0.90 - 0.010) / (0.85 - 0.030), 1e-6);
    EXPECT_NEAR(m.gain().b, (0.86 - 0.008) / (0.70 - 0.040), 1e-6);
}

TEST(ColourMatch, TransparentPixelsStayExactlyZero) {
    // Offsets of both signs: the set's black above and below the gained live black.
    ColourReferences refs = studio_references();
    refs.set_black = {0.2f, 0.001f, 0.05f};
    const ColourMatch m(refs);
    ASSERT_GT(m.offset().r, 0.f);
    ASSERT_LT(m.offset().g, 0.f);
    const Rgb out = match_row(m, {0, 0, 0}, 0.f, 13);
    EXPECT_EQ(out.r, 0.f);
    EXPECT_EQ(out.g, 0.f);
    EXPECT_EQ(out.b, 0.f);
}

TEST(ColourMatch, PremultipliedPixelsMatchAsTheirOpaqueColourTimesAlpha) {
    const ColourReferences refs = studio_references();
    const ColourMatch m(refs);
    const Rgb colour{0.5f, 0.3f, 0.2f};  // unpremultiplied, above the live black
    for (const float alpha : {0.1f, 0.45f, 0.9f}) {
        const Rgb out = match_row(m, scaled(colour, alpha), alpha);
        // The brief's formula per channel, unpremultiplied, in double.
        const auto expect = [&](double in, double lb, double lw, double sb, double sw) {
            return alpha * (sb + (in - lb) * (sw - sb) / (lw - lb));
        };
        EXPECT_NEAR(out.r, expect(0.5, 0.030, 0.85, 0.010, 0.90), 1e-6) << alpha;
        EXPECT_NEAR(out.g, expect(0.3, 0.025, 0.80, 0.012, 0.88), 1e-6) << alpha;
        EXPECT_NEAR(out.b, expect(0.2, 0.040, 0.70, 0.008, 0.86), 1e-6) << alpha;
    }
}

TEST(ColourMatch, SuperWhiteAndNegativeInputsStayFinite) {
    const ColourMatch m(studio_references());
    const float values[] = {1.5f, 4.f, 100.f, 1e4f, -0.5f, -1e4f, 0.f, 1.f};
    const int n = 8;
    std::vector<float> r(values, values + n), g(values, values + n), b(values, values + n);
    std::vector<float> a = {1.f, 1.f, 1.f, 1.f, 1.f, 1.f, 0.5f, 0.5f};
    m.apply(r.data(), g.data(), b.data(), a.data(), n);
    for (int i = 0; i < n; ++i) {
        EXPECT_TRUE(std::isfinite(r[i]) && std::isfinite(g[i]) && std::isfinite(b[i])) << i;
        EXPECT_GE(std::min({r[i], g[i], b[i]}), 0.f) << i;  // never below 0: the set is not subtracted
    }
    // Super-white is not clamped: it keeps its linear relation (gain > 1 here).
    EXPECT_NEAR(r[1], 4.f * m.gain().r + m.offset().r, 1e-5f);
    EXPECT_GT(r[3], r[2]);
    EXPECT_EQ(r[5], 0.f);
}

// Ground truth: a premultiplied foreground with known alpha (an opaque figure with soft edges,
// fine semi-transparent strands and a sheer veil, in the simulator's talent colours), seen through
// a camera with a black lift and a colour cast, matched back.
TEST(ColourMatch, RemovesACameraCastFromAPremultipliedForeground) {
    const int w = 203;  // not a multiple of 4: the scalar tail too
    const int h = 64;
    cv::Mat alpha(h, w, CV_32FC1);
    cv::Mat truth(h, w, CV_32FC3);
    const Rgb skin{0.45f, 0.26f, 0.19f};
    const Rgb shirt{0.05f, 0.05f, 0.08f};
    const Rgb chiffon{0.60f, 0.60f, 0.60f};
    for (int y = 0; y < h; ++y) {
        for (int x = 0; x < w; ++x) {
            // A disc with a 4-pixel linear edge, vertical strands beside it, a veil at the right.
            const double d = std::hypot(x - 60.0, y - 32.0);
            float a = static_cast<float>(std::clamp((26.0 - d) / 4.0, 0.0, 1.0));
            Rgb c = y < 32 ? skin : shirt;
            if (x >= 100 && x < 140) {
                a = 0.5f + 0.45f * static_cast<float>(std::sin(0.9 * x + 0.3 * y));
                c = skin;
            } else if (x >= 150) {
                a = 0.45f;
                c = chiffon;
            }
            alpha.at<float>(y, x) = a;
            truth.at<cv::Vec3f>(y, x) = {a * c.r, a * c.g, a * c.b};
        }
    }

    const ColourReferences refs = studio_references();
    const ColourMatch m(refs);
    std::vector<float> r(w), g(w), b(w);
    int partial = 0;
    double worst = 0.0;
    double worst_naive = 0.0;  // the black point NOT scaled by alpha: must be visibly wrong
    for (int y = 0; y < h; ++y) {
        const float* t = truth.ptr<float>(y);
        const float* a = alpha.ptr<float>(y);
        // The camera's view of the set's colours (the inverse map), premultiplied, in double.
        for (int x = 0; x < w; ++x) {
            const auto cast = [&](double fg, double lb, double lw, double sb, double sw) {
                return static_cast<float>(a[x] * lb + (fg - a[x] * sb) * (lw - lb) / (sw - sb));
            };
            r[x] = cast(t[3 * x], refs.live_black.r, refs.live_white.r, refs.set_black.r, refs.set_white.r);
            g[x] = cast(t[3 * x + 1], refs.live_black.g, refs.live_white.g, refs.set_black.g, refs.set_white.g);
            b[x] = cast(t[3 * x + 2], refs.live_black.b, refs.live_white.b, refs.set_black.b, refs.set_white.b);
            if (a[x] > 0.05f && a[x] < 0.95f) {
                ++partial;
                const double naive = r[x] * m.gain().r + m.offset().r;
                worst_naive = std::max(worst_naive, std::abs(naive - t[3 * x]));
            }
        }
        m.apply(r.data(), g.data(), b.data(), a, w);
        for (int x = 0; x < w; ++x) {
            worst = std::max({worst, std::abs(r[x] - double{t[3 * x]}), std::abs(g[x] - double{t[3 * x + 1]}),
                              std::abs(b[x] - double{t[3 * x + 2]})});
        }
    }
    EXPECT_GT(partial, 2000);  // the test does exercise semi-transparent pixels
    EXPECT_LT(worst, 1e-6);
    EXPECT_GT(worst_naive, 0.005);
}

// ---- Colour temperature ------------------------------------------------------------------------------

TEST(Realism, McCamyGivesD65ForTheSrgbWhite) {
    const CctEstimate d65 = correlated_colour_temperature({1.f, 1.f, 1.f});
    EXPECT_TRUE(d65.in_range);
    EXPECT_NEAR(d65.kelvin, 6504.0, 100.0);  // D65's CCT (CIE 15): 6504 K
    // Scale does not change chromaticity.
    EXPECT_NEAR(correlated_colour_temperature({0.2f, 0.2f, 0.2f}).kelvin, d65.kelvin, 1e-3);
}

TEST(Realism, McCamyGivesTheTemperatureOfABlackbodyWhite) {
    // The Planck integration agrees with the published locus, so the white below is the locus's.
    for (const double t : {2972.0, 3200.0, 3328.0}) {
        const Chromaticity planck = planck_xy(t);
        const Chromaticity kim = kim_planck_xy(t);
        EXPECT_NEAR(planck.x, kim.x, 0.0015) << t;
        EXPECT_NEAR(planck.y, kim.y, 0.0015) << t;
    }
    const Rgb tungsten = blackbody_white(3200.0);
    EXPECT_GT(tungsten.b, 0.f);  // inside the sRGB gamut
    EXPECT_GT(tungsten.r, tungsten.g);
    EXPECT_GT(tungsten.g, tungsten.b);
    const CctEstimate e = correlated_colour_temperature(tungsten);
    EXPECT_TRUE(e.in_range);
    EXPECT_NEAR(e.kelvin, 3200.0, 100.0);
    EXPECT_NEAR(correlated_colour_temperature(blackbody_white(6504.0)).kelvin, 6504.0, 100.0);
    EXPECT_NEAR(correlated_colour_temperature(blackbody_white(2500.0)).kelvin, 2500.0, 100.0);
}

TEST(Realism, TheThesisShiftsSitAtTheThresholds) {
    // The thesis's own steps, as blackbody whites, reproduce its mired thresholds.
    const Rgb set = blackbody_white(3200.0);
    const RealismReport blue = realism(blackbody_white(3328.0), set);
    EXPECT_NEAR(blue.mired_shift, -kBlueShiftDetectableMired, 1.0);
    const RealismReport red = realism(blackbody_white(2972.0), set);
    EXPECT_NEAR(red.mired_shift, kRedShiftDetectableMired, 1.5);
    // Clearly inside and clearly beyond, in each direction.
    EXPECT_FALSE(realism(blackbody_white(3260.0), set).chromaticity_detectable);
    EXPECT_TRUE(realism(blackbody_white(3450.0), set).chromaticity_detectable);
    EXPECT_FALSE(realism(blackbody_white(3050.0), set).chromaticity_detectable);  // ~15 mired redder
    EXPECT_TRUE(realism(blackbody_white(2850.0), set).chromaticity_detectable);
    EXPECT_NEAR(kBlueShiftDetectableMired, 12.019, 1e-3);
    EXPECT_NEAR(kRedShiftDetectableMired, 23.974, 1e-3);
}

TEST(Realism, IntensityThresholdsAreAsymmetric) {
    const Rgb set = scaled(blackbody_white(3200.0), 0.5f);
    const RealismReport brighter = realism(scaled(set, 1.05f), set);
    EXPECT_TRUE(brighter.valid);
    EXPECT_NEAR(brighter.intensity_ratio, 1.05, 1e-6);
    EXPECT_NEAR(brighter.intensity_error_percent, 5.0, 1e-4);
    EXPECT_TRUE(brighter.intensity_detectable);
    EXPECT_FALSE(brighter.chromaticity_detectable);
    EXPECT_NEAR(brighter.mired_shift, 0.0, 1e-3);
    EXPECT_FALSE(realism(scaled(set, 1.03f), set).intensity_detectable);
    EXPECT_FALSE(realism(scaled(set, 0.90f), set).intensity_detectable);  // 10 % darker passes
    EXPECT_TRUE(realism(scaled(set, 0.87f), set).intensity_detectable);
    // Luminance weights: +10 % on blue alone is only +0.72 % of luminance (BT.709 kb = 0.0722).
    const Rgb grey{0.5f, 0.5f, 0.5f};
    EXPECT_NEAR(realism({0.5f, 0.5f, 0.55f}, grey).intensity_error_percent, 0.722, 1e-3);
}

TEST(Realism, ColoursOffTheLocusAreClampedAndFlaggedAndBlackIsNotJudged) {
    // Saturated primaries are no whites: McCamy still gives a number (pure red: ~2650 K, in its
    // range), but they are far from the Planckian locus and flagged unreliable.
    for (const Rgb c : {Rgb{1, 0, 0}, Rgb{0, 0, 1}, Rgb{1, 0, 1}, Rgb{0, 1, 0}}) {
        const CctEstimate e = correlated_colour_temperature(c);
        EXPECT_GE(e.kelvin, kCctMinK);
        EXPECT_LE(e.kelvin, kCctMaxK);
        EXPECT_FALSE(e.near_locus) << e.duv;
        EXPECT_FALSE(e.reliable());
        const RealismReport rep = realism(c, {1, 1, 1});
        EXPECT_TRUE(rep.valid);
        EXPECT_TRUE(std::isfinite(rep.mired_shift));
        EXPECT_FALSE(rep.cct_reliable);
    }
    // Pure blue is where McCamy's cubic fails outright (~1670 K for the bluest colour): clamped.
    EXPECT_FALSE(correlated_colour_temperature({0, 0, 1}).in_range);
    EXPECT_TRUE(correlated_colour_temperature({1, 0, 0}).in_range);
    // A very warm white (candle, ~1800 K) is near the locus but below McCamy's range.
    const CctEstimate candle = correlated_colour_temperature(blackbody_white(1800.0));
    EXPECT_TRUE(candle.near_locus);
    EXPECT_FALSE(candle.in_range);
    EXPECT_DOUBLE_EQ(candle.kelvin, kCctMinK);
    // Whites on the locus: D65's Duv is +0.0032 (CIE 15), a blackbody's is 0.
    EXPECT_NEAR(correlated_colour_temperature({1, 1, 1}).duv, 0.0032, 0.0003);
    EXPECT_NEAR(correlated_colour_temperature(blackbody_white(3200.0)).duv, 0.0, 0.001);
    EXPECT_TRUE(realism(blackbody_white(3300.0), blackbody_white(3200.0)).cct_reliable);
    const RealismReport black = realism({0, 0, 0}, {1, 1, 1});
    EXPECT_FALSE(black.valid);
    EXPECT_FALSE(black.intensity_detectable);
    EXPECT_FALSE(realism({1, 1, 1}, {0, 0, 0}).valid);
    EXPECT_FALSE(realism({std::numeric_limits<float>::quiet_NaN(), 1, 1}, {1, 1, 1}).valid);
}

// A cast on the live white, through the matcher's rows: what the report says before and after.
struct CastCase {
    Rgb cast;
    // Unmatched, against a 3200 K set white (computed independently, in Python, from the same
    // Planck white, the IEC 61966-2-1 matrices and McCamy's formula).
    double expected_mired;
    bool chromaticity_detectable;
    double expected_intensity_percent;
    bool intensity_detectable;
};

TEST(Realism, MatchingRemovesAKnownColourCast) {
    const Rgb set_white = scaled(blackbody_white(3200.0), 0.5f);
    const Rgb set_black = scaled(set_white, 0.02f);
    const CastCase cases[] = {
        // The brief's cast: 23 mired warmer, just inside the thesis's red tolerance (24 mired),
        // and 3.3 % brighter (the 3200 K white is mostly red), inside the 3.9 %.
        {{1.1f, 1.0f, 0.9f}, 22.88, false, 3.31, false},
        // The same cast toward blue: twice the blue threshold (12 mired).
        {{0.9f, 1.0f, 1.1f}, -23.17, true, -3.31, false},
        // Stronger toward red: beyond the red threshold, and +5 % luminance.
        {{1.15f, 1.0f, 0.85f}, 34.15, true, 4.96, true},
        // Brighter and bluer: both parts of the report flag it.
        {{0.9f * 1.08f, 1.08f, 1.1f * 1.08f}, -23.17, true, 4.43, true},
    };
    for (const CastCase& c : cases) {
        const Rgb live_white = times(set_white, c.cast);
        const Rgb live_black = times(set_black, c.cast);
        const RealismReport before = realism(live_white, set_white);
        ASSERT_TRUE(before.valid);
        EXPECT_NEAR(before.mired_shift, c.expected_mired, 0.3) << c.cast.r;
        EXPECT_EQ(before.chromaticity_detectable, c.chromaticity_detectable) << c.cast.r;
        EXPECT_NEAR(before.intensity_error_percent, c.expected_intensity_percent, 0.02) << c.cast.r;
        EXPECT_EQ(before.intensity_detectable, c.intensity_detectable) << c.cast.r;

        const ColourMatch m({live_black, live_white, set_black, set_white});
        const Rgb after_white = match_row(m, live_white, 1.f);
        const RealismReport after = realism(after_white, set_white);
        EXPECT_FALSE(after.chromaticity_detectable);
        EXPECT_FALSE(after.intensity_detectable);
        EXPECT_NEAR(after.mired_shift, 0.0, 0.05);
        EXPECT_NEAR(after.intensity_error_percent, 0.0, 1e-3);
        // A grey between the references comes out neutral for the set (its white's chromaticity).
        const Rgb mid_live = times(scaled(set_white, 0.4f), c.cast);
        const Rgb mid = match_row(m, mid_live, 1.f);
        EXPECT_NEAR(realism(mid, set_white).mired_shift, 0.0, 0.05);
    }
}

// ---- Measuring patches ----------------------------------------------------------------------------

// A 40 x 30 CV_32FC3 image: a noisy patch of `value` with 8 % specular (clipped) pixels.
cv::Mat patch_image(const Rgb& value, std::uint32_t seed, double specular = 0.08) {
    cv::Mat img(30, 40, CV_32FC3, cv::Scalar(0.3, 0.4, 0.5));
    std::mt19937 rng(seed);
    std::uniform_real_distribution<float> noise(-0.01f, 0.01f);
    std::uniform_real_distribution<double> u(0.0, 1.0);
    for (int y = 0; y < img.rows; ++y) {
        for (int x = 0; x < img.cols; ++x) {
            auto& p = img.at<cv::Vec3f>(y, x);
            p = {value.r + noise(rng), value.g + noise(rng), value.b + noise(rng)};
            if (u(rng) < specular) {
                p = {1.f, 1.f, 1.f};
            }
        }
    }
    return img;
}

cv::Mat to_planar(const cv::Mat& rgb) {
    cv::Mat planar(rgb.rows, 3 * rgb.cols, CV_32FC1);
    for (int y = 0; y < rgb.rows; ++y) {
        for (int x = 0; x < rgb.cols; ++x) {
            const auto& p = rgb.at<cv::Vec3f>(y, x);
            for (int c = 0; c < 3; ++c) {
                planar.at<float>(y, c * rgb.cols + x) = p[c];
            }
        }
    }
    return planar;
}

TEST(PatchMeter, TrimmedMeanIgnoresSpecularPixelsAndReportsThemClipped) {
    const Rgb value{0.70f, 0.65f, 0.60f};
    const cv::Mat img = patch_image(value, 3);
    PatchMeter meter;
    const cv::Rect all(0, 0, img.cols, img.rows);
    const PatchMeasurement m = meter.measure(img, all);
    ASSERT_TRUE(m.valid) << m.problem;
    EXPECT_EQ(m.pixels, 1200);
    EXPECT_NEAR(m.value.r, value.r, 0.002f);
    EXPECT_NEAR(m.value.g, value.g, 0.002f);
    EXPECT_NEAR(m.value.b, value.b, 0.002f);
    // The plain mean is pulled up by the highlights: the trim matters.
    const cv::Scalar plain = cv::mean(img);
    EXPECT_GT(plain[0] - value.r, 0.015);
    // Exactly the specular pixels are clipped.
    int specular = 0;
    for (int y = 0; y < img.rows; ++y) {
        for (int x = 0; x < img.cols; ++x) {
            specular += img.at<cv::Vec3f>(y, x)[0] == 1.f ? 1 : 0;
        }
    }
    EXPECT_DOUBLE_EQ(m.clipped_fraction, specular / 1200.0);
    EXPECT_GT(m.clipped_fraction, 0.05);
}

TEST(PatchMeter, PlanarRowsMeasureLikeInterleaved) {
    const cv::Mat img = patch_image({0.2f, 0.25f, 0.3f}, 5);
    const cv::Mat planar = to_planar(img);
    PatchMeter meter;
    for (const cv::Rect r : {cv::Rect(3, 2, 17, 9), cv::Rect(0, 0, 40, 30), cv::Rect(39, 29, 1, 1)}) {
        const PatchMeasurement a = meter.measure(img, r);
        const PatchMeasurement b = meter.measure_planar(planar, r);
        ASSERT_TRUE(a.valid && b.valid);
        EXPECT_FLOAT_EQ(a.value.r, b.value.r);
        EXPECT_FLOAT_EQ(a.value.g, b.value.g);
        EXPECT_FLOAT_EQ(a.value.b, b.value.b);
        EXPECT_DOUBLE_EQ(a.clipped_fraction, b.clipped_fraction);
    }
    // One pixel is its own value.
    const auto& p = img.at<cv::Vec3f>(29, 39);
    EXPECT_FLOAT_EQ(meter.measure(img, cv::Rect(39, 29, 1, 1)).value.g, p[1]);
}

TEST(PatchMeter, RejectsEmptyOutsideAndMostlyClippedRegions) {
    const cv::Mat img = patch_image({0.5f, 0.5f, 0.5f}, 7);
    PatchMeter meter;
    PatchMeasurement m = meter.measure(img, cv::Rect(5, 5, 0, 4));
    EXPECT_FALSE(m.valid);
    EXPECT_STREQ(m.problem, "empty region");
    m = meter.measure(img, cv::Rect(30, 20, 20, 5));  // runs off the right edge
    EXPECT_FALSE(m.valid);
    EXPECT_STREQ(m.problem, "region outside the image");
    m = meter.measure(img, cv::Rect(-1, 0, 5, 5));
    EXPECT_FALSE(m.valid);
    m = meter.measure_planar(to_planar(img), cv::Rect(0, 28, 4, 4));
    EXPECT_FALSE(m.valid);
    EXPECT_FALSE(meter.measure(cv::Mat(4, 4, CV_8UC3, cv::Scalar::all(0)), cv::Rect(0, 0, 2, 2)).valid);

    // A white patch blown out in 60 % of its pixels does not measure the white.
    const cv::Mat blown = patch_image({0.9f, 0.9f, 0.9f}, 9, 0.6);
    m = meter.measure(blown, cv::Rect(0, 0, blown.cols, blown.rows));
    EXPECT_FALSE(m.valid);
    EXPECT_STREQ(m.problem, "mostly clipped");
    EXPECT_NEAR(m.clipped_fraction, 0.6, 0.05);
    // A black patch crushed to 0 is clipped too.
    const cv::Mat crushed(10, 10, CV_32FC3, cv::Scalar::all(0.0));
    m = meter.measure(crushed, cv::Rect(0, 0, 10, 10));
    EXPECT_FALSE(m.valid);
    EXPECT_DOUBLE_EQ(m.clipped_fraction, 1.0);
}

TEST(PatchMeter, NonFinitePixelsAreLeftOutAndCounted) {
    cv::Mat img(10, 10, CV_32FC3, cv::Scalar(0.4, 0.5, 0.6));
    const float nan = std::numeric_limits<float>::quiet_NaN();
    for (int i = 0; i < 10; ++i) {
        img.at<cv::Vec3f>(i, i) = {nan, std::numeric_limits<float>::infinity(), 0.5f};
    }
    PatchMeter meter;
    const PatchMeasurement m = meter.measure(img, cv::Rect(0, 0, 10, 10));
    ASSERT_TRUE(m.valid);
    EXPECT_DOUBLE_EQ(m.clipped_fraction, 0.1);
    EXPECT_NEAR(m.value.r, 0.4f, 1e-6f);
    EXPECT_NEAR(m.value.g, 0.5f, 1e-6f);
    EXPECT_NEAR(m.value.b, 0.6f, 1e-5f);
}

TEST(PatchMeter, MeasuresALiveFieldAsAFullRowDecodeWould) {
    // Random 4:2:2 (each row a new chroma pattern), regions at odd columns and at the right edge.
    const int w = 64;
    const int h = 12;
    Image422 field;
    field.create(w, h);
    cv::randu(field.y, 16, 236);
    cv::randu(field.cb, 16, 241);
    cv::randu(field.cr, 16, 241);
    const RowCodec codec(Matrix::bt709);
    cv::Mat planar(h, 3 * w, CV_32FC1);
    for (int y = 0; y < h; ++y) {
        float* p = planar.ptr<float>(y);
        codec.decode(field.y.ptr<std::uint8_t>(y), field.cb.ptr<std::uint8_t>(y), field.cr.ptr<std::uint8_t>(y), w, p,
                     p + w, p + 2 * w);
    }
    PatchMeterSettings loose;
    loose.max_clipped_fraction = 1.0;  // random codes clip often; compare the values
    PatchMeter meter(loose);
    for (const cv::Rect r : {cv::Rect(5, 1, 7, 4), cv::Rect(0, 0, 64, 12), cv::Rect(57, 3, 7, 9), cv::Rect(62, 0, 2, 2),
                             cv::Rect(33, 6, 1, 1)}) {
        const PatchMeasurement live = meter.measure(field, codec, r);
        const PatchMeasurement ref = meter.measure_planar(planar, r);
        ASSERT_TRUE(live.valid) << live.problem;
        EXPECT_FLOAT_EQ(live.value.r, ref.value.r) << r;
        EXPECT_FLOAT_EQ(live.value.g, ref.value.g) << r;
        EXPECT_FLOAT_EQ(live.value.b, ref.value.b) << r;
        EXPECT_DOUBLE_EQ(live.clipped_fraction, ref.clipped_fraction) << r;
    }
    EXPECT_FALSE(meter.measure(field, codec, cv::Rect(60, 0, 6, 2)).valid);
}

// ---- Per-field updates -----------------------------------------------------------------------------

TEST(FieldColourMatch, ADegenerateMeasurementKeepsThePreviousMapAndIsCounted) {
    const ColourReferences refs = studio_references();
    FieldColourMatch field{ColourMatch(refs)};
    const Rgb gain = field.match().gain();

    ColourReferences bad = refs;
    bad.live_white.g = bad.live_black.g;  // the white patch occluded by something black
    EXPECT_FALSE(field.update(bad));
    EXPECT_EQ(field.rejected_degenerate(), 1u);
    EXPECT_STREQ(field.last_rejection().channel, "g");
    EXPECT_EQ(field.match().gain().g, gain.g);
    EXPECT_EQ(field.match().references().live_white.g, refs.live_white.g);

    // A measured patch that is not valid (clipped) is counted apart and also keeps the map.
    PatchMeasurement black;
    black.valid = true;
    black.value = {0.02f, 0.02f, 0.02f};
    PatchMeasurement white;
    white.valid = false;
    white.problem = "mostly clipped";
    EXPECT_FALSE(field.update_live(black, white));
    EXPECT_EQ(field.rejected_unmeasured(), 1u);
    EXPECT_EQ(field.match().gain().r, gain.r);

    // A sound measurement is adopted, keeping the set's references.
    white.valid = true;
    white.value = {0.5f, 0.6f, 0.7f};
    EXPECT_TRUE(field.update_live(black, white));
    EXPECT_EQ(field.accepted(), 1u);
    EXPECT_NEAR(field.match().map(white.value).b, refs.set_white.b, 1e-6f);
    EXPECT_NEAR(field.match().map(black.value).r, refs.set_black.r, 1e-6f);
}

TEST(ColourMatch, DefaultIsTheIdentity) {
    const ColourMatch m;
    const Rgb out = match_row(m, {0.3f, 1.7f, 0.01f}, 0.6f);
    EXPECT_FLOAT_EQ(out.r, 0.3f);
    EXPECT_FLOAT_EQ(out.g, 1.7f);
    EXPECT_FLOAT_EQ(out.b, 0.01f);
}

}  // namespace
}  // namespace vset::render
