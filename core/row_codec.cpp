#include "core/row_codec.hpp"

#include <algorithm>
#include <cmath>

#include <opencv2/core/hal/intrin.hpp>

#include "core/row_codec_avx2.hpp"
#include "core/simd.hpp"

namespace vset {

namespace {

constexpr float kYScale = 219.f;
constexpr float kCScale = 224.f;

// NaN-safe clamp to [0, 1]: std::max(0, NaN) is 0.
inline float unit(float v) {
    return std::min(1.f, std::max(0.f, v));
}
inline std::uint8_t to_u8(float v) {
    return static_cast<std::uint8_t>(std::min(255.f, std::max(0.f, v + 0.5f)));
}

}  // namespace

RowCodec::RowCodec(Matrix m) : matrix_(m) {
    const LumaCoefficients k = luma_coefficients(m);
    kr_ = k.kr;
    kb_ = k.kb;
    kg_ = 1.f - k.kr - k.kb;
    const float n = kSignalSteps;
    luma_ = n / kYScale;
    r_cr_ = n * 2.f * (1.f - kr_) / kCScale;
    b_cb_ = n * 2.f * (1.f - kb_) / kCScale;
    g_cr_ = -n * kr_ * 2.f * (1.f - kr_) / kCScale / kg_;
    g_cb_ = -n * kb_ * 2.f * (1.f - kb_) / kCScale / kg_;
    to_linear_.resize(kSignalSteps + 1);
    for (int i = 0; i <= kSignalSteps; ++i) {
        to_linear_[static_cast<std::size_t>(i)] = inverse_oetf_709(static_cast<float>(i) / kSignalSteps);
    }
    to_signal_.resize(kLinearSteps + 1);
    for (int i = 0; i <= kLinearSteps; ++i) {
        to_signal_[static_cast<std::size_t>(i)] = oetf_709(static_cast<float>(i) / kLinearSteps);
    }
}

void RowCodec::decode(const std::uint8_t* __restrict y, const std::uint8_t* __restrict cb,
                      const std::uint8_t* __restrict cr, int width, float* __restrict r, float* __restrict g,
                      float* __restrict b) const {
    const float* lin = to_linear_.data();
    const float top = kSignalSteps;
    const int half = width / 2;

    const cv::v_float32x4 zero = cv::v_setzero_f32();
    const cv::v_float32x4 vtop = cv::v_setall_f32(top);
    const cv::v_float32x4 vhalf = cv::v_setall_f32(0.5f);
    const cv::v_float32x4 v16 = cv::v_setall_f32(16.f);
    const cv::v_float32x4 v128 = cv::v_setall_f32(128.f);
    const cv::v_float32x4 vluma = cv::v_setall_f32(luma_);
    const cv::v_float32x4 vrcr = cv::v_setall_f32(r_cr_);
    const cv::v_float32x4 vgcb = cv::v_setall_f32(g_cb_);
    const cv::v_float32x4 vgcr = cv::v_setall_f32(g_cr_);
    const cv::v_float32x4 vbcb = cv::v_setall_f32(b_cb_);
    const auto bytes4 = [](const std::uint8_t* p) __attribute__((always_inline)) {
        return cv::v_cvt_f32(cv::v_reinterpret_as_s32(cv::v_load_expand_q(p)));
    };
    const auto linear = [&](const cv::v_float32x4& steps) __attribute__((always_inline)) {
        return cv::v_lut(lin, cv::v_trunc(cv::v_min(cv::v_max(steps, zero), vtop) + vhalf));
    };
    // Four pixels from luma and (interpolated) chroma already centred on zero.
    const auto four = [&](int i, const cv::v_float32x4& pb, const cv::v_float32x4& pr) __attribute__((always_inline)) {
        const cv::v_float32x4 yl = (bytes4(y + i) - v16) * vluma;
        cv::v_store(r + i, linear(cv::v_fma(pr, vrcr, yl)));
        cv::v_store(g + i, linear(cv::v_fma(pr, vgcr, cv::v_fma(pb, vgcb, yl))));
        cv::v_store(b + i, linear(cv::v_fma(pb, vbcb, yl)));
    };
    int c = 0;
#if defined(VSET_AVX2_KERNELS)
    if (simd::avx2()) {
        c = avx2::decode_row(y, cb, cr, half, {lin, top, luma_, r_cr_, g_cb_, g_cr_, b_cb_}, r, g, b);
    }
#endif
    // Eight pixels (four chroma samples) per step; odd pixels take the mean of the co-sited
    // chroma on either side, so the step also reads the next group's first chroma sample.
    for (; c + 5 <= half; c += 4) {
        const cv::v_float32x4 cb_even = bytes4(cb + c) - v128;
        const cv::v_float32x4 cr_even = bytes4(cr + c) - v128;
        const cv::v_float32x4 cb_odd = (cb_even + bytes4(cb + c + 1) - v128) * vhalf;
        const cv::v_float32x4 cr_odd = (cr_even + bytes4(cr + c + 1) - v128) * vhalf;
        cv::v_float32x4 pb_lo, pb_hi, pr_lo, pr_hi;
        cv::v_zip(cb_even, cb_odd, pb_lo, pb_hi);
        cv::v_zip(cr_even, cr_odd, pr_lo, pr_hi);
        four(2 * c, pb_lo, pr_lo);
        four(2 * c + 4, pb_hi, pr_hi);
    }
    const auto index = [&](float steps) { return static_cast<int>(std::min(top, std::max(0.f, steps)) + 0.5f); };
    const auto pixel = [&](int i, float pb, float pr) {
        const float yl = (static_cast<float>(y[i]) - 16.f) * luma_;
        r[i] = lin[index(yl + r_cr_ * pr)];
        g[i] = lin[index(yl + g_cb_ * pb + g_cr_ * pr)];
        b[i] = lin[index(yl + b_cb_ * pb)];
    };
    for (; c < half; ++c) {
        const float cb0 = static_cast<float>(cb[c]) - 128.f;
        const float cr0 = static_cast<float>(cr[c]) - 128.f;
        pixel(2 * c, cb0, cr0);
        // The last odd sample has no right neighbour: repeat the left one (as ColourCodec does).
        const float cb1 = c + 1 < half ? static_cast<float>(cb[c + 1]) - 128.f : cb0;
        const float cr1 = c + 1 < half ? static_cast<float>(cr[c + 1]) - 128.f : cr0;
        pixel(2 * c + 1, 0.5f * (cb0 + cb1), 0.5f * (cr0 + cr1));
    }
}

void RowCodec::encode(const float* __restrict r, const float* __restrict g, const float* __restrict b, int width,
                      std::uint8_t* __restrict y, std::uint8_t* __restrict cb, std::uint8_t* __restrict cr,
                      float* __restrict scratch) const {
    float* __restrict pb = scratch;
    float* __restrict pr = scratch + width;
    const float* sig = to_signal_.data();
    const float steps = static_cast<float>(kLinearSteps);
    const float cb_scale = 1.f / (2.f * (1.f - kb_));
    const float cr_scale = 1.f / (2.f * (1.f - kr_));

    // Eight pixels per step (two 4-lane halves), so the luma codes pack into one 8-byte store.
    const cv::v_float32x4 zero = cv::v_setzero_f32();
    const cv::v_float32x4 one = cv::v_setall_f32(1.f);
    const cv::v_float32x4 vsteps = cv::v_setall_f32(steps);
    const cv::v_float32x4 vhalf = cv::v_setall_f32(0.5f);
    const cv::v_float32x4 vkr = cv::v_setall_f32(kr_);
    const cv::v_float32x4 vkg = cv::v_setall_f32(kg_);
    const cv::v_float32x4 vkb = cv::v_setall_f32(kb_);
    const cv::v_float32x4 vcbs = cv::v_setall_f32(cb_scale);
    const cv::v_float32x4 vcrs = cv::v_setall_f32(cr_scale);
    const cv::v_float32x4 vyscale = cv::v_setall_f32(kYScale);
    const cv::v_float32x4 vyoff = cv::v_setall_f32(16.5f);
    const auto signal = [&](const float* src) __attribute__((always_inline)) {
        // NaN-safe: v_max(0, NaN) is 0 on every backend OpenCV maps it to (maxps returns its 2nd operand).
        const cv::v_float32x4 v = cv::v_min(cv::v_max(cv::v_load(src), zero), one);
        return cv::v_lut(sig, cv::v_trunc(cv::v_fma(v, vsteps, vhalf)));
    };
    const auto half_group = [&](int i) __attribute__((always_inline)) {
        const cv::v_float32x4 sr = signal(r + i);
        const cv::v_float32x4 sg = signal(g + i);
        const cv::v_float32x4 sb = signal(b + i);
        const cv::v_float32x4 yl = vkr * sr + vkg * sg + vkb * sb;
        cv::v_store(pb + i, (sb - yl) * vcbs);
        cv::v_store(pr + i, (sr - yl) * vcrs);
        return cv::v_trunc(cv::v_fma(yl, vyscale, vyoff));  // in [16, 235.5]: no clamp needed
    };
    int i = 0;
#if defined(VSET_AVX2_KERNELS)
    const bool wide = simd::avx2();
    if (wide) {
        i = avx2::encode_luma(r, g, b, width, {sig, steps, kr_, kg_, kb_, cb_scale, cr_scale, kYScale, kCScale}, y, pb,
                              pr);
    }
#endif
    for (; i + 8 <= width; i += 8) {
        const cv::v_int32x4 lo = half_group(i);
        const cv::v_int32x4 hi = half_group(i + 4);
        cv::v_pack_u_store(y + i, cv::v_pack(lo, hi));
    }
    for (; i < width; ++i) {
        const float sr = sig[static_cast<int>(unit(r[i]) * steps + 0.5f)];
        const float sg = sig[static_cast<int>(unit(g[i]) * steps + 0.5f)];
        const float sb = sig[static_cast<int>(unit(b[i]) * steps + 0.5f)];
        const float yl = kr_ * sr + kg_ * sg + kb_ * sb;
        y[i] = to_u8(16.f + kYScale * yl);
        pb[i] = (sb - yl) * cb_scale;
        pr[i] = (sr - yl) * cr_scale;
    }

    // [1 2 1]/4 centred on the even (co-sited) samples, edges repeated.
    const int half = width / 2;
    const auto filtered = [&](const float* p, int c) {
        const int e = 2 * c;
        const int left = e > 0 ? e - 1 : 0;
        const int right = e + 1 < width ? e + 1 : e;
        return to_u8(128.f + kCScale * (0.25f * p[left] + 0.5f * p[e] + 0.25f * p[right]));
    };
    const cv::v_float32x4 vq = cv::v_setall_f32(0.25f * kCScale);
    const cv::v_float32x4 vh = cv::v_setall_f32(0.5f * kCScale);
    const cv::v_float32x4 vcoff = cv::v_setall_f32(128.5f);
    // Four chroma samples from pixels 2c-1 .. 2c+7: deinterleaving loads give the even
    // samples, their right neighbours, and (one float earlier) their left neighbours.
    const auto chroma4 = [&](const float* p, int c) __attribute__((always_inline)) {
        cv::v_float32x4 even, right, left, unused;
        cv::v_load_deinterleave(p + 2 * c, even, right);
        cv::v_load_deinterleave(p + 2 * c - 1, left, unused);
        const cv::v_float32x4 v = cv::v_fma(left + right, vq, cv::v_fma(even, vh, vcoff));
        return cv::v_trunc(cv::v_min(cv::v_max(v, zero), cv::v_setall_f32(255.f)));
    };
    int c = 0;
    if (half > 0) {
        cb[0] = filtered(pb, 0);
        cr[0] = filtered(pr, 0);
        c = 1;
    }
    // The last chroma sample may need the repeated edge: leave it to the scalar tail.
#if defined(VSET_AVX2_KERNELS)
    if (wide && c < half) {
        const int first = c;
        c = avx2::encode_chroma(pb, first, half, kCScale, cb);
        avx2::encode_chroma(pr, first, half, kCScale, cr);
    }
#endif
    for (; c + 8 <= half - 1; c += 8) {
        cv::v_pack_u_store(cb + c, cv::v_pack(chroma4(pb, c), chroma4(pb, c + 4)));
        cv::v_pack_u_store(cr + c, cv::v_pack(chroma4(pr, c), chroma4(pr, c + 4)));
    }
    for (; c < half; ++c) {
        cb[c] = filtered(pb, c);
        cr[c] = filtered(pr, c);
    }
}

}  // namespace vset
