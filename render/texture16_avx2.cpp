// Built with -mavx2 (see CMakeLists.txt's vset_library): called only when vset::simd::avx2()
// says so, and it includes nothing with inline code shared with the rest of the program.
#include "render/texture16_avx2.hpp"

#if defined(__AVX2__)

#include <immintrin.h>

namespace vset::avx2 {

int bilinear_rgba16_row(const std::uint16_t* __restrict tex, std::size_t step, const float* __restrict xs,
                        const float* __restrict ys, int width, float* __restrict r, float* __restrict g,
                        float* __restrict b) {
    const __m256i zero = _mm256_setzero_si256();
    const __m256 scale = _mm256_set1_ps(1.f / 65535.f);
    alignas(32) int ix[8];
    alignas(32) int iy[8];
    int c = 0;
    for (; c + 8 <= width; c += 8) {
        const __m256 x = _mm256_loadu_ps(xs + c);
        const __m256 y = _mm256_loadu_ps(ys + c);
        const __m256i vix = _mm256_cvttps_epi32(x);  // x, y >= 0: truncation is floor
        const __m256i viy = _mm256_cvttps_epi32(y);
        const __m256 fx = _mm256_sub_ps(x, _mm256_cvtepi32_ps(vix));
        const __m256 fy = _mm256_sub_ps(y, _mm256_cvtepi32_ps(viy));
        _mm256_store_si256(reinterpret_cast<__m256i*>(ix), vix);
        _mm256_store_si256(reinterpret_cast<__m256i*>(iy), viy);
        // Register k holds pixel c + k in its low half and c + 4 + k in its high half, so the
        // in-lane 4 x 4 transpose below gives eight pixels' R, G, B in order.
        const auto sample = [&](int k) __attribute__((always_inline)) {
            const std::uint16_t* pa =
                tex + static_cast<std::size_t>(iy[k]) * step + 4 * static_cast<std::size_t>(ix[k]);
            const std::uint16_t* pb =
                tex + static_cast<std::size_t>(iy[k + 4]) * step + 4 * static_cast<std::size_t>(ix[k + 4]);
            const __m256i row0 =
                _mm256_inserti128_si256(_mm256_castsi128_si256(_mm_loadu_si128(reinterpret_cast<const __m128i*>(pa))),
                                        _mm_loadu_si128(reinterpret_cast<const __m128i*>(pb)), 1);
            const __m256i row1 = _mm256_inserti128_si256(
                _mm256_castsi128_si256(_mm_loadu_si128(reinterpret_cast<const __m128i*>(pa + step))),
                _mm_loadu_si128(reinterpret_cast<const __m128i*>(pb + step)), 1);
            const __m256 a0 = _mm256_cvtepi32_ps(_mm256_unpacklo_epi16(row0, zero));
            const __m256 a1 = _mm256_cvtepi32_ps(_mm256_unpackhi_epi16(row0, zero));
            const __m256 b0 = _mm256_cvtepi32_ps(_mm256_unpacklo_epi16(row1, zero));
            const __m256 b1 = _mm256_cvtepi32_ps(_mm256_unpackhi_epi16(row1, zero));
            const __m256i lanes = _mm256_setr_epi32(k, k, k, k, k + 4, k + 4, k + 4, k + 4);
            const __m256 wx = _mm256_permutevar8x32_ps(fx, lanes);
            const __m256 wy = _mm256_permutevar8x32_ps(fy, lanes);
            const __m256 top = _mm256_add_ps(_mm256_mul_ps(_mm256_sub_ps(a1, a0), wx), a0);
            const __m256 bot = _mm256_add_ps(_mm256_mul_ps(_mm256_sub_ps(b1, b0), wx), b0);
            return _mm256_mul_ps(_mm256_add_ps(_mm256_mul_ps(_mm256_sub_ps(bot, top), wy), top), scale);
        };
        const __m256 p0 = sample(0), p1 = sample(1), p2 = sample(2), p3 = sample(3);
        const __m256 t0 = _mm256_unpacklo_ps(p0, p1);  // r0 r1 g0 g1
        const __m256 t1 = _mm256_unpacklo_ps(p2, p3);  // r2 r3 g2 g3
        const __m256 t2 = _mm256_unpackhi_ps(p0, p1);  // b0 b1 . .
        const __m256 t3 = _mm256_unpackhi_ps(p2, p3);  // b2 b3 . .
        _mm256_storeu_ps(r + c, _mm256_shuffle_ps(t0, t1, 0x44));
        _mm256_storeu_ps(g + c, _mm256_shuffle_ps(t0, t1, 0xEE));
        _mm256_storeu_ps(b + c, _mm256_shuffle_ps(t2, t3, 0x44));
    }
    return c;
}

}  // namespace vset::avx2

#endif  // __AVX2__
