// Built with -mavx2 (see CMakeLists.txt's vset_library): called only when vset::simd::avx2()
// says so, and it includes nothing with inline code shared with the rest of the program.
#include "render/row_passes_avx2.hpp"

#if defined(__AVX2__)

#include <immintrin.h>

namespace vset::avx2 {

int pair_means_row(const float* __restrict r, const float* __restrict g, const float* __restrict b,
                   const float* __restrict alpha, int width, float* __restrict out) {
    const __m256 half = _mm256_set1_ps(0.5f);
    const __m256 zero = _mm256_setzero_ps();
    const __m256 one = _mm256_set1_ps(1.f);
    // (even + odd) * 0.5 of columns s .. s+15, in order (as the SSE2 loop's deinterleave).
    const auto pair_mean = [&](const float* s) __attribute__((always_inline)) {
        const __m256 lo = _mm256_loadu_ps(s);
        const __m256 hi = _mm256_loadu_ps(s + 8);
        const __m256 even =
            _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(_mm256_shuffle_ps(lo, hi, 0x88)), 0xD8));
        const __m256 odd =
            _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(_mm256_shuffle_ps(lo, hi, 0xDD)), 0xD8));
        return _mm256_mul_ps(_mm256_add_ps(even, odd), half);
    };
    int x = 0;
    for (; x + 16 <= width; x += 16) {
        const __m256 vr = pair_mean(r + x);
        const __m256 vg = pair_mean(g + x);
        const __m256 vb = pair_mean(b + x);
        const __m256 va = _mm256_min_ps(one, _mm256_max_ps(zero, pair_mean(alpha + x)));
        // Eight outputs (r, g, b, a) interleaved: an in-lane transpose, then the lanes in order.
        const __m256 t0 = _mm256_unpacklo_ps(vr, vg);
        const __m256 t1 = _mm256_unpacklo_ps(vb, va);
        const __m256 t2 = _mm256_unpackhi_ps(vr, vg);
        const __m256 t3 = _mm256_unpackhi_ps(vb, va);
        const __m256 q0 = _mm256_shuffle_ps(t0, t1, 0x44);  // outputs 0 | 4
        const __m256 q1 = _mm256_shuffle_ps(t0, t1, 0xEE);  // 1 | 5
        const __m256 q2 = _mm256_shuffle_ps(t2, t3, 0x44);  // 2 | 6
        const __m256 q3 = _mm256_shuffle_ps(t2, t3, 0xEE);  // 3 | 7
        float* o = out + 2 * x;
        _mm256_storeu_ps(o, _mm256_permute2f128_ps(q0, q1, 0x20));
        _mm256_storeu_ps(o + 8, _mm256_permute2f128_ps(q2, q3, 0x20));
        _mm256_storeu_ps(o + 16, _mm256_permute2f128_ps(q0, q1, 0x31));
        _mm256_storeu_ps(o + 24, _mm256_permute2f128_ps(q2, q3, 0x31));
    }
    return x;
}

int gain_offset_row(float* __restrict r, float* __restrict g, float* __restrict b, const float* __restrict alpha,
                    int width, const float* gain, const float* offset) {
    const __m256 zero = _mm256_setzero_ps();
    float* planes[3] = {r, g, b};
    int i = 0;
    for (; i + 8 <= width; i += 8) {
        const __m256 a = _mm256_loadu_ps(alpha + i);
        for (int c = 0; c < 3; ++c) {
            float* p = planes[c] + i;
            const __m256 v = _mm256_add_ps(_mm256_mul_ps(_mm256_loadu_ps(p), _mm256_set1_ps(gain[c])),
                                           _mm256_mul_ps(a, _mm256_set1_ps(offset[c])));
            _mm256_storeu_ps(p, _mm256_max_ps(zero, v));
        }
    }
    return i;
}

}  // namespace vset::avx2

#endif  // __AVX2__
