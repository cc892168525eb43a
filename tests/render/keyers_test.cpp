#include "render/keyers.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <vector>

#include <opencv2/core/hal/intrin.hpp>
#include <opencv2/imgproc.hpp>

#include "core/colour.hpp"
#include "core/row_codec.hpp"
#include "sim/synthetic_camera.hpp"
#include "tracking/camera.hpp"

namespace vset::render {
namespace {

// ---------------------------------------------------------------------------------------------
// Ground truth from the simulated camera.

const VideoFormat& hd() {
    static const VideoFormat f = *find_format("1080i59.94");
    return f;
}

// A still camera 3.5 m from the talent, seeing it from the knees up to above the hair (the
// simulator tests' "wide" shot): lots of screen with uneven light, and every kind of edge.
tracking::CameraState wide() {
    tracking::CameraState c;
    c.pose.position = {0.0, 0.0, 1.0};
    c.pose.orientation = tracking::orientation_from_ptr({0.0, 0.0, 0.0});
    c.hfov = tracking::deg_to_rad(50.0);
    return c;
}

sim::SceneSettings uneven_scene(double unevenness) {
    sim::SceneSettings s;
    s.unevenness = unevenness;
    return s;
}

// The keyer set up for the simulated studio: its backing measured on the evenly lit screen.
KeyerSettings studio_keyer(const sim::SceneSettings& scene, KeyerType type) {
    KeyerSettings k;
    k.type = type;
    k.backing = scene.backing;
    return k;
}

struct Shot {
    VideoField field;
    cv::Mat alpha;       // ground truth
    cv::Mat foreground;  // ground truth, premultiplied, without spill
};

Shot shoot(sim::SyntheticCamera& cam, int parity, std::uint64_t noise_key) {
    Shot s;
    s.field.parity = parity;
    s.field.interlaced = true;
    cam.render(wide(), parity, noise_key, s.field.image, &s.alpha, &s.foreground);
    return s;
}

// The clean plate as a studio captures it: `per_parity` fields of each parity of the empty screen
// (the talent walked off: here, behind the camera), averaged. Its own noise keys, so the plate's
// noise is independent of the live fields'.
CleanPlate capture_plate(const sim::SceneSettings& scene, int per_parity) {
    sim::SceneSettings empty = scene;
    empty.talent_position.y = wide().pose.position.y - 10.0;
    sim::SyntheticCamera cam(hd(), empty);
    std::vector<VideoField> fields;
    for (int i = 0; i < 2 * per_parity; ++i) {
        Shot s = shoot(cam, i % 2, 1000 + static_cast<std::uint64_t>(i));
        EXPECT_EQ(cv::countNonZero(s.alpha), 0) << "the plate must see no talent";
        fields.push_back(std::move(s.field));
    }
    return clean_plate_from_fields(fields, hd().matrix);
}

struct Keyed {
    cv::Mat alpha;
    cv::Mat foreground;
    cv::Mat shadow;
};

Keyed key(const Keyer& keyer, const VideoField& field) {
    Keyed k;
    key_field(keyer, RowCodec(hd().matrix), field, k.alpha, k.foreground, &k.shadow);
    return k;
}

double mean_abs_error(const cv::Mat& a, const cv::Mat& truth, const cv::Mat& mask) {
    cv::Mat diff;
    cv::absdiff(a, truth, diff);
    return cv::mean(diff, mask)[0];
}

cv::Mat screen_of(const cv::Mat& truth) {
    return truth <= 0.f;
}

// A uniformly coloured field (for all-opaque fields and plate parities).
VideoField filled_field(const Rgb& linear, int parity, int width = 1920, int rows = 540) {
    VideoField f;
    f.parity = parity;
    f.image.create(width, rows);
    const ColourCodec codec(hd().matrix);
    const float rgb[6] = {linear.r, linear.g, linear.b, linear.r, linear.g, linear.b};
    std::uint8_t y[2], cb[1], cr[1];
    codec.encode_row(rgb, 2, y, cb, cr);
    f.image.fill(y[0], cb[0], cr[0]);
    return f;
}

// Decodes a field to planar linear rows (R, G, B planes of one row side by side).
cv::Mat decode_planar(const VideoField& f) {
    const RowCodec codec(hd().matrix);
    const int w = f.image.width();
    cv::Mat out(f.image.height(), 3 * w, CV_32FC1);
    for (int row = 0; row < out.rows; ++row) {
        float* r = out.ptr<float>(row);
        codec.decode(f.image.y.ptr<std::uint8_t>(row), f.image.cb.ptr<std::uint8_t>(row),
                     f.image.cr.ptr<std::uint8_t>(row), w, r, r + w, r + 2 * w);
    }
    return out;
}

void encode_planar(const cv::Mat& planar, VideoField& f) {
    const RowCodec codec(hd().matrix);
    const int w = f.image.width();
    std::vector<float> scratch(3 * static_cast<std::size_t>(w));
    for (int row = 0; row < planar.rows; ++row) {
        const float* r = planar.ptr<float>(row);
        codec.encode(r, r + w, r + 2 * w, w, f.image.y.ptr<std::uint8_t>(row), f.image.cb.ptr<std::uint8_t>(row),
                     f.image.cr.ptr<std::uint8_t>(row), scratch.data());
    }
}

// One pixel through a keyer's row interface (a row of one: the scalar path).
struct Pixel {
    float alpha = 0.f;
    float r = 0.f, g = 0.f, b = 0.f;  // premultiplied foreground
    float shadow = 0.f;
};

Pixel key_one(const Keyer& k, float r, float g, float b, int parity = 0, int row = 0) {
    Pixel p;
    k.key_planar_row(parity, row, &r, &g, &b, 1, &p.r, &p.g, &p.b, &p.alpha, &p.shadow);
    return p;
}

// A one-pixel-wide plate of the given colour (both parities).
CleanPlate plate_of(const Rgb& c, int width = 1, int rows = 1) {
    CleanPlate p;
    p.even = cv::Mat(rows, width, CV_32FC3, cv::Scalar(c.r, c.g, c.b));
    return p;
}

Rgb scaled(const Rgb& c, float k) {
    return Rgb{c.r * k, c.g * k, c.b * k};
}

bool finite(const Pixel& p) {
    return std::isfinite(p.alpha) && std::isfinite(p.r) && std::isfinite(p.g) && std::isfinite(p.b) &&
           std::isfinite(p.shadow);
}

// ---------------------------------------------------------------------------------------------
// Against the simulator's ground truth.

TEST(CleanPlateKeyer, CancelsUnevenScreenLighting) {
    const sim::SceneSettings scene = uneven_scene(0.3);
    sim::SyntheticCamera cam(hd(), scene);
    const CleanPlate plate = capture_plate(scene, 4);
    const auto linear = make_keyer(studio_keyer(scene, KeyerType::linear), hd().matrix);
    const auto clean = make_keyer(studio_keyer(scene, KeyerType::clean_plate), hd().matrix, &plate);
    ASSERT_EQ(clean->type(), KeyerType::clean_plate);
    ASSERT_EQ(linear->type(), KeyerType::linear);
    EXPECT_EQ(dynamic_cast<const CleanPlateKeyer&>(*clean).substituted_pixels(), 0);
    for (int parity : {0, 1}) {
        const Shot shot = shoot(cam, parity, 7 + static_cast<std::uint64_t>(parity));
        const cv::Mat screen = screen_of(shot.alpha);
        cv::Mat partial = (shot.alpha > 0.f) & (shot.alpha < 1.f);
        ASSERT_GT(cv::countNonZero(partial), 2000);
        const Keyed l = key(*linear, shot.field);
        const Keyed c = key(*clean, shot.field);
        const double l_screen = mean_abs_error(l.alpha, shot.alpha, screen);
        const double c_screen = mean_abs_error(c.alpha, shot.alpha, screen);
        const double l_edge = mean_abs_error(l.alpha, shot.alpha, partial);
        const double c_edge = mean_abs_error(c.alpha, shot.alpha, partial);
        std::printf(
            "unevenness 0.3, parity %d: alpha MAE on the screen linear %.4f clean plate %.4f; "
            "on edges %.4f %.4f; whole field %.4f %.4f\n",
            parity, l_screen, c_screen, l_edge, c_edge, mean_abs_error(l.alpha, shot.alpha, cv::Mat()),
            mean_abs_error(c.alpha, shot.alpha, cv::Mat()));
        // What is left on the screen is sensor noise, not the lighting (measured: 7x lower).
        EXPECT_LT(c_screen * 5.0, l_screen);
        EXPECT_LT(c_screen, 0.005);
        // Edges key better too, the backing behind them being the plate's, not the average.
        EXPECT_LT(c_edge, 0.7 * l_edge);

        // Inside the opaque body (away from edges and spill) the foreground is the talent.
        cv::Mat body;
        cv::erode(shot.alpha >= 1.f, body, cv::getStructuringElement(cv::MORPH_RECT, cv::Size(15, 15)));
        ASSERT_GT(cv::countNonZero(body), 10000);
        cv::Mat diff;
        cv::absdiff(c.foreground, shot.foreground, diff);
        const cv::Scalar fg_error = cv::mean(diff, body);
        EXPECT_LT(std::max({fg_error[0], fg_error[1], fg_error[2]}), 0.01);
        EXPECT_EQ(cv::countNonZero(c.alpha < 0.f), 0);
        // No shadow in this studio: the matte is (nearly) empty.
        EXPECT_LT(cv::mean(c.shadow)[0], 0.01);
    }
}

TEST(BinaryKeyer, HardMatteMatchesTheTruthCutAtHalf) {
    const sim::SceneSettings scene = uneven_scene(0.3);
    sim::SyntheticCamera cam(hd(), scene);
    const auto binary = make_keyer(studio_keyer(scene, KeyerType::binary), hd().matrix);
    ASSERT_EQ(binary->type(), KeyerType::binary);
    const Shot shot = shoot(cam, 1, 11);
    const Keyed k = key(*binary, shot.field);
    const int n = k.alpha.rows * k.alpha.cols;
    EXPECT_EQ(cv::countNonZero(k.alpha == 0.f) + cv::countNonZero(k.alpha == 1.f), n);
    const cv::Mat opaque = k.alpha == 1.f;
    const cv::Mat truth_opaque = shot.alpha >= 0.5f;
    cv::Mat mismatch;
    cv::bitwise_xor(opaque, truth_opaque, mismatch);
    const cv::Mat partial = (shot.alpha > 0.f) & (shot.alpha < 1.f);
    const double mismatched = 100.0 * cv::countNonZero(mismatch) / n;
    const double edge_mismatched = 100.0 * cv::countNonZero(mismatch & partial) / cv::countNonZero(partial);
    std::printf("binary: %.3f %% of pixels differ from the truth cut at 0.5 (%.1f %% of the edge pixels)\n", mismatched,
                edge_mismatched);
    EXPECT_LT(mismatched, 0.3);
    // Only edges can differ: every solid pixel is right.
    EXPECT_EQ(cv::countNonZero(mismatch & ~partial), 0);
    EXPECT_LT(edge_mismatched, 25.0);

    // Foreground: the spill-suppressed pixel where opaque, nothing where not.
    const cv::Mat in = decode_planar(shot.field);
    const int w = in.cols / 3;
    for (int row = 0; row < in.rows; row += 7) {
        const float* r = in.ptr<float>(row);
        for (int x = 0; x < w; ++x) {
            const cv::Vec3f f = k.foreground.at<cv::Vec3f>(row, x);
            if (k.alpha.at<float>(row, x) == 0.f) {
                ASSERT_EQ(f[0] + f[1] + f[2], 0.f);
            } else {
                const float pr = std::max(0.f, r[x]), pg = std::max(0.f, r[w + x]), pb = std::max(0.f, r[2 * w + x]);
                ASSERT_FLOAT_EQ(f[0], pr);
                ASSERT_FLOAT_EQ(f[1], std::min(pg, std::max(pr, pb)));  // spill 1
                ASSERT_FLOAT_EQ(f[2], pb);
            }
        }
    }
}

TEST(CleanPlateKeyer, ShadowMatteRecoversAShadowOnTheScreen) {
    // The empty screen, a rectangle of it darkened to 70 % (a shadow of strength 0.3) before the
    // camera's 4:2:2 encoding; the plate is of the same screen unshadowed.
    const sim::SceneSettings scene = uneven_scene(0.3);
    const CleanPlate plate = capture_plate(scene, 2);
    sim::SceneSettings empty = scene;
    empty.talent_position.y = -10.0;
    sim::SyntheticCamera cam(hd(), empty);
    Shot shot = shoot(cam, 0, 21);
    const cv::Rect box(600, 150, 500, 200);
    cv::Mat planar = decode_planar(shot.field);
    for (int row = box.y; row < box.y + box.height; ++row) {
        float* p = planar.ptr<float>(row);
        for (int ch = 0; ch < 3; ++ch) {
            for (int x = box.x; x < box.x + box.width; ++x) {
                p[ch * 1920 + x] *= 0.7f;
            }
        }
    }
    encode_planar(planar, shot.field);
    // Gain 1.5: the screen keys clear down to 1 / 1.5 of the plate, so this shadow is all shadow.
    KeyerSettings ks = studio_keyer(scene, KeyerType::clean_plate);
    ks.gain = 1.5f;
    const CleanPlateKeyer keyer(ks, hd().matrix, plate);
    const Keyed k = key(keyer, shot.field);
    cv::Mat inside = cv::Mat::zeros(k.shadow.size(), CV_8UC1);
    inside(cv::Rect(box.x + 2, box.y + 1, box.width - 4, box.height - 2)).setTo(255);  // clear of 4:2:2 edges
    cv::Mat outside = cv::Mat::ones(k.shadow.size(), CV_8UC1) * 255;
    outside(cv::Rect(box.x - 3, box.y - 1, box.width + 6, box.height + 2)).setTo(0);
    const double mean_in = cv::mean(k.shadow, inside)[0];
    const double mean_out = cv::mean(k.shadow, outside)[0];
    const double off_by =
        100.0 * cv::countNonZero((cv::abs(k.shadow - 0.3f) > 0.06f) & inside) / cv::countNonZero(inside);
    std::printf("shadow 0.3: recovered mean %.4f (%.2f %% of pixels off by > 0.06), elsewhere mean %.4f\n", mean_in,
                off_by, mean_out);
    EXPECT_NEAR(mean_in, 0.3, 0.01);
    EXPECT_LT(off_by, 5.0);
    EXPECT_LT(mean_out, 0.01);
    // The shadow is not taken for talent: alpha stays 0 under it.
    EXPECT_LT(cv::mean(k.alpha, inside)[0], 0.005);
    EXPECT_LT(cv::mean(k.alpha, outside)[0], 0.005);
}

// ---------------------------------------------------------------------------------------------
// The formulas on exact inputs.

TEST(CleanPlateKeyer, AlphaAndForegroundOfAMixOverAnyScreenLevel) {
    // A plate lit from 0.6 to 1.3 of the backing: a grey mixed over it keys exactly wherever it is,
    // which no single backing colour can do.
    KeyerSettings s;
    s.type = KeyerType::clean_plate;
    s.black_clip = 0.f;
    s.desaturation = 0.f;
    const int w = 15;
    CleanPlate plate;
    plate.even.create(1, w, CV_32FC3);
    for (int x = 0; x < w; ++x) {
        const Rgb c = scaled(s.backing, 0.6f + 0.05f * x);
        plate.even.at<cv::Vec3f>(0, x) = cv::Vec3f(c.r, c.g, c.b);
    }
    const CleanPlateKeyer keyer(s, hd().matrix, plate);
    const LinearKeyer linear(s, hd().matrix);
    const float grey = 0.4f;
    for (float a : {0.f, 0.1f, 0.35f, 0.8f, 1.f}) {
        std::vector<float> r(w), g(w), b(w), fr(w), fg(w), fb(w), alpha(w), shadow(w);
        for (int x = 0; x < w; ++x) {
            const cv::Vec3f p = plate.even.at<cv::Vec3f>(0, x);
            r[x] = a * grey + (1.f - a) * p[0];
            g[x] = a * grey + (1.f - a) * p[1];
            b[x] = a * grey + (1.f - a) * p[2];
        }
        keyer.key_planar_row(0, 0, r.data(), g.data(), b.data(), w, fr.data(), fg.data(), fb.data(), alpha.data(),
                             shadow.data());
        float worst_linear = 0.f;
        for (int x = 0; x < w; ++x) {
            ASSERT_NEAR(alpha[x], a, 1e-5f) << "x " << x;
            ASSERT_NEAR(fr[x], a * grey, 1e-5f);
            ASSERT_NEAR(fg[x], a * grey, 1e-5f);
            ASSERT_NEAR(fb[x], a * grey, 1e-5f);
            ASSERT_EQ(shadow[x], 0.f);
            float lr, lg, lb;
            worst_linear = std::max(worst_linear, std::abs(linear.key(r[x], g[x], b[x], lr, lg, lb) - a));
        }
        // The linear keyer misses by the screen's deviation from the backing (up to 0.4) times 1 - a.
        if (a < 1.f) {
            EXPECT_GT(worst_linear, 0.3f * (1.f - a)) << a;
        }
    }
}

TEST(CleanPlateKeyer, ShadowsSplitBetweenAlphaAndTheShadowMatteAndKeepTheScreenDarkness) {
    const Rgb c = scaled(KeyerSettings{}.backing, 0.8f);
    const CleanPlate plate = plate_of(c);
    for (float gain : {1.f, 1.25f, 2.f}) {
        for (float black_clip : {0.f, 0.01f}) {
            KeyerSettings s;
            s.gain = gain;
            s.black_clip = black_clip;
            s.shadow_floor = 0.f;
            const CleanPlateKeyer keyer(s, hd().matrix, plate);
            for (float sigma : {0.f, 0.1f, 0.2f, 0.3f, 0.5f, 0.7f, 0.95f}) {
                const Pixel p = key_one(keyer, (1 - sigma) * c.r, (1 - sigma) * c.g, (1 - sigma) * c.b);
                const float raw = std::max(0.f, 1.f - gain * (1.f - sigma));
                const float alpha = std::clamp((raw - black_clip) / (1.f - black_clip), 0.f, 1.f);
                EXPECT_NEAR(p.alpha, alpha, 1e-5f) << gain << " " << sigma;
                EXPECT_NEAR(p.r + p.g + p.b, 0.f, 1e-5f);  // a shadow has no foreground colour
                // What the composite shows of the set there: exactly the observed darkening.
                EXPECT_NEAR((1.f - p.alpha) * (1.f - p.shadow), 1.f - sigma, 1e-5f) << gain << " " << sigma;
                if (alpha == 0.f) {
                    EXPECT_NEAR(p.shadow, sigma, 1e-5f);  // the screen's own formula: 1 - Y / Y(plate)
                }
            }
            // At gain 1 without a clip, a shadow is all alpha (the linear keyer's semi-transparent black).
            if (gain == 1.f && black_clip == 0.f) {
                EXPECT_NEAR(key_one(keyer, 0.6f * c.r, 0.6f * c.g, 0.6f * c.b).shadow, 0.f, 1e-6f);
            }
        }
    }
}

TEST(CleanPlateKeyer, ShadowFloorCoresNoise) {
    const Rgb c = KeyerSettings{}.backing;
    KeyerSettings s;
    s.gain = 1.5f;
    s.shadow_floor = 0.02f;
    const CleanPlateKeyer keyer(s, hd().matrix, plate_of(c));
    const auto shadow = [&](float sigma) {
        return key_one(keyer, (1 - sigma) * c.r, (1 - sigma) * c.g, (1 - sigma) * c.b).shadow;
    };
    EXPECT_EQ(shadow(0.01f), 0.f);
    EXPECT_EQ(shadow(0.02f), 0.f);
    EXPECT_NEAR(shadow(0.03f), 0.03f * 0.5f, 1e-4f);  // halfway up the ramp
    EXPECT_NEAR(shadow(0.04f), 0.04f, 1e-4f);
    EXPECT_NEAR(shadow(0.25f), 0.25f, 1e-5f);
    EXPECT_EQ(shadow(-0.2f), 0.f);  // brighter than the plate: no shadow
}

// The documented formula, stated once more in double precision.
Pixel reference_clean_plate(const KeyerSettings& s, const double in[3], const cv::Vec3f& plate) {
    const LumaCoefficients k = luma_coefficients(hd().matrix);
    const double kr = k.kr, kb = k.kb, kg = 1.0 - kr - kb;
    const double d = in[1] - std::max(in[0], in[2]);
    const double dp = plate[1] - std::max(plate[0], plate[2]);
    const double raw = 1.0 - std::clamp(s.gain * d / dp, 0.0, 1.0);
    const double t = 1.0 - raw;
    double f[3];
    for (int i = 0; i < 3; ++i) {
        f[i] = std::max(0.0, in[i] - t * plate[i]);
    }
    f[1] -= s.spill * std::max(0.0, f[1] - std::max(f[0], f[2]));
    const double y = kr * f[0] + kg * f[1] + kb * f[2];
    for (double& v : f) {
        v += s.desaturation * t * (y - v);
    }
    const double alpha = std::clamp((raw - s.black_clip) / (s.white_clip - s.black_clip), 0.0, 1.0);
    for (double& v : f) {
        v *= alpha / std::max(raw, 1e-6);
    }
    const double seen = (1.0 - alpha) * (kr * plate[0] + kg * plate[1] + kb * plate[2]);
    const double y_in = kr * in[0] + kg * in[1] + kb * in[2];
    double sh = std::clamp((seen - y_in) / std::max(seen, 1e-6), 0.0, 1.0);
    sh *= std::clamp((sh - s.shadow_floor) / s.shadow_floor, 0.0, 1.0);
    return Pixel{static_cast<float>(alpha), static_cast<float>(f[0]), static_cast<float>(f[1]),
                 static_cast<float>(f[2]), static_cast<float>(sh)};
}

TEST(CleanPlateKeyer, LanesAndTailFollowTheFormula) {
    KeyerSettings s;
    s.gain = 1.2f;
    s.black_clip = 0.03f;
    s.white_clip = 0.9f;
    s.spill = 0.7f;
    s.desaturation = 0.6f;
    s.shadow_floor = 0.03f;
    const int w = 4 * 5 + 3;  // lanes and a scalar tail
    std::mt19937 rng(5);
    std::uniform_real_distribution<float> u(0.f, 1.f);
    CleanPlate plate;
    plate.even.create(2, w, CV_32FC3);
    plate.odd.create(2, w, CV_32FC3);
    for (cv::Mat* m : {&plate.even, &plate.odd}) {
        for (int row = 0; row < 2; ++row) {
            for (int x = 0; x < w; ++x) {
                m->at<cv::Vec3f>(row, x) = cv::Vec3f(0.15f * u(rng), 0.3f + 0.4f * u(rng), 0.2f * u(rng));
            }
        }
    }
    const CleanPlateKeyer keyer(s, hd().matrix, plate);
    ASSERT_EQ(keyer.substituted_pixels(), 0);
    std::vector<float> r(w), g(w), b(w), fr(w), fg(w), fb(w), alpha(w), shadow(w);
    int shadowed = 0, partial = 0;
    for (int n = 0; n < 200; ++n) {
        const int parity = n % 2, row = (n / 2) % 2;
        const cv::Mat& pm = parity ? plate.odd : plate.even;
        for (int x = 0; x < w; ++x) {
            // Mixes of a random colour over a darkened or brightened plate pixel: every branch of the
            // clamps is visited.
            const cv::Vec3f p = pm.at<cv::Vec3f>(row, x);
            const float a = u(rng) < 0.3f ? 0.f : u(rng), light = 0.4f + 0.8f * u(rng);
            r[x] = a * u(rng) + (1 - a) * light * p[0];
            g[x] = a * u(rng) + (1 - a) * light * p[1];
            b[x] = a * u(rng) + (1 - a) * light * p[2];
        }
        keyer.key_planar_row(parity, row, r.data(), g.data(), b.data(), w, fr.data(), fg.data(), fb.data(),
                             alpha.data(), shadow.data());
        for (int x = 0; x < w; ++x) {
            const double in[3] = {r[x], g[x], b[x]};
            const Pixel want = reference_clean_plate(s, in, pm.at<cv::Vec3f>(row, x));
            ASSERT_NEAR(alpha[x], want.alpha, 2e-5f) << n << " " << x;
            ASSERT_NEAR(fr[x], want.r, 2e-5f);
            ASSERT_NEAR(fg[x], want.g, 2e-5f);
            ASSERT_NEAR(fb[x], want.b, 2e-5f);
            ASSERT_NEAR(shadow[x], want.shadow, 1e-4f);
            shadowed += shadow[x] > 0.05f ? 1 : 0;
            partial += alpha[x] > 0.05f && alpha[x] < 0.95f ? 1 : 0;
        }
    }
    EXPECT_GT(shadowed, 200);
    EXPECT_GT(partial, 200);
    // Without a shadow row the rest is the same.
    std::vector<float> alpha2(w), fr2(w);
    keyer.key_planar_row(1, 1, r.data(), g.data(), b.data(), w, fr2.data(), fg.data(), fb.data(), alpha2.data(),
                         nullptr);
    EXPECT_EQ(alpha2, alpha);
    EXPECT_EQ(fr2, fr);
}

TEST(BinaryKeyer, CutsAtTheThresholdOfTheScreenLevel) {
    KeyerSettings s;
    s.threshold = 0.4f;
    s.gain = 2.f;
    const BinaryKeyer k(s);
    const Rgb bk = s.backing;
    const float level = bk.g - std::max(bk.r, bk.b);
    EXPECT_FLOAT_EQ(k.cut(), 0.4f * level / 2.f);
    float fr, fg, fb;
    // Colour difference just below and at the cut.
    EXPECT_EQ(k.key(0.2f, 0.2f + 0.999f * k.cut(), 0.1f, fr, fg, fb), 1.f);
    EXPECT_FLOAT_EQ(fg, 0.2f);  // spill suppressed to max(R, B)
    EXPECT_FLOAT_EQ(fr, 0.2f);
    EXPECT_EQ(k.key(0.2f, 0.2f + 1.001f * k.cut(), 0.1f, fr, fg, fb), 0.f);
    EXPECT_EQ(fr + fg + fb, 0.f);
    // Threshold 1 at gain 1: only a screen at least as green as the backing keys out.
    s = KeyerSettings{};
    s.threshold = 1.f;
    const BinaryKeyer full(s);
    EXPECT_EQ(full.key(bk.r, bk.g, bk.b, fr, fg, fb), 0.f);
    EXPECT_EQ(full.key(0.9f * bk.r, 0.9f * bk.g, 0.9f * bk.b, fr, fg, fb), 1.f);
    // Spill 0: the foreground is the pixel as it is.
    s.spill = 0.f;
    EXPECT_EQ(BinaryKeyer(s).key(0.2f, 0.25f, 0.1f, fr, fg, fb), 1.f);
    EXPECT_FLOAT_EQ(fg, 0.25f);
}

TEST(Keyers, RowsMatchThePixelFormulaAtAnyWidth) {
    KeyerSettings s;
    s.gain = 1.1f;
    const LinearKeyer linear(s, hd().matrix);
    const LinearRowKeyer linear_rows(linear);
    const BinaryKeyer binary(s, hd().matrix);
    std::mt19937 rng(9);
    std::uniform_real_distribution<float> u(0.f, 1.f);
    for (int w : {1, 3, 4, 7, 64, 67}) {
        std::vector<float> r(w), g(w), b(w);
        for (int x = 0; x < w; ++x) {
            r[x] = 0.4f * u(rng), g[x] = u(rng), b[x] = 0.4f * u(rng);
        }
        for (const Keyer* k : {static_cast<const Keyer*>(&linear_rows), static_cast<const Keyer*>(&binary)}) {
            const float nan = std::numeric_limits<float>::quiet_NaN();
            std::vector<float> fr(w, nan), fg(w, nan), fb(w, nan), alpha(w, nan), shadow(w, nan);
            k->key_planar_row(0, 0, r.data(), g.data(), b.data(), w, fr.data(), fg.data(), fb.data(), alpha.data(),
                              shadow.data());
            EXPECT_FALSE(k->has_shadow_matte());
            for (int x = 0; x < w; ++x) {
                float er, eg, eb;
                const float ea =
                    k == &binary ? binary.key(r[x], g[x], b[x], er, eg, eb) : linear.key(r[x], g[x], b[x], er, eg, eb);
                ASSERT_NEAR(alpha[x], ea, 1e-6f) << w << " " << x;
                ASSERT_NEAR(fr[x], er, 1e-6f);
                ASSERT_NEAR(fg[x], eg, 1e-6f);
                ASSERT_NEAR(fb[x], eb, 1e-6f);
                ASSERT_EQ(shadow[x], 0.f);
            }
        }
    }
    // Lanes and scalar agree for the binary keyer.
    float r[4] = {0.1f, 0.2f, 0.05f, 0.3f}, g[4] = {0.45f, 0.22f, 0.3f, 0.9f}, b[4] = {0.1f, 0.1f, 0.2f, 0.3f};
    cv::v_float32x4 fr, fg, fb;
    float a[4], vg[4];
    cv::v_store(a, binary.key(cv::v_load(r), cv::v_load(g), cv::v_load(b), fr, fg, fb));
    cv::v_store(vg, fg);
    for (int i = 0; i < 4; ++i) {
        float sr, sg, sb;
        EXPECT_EQ(a[i], binary.key(r[i], g[i], b[i], sr, sg, sb));
        EXPECT_EQ(vg[i], sg);
    }
}

// ---------------------------------------------------------------------------------------------
// Hard cases.

std::vector<std::unique_ptr<Keyer>> all_keyers(const KeyerSettings& base, const CleanPlate& plate) {
    std::vector<std::unique_ptr<Keyer>> keyers;
    for (KeyerType t : {KeyerType::linear, KeyerType::binary, KeyerType::clean_plate}) {
        KeyerSettings s = base;
        s.type = t;
        keyers.push_back(make_keyer(s, hd().matrix, &plate));
    }
    return keyers;
}

TEST(KeyersHardCases, PureKeyColourIsTransparent) {
    const KeyerSettings s;
    const Rgb screen = scaled(s.backing, 0.8f);  // the clean plate's screen is darker than the backing
    const CleanPlate plate = plate_of(screen);
    for (const auto& k : all_keyers(s, plate)) {
        const Rgb key_colour = k->type() == KeyerType::clean_plate ? screen : s.backing;
        const Pixel p = key_one(*k, key_colour.r, key_colour.g, key_colour.b);
        EXPECT_EQ(p.alpha, 0.f) << static_cast<int>(k->type());
        EXPECT_EQ(p.r + p.g + p.b, 0.f);
        EXPECT_EQ(p.shadow, 0.f);
        // Brighter and more saturated than the screen is still screen.
        EXPECT_EQ(key_one(*k, 0.f, 1.f, 0.f).alpha, 0.f);
    }
}

TEST(KeyersHardCases, BlackIsOpaqueAndSuperWhiteStaysFinite) {
    // Black and greys have no colour difference: every colour-difference keyer takes them for
    // foreground (a black shadow on the screen is the clean-plate keyer's to split off, not black).
    const KeyerSettings s;
    const CleanPlate plate = plate_of(s.backing);
    for (const auto& k : all_keyers(s, plate)) {
        const Pixel black = key_one(*k, 0.f, 0.f, 0.f);
        EXPECT_EQ(black.alpha, 1.f);
        EXPECT_EQ(black.r + black.g + black.b, 0.f);
        EXPECT_EQ(black.shadow, 0.f);
        for (const float v : {1.f, 1.5f, 4.f}) {
            const Pixel white = key_one(*k, v, v, v);
            EXPECT_TRUE(finite(white));
            EXPECT_EQ(white.alpha, 1.f);
            EXPECT_FLOAT_EQ(white.r, v);  // super-white passes through (the encoder clamps it)
            EXPECT_FLOAT_EQ(white.g, v);
            EXPECT_FLOAT_EQ(white.b, v);
            EXPECT_EQ(white.shadow, 0.f);
        }
        for (const auto& in : {std::array<float, 3>{0.f, 8.f, 0.f}, std::array<float, 3>{-1.f, 0.5f, -1.f},
                               std::array<float, 3>{-0.5f, -0.5f, -0.5f}, std::array<float, 3>{1e6f, 0.f, 1e6f}}) {
            const Pixel p = key_one(*k, in[0], in[1], in[2]);
            EXPECT_TRUE(finite(p));
            EXPECT_GE(p.alpha, 0.f);
            EXPECT_LE(p.alpha, 1.f);
            EXPECT_GE(std::min({p.r, p.g, p.b}), 0.f);
            EXPECT_GE(p.shadow, 0.f);
            EXPECT_LE(p.shadow, 1.f);
        }
        // Super-white and sub-black codes, decoded as the compositor does.
        const RowCodec codec(hd().matrix);
        const std::uint8_t y[4] = {255, 255, 1, 1}, cb[2] = {128, 128}, cr[2] = {128, 128};
        float r[4], g[4], b[4];
        codec.decode(y, cb, cr, 4, r, g, b);
        for (int i = 0; i < 4; ++i) {
            const Pixel p = key_one(*k, r[i], g[i], b[i]);
            EXPECT_TRUE(finite(p));
            EXPECT_EQ(p.alpha, 1.f);
        }
    }
}

TEST(KeyersHardCases, PlatePixelsThatAreNotScreenFallBackToTheBacking) {
    const KeyerSettings s;
    const float nan = std::numeric_limits<float>::quiet_NaN();
    const float inf = std::numeric_limits<float>::infinity();
    const cv::Vec3f bad[] = {{0.3f, 0.3f, 0.3f}, {0.f, 0.f, 0.f},   {0.4f, 0.05f, 0.4f}, {0.1f, 0.11f, 0.1f},
                             {nan, 0.4f, 0.1f},  {0.1f, inf, 0.1f}, {0.f, -inf, 0.f}};
    const int n_bad = static_cast<int>(std::size(bad));
    const int w = n_bad + 5;
    CleanPlate plate;
    plate.even = cv::Mat(1, w, CV_32FC3, cv::Scalar(s.backing.r, 0.9 * s.backing.g, s.backing.b));
    for (int i = 0; i < n_bad; ++i) {
        plate.even.at<cv::Vec3f>(0, i) = bad[i];
    }
    plate.odd = plate.even.clone();
    plate.odd.at<cv::Vec3f>(0, w - 1) = cv::Vec3f(0.2f, 0.2f, 0.2f);
    const CleanPlateKeyer k(s, hd().matrix, plate);
    EXPECT_EQ(k.substituted_pixels(), 2 * n_bad + 1);
    // Keyed there as against the configured backing: the backing is screen, the rest finite.
    std::vector<float> r(w, s.backing.r), g(w, s.backing.g), b(w, s.backing.b), fr(w), fg(w), fb(w), alpha(w),
        shadow(w);
    for (int parity : {0, 1}) {
        k.key_planar_row(parity, 0, r.data(), g.data(), b.data(), w, fr.data(), fg.data(), fb.data(), alpha.data(),
                         shadow.data());
        for (int x = 0; x < n_bad; ++x) {
            EXPECT_EQ(alpha[x], 0.f) << x;
            EXPECT_EQ(shadow[x], 0.f) << x;
            EXPECT_EQ(fr[x] + fg[x] + fb[x], 0.f);
        }
        for (int x = 0; x < w; ++x) {
            EXPECT_TRUE(std::isfinite(alpha[x] + fr[x] + fg[x] + fb[x] + shadow[x])) << x;
        }
    }
    EXPECT_EQ(alpha[w - 1], 0.f);  // the odd plate's own bad pixel
}

TEST(KeyersHardCases, AllTransparentAndAllOpaqueFields) {
    const sim::SceneSettings scene = uneven_scene(0.3);
    const CleanPlate plate = capture_plate(scene, 2);
    sim::SceneSettings empty = scene;
    empty.talent_position.y = -10.0;
    sim::SyntheticCamera cam(hd(), empty);
    KeyerSettings s = studio_keyer(scene, KeyerType::linear);
    s.gain = 1.15f;  // what a clean plate needs to clear sensor noise; not enough for the linear keyer
    const auto keyers = all_keyers(s, plate);
    const int n = 1920 * 540;
    // All transparent: the empty screen.
    for (int parity : {0, 1}) {
        const Shot shot = shoot(cam, parity, 31 + static_cast<std::uint64_t>(parity));
        for (const auto& k : keyers) {
            const Keyed out = key(*k, shot.field);
            const double clear = 100.0 * cv::countNonZero(out.alpha == 0.f) / n;
            std::printf("empty screen, parity %d, keyer %d: %.2f %% alpha 0, mean alpha %.4f\n", parity,
                        static_cast<int>(k->type()), clear, cv::mean(out.alpha)[0]);
            if (k->type() == KeyerType::linear) {
                EXPECT_LT(clear, 98.0);  // the uneven light shows through
            } else {
                EXPECT_GT(clear, 99.9);
                EXPECT_LT(cv::mean(out.alpha)[0], 1e-3);
            }
            EXPECT_LT(cv::mean(out.shadow)[0], 0.01);
        }
    }
    // All opaque: a field of skin, and one of black.
    for (const Rgb& c : {sim::TalentColours::skin, Rgb{0.f, 0.f, 0.f}, Rgb{1.f, 1.f, 1.f}}) {
        const VideoField f = filled_field(c, 1);
        for (const auto& k : keyers) {
            const Keyed out = key(*k, f);
            EXPECT_EQ(cv::countNonZero(out.alpha == 1.f), n) << static_cast<int>(k->type());
            EXPECT_EQ(cv::countNonZero(out.shadow), 0);
        }
    }
}

TEST(CleanPlateKeyer, RejectsBadPlatesAndRows) {
    const KeyerSettings s;
    EXPECT_THROW(CleanPlateKeyer(s, hd().matrix, CleanPlate{}), std::invalid_argument);
    CleanPlate bytes;
    bytes.even = cv::Mat(4, 4, CV_8UC3, cv::Scalar(20, 120, 20));
    EXPECT_THROW(CleanPlateKeyer(s, hd().matrix, bytes), std::invalid_argument);
    CleanPlate mismatched = plate_of(s.backing, 8, 4);
    mismatched.odd = cv::Mat(3, 8, CV_32FC3, cv::Scalar(0.1, 0.4, 0.1));
    EXPECT_THROW(CleanPlateKeyer(s, hd().matrix, mismatched), std::invalid_argument);
    KeyerSettings bad = s;
    bad.threshold = 0.f;
    EXPECT_THROW(CleanPlateKeyer(bad, hd().matrix, plate_of(s.backing)), std::invalid_argument);
    EXPECT_THROW(make_keyer(bad, hd().matrix), std::invalid_argument);

    KeyerSettings cp = s;
    cp.type = KeyerType::clean_plate;
    EXPECT_THROW(make_keyer(cp, hd().matrix), std::invalid_argument);  // no plate
    CleanPlate two = plate_of(s.backing, 8, 4);
    two.odd = two.even.clone();
    two.odd.setTo(cv::Scalar(0.05, 0.3, 0.05));  // the odd field sees a darker screen
    const auto k = make_keyer(cp, hd().matrix, &two);
    EXPECT_TRUE(k->has_shadow_matte());
    const auto& plate_keyer = dynamic_cast<const CleanPlateKeyer&>(*k);
    EXPECT_EQ(plate_keyer.width(), 8);
    EXPECT_EQ(plate_keyer.rows(), 4);
    std::vector<float> in(9, 0.1f), out(9);
    float* o = out.data();
    EXPECT_THROW(k->key_planar_row(0, 0, in.data(), in.data(), in.data(), 9, o, o, o, o, o), std::invalid_argument);
    EXPECT_THROW(k->key_planar_row(0, 4, in.data(), in.data(), in.data(), 8, o, o, o, o, o), std::invalid_argument);
    EXPECT_THROW(k->key_planar_row(1, -1, in.data(), in.data(), in.data(), 8, o, o, o, o, o), std::invalid_argument);
    // Parity picks the plate; any non-zero parity is the odd field.
    const std::vector<float> r(8, 0.05f), g(8, 0.3f), b(8, 0.05f);
    const auto alpha_at = [&](int parity) {
        std::vector<float> fr(8), fg(8), fb(8), alpha(8);
        k->key_planar_row(parity, 3, r.data(), g.data(), b.data(), 8, fr.data(), fg.data(), fb.data(), alpha.data(),
                          nullptr);
        return *std::max_element(alpha.begin(), alpha.end());
    };
    EXPECT_EQ(alpha_at(1), 0.f);
    EXPECT_EQ(alpha_at(5), 0.f);
    EXPECT_GT(alpha_at(0), 0.2f);
}

TEST(CleanPlate, AveragesFieldsPerParity) {
    // Parity routing: even fields of one colour, odd of another.
    const Rgb a{0.05f, 0.4f, 0.08f}, b{0.07f, 0.3f, 0.06f};
    std::vector<VideoField> fields;
    for (int i = 0; i < 3; ++i) {
        fields.push_back(filled_field(a, 0, 64, 8));
        fields.push_back(filled_field(b, 1, 64, 8));
    }
    const CleanPlate p = clean_plate_from_fields(fields, hd().matrix);
    ASSERT_EQ(p.even.type(), CV_32FC3);
    ASSERT_EQ(p.odd.size(), cv::Size(64, 8));
    const cv::Scalar even = cv::mean(p.even), odd = cv::mean(p.odd);
    EXPECT_NEAR(even[1], a.g, 0.004);
    EXPECT_NEAR(odd[1], b.g, 0.004);
    EXPECT_NEAR(even[0], a.r, 0.004);
    EXPECT_NEAR(odd[2], b.b, 0.004);
    // One parity only: it serves both.
    const std::vector<VideoField> odd_only(fields.begin() + 1, fields.begin() + 2);
    const CleanPlate q = clean_plate_from_fields(odd_only, hd().matrix);
    EXPECT_TRUE(q.odd.empty());
    EXPECT_NEAR(cv::mean(q.even)[1], b.g, 0.004);
    // Bad input.
    EXPECT_THROW(clean_plate_from_fields({}, hd().matrix), std::invalid_argument);
    fields.push_back(filled_field(a, 0, 32, 8));
    EXPECT_THROW(clean_plate_from_fields(fields, hd().matrix), std::invalid_argument);

    // Averaging lowers the sensor noise: against a noise-free render of the same screen.
    sim::SceneSettings quiet = uneven_scene(0.3);
    quiet.talent_position.y = -10.0;
    quiet.noise_sigma = 0.0;
    sim::SyntheticCamera clean_cam(hd(), quiet);
    const Shot truth = shoot(clean_cam, 0, 0);
    const CleanPlate one = clean_plate_from_fields(std::span<const VideoField>(&truth.field, 1), hd().matrix);
    sim::SceneSettings noisy = quiet;
    noisy.noise_sigma = sim::SceneSettings{}.noise_sigma;
    const CleanPlate single = capture_plate(noisy, 1);
    const CleanPlate eight = capture_plate(noisy, 8);
    cv::Mat d1, d8;
    cv::absdiff(single.even, one.even, d1);
    cv::absdiff(eight.even, one.even, d8);
    const double e1 = cv::mean(d1)[1], e8 = cv::mean(d8)[1];
    std::printf("plate noise (mean |G error|): one field %.5f, eight %.5f\n", e1, e8);
    EXPECT_LT(e8, 0.45 * e1);  // 1 / sqrt(8) = 0.35, plus 8-bit rounding
}

}  // namespace
}  // namespace vset::render
