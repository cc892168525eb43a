// Colour: Y'CbCr (BT.709 / BT.601, limited range) to and from linear-light RGB.
//
// Linear light is where mixing is physical, so keying and compositing happen there. The transfer
// function is BT.709's camera OETF and its exact inverse, used identically by the simulator
// (which encodes) and the renderer (which decodes), so a round trip is exact up to 8-bit rounding.
// 4:2:2 chroma is co-sited with even luma samples: decoding interpolates the odd positions,
// encoding filters [1 2 1]/4 centred on the even positions.
#pragma once

#include <array>
#include <cstdint>

#include "core/video_format.hpp"

namespace vset {

struct Rgb {
    float r = 0.f;
    float g = 0.f;
    float b = 0.f;
};

// BT.709 OETF (scene linear -> non-linear signal) and its inverse, on [0, 1] (clamped).
float oetf_709(float linear);
float inverse_oetf_709(float signal);

struct LumaCoefficients {
    float kr;
    float kb;
};
LumaCoefficients luma_coefficients(Matrix m);

// One 8-bit limited-range pixel from a non-linear R'G'B' triple in [0, 1].
void encode_ycbcr(Matrix m, const Rgb& nonlinear, std::uint8_t& y, float& cb, float& cr);

// The reference codec: plain scalar code that states the maths once, readably. The per-field
// paths (compositor, simulator) use RowCodec (core/row_codec.hpp), which is tested against this.
class ColourCodec {
public:
    explicit ColourCodec(Matrix m);

    // Y'CbCr 4:2:2 row (width luma, width/2 chroma samples) -> linear RGB, 3 floats per pixel.
    void decode_row(const std::uint8_t* y, const std::uint8_t* cb, const std::uint8_t* cr, int width, float* rgb) const;
    // Linear RGB row -> Y'CbCr 4:2:2 (values outside [0, 1] are clamped).
    void encode_row(const float* rgb, int width, std::uint8_t* y, std::uint8_t* cb, std::uint8_t* cr) const;

    // Single-pixel helpers for tests and tools.
    Rgb decode_pixel(std::uint8_t y, std::uint8_t cb, std::uint8_t cr) const;
    Matrix matrix() const { return matrix_; }

private:
    Matrix matrix_;
    LumaCoefficients k_;
    std::array<float, 4096> to_linear_{};  // inverse OETF sampled on a 1/4095 grid of R'
    std::array<float, 4097> to_signal_{};  // OETF on a sqrt-spaced grid of linear values
    float linear_to_signal(float v) const;
    float signal_to_linear(float v) const;
};

}  // namespace vset
