// The compositor's key and "over" row loops (render/compositor.cpp) in AVX2 (core/simd.hpp):
// eight lanes where the SSE2 loops have four, the linear keyer's formula (render/keyer.hpp,
// keying::colour_difference_key) in the same order of operations, so the same floats and matte
// codes. Plain pointers and numbers only: shared with the one file built with -mavx2.
#pragma once

#include <cstdint>

namespace vset::avx2 {

// LinearKeyer's per-pixel constants (LinearKeyer::avx2_terms).
struct KeyTerms {
    float backing_r, backing_g, backing_b;
    float gain_over_level;
    float white_clip, inv_clip_range, spill, desaturation;
    float kr, kg, kb;
};

// Pixels 0 .. (returned) - 1, eight a step: linear live r, g, b -> premultiplied foreground and
// alpha (the compositor's key_row).
int key_row(const KeyTerms& k, const float* r, const float* g, const float* b, int width, float* fg_r, float* fg_g,
            float* fg_b, float* alpha);
// out = fg + (1 - a) * bg with a = alpha clamped to [0, 1], and the 8-bit matte (over_row).
int over_row(const float* alpha, const float* fg_r, const float* fg_g, const float* fg_b, const float* bg_r,
             const float* bg_g, const float* bg_b, int width, float* out_r, float* out_g, float* out_b,
             std::uint8_t* matte);
// Both at once without keeping the foreground (the fused loop of a scene without row passes).
int key_over_row(const KeyTerms& k, const float* r, const float* g, const float* b, const float* bg_r,
                 const float* bg_g, const float* bg_b, int width, float* out_r, float* out_g, float* out_b,
                 std::uint8_t* matte);

}  // namespace vset::avx2
