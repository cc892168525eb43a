#include "core/colour.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

namespace vset {
namespace {

TEST(Colour, OetfRoundTrip) {
    for (float l = 0.f; l <= 1.f; l += 0.001f) {
        EXPECT_NEAR(inverse_oetf_709(oetf_709(l)), l, 1e-5f);
    }
    EXPECT_FLOAT_EQ(oetf_709(0.f), 0.f);
    EXPECT_NEAR(oetf_709(1.f), 1.f, 1e-6f);
}

TEST(Colour, LimitedRangeCodes) {
    std::uint8_t y = 0;
    float cb = 0.f;
    float cr = 0.f;
    encode_ycbcr(Matrix::bt709, Rgb{1.f, 1.f, 1.f}, y, cb, cr);
    EXPECT_EQ(y, 235);
    EXPECT_NEAR(cb, 128.f, 1e-3f);
    encode_ycbcr(Matrix::bt709, Rgb{0.f, 0.f, 0.f}, y, cb, cr);
    EXPECT_EQ(y, 16);
    // Pure BT.709 blue: Cb at its top code 240, pure red: Cr at 240.
    encode_ycbcr(Matrix::bt709, Rgb{0.f, 0.f, 1.f}, y, cb, cr);
    EXPECT_NEAR(cb, 240.f, 1e-3f);
    EXPECT_EQ(y, 32);  // 16 + 219 * 0.0722
    encode_ycbcr(Matrix::bt601, Rgb{1.f, 0.f, 0.f}, y, cb, cr);
    EXPECT_NEAR(cr, 240.f, 1e-3f);
    EXPECT_EQ(y, 81);  // 16 + 219 * 0.299
}

TEST(Colour, RowRoundTripOnFlatColour) {
    for (Matrix m : {Matrix::bt709, Matrix::bt601}) {
        const ColourCodec codec(m);
        const int w = 16;
        std::vector<float> rgb(3 * w);
        for (int i = 0; i < w; ++i) {
            rgb[3 * i] = 0.05f;
            rgb[3 * i + 1] = 0.45f;
            rgb[3 * i + 2] = 0.08f;
        }
        std::vector<std::uint8_t> y(w), cb(w / 2), cr(w / 2);
        codec.encode_row(rgb.data(), w, y.data(), cb.data(), cr.data());
        std::vector<float> back(3 * w);
        codec.decode_row(y.data(), cb.data(), cr.data(), w, back.data());
        for (int i = 0; i < 3 * w; ++i) {
            // 8-bit quantisation of the non-linear signal: relative error of a few percent near black.
            EXPECT_NEAR(back[i], rgb[i], 0.01f + 0.03f * rgb[i]) << i;
        }
    }
}

TEST(Colour, CoSitedChromaInterpolatesOddSamples) {
    const ColourCodec codec(Matrix::bt709);
    const std::uint8_t y[4] = {126, 126, 126, 126};
    const std::uint8_t cb[2] = {100, 156};
    const std::uint8_t cr[2] = {128, 128};
    float rgb[12];
    codec.decode_row(y, cb, cr, 4, rgb);
    const Rgb even0 = codec.decode_pixel(126, 100, 128);
    const Rgb mid = codec.decode_pixel(126, 128, 128);
    const Rgb even1 = codec.decode_pixel(126, 156, 128);
    EXPECT_NEAR(rgb[2], even0.b, 1e-4f);   // pixel 0 takes its own chroma
    EXPECT_NEAR(rgb[5], mid.b, 1e-4f);     // pixel 1: average of samples 0 and 1
    EXPECT_NEAR(rgb[8], even1.b, 1e-4f);   // pixel 2 takes chroma sample 1
    EXPECT_NEAR(rgb[11], even1.b, 1e-4f);  // last odd pixel repeats the last sample
}

}  // namespace
}  // namespace vset
