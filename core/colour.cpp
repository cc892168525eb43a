#include "core/colour.hpp"

#include <algorithm>
#include <cmath>

namespace vset {

namespace {

constexpr float kYScale = 219.f;  // limited range: Y' 16..235
constexpr float kCScale = 224.f;  // Cb, Cr 16..240 around 128

inline float clamp01(float v) {
    return std::min(1.f, std::max(0.f, v));
}
inline std::uint8_t to_u8(float v) {
    return static_cast<std::uint8_t>(std::clamp(v + 0.5f, 0.f, 255.f));
}

}  // namespace

float oetf_709(float l) {
    l = clamp01(l);
    return l < 0.018f ? 4.5f * l : 1.099f * std::pow(l, 0.45f) - 0.099f;
}

float inverse_oetf_709(float v) {
    v = clamp01(v);
    return v < 0.081f ? v / 4.5f : std::pow((v + 0.099f) / 1.099f, 1.f / 0.45f);
}

LumaCoefficients luma_coefficients(Matrix m) {
    return m == Matrix::bt709 ? LumaCoefficients{0.2126f, 0.0722f} : LumaCoefficients{0.299f, 0.114f};
}

void encode_ycbcr(Matrix m, const Rgb& p, std::uint8_t& y, float& cb, float& cr) {
    const auto k = luma_coefficients(m);
    const float yl = k.kr * p.r + (1.f - k.kr - k.kb) * p.g + k.kb * p.b;
    y = to_u8(16.f + kYScale * yl);
    cb = 128.f + kCScale * (p.b - yl) / (2.f * (1.f - k.kb));
    cr = 128.f + kCScale * (p.r - yl) / (2.f * (1.f - k.kr));
}

ColourCodec::ColourCodec(Matrix m) : matrix_(m), k_(luma_coefficients(m)) {
    for (std::size_t i = 0; i < to_linear_.size(); ++i) {
        to_linear_[i] = inverse_oetf_709(static_cast<float>(i) / 4095.f);
    }
    // Linear values are dense near black where the OETF is steep: index by sqrt(linear).
    for (std::size_t i = 0; i < to_signal_.size(); ++i) {
        const float s = static_cast<float>(i) / 4096.f;
        to_signal_[i] = oetf_709(s * s);
    }
}

float ColourCodec::signal_to_linear(float v) const {
    const float x = clamp01(v) * 4095.f;
    const int i = std::min(static_cast<int>(x), 4094);
    const float f = x - static_cast<float>(i);
    return to_linear_[i] + f * (to_linear_[i + 1] - to_linear_[i]);
}

float ColourCodec::linear_to_signal(float v) const {
    const float x = std::sqrt(clamp01(v)) * 4096.f;
    const int i = std::min(static_cast<int>(x), 4095);
    const float f = x - static_cast<float>(i);
    return to_signal_[i] + f * (to_signal_[i + 1] - to_signal_[i]);
}

Rgb ColourCodec::decode_pixel(std::uint8_t y, std::uint8_t cb, std::uint8_t cr) const {
    const float yl = (static_cast<float>(y) - 16.f) / kYScale;
    const float pb = (static_cast<float>(cb) - 128.f) / kCScale;
    const float pr = (static_cast<float>(cr) - 128.f) / kCScale;
    const float r = yl + 2.f * (1.f - k_.kr) * pr;
    const float b = yl + 2.f * (1.f - k_.kb) * pb;
    const float g = (yl - k_.kr * r - k_.kb * b) / (1.f - k_.kr - k_.kb);
    return Rgb{signal_to_linear(r), signal_to_linear(g), signal_to_linear(b)};
}

void ColourCodec::decode_row(const std::uint8_t* y, const std::uint8_t* cb, const std::uint8_t* cr, int width,
                             float* rgb) const {
    const int half = width / 2;
    const float kg = 1.f - k_.kr - k_.kb;
    for (int i = 0; i < width; ++i) {
        const int c = i / 2;
        float pb;
        float pr;
        if ((i & 1) == 0 || c + 1 >= half) {
            pb = static_cast<float>(cb[c]);
            pr = static_cast<float>(cr[c]);
        } else {
            // Odd sample: halfway between the co-sited chroma on its left and right.
            pb = 0.5f * (static_cast<float>(cb[c]) + static_cast<float>(cb[c + 1]));
            pr = 0.5f * (static_cast<float>(cr[c]) + static_cast<float>(cr[c + 1]));
        }
        const float yl = (static_cast<float>(y[i]) - 16.f) / kYScale;
        pb = (pb - 128.f) / kCScale;
        pr = (pr - 128.f) / kCScale;
        const float r = yl + 2.f * (1.f - k_.kr) * pr;
        const float b = yl + 2.f * (1.f - k_.kb) * pb;
        const float g = (yl - k_.kr * r - k_.kb * b) / kg;
        rgb[3 * i + 0] = signal_to_linear(r);
        rgb[3 * i + 1] = signal_to_linear(g);
        rgb[3 * i + 2] = signal_to_linear(b);
    }
}

void ColourCodec::encode_row(const float* rgb, int width, std::uint8_t* y, std::uint8_t* cb, std::uint8_t* cr) const {
    const int half = width / 2;
    // Chroma of each pixel first (non-linear), then filter onto the even positions.
    auto chroma_at = [&](int i, float& pb, float& pr) {
        i = std::clamp(i, 0, width - 1);
        const float r = linear_to_signal(rgb[3 * i + 0]);
        const float g = linear_to_signal(rgb[3 * i + 1]);
        const float b = linear_to_signal(rgb[3 * i + 2]);
        const float yl = k_.kr * r + (1.f - k_.kr - k_.kb) * g + k_.kb * b;
        pb = (b - yl) / (2.f * (1.f - k_.kb));
        pr = (r - yl) / (2.f * (1.f - k_.kr));
        return yl;
    };
    for (int c = 0; c < half; ++c) {
        float pb0, pr0, pbl, prl, pbr, prr;
        const float y0 = chroma_at(2 * c, pb0, pr0);
        chroma_at(2 * c - 1, pbl, prl);
        float pb1, pr1;
        const float y1 = chroma_at(2 * c + 1, pb1, pr1);
        pbr = pb1;
        prr = pr1;
        y[2 * c] = to_u8(16.f + kYScale * y0);
        y[2 * c + 1] = to_u8(16.f + kYScale * y1);
        cb[c] = to_u8(128.f + kCScale * (0.25f * pbl + 0.5f * pb0 + 0.25f * pbr));
        cr[c] = to_u8(128.f + kCScale * (0.25f * prl + 0.5f * pr0 + 0.25f * prr));
    }
}

}  // namespace vset
