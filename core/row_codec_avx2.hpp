// RowCodec's row loops in AVX2 (core/simd.hpp): eight lanes where RowCodec's own loops have
// four, the same arithmetic in the same order, so the same codes and floats. Plain pointers and
// numbers only: this header is shared by row_codec.cpp and the one file built with -mavx2.
#pragma once

#include <cstdint>

namespace vset::avx2 {

struct DecodeTerms {
    const float* to_linear;  // RowCodec's decode table
    float top;               // its last index
    float luma, r_cr, g_cb, g_cr, b_cb;
};
// Sixteen pixels (eight chroma samples) a step while the step's odd pixels have their right
// chroma neighbour: from chroma sample 0 up to the returned one (the caller does the rest).
int decode_row(const std::uint8_t* y, const std::uint8_t* cb, const std::uint8_t* cr, int half, const DecodeTerms& t,
               float* r, float* g, float* b);

struct EncodeTerms {
    const float* to_signal;  // RowCodec's encode table
    float steps;             // its last index
    float kr, kg, kb, cb_scale, cr_scale;
    float y_scale, c_scale;  // 219 and 224 code values
};
// Luma codes and the pre-filter chroma differences pb, pr of pixels 0 .. (returned) - 1,
// sixteen a step.
int encode_luma(const float* r, const float* g, const float* b, int width, const EncodeTerms& t, std::uint8_t* y,
                float* pb, float* pr);
// The [1 2 1]/4 chroma codes of samples `first` .. (returned) - 1 of one plane (p: pb or pr),
// eight a step, while a step needs no repeated edge (the caller's bound: c + 8 <= half - 1).
int encode_chroma(const float* p, int first, int half, float c_scale, std::uint8_t* out);

}  // namespace vset::avx2
