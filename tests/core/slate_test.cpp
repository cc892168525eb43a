// The slate's colour bars against the published 8-bit codes of 75 % bars (ITU-R BT.801 /
// EBU Tech 3325 tables for BT.601, SMPTE RP 219's for BT.709), not against the encoder.
#include "core/slate.hpp"

#include <array>

#include <gtest/gtest.h>

namespace vset {
namespace {

struct Code {
    int y, cb, cr;
};
// White, yellow, cyan, green, magenta, red, blue, black.
constexpr std::array<Code, 8> kBt709{{{180, 128, 128},
                                      {168, 44, 136},
                                      {145, 147, 44},
                                      {133, 63, 52},
                                      {63, 193, 204},
                                      {51, 109, 212},
                                      {28, 212, 120},
                                      {16, 128, 128}}};
constexpr std::array<Code, 8> kBt601{{{180, 128, 128},
                                      {162, 44, 142},
                                      {131, 156, 44},
                                      {112, 72, 58},
                                      {84, 184, 198},
                                      {65, 100, 212},
                                      {35, 212, 114},
                                      {16, 128, 128}}};

void expect_bars(Matrix m, int width, int height, const std::array<Code, 8>& codes) {
    Image422 img;
    colour_bars_75(m, width, height, img);
    ASSERT_EQ(img.width(), width);
    ASSERT_EQ(img.height(), height);
    const int bar = width / 8;  // these widths divide into 8 bars of whole pixel pairs
    for (int i = 0; i < 8; ++i) {
        for (int x = i * bar; x < (i + 1) * bar; ++x) {
            for (int r : {0, height - 1}) {
                ASSERT_EQ(img.y.at<std::uint8_t>(r, x), codes[i].y) << "bar " << i << " x " << x;
                if (x % 2 == 0) {
                    ASSERT_EQ(img.cb.at<std::uint8_t>(r, x / 2), codes[i].cb) << "bar " << i;
                    ASSERT_EQ(img.cr.at<std::uint8_t>(r, x / 2), codes[i].cr) << "bar " << i;
                }
            }
        }
    }
}

TEST(Slate, Bt709BarsAtTheHdRaster) {
    expect_bars(Matrix::bt709, 1920, 540, kBt709);
    expect_bars(Matrix::bt709, 1280, 720, kBt709);
}

TEST(Slate, Bt601BarsAtTheSdRaster) {
    expect_bars(Matrix::bt601, 720, 288, kBt601);
}

TEST(Slate, FieldOfAFormatUsesItsMatrixAndFieldRaster) {
    Image422 img;
    slate_field(*find_format("576i50"), img);
    EXPECT_EQ(img.width(), 720);
    EXPECT_EQ(img.height(), 288);
    EXPECT_EQ(img.y.at<std::uint8_t>(0, 90 * 3), kBt601[3].y);  // green, 601 codes
}

TEST(Slate, NarrowPicturesKeepBarEdgesOnPixelPairs) {
    // 10 pixels are 5 pairs: some bars are empty, none splits a chroma sample, black ends it.
    Image422 img;
    colour_bars_75(Matrix::bt709, 10, 1, img);
    for (int x = 0; x < 10; x += 2) {
        EXPECT_EQ(img.y.at<std::uint8_t>(0, x), img.y.at<std::uint8_t>(0, x + 1)) << x;
    }
    EXPECT_EQ(img.y.at<std::uint8_t>(0, 0), 168);  // bar 0 spans 5 * 0 / 8 .. 5 * 1 / 8 pairs: empty; yellow first
    EXPECT_EQ(img.y.at<std::uint8_t>(0, 9), 16);
    colour_bars_75(Matrix::bt709, 2, 1, img);  // one pair: only the last bar (black) has room
    EXPECT_EQ(img.y.at<std::uint8_t>(0, 0), 16);
}

}  // namespace
}  // namespace vset
