// Bilinear sampling of the backgrounds' textures: CV_16UC4 (R, G, B, unused; 65535 = 1.0), padded
// so that the texel right of and below any sampled one exists.
#pragma once

#include <cstddef>
#include <cstdint>

#include <opencv2/core/hal/intrin.hpp>

namespace vset::render {

// (R, G, B, unused) in [0, 1] at texel coordinates x, y >= 0 (texel centres at integers). The two
// texels of each texture row are 16 contiguous bytes, so one load per row feeds a 4-lane lerp.
inline cv::v_float32x4 bilinear_rgba16(const std::uint16_t* __restrict tex, std::size_t step, float x, float y) {
    const int ix = static_cast<int>(x);  // x, y >= 0: truncation is floor
    const int iy = static_cast<int>(y);
    const cv::v_float32x4 fx = cv::v_setall_f32(x - static_cast<float>(ix));
    const cv::v_float32x4 fy = cv::v_setall_f32(y - static_cast<float>(iy));
    const std::uint16_t* p0 = tex + static_cast<std::size_t>(iy) * step + 4 * static_cast<std::size_t>(ix);
    cv::v_uint32x4 a0, a1, b0, b1;
    cv::v_expand(cv::v_load(p0), a0, a1);
    cv::v_expand(cv::v_load(p0 + step), b0, b1);
    const cv::v_float32x4 fa0 = cv::v_cvt_f32(cv::v_reinterpret_as_s32(a0));
    const cv::v_float32x4 fa1 = cv::v_cvt_f32(cv::v_reinterpret_as_s32(a1));
    const cv::v_float32x4 fb0 = cv::v_cvt_f32(cv::v_reinterpret_as_s32(b0));
    const cv::v_float32x4 fb1 = cv::v_cvt_f32(cv::v_reinterpret_as_s32(b1));
    const cv::v_float32x4 top = cv::v_fma(fa1 - fa0, fx, fa0);
    const cv::v_float32x4 bot = cv::v_fma(fb1 - fb0, fx, fb0);
    return cv::v_fma(bot - top, fy, top) * cv::v_setall_f32(1.f / 65535.f);
}

// A row of `width` pixels, each `pixel(c)` an (R, G, B, unused) vector, into planar R, G, B rows:
// four pixels' vectors transpose into R, G, B vectors of four pixels.
// `first`: columns before it are left alone (a caller's wider kernel did them).
template <class Pixel>
inline void store_planar_row(int width, Pixel&& pixel, float* __restrict r, float* __restrict g, float* __restrict b,
                             int first = 0) {
    int c = first;
    for (; c + 4 <= width; c += 4) {
        cv::v_float32x4 p0 = pixel(c), p1 = pixel(c + 1), p2 = pixel(c + 2), p3 = pixel(c + 3);
        cv::v_float32x4 vr, vg, vb, unused;
        cv::v_transpose4x4(p0, p1, p2, p3, vr, vg, vb, unused);
        cv::v_store(r + c, vr);
        cv::v_store(g + c, vg);
        cv::v_store(b + c, vb);
    }
    for (; c < width; ++c) {
        float v[4];
        cv::v_store(v, pixel(c));
        r[c] = v[0];
        g[c] = v[1];
        b[c] = v[2];
    }
}

}  // namespace vset::render
