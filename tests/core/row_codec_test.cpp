#include "core/row_codec.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <limits>
#include <random>
#include <vector>

#include "tests/support/simd_paths.hpp"

namespace vset {
namespace {

// The fast codec must agree with core's ColourCodec (the reference the simulator encodes with).
TEST(RowCodec, DecodeMatchesColourCodec) {
    for (Matrix m : {Matrix::bt709, Matrix::bt601}) {
        const ColourCodec ref(m);
        const RowCodec fast(m);
        std::mt19937 rng(11);
        for (int w : {2, 6, 10, 1920, 1282}) {
            std::vector<std::uint8_t> y(w), cb(w / 2), cr(w / 2);
            for (auto& v : y)
                v = static_cast<std::uint8_t>(rng());
            for (auto& v : cb)
                v = static_cast<std::uint8_t>(rng());
            for (auto& v : cr)
                v = static_cast<std::uint8_t>(rng());
            std::vector<float> want(3 * w), r(w), g(w), b(w);
            ref.decode_row(y.data(), cb.data(), cr.data(), w, want.data());
            fast.decode(y.data(), cb.data(), cr.data(), w, r.data(), g.data(), b.data());
            for (int i = 0; i < w; ++i) {
                ASSERT_NEAR(r[i], want[3 * i], 3e-4f) << "width " << w << " pixel " << i;
                ASSERT_NEAR(g[i], want[3 * i + 1], 3e-4f) << "width " << w << " pixel " << i;
                ASSERT_NEAR(b[i], want[3 * i + 2], 3e-4f) << "width " << w << " pixel " << i;
            }
        }
    }
}

TEST(RowCodec, EncodeMatchesColourCodec) {
    for (Matrix m : {Matrix::bt709, Matrix::bt601}) {
        const ColourCodec ref(m);
        const RowCodec fast(m);
        std::mt19937 rng(5);
        std::uniform_real_distribution<float> u(-0.1f, 1.1f);
        for (int w : {2, 4, 18, 1920, 1282}) {
            std::vector<float> rgb(3 * w), r(w), g(w), b(w), scratch(3 * w);
            for (int i = 0; i < w; ++i) {
                // Smooth-ish rows plus some jumps, like pictures.
                const float base = 0.5f + 0.45f * std::sin(0.01f * i);
                r[i] = rgb[3 * i] = (i % 97 == 0) ? u(rng) : base;
                g[i] = rgb[3 * i + 1] = (i % 89 == 0) ? u(rng) : 1.f - base;
                b[i] = rgb[3 * i + 2] = (i % 83 == 0) ? u(rng) : 0.3f * base;
            }
            std::vector<std::uint8_t> y0(w), cb0(w / 2), cr0(w / 2), y1(w), cb1(w / 2), cr1(w / 2);
            ref.encode_row(rgb.data(), w, y0.data(), cb0.data(), cr0.data());
            fast.encode(r.data(), g.data(), b.data(), w, y1.data(), cb1.data(), cr1.data(), scratch.data());
            for (int i = 0; i < w; ++i) {
                ASSERT_LE(std::abs(y0[i] - y1[i]), 1) << "width " << w << " pixel " << i;
            }
            for (int c = 0; c < w / 2; ++c) {
                ASSERT_LE(std::abs(cb0[c] - cb1[c]), 1) << "width " << w << " chroma " << c;
                ASSERT_LE(std::abs(cr0[c] - cr1[c]), 1) << "width " << w << " chroma " << c;
            }
        }
    }
}

TEST(RowCodec, NonFiniteLightEncodesAsBlack) {
    const RowCodec fast(Matrix::bt709);
    const float nan = std::nanf("");
    std::vector<float> r(8, nan), g(8, -1.f), b(8, 0.f), scratch(24);
    std::vector<std::uint8_t> y(8), cb(4), cr(4);
    fast.encode(r.data(), g.data(), b.data(), 8, y.data(), cb.data(), cr.data(), scratch.data());
    for (int i = 0; i < 8; ++i) {
        EXPECT_EQ(y[i], 16);
    }
}

// The AVX2 kernels (core/simd.hpp) give the SSE2 path's bits: every width from 2 to 80 (every
// split between the 16-pixel AVX2 steps, the 8-pixel SSE2 steps and the scalar tails, odd chroma
// counts) and a 1080 line, random codes; on encode also light below 0, above 1, NaN and
// infinities.
TEST(RowCodec, Avx2AndSse2PathsGiveTheSameBits) {
    if (!simd::avx2_available()) {
        GTEST_SKIP() << "this CPU or build has no AVX2 kernels: only the SSE2 path runs";
    }
    const RowCodec codec(Matrix::bt709);
    std::mt19937 rng(3);
    std::uniform_real_distribution<float> light(-0.2f, 1.3f);
    std::vector<int> widths;
    for (int w = 2; w <= 80; w += 2) {
        widths.push_back(w);
    }
    widths.push_back(1920);
    for (const int w : widths) {
        std::vector<std::uint8_t> y(w), cb(w / 2), cr(w / 2);
        for (auto& v : y)
            v = static_cast<std::uint8_t>(rng());
        for (auto& v : cb)
            v = static_cast<std::uint8_t>(rng());
        for (auto& v : cr)
            v = static_cast<std::uint8_t>(rng());
        const auto decoded = test::on_both_paths([&] {
            std::vector<float> rgb(3 * w);
            codec.decode(y.data(), cb.data(), cr.data(), w, rgb.data(), rgb.data() + w, rgb.data() + 2 * w);
            return rgb;
        });
        for (int i = 0; i < 3 * w; ++i) {
            ASSERT_EQ(decoded.baseline[i], decoded.avx2[i]) << "width " << w << " value " << i;
        }
        std::vector<float> rgb(3 * w);
        for (int i = 0; i < 3 * w; ++i) {
            rgb[i] = light(rng);
        }
        const float specials[] = {std::numeric_limits<float>::quiet_NaN(),
                                  std::numeric_limits<float>::infinity(),
                                  -std::numeric_limits<float>::infinity(),
                                  1.f,
                                  0.f,
                                  2.f};
        for (int i = 0; i < 3 * w; i += 7) {
            rgb[i] = specials[(i / 7) % 6];
        }
        const auto encoded = test::on_both_paths([&] {
            std::vector<std::uint8_t> out(2 * w);
            std::vector<float> scratch(3 * w);
            codec.encode(rgb.data(), rgb.data() + w, rgb.data() + 2 * w, w, out.data(), out.data() + w,
                         out.data() + w + w / 2, scratch.data());
            return out;
        });
        for (int i = 0; i < 2 * w; ++i) {
            ASSERT_EQ(encoded.baseline[i], encoded.avx2[i]) << "width " << w << " code " << i;
        }
    }
}

}  // namespace
}  // namespace vset
