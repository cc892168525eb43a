// Colour matching of the live element to the set (thesis chapter 5) and the realism report
// against the thesis's perception thresholds (chapter 4).
//
// The thesis sets the live element's black and white points from references: what the camera
// sees of a black and a white patch, and what the set's renderer gives at the same references
// (diffuse black and white in the set, or the irradiance at the video polygon through the tone
// mapper). Per channel, on linear light, an affine map
//   out = set_black + (in - live_black) * (set_white - set_black) / (live_white - live_black)
// applied to the keyed PREMULTIPLIED foreground, where the black point scales with alpha:
//   fg' = alpha * set_black + (fg - alpha * live_black) * gain  =  gain * fg + alpha * offset
// (offset = set_black - gain * live_black), so a transparent pixel stays transparent and an opaque
// one maps exactly as its unpremultiplied colour would. One map for the whole video polygon: the
// thesis assumes it is lit evenly.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <glm/vec3.hpp>
#include <opencv2/core.hpp>
#include <opencv2/core/hal/intrin.hpp>

#include "core/colour.hpp"
#include "core/image.hpp"
#include "core/row_codec.hpp"

namespace vset::render {

// Linear RGB. live_*: the camera's view of the black and white reference patches (measured or
// entered); set_*: the set renderer's value at the same references.
struct ColourReferences {
    Rgb live_black;
    Rgb live_white;
    Rgb set_black;
    Rgb set_white;
};

// [colour] white_point: where the white reference is, to measure it every field
// (render/colour_match_pass.hpp).
struct ColourProbe {
    glm::dvec3 point{0.0};  // world, metres: the white card in the studio, the set's white there
    double radius_m = 0.1;  // the square measured: the sphere of this radius around it, as seen
    bool adapt = false;     // the measured whites also set the map's white references
};

// The smallest white - black difference a channel may have (linear; about one 8-bit code near
// black): below it the gain is meaningless and an inverted pair would mirror the picture.
inline constexpr float kMinReferenceRange = 1e-3f;

// Why a set of references cannot define a map. No allocation: a per-field measurement that fails
// is counted, not described in a new string (message() is for the config path).
struct ReferenceCheck {
    enum class Fault : std::uint8_t { none, not_finite, negative, range_too_small };
    Fault fault = Fault::none;
    const char* reference = "";  // "live_black", "live_white", "set_black", "set_white"
    const char* channel = "";    // "r", "g", "b"

    bool ok() const { return fault == Fault::none; }
    // E.g. "colour references: live_white.g must exceed live_black.g by more than 0.001 (white 0.5,
    // black 0.5: black point = white point)".
    std::string message(const ColourReferences& refs) const;
};
ReferenceCheck check_references(const ColourReferences& refs);

class ColourMatch {
public:
    // The identity (live references = set references = black (0,0,0) and white (1,1,1)).
    ColourMatch();
    // Throws std::invalid_argument naming the reference and channel when check_references fails.
    explicit ColourMatch(const ColourReferences& refs);
    // The runtime path: no throw; on failure `why` (when given) says what was wrong.
    static std::optional<ColourMatch> try_make(const ColourReferences& refs, ReferenceCheck* why = nullptr);

    const ColourReferences& references() const { return refs_; }
    Rgb gain() const { return {gain_[0], gain_[1], gain_[2]}; }
    Rgb offset() const { return {offset_[0], offset_[1], offset_[2]}; }

    // Premultiplied rows in place: r, g, b (the keyed foreground) and its alpha, `width` pixels.
    // Below the live black point the result clamps to 0 (a premultiplied colour cannot be
    // negative, and the composite must not subtract from the set); above white it is not clamped.
    void apply(float* r, float* g, float* b, const float* alpha, int width) const;
    // Four pixels, for callers that fuse matching into their own loop (the compositor's over4).
    void apply(cv::v_float32x4& r, cv::v_float32x4& g, cv::v_float32x4& b, const cv::v_float32x4& alpha) const {
        const cv::v_float32x4 zero = cv::v_setzero_f32();
        r = cv::v_max(zero, cv::v_fma(r, cv::v_setall_f32(gain_[0]), alpha * cv::v_setall_f32(offset_[0])));
        g = cv::v_max(zero, cv::v_fma(g, cv::v_setall_f32(gain_[1]), alpha * cv::v_setall_f32(offset_[1])));
        b = cv::v_max(zero, cv::v_fma(b, cv::v_setall_f32(gain_[2]), alpha * cv::v_setall_f32(offset_[2])));
    }
    // One opaque (unpremultiplied) colour, e.g. the measured live white for the realism report.
    Rgb map(const Rgb& colour) const;

private:
    ColourReferences refs_;
    float gain_[3];
    float offset_[3];
};

// ---- Measuring a reference patch ----------------------------------------------------------------

struct PatchMeterSettings {
    float clip_low = 0.f;               // a channel at or below this is crushed (decoded black clamps to 0)
    float clip_high = 0.995f;           // at or above this it is clipped (only code 235 decodes this high)
    double max_clipped_fraction = 0.5;  // more clipped pixels than this: the patch does not measure
    double trim = 0.1;                  // trimmed mean: this share dropped at each end, per channel
};

struct PatchMeasurement {
    Rgb value;                      // per-channel trimmed mean, linear
    int pixels = 0;                 // pixels in the region
    double clipped_fraction = 0.0;  // share with a channel clipped or crushed, or not finite
    bool valid = false;
    const char* problem = "";  // why not valid: "empty region", "region outside the image", ...
};

// Robust mean of a rectangle: per channel, a trimmed mean (sub-code accurate on quantised video,
// unlike a median, yet a few specular or dead pixels do not move it). Non-finite samples are left
// out of the mean and count as clipped. Scratch grows to the largest patch and is reused, so a
// warm meter allocates nothing.
class PatchMeter {
public:
    explicit PatchMeter(const PatchMeterSettings& settings = {});

    // Interleaved linear RGB, CV_32FC3.
    PatchMeasurement measure(const cv::Mat& rgb, const cv::Rect& region);
    // Row-planar linear RGB, CV_32FC1 of rows x 3*width (each row: width R, width G, width B),
    // the layout of Panorama::render_planar and the compositor's background.
    PatchMeasurement measure_planar(const cv::Mat& planar, const cv::Rect& region);
    // A live 4:2:2 field, decoded with `codec` (only the region's columns, even-aligned).
    PatchMeasurement measure(const Image422& image, const RowCodec& codec, const cv::Rect& region);

    const PatchMeterSettings& settings() const { return settings_; }

private:
    PatchMeasurement begin(const cv::Rect& region, int cols, int rows);
    void add(float r, float g, float b);
    PatchMeasurement finish(PatchMeasurement m);

    PatchMeterSettings settings_;
    std::vector<float> samples_[3];  // finite samples per channel
    std::vector<float> decoded_;     // 3 decoded rows (4:2:2 path)
    int clipped_ = 0;
};

// The per-field path: references measured every field; a degenerate set keeps the previous map
// and is counted by reason.
class FieldColourMatch {
public:
    explicit FieldColourMatch(const ColourMatch& initial = {}) : match_(initial) {}

    // Adopts `measured` when sound; otherwise keeps the current map. Returns whether adopted.
    bool update(const ColourReferences& measured);
    // Live patches measured this field, the set's references unchanged. An invalid measurement
    // (outside the image, clipped) is counted as unmeasured and keeps the map.
    bool update_live(const PatchMeasurement& black, const PatchMeasurement& white);

    const ColourMatch& match() const { return match_; }
    std::uint64_t accepted() const { return accepted_; }
    std::uint64_t rejected_degenerate() const { return rejected_degenerate_; }
    std::uint64_t rejected_unmeasured() const { return rejected_unmeasured_; }
    const ReferenceCheck& last_rejection() const { return last_rejection_; }

private:
    ColourMatch match_;
    std::uint64_t accepted_ = 0;
    std::uint64_t rejected_degenerate_ = 0;
    std::uint64_t rejected_unmeasured_ = 0;
    ReferenceCheck last_rejection_;
};

// ---- Realism against the thesis's detection thresholds ------------------------------------------

// Thesis chapter 4 (2AFC, 46 observers; the people scene, the more sensitive one). Mired
// differences are roughly perceptually uniform along the Planckian locus, so the thresholds
// measured around 3200 K are applied as mired shifts at any white.
inline constexpr double kBrighterDetectable = 0.039;                          // +3.9 % luminance
inline constexpr double kDarkerDetectable = 0.117;                            // -11.7 % luminance
inline constexpr double kBlueShiftDetectableMired = 1e6 / 3200 - 1e6 / 3328;  // 12.02 mired
inline constexpr double kRedShiftDetectableMired = 1e6 / 2972 - 1e6 / 3200;   // 23.97 mired

// McCamy's formula is fitted for about 2000 to 12500 K.
inline constexpr double kCctMinK = 2000.0;
inline constexpr double kCctMaxK = 12500.0;

struct Chromaticity {
    double x = 0.0;
    double y = 0.0;
};

struct CctEstimate {
    double kelvin = 0.0;      // McCamy's estimate, clamped to [kCctMinK, kCctMaxK]
    double duv = 0.0;         // signed distance from the Planckian locus in CIE 1960 uv (+ above: greener)
    bool in_range = false;    // McCamy's value inside [kCctMinK, kCctMaxK] (false: clamped, or no chromaticity)
    bool near_locus = false;  // |duv| <= kMaxCctDuv: a correlated colour temperature means something
    bool reliable() const { return in_range && near_locus; }
};

// CIE 15: a CCT is not meaningful further than 0.05 in uv from the Planckian locus (a pure
// primary has a McCamy "temperature", but it is no white).
inline constexpr double kMaxCctDuv = 0.05;

// CIE 1931 xy of linear BT.709/sRGB (D65) RGB; false when X + Y + Z is not positive and finite.
bool chromaticity_of(const Rgb& linear, Chromaticity& xy);
// Ohno's distance from the Planckian locus (LEUKOS 10(1), 2014), in CIE 1960 uv.
double planckian_duv(const Chromaticity& xy);
// McCamy's correlated colour temperature of a chromaticity (with its Duv), and of a linear RGB white.
CctEstimate mccamy_cct(const Chromaticity& xy);
CctEstimate correlated_colour_temperature(const Rgb& linear);

struct RealismReport {
    double intensity_ratio = 0.0;          // luminance(live) / luminance(set)
    double intensity_error_percent = 0.0;  // (ratio - 1) * 100: + brighter, - darker
    double mired_shift = 0.0;              // 1e6/cct_live - 1e6/cct_set: + toward red, - toward blue
    double cct_live_k = 0.0;
    double cct_set_k = 0.0;
    bool intensity_detectable = false;
    bool chromaticity_detectable = false;
    double duv_shift = 0.0;     // duv(live) - duv(set): a green (+) / magenta (-) tint, not judged
    bool cct_reliable = false;  // both whites' CCTs reliable (in McCamy's range, near the locus)
    bool valid = false;         // both whites have a positive, finite luminance (else nothing is judged)
};

// How far the live element's white (after matching) is from the set's, judged against the
// thesis's thresholds: intensity by BT.709 luminance, chromaticity by the mired shift between the
// two whites' correlated colour temperatures.
RealismReport realism(const Rgb& live_white_after_match, const Rgb& set_white);

}  // namespace vset::render
