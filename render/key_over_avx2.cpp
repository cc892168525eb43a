// Built with -mavx2 (see CMakeLists.txt's vset_library): called only when vset::simd::avx2()
// says so, and it includes nothing with inline code shared with the rest of the program.
#include "render/key_over_avx2.hpp"

#if defined(__AVX2__)

#include <immintrin.h>

namespace vset::avx2 {

namespace {

// keying::colour_difference_key on eight lanes, operation for operation (max and min with the
// operands in the same places, so NaN resolves the same way).
struct Keyed {
    __m256 alpha, r, g, b;
};
inline __attribute__((always_inline)) Keyed key8(const KeyTerms& k, __m256 r, __m256 g, __m256 b) {
    const __m256 zero = _mm256_setzero_ps();
    const __m256 one = _mm256_set1_ps(1.f);
    const __m256 d = _mm256_sub_ps(g, _mm256_max_ps(r, b));
    const __m256 raw = _mm256_sub_ps(
        one, _mm256_min_ps(one, _mm256_max_ps(zero, _mm256_mul_ps(d, _mm256_set1_ps(k.gain_over_level)))));
    const __m256 t = _mm256_sub_ps(one, raw);
    __m256 fr = _mm256_max_ps(zero, _mm256_sub_ps(r, _mm256_mul_ps(t, _mm256_set1_ps(k.backing_r))));
    __m256 fg = _mm256_max_ps(zero, _mm256_sub_ps(g, _mm256_mul_ps(t, _mm256_set1_ps(k.backing_g))));
    __m256 fb = _mm256_max_ps(zero, _mm256_sub_ps(b, _mm256_mul_ps(t, _mm256_set1_ps(k.backing_b))));
    fg = _mm256_sub_ps(
        fg, _mm256_mul_ps(_mm256_set1_ps(k.spill), _mm256_max_ps(zero, _mm256_sub_ps(fg, _mm256_max_ps(fr, fb)))));
    const __m256 luma =
        _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(_mm256_set1_ps(k.kr), fr), _mm256_mul_ps(_mm256_set1_ps(k.kg), fg)),
                      _mm256_mul_ps(_mm256_set1_ps(k.kb), fb));
    const __m256 s = _mm256_mul_ps(_mm256_set1_ps(k.desaturation), t);
    fr = _mm256_add_ps(fr, _mm256_mul_ps(s, _mm256_sub_ps(luma, fr)));
    fg = _mm256_add_ps(fg, _mm256_mul_ps(s, _mm256_sub_ps(luma, fg)));
    fb = _mm256_add_ps(fb, _mm256_mul_ps(s, _mm256_sub_ps(luma, fb)));
    const __m256 alpha = _mm256_sub_ps(
        one, _mm256_min_ps(one, _mm256_max_ps(zero, _mm256_mul_ps(_mm256_sub_ps(_mm256_set1_ps(k.white_clip), raw),
                                                                  _mm256_set1_ps(k.inv_clip_range)))));
    const __m256 scale = _mm256_div_ps(alpha, _mm256_max_ps(raw, _mm256_set1_ps(1e-6f)));
    return {alpha, _mm256_mul_ps(fr, scale), _mm256_mul_ps(fg, scale), _mm256_mul_ps(fb, scale)};
}

// Eight int32 in [0, 255] (or saturating like v_pack + v_pack_u_store) as eight bytes.
inline __attribute__((always_inline)) void store_bytes8(std::uint8_t* out, __m256i v) {
    const __m128i words = _mm_packs_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256(v, 1));
    _mm_storel_epi64(reinterpret_cast<__m128i*>(out), _mm_packus_epi16(words, words));
}

// fg + (1 - a) * bg for the three planes at i, and a's matte codes.
inline __attribute__((always_inline)) void over8(int i, __m256 a, __m256 fr, __m256 fg, __m256 fb, const float* bg_r,
                                                 const float* bg_g, const float* bg_b, float* out_r, float* out_g,
                                                 float* out_b, std::uint8_t* matte) {
    const __m256 t = _mm256_sub_ps(_mm256_set1_ps(1.f), a);
    _mm256_storeu_ps(out_r + i, _mm256_add_ps(_mm256_mul_ps(t, _mm256_loadu_ps(bg_r + i)), fr));
    _mm256_storeu_ps(out_g + i, _mm256_add_ps(_mm256_mul_ps(t, _mm256_loadu_ps(bg_g + i)), fg));
    _mm256_storeu_ps(out_b + i, _mm256_add_ps(_mm256_mul_ps(t, _mm256_loadu_ps(bg_b + i)), fb));
    store_bytes8(matte + i,
                 _mm256_cvttps_epi32(_mm256_add_ps(_mm256_mul_ps(a, _mm256_set1_ps(255.f)), _mm256_set1_ps(0.5f))));
}

}  // namespace

int key_row(const KeyTerms& k, const float* __restrict r, const float* __restrict g, const float* __restrict b,
            int width, float* __restrict fg_r, float* __restrict fg_g, float* __restrict fg_b,
            float* __restrict alpha) {
    int i = 0;
    for (; i + 8 <= width; i += 8) {
        const Keyed p = key8(k, _mm256_loadu_ps(r + i), _mm256_loadu_ps(g + i), _mm256_loadu_ps(b + i));
        _mm256_storeu_ps(alpha + i, p.alpha);
        _mm256_storeu_ps(fg_r + i, p.r);
        _mm256_storeu_ps(fg_g + i, p.g);
        _mm256_storeu_ps(fg_b + i, p.b);
    }
    return i;
}

int over_row(const float* __restrict alpha, const float* __restrict fg_r, const float* __restrict fg_g,
             const float* __restrict fg_b, const float* __restrict bg_r, const float* __restrict bg_g,
             const float* __restrict bg_b, int width, float* __restrict out_r, float* __restrict out_g,
             float* __restrict out_b, std::uint8_t* __restrict matte) {
    const __m256 zero = _mm256_setzero_ps();
    const __m256 one = _mm256_set1_ps(1.f);
    int i = 0;
    for (; i + 8 <= width; i += 8) {
        const __m256 a = _mm256_min_ps(one, _mm256_max_ps(zero, _mm256_loadu_ps(alpha + i)));
        over8(i, a, _mm256_loadu_ps(fg_r + i), _mm256_loadu_ps(fg_g + i), _mm256_loadu_ps(fg_b + i), bg_r, bg_g, bg_b,
              out_r, out_g, out_b, matte);
    }
    return i;
}

int key_over_row(const KeyTerms& k, const float* __restrict r, const float* __restrict g, const float* __restrict b,
                 const float* __restrict bg_r, const float* __restrict bg_g, const float* __restrict bg_b, int width,
                 float* __restrict out_r, float* __restrict out_g, float* __restrict out_b,
                 std::uint8_t* __restrict matte) {
    int i = 0;
    for (; i + 8 <= width; i += 8) {
        const Keyed p = key8(k, _mm256_loadu_ps(r + i), _mm256_loadu_ps(g + i), _mm256_loadu_ps(b + i));
        over8(i, p.alpha, p.r, p.g, p.b, bg_r, bg_g, bg_b, out_r, out_g, out_b, matte);
    }
    return i;
}

}  // namespace vset::avx2

#endif  // __AVX2__
