// The backgrounds' bilinear texture sampling (render/texture16.hpp) in AVX2 (core/simd.hpp):
// two pixels a register where bilinear_rgba16 has one, the same arithmetic in the same order,
// so the same floats. Plain pointers only: shared with the one file built with -mavx2.
#pragma once

#include <cstddef>
#include <cstdint>

namespace vset::avx2 {

// Pixels 0 .. (returned) - 1 of a row, eight a step: bilinear_rgba16(tex, step, xs[c], ys[c])
// into planar r, g, b (store_planar_row's layout). xs, ys >= 0 as bilinear_rgba16 needs them.
int bilinear_rgba16_row(const std::uint16_t* tex, std::size_t step, const float* xs, const float* ys, int width,
                        float* r, float* g, float* b);

}  // namespace vset::avx2
