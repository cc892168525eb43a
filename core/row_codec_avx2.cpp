// Built with -mavx2 (see CMakeLists.txt's vset_library): nothing here may be called unless
// vset::simd::avx2() says so, and nothing is included that has inline code shared with the
// rest of the program (an out-of-line copy of it built here could be the one the linker keeps).
#include "core/row_codec_avx2.hpp"

#if defined(__AVX2__)

#include <immintrin.h>

namespace vset::avx2 {

namespace {

// Eight bytes as eight floats.
inline __m256 bytes8(const std::uint8_t* p) {
    return _mm256_cvtepi32_ps(_mm256_cvtepu8_epi32(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(p))));
}

// Eight int32 in [0, 255] as eight bytes at `out` (what v_pack + v_pack_u_store do for two halves).
inline void store_bytes8(std::uint8_t* out, __m256i v) {
    const __m128i words = _mm_packs_epi32(_mm256_castsi256_si128(v), _mm256_extracti128_si256(v, 1));
    _mm_storel_epi64(reinterpret_cast<__m128i*>(out), _mm_packus_epi16(words, words));
}

}  // namespace

int decode_row(const std::uint8_t* __restrict y, const std::uint8_t* __restrict cb, const std::uint8_t* __restrict cr,
               int half, const DecodeTerms& t, float* __restrict r, float* __restrict g, float* __restrict b) {
    const __m256 zero = _mm256_setzero_ps();
    const __m256 top = _mm256_set1_ps(t.top);
    const __m256 vhalf = _mm256_set1_ps(0.5f);
    const __m256 v16 = _mm256_set1_ps(16.f);
    const __m256 v128 = _mm256_set1_ps(128.f);
    const __m256 luma = _mm256_set1_ps(t.luma);
    const __m256 rcr = _mm256_set1_ps(t.r_cr);
    const __m256 gcb = _mm256_set1_ps(t.g_cb);
    const __m256 gcr = _mm256_set1_ps(t.g_cr);
    const __m256 bcb = _mm256_set1_ps(t.b_cb);
    const auto linear = [&](__m256 steps) __attribute__((always_inline)) {
        const __m256 clamped = _mm256_min_ps(_mm256_max_ps(steps, zero), top);
        return _mm256_i32gather_ps(t.to_linear, _mm256_cvttps_epi32(_mm256_add_ps(clamped, vhalf)), 4);
    };
    const auto eight = [&](int i, __m256 pb, __m256 pr) __attribute__((always_inline)) {
        const __m256 yl = _mm256_mul_ps(_mm256_sub_ps(bytes8(y + i), v16), luma);
        _mm256_storeu_ps(r + i, linear(_mm256_add_ps(_mm256_mul_ps(pr, rcr), yl)));
        _mm256_storeu_ps(g + i,
                         linear(_mm256_add_ps(_mm256_mul_ps(pr, gcr), _mm256_add_ps(_mm256_mul_ps(pb, gcb), yl))));
        _mm256_storeu_ps(b + i, linear(_mm256_add_ps(_mm256_mul_ps(pb, bcb), yl)));
    };
    // Even pixels take their co-sited chroma, odd ones the mean of the two around them.
    const auto chroma = [&](const std::uint8_t* p, __m256& lo, __m256& hi) __attribute__((always_inline)) {
        const __m256 even = _mm256_sub_ps(bytes8(p), v128);
        const __m256 odd = _mm256_mul_ps(_mm256_sub_ps(_mm256_add_ps(even, bytes8(p + 1)), v128), vhalf);
        const __m256 a = _mm256_unpacklo_ps(even, odd);  // e0 o0 e1 o1 | e4 o4 e5 o5
        const __m256 c = _mm256_unpackhi_ps(even, odd);  // e2 o2 e3 o3 | e6 o6 e7 o7
        lo = _mm256_permute2f128_ps(a, c, 0x20);
        hi = _mm256_permute2f128_ps(a, c, 0x31);
    };
    int c = 0;
    for (; c + 9 <= half; c += 8) {
        __m256 pb_lo, pb_hi, pr_lo, pr_hi;
        chroma(cb + c, pb_lo, pb_hi);
        chroma(cr + c, pr_lo, pr_hi);
        eight(2 * c, pb_lo, pr_lo);
        eight(2 * c + 8, pb_hi, pr_hi);
    }
    return c;
}

int encode_luma(const float* __restrict r, const float* __restrict g, const float* __restrict b, int width,
                const EncodeTerms& t, std::uint8_t* __restrict y, float* __restrict pb, float* __restrict pr) {
    const __m256 zero = _mm256_setzero_ps();
    const __m256 one = _mm256_set1_ps(1.f);
    const __m256 steps = _mm256_set1_ps(t.steps);
    const __m256 vhalf = _mm256_set1_ps(0.5f);
    const __m256 kr = _mm256_set1_ps(t.kr);
    const __m256 kg = _mm256_set1_ps(t.kg);
    const __m256 kb = _mm256_set1_ps(t.kb);
    const __m256 cbs = _mm256_set1_ps(t.cb_scale);
    const __m256 crs = _mm256_set1_ps(t.cr_scale);
    const __m256 yscale = _mm256_set1_ps(t.y_scale);
    const __m256 yoff = _mm256_set1_ps(16.5f);
    const auto signal = [&](const float* src) __attribute__((always_inline)) {
        // max first: max(NaN, 0) is 0, as in RowCodec's loop.
        const __m256 v = _mm256_min_ps(_mm256_max_ps(_mm256_loadu_ps(src), zero), one);
        return _mm256_i32gather_ps(t.to_signal, _mm256_cvttps_epi32(_mm256_add_ps(_mm256_mul_ps(v, steps), vhalf)), 4);
    };
    int i = 0;
    for (; i + 8 <= width; i += 8) {
        const __m256 sr = signal(r + i);
        const __m256 sg = signal(g + i);
        const __m256 sb = signal(b + i);
        const __m256 yl =
            _mm256_add_ps(_mm256_add_ps(_mm256_mul_ps(kr, sr), _mm256_mul_ps(kg, sg)), _mm256_mul_ps(kb, sb));
        _mm256_storeu_ps(pb + i, _mm256_mul_ps(_mm256_sub_ps(sb, yl), cbs));
        _mm256_storeu_ps(pr + i, _mm256_mul_ps(_mm256_sub_ps(sr, yl), crs));
        store_bytes8(y + i, _mm256_cvttps_epi32(_mm256_add_ps(_mm256_mul_ps(yl, yscale), yoff)));
    }
    return i;
}

int encode_chroma(const float* __restrict p, int first, int half, float c_scale, std::uint8_t* __restrict out) {
    const __m256 zero = _mm256_setzero_ps();
    const __m256 top = _mm256_set1_ps(255.f);
    const __m256 q = _mm256_set1_ps(0.25f * c_scale);
    const __m256 h = _mm256_set1_ps(0.5f * c_scale);
    const __m256 off = _mm256_set1_ps(128.5f);
    // Floats s .. s+15 split into their even and odd members, in order.
    const auto split = [](const float* s, __m256& even, __m256& odd) __attribute__((always_inline)) {
        const __m256 a = _mm256_loadu_ps(s);
        const __m256 b = _mm256_loadu_ps(s + 8);
        even = _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(_mm256_shuffle_ps(a, b, 0x88)), 0xD8));
        odd = _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(_mm256_shuffle_ps(a, b, 0xDD)), 0xD8));
    };
    int c = first;
    for (; c + 8 <= half - 1; c += 8) {
        __m256 even, right, left, unused;
        split(p + 2 * c, even, right);
        split(p + 2 * c - 1, left, unused);
        const __m256 v =
            _mm256_add_ps(_mm256_mul_ps(_mm256_add_ps(left, right), q), _mm256_add_ps(_mm256_mul_ps(even, h), off));
        store_bytes8(out + c, _mm256_cvttps_epi32(_mm256_min_ps(_mm256_max_ps(v, zero), top)));
    }
    return c;
}

}  // namespace vset::avx2

#endif  // __AVX2__
