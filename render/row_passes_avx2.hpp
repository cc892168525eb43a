// Row loops of the passes in AVX2 (core/simd.hpp), the same arithmetic in the same order as
// their SSE2 loops, so the same floats. Plain pointers only: shared with the one file built
// with -mavx2.
#pragma once

namespace vset::avx2 {

// store_foreground_row at step 2 (render/pipeline.hpp): outputs 0 .. (returned) / 2 - 1, each the
// mean of two columns, interleaved r, g, b, clamped alpha; sixteen columns a step. Returns the
// first column not done.
int pair_means_row(const float* r, const float* g, const float* b, const float* alpha, int width, float* out);
// ColourMatch::apply (render/colour_match.hpp): c = max(0, c * gain + alpha * offset) per plane,
// in place; pixels 0 .. (returned) - 1, eight a step.
int gain_offset_row(float* r, float* g, float* b, const float* alpha, int width, const float* gain,
                    const float* offset);

}  // namespace vset::avx2
