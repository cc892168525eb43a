// Fast 4:2:2 row conversion for the per-field hot path, numerically equivalent to
// core::ColourCodec (same matrix, limited range, co-sited chroma, BT.709 OETF, [1 2 1]/4 chroma
// filter) but built on integer tables and planar rows so it costs a few ns per pixel instead of
// ColourCodec's ~14 ns (decode) and ~28 ns (encode) per pixel on this machine.
//
// Decode: R'G'B' from the codes in 4-lane float arithmetic, then the inverse OETF as a
// nearest-entry table on a 1/8192 grid of the signal (error < 1.5e-4 linear).
// Encode: the OETF is a nearest-entry table on a 1/16384 grid of linear light (error < 0.03 of an
// 8-bit code); codes differ from ColourCodec's by at most one where both round near a half.
#pragma once

#include <cstdint>
#include <vector>

#include "core/colour.hpp"
#include "core/video_format.hpp"

namespace vset {

class RowCodec {
public:
    explicit RowCodec(Matrix m);

    // Y'CbCr 4:2:2 row (width luma, width/2 chroma; width even) -> planar linear R, G, B.
    void decode(const std::uint8_t* y, const std::uint8_t* cb, const std::uint8_t* cr, int width, float* r, float* g,
                float* b) const;
    // Planar linear R, G, B (clamped to [0, 1]) -> Y'CbCr 4:2:2. `scratch` must hold 3 * width
    // floats (per-thread, so encoding allocates nothing).
    void encode(const float* r, const float* g, const float* b, int width, std::uint8_t* y, std::uint8_t* cb,
                std::uint8_t* cr, float* scratch) const;

    Matrix matrix() const { return matrix_; }

private:
    static constexpr int kSignalSteps = 8192;   // decode LUT resolution (signal)
    static constexpr int kLinearSteps = 16384;  // encode LUT resolution (linear)

    Matrix matrix_;
    float kr_;
    float kg_;
    float kb_;
    // Decode: R'G'B' (in LUT steps) = luma * (Y - 16) + chroma terms * (C - 128).
    float luma_;
    float r_cr_;
    float g_cb_;
    float g_cr_;
    float b_cb_;
    std::vector<float> to_linear_;  // kSignalSteps + 1 entries
    std::vector<float> to_signal_;  // kLinearSteps + 1 entries
};

}  // namespace vset
