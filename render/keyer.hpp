// Linear colour-difference keyer (the thesis's "linear keyer", Vlahos family) for a green backing.
//
// On linear RGB:
//   raw   = 1 - clamp(gain * (G - max(R, B)) / screen_level, 0, 1)
//   fg    = max(0, observed - (1 - raw) * backing)          premultiplied foreground
//   spill : G_fg -= spill * max(0, G_fg - max(R_fg, B_fg))   (spill = 1: G' = min(G, max(R, B)))
//   desat : fg -> fg + desaturation * (1 - raw) * (luma(fg) - fg)   edges lose colour with opacity
//   alpha = clamp((raw - black_clip) / (white_clip - black_clip), 0, 1), and fg is scaled by
//           alpha / raw so the unpremultiplied foreground colour is what the matte levels leave.
// screen_level is the backing's own G - max(R, B), so the configured backing keys to alpha 0.
// Alpha is exact for foreground colours with G = max(R, B) where the larger of R, B is the same
// channel as the backing's (greys always; cyans for the default backing, whose B > R). Colours
// with G < max(R, B) (skin, reds, blues) mixed with the screen read more opaque, as in every
// colour-difference keyer.
// KeyerSettings also configure the binary and clean-plate keyers (render/keyers.hpp), which share
// this file's per-pixel maths (namespace keying).
#pragma once

#include <algorithm>
#include <memory>
#include <string>

#include <opencv2/core/hal/intrin.hpp>

#include "config/reader.hpp"
#include "core/colour.hpp"
#include "core/video_format.hpp"
#include "render/key_over_avx2.hpp"
#include "tracking/grid_tracker.hpp"

namespace vset::render {

// Which keyer pulls the matte (render::make_keyer in render/keyers.hpp builds it).
enum class KeyerType {
    linear,       // LinearKeyer: soft edges, semi-transparency, spill suppression (the thesis's keyer)
    binary,       // BinaryKeyer: alpha 0 or 1 by the same colour difference (the cheap path, hard edges)
    clean_plate,  // CleanPlateKeyer: each pixel's colour difference over a clean plate's (IBK style)
};

// Smallest G - max(R, B) (linear) that still reads as green screen: the configured backing must
// have it, and a clean-plate pixel without it is replaced by the backing.
inline constexpr float kMinScreenLevel = 0.02f;

struct KeyerSettings {
    KeyerType type = KeyerType::linear;
    // Linear RGB of the evenly lit backing as the camera sees it: a typical chroma-key green at
    // normal exposure (R'G'B' about 0.26, 0.68, 0.30 on a BT.709 camera).
    Rgb backing{0.08f, 0.45f, 0.10f};
    float gain = 1.0f;          // > 1 also clears a darker (unevenly lit) screen, at the cost of edges
    float black_clip = 0.01f;   // raw alpha at or below this is fully transparent (8-bit screen noise)
    float white_clip = 1.0f;    // raw alpha at or above this is fully opaque
    float spill = 1.0f;         // 0: no spill suppression, 1: G' = min(G, max(R, B))
    float desaturation = 0.5f;  // strength of the edge desaturation (0: none)
    // Binary keyer: a pixel is screen (alpha 0) where gain * (G - max(R, B)) reaches this share of
    // the backing's screen level, opaque below. Matte levels (black/white clip) do not apply.
    float threshold = 0.5f;
    // Clean-plate keyer: shadow matte values below this are sensor noise (cored to 0; values
    // above twice it are kept exactly, a ramp between).
    float shadow_floor = 0.02f;
    // Clean-plate keyer: the plate's file (render/clean_plate_file.hpp); required for
    // type = "clean_plate", refused for the others.
    std::string clean_plate;
};

// The colour-difference maths on one value type (float, or 4 float lanes of cv::v_float32x4),
// branch-free, shared by LinearKeyer (one backing) and CleanPlateKeyer (a backing per pixel).
namespace keying {

inline float splat(float v, float) {
    return v;
}
inline cv::v_float32x4 splat(float v, const cv::v_float32x4&) {
    return cv::v_setall_f32(v);
}
inline float vmax(float a, float b) {
    return std::max(a, b);
}
inline float vmin(float a, float b) {
    return std::min(a, b);
}
inline cv::v_float32x4 vmax(const cv::v_float32x4& a, const cv::v_float32x4& b) {
    return cv::v_max(a, b);
}
inline cv::v_float32x4 vmin(const cv::v_float32x4& a, const cv::v_float32x4& b) {
    return cv::v_min(a, b);
}

// The settings in the form the per-pixel maths uses.
struct Terms {
    float white_clip;
    float inv_clip_range;  // 1 / (white_clip - black_clip)
    float spill;
    float desaturation;
    float kr;  // luma weights of the video matrix
    float kg;
    float kb;
};

// G -= spill * max(0, G - max(R, B)).
template <class V>
inline V suppress_spill(V fr, V fg, V fb, float spill) {
    return fg - splat(spill, fr) * vmax(splat(0.f, fr), fg - vmax(fr, fb));
}

// The linear keyer's formula (see the top of this file) against the backing (br, bg, bb), whose
// gain / screen level is `gain_over_level`. Returns alpha, writes the premultiplied foreground.
template <class V>
inline V colour_difference_key(V r, V g, V b, V br, V bg, V bb, V gain_over_level, const Terms& k, V& fr, V& fg,
                               V& fb) {
    const V zero = splat(0.f, r);
    const V one = splat(1.f, r);
    const V d = g - vmax(r, b);
    const V raw = one - vmin(one, vmax(zero, d * gain_over_level));
    const V t = one - raw;
    fr = vmax(zero, r - t * br);
    fg = vmax(zero, g - t * bg);
    fb = vmax(zero, b - t * bb);
    fg = suppress_spill(fr, fg, fb, k.spill);
    const V luma = splat(k.kr, r) * fr + splat(k.kg, r) * fg + splat(k.kb, r) * fb;
    const V s = splat(k.desaturation, r) * t;
    fr = fr + s * (luma - fr);
    fg = fg + s * (luma - fg);
    fb = fb + s * (luma - fb);
    // (raw - black_clip) / (white_clip - black_clip) measured from the white end, so that an opaque
    // pixel (raw 1) is exactly 1 and the screen (raw 0) exactly 0 after the clamp.
    const V alpha = one - vmin(one, vmax(zero, (splat(k.white_clip, r) - raw) * splat(k.inv_clip_range, r)));
    // Matte levels change opacity, not colour: rescale the premultiplied foreground.
    const V scale = alpha / vmax(raw, splat(1e-6f, r));
    fr = fr * scale;
    fg = fg * scale;
    fb = fb * scale;
    return alpha;
}

}  // namespace keying

// Throws std::invalid_argument naming the setting when `settings` are out of range (the checks
// keyer_settings_from reports as config errors).
void validate_keyer_settings(const KeyerSettings& settings);
// The settings in the form the per-pixel maths uses; `matrix` picks the luma weights.
keying::Terms key_terms(const KeyerSettings& settings, Matrix matrix);

// Reads [render.keyer]: type = "linear" | "binary" | "clean_plate", backing = [r, g, b] (linear,
// 0..1, with G - max(R, B) >= 0.02), gain, black_clip, white_clip, spill, desaturation,
// threshold (binary, (0, 1]), shadow_floor (clean plate, 0..0.5), clean_plate (the plate's
// file, as written: render_settings_from resolves it against the config's folder; required for
// and only for type = "clean_plate"). Calls finish() on the table.
KeyerSettings keyer_settings_from(config::Table& keyer);

class LinearKeyer {
public:
    // `matrix` picks the luma weights used for desaturation.
    explicit LinearKeyer(const KeyerSettings& settings, Matrix matrix = Matrix::bt709);

    // One pixel: linear (r, g, b) in, premultiplied foreground out; returns alpha in [0, 1].
    float key(float r, float g, float b, float& fr, float& fg, float& fb) const {
        return key_lanes(r, g, b, fr, fg, fb);
    }
    // Four pixels at once (the compositor's loop); the same formula as key().
    cv::v_float32x4 key(cv::v_float32x4 r, cv::v_float32x4 g, cv::v_float32x4 b, cv::v_float32x4& fr,
                        cv::v_float32x4& fg, cv::v_float32x4& fb) const {
        return key_lanes(r, g, b, fr, fg, fb);
    }

    // A row of `width` interleaved linear RGB pixels -> premultiplied foreground (interleaved)
    // and alpha.
    void key_row(const float* rgb, int width, float* fg_premult, float* alpha) const;
    // Alpha only, from planar linear R, G, B (RowCodec::decode's layout): the matte the grid
    // tracker uses to drop points on the talent.
    void alpha_planar(const float* r, const float* g, const float* b, int width, float* alpha) const;

    const KeyerSettings& settings() const { return settings_; }
    float screen_level() const { return screen_level_; }
    // The per-pixel constants of key(), for the compositor's AVX2 loops (render/key_over_avx2.hpp).
    avx2::KeyTerms avx2_terms() const {
        return {
            backing_.r,   backing_.g,          backing_.b, gain_over_screen_, terms_.white_clip, terms_.inv_clip_range,
            terms_.spill, terms_.desaturation, terms_.kr,  terms_.kg,         terms_.kb};
    }

private:
    template <class V>
    V key_lanes(V r, V g, V b, V& fr, V& fg, V& fb) const {
        using keying::splat;
        return keying::colour_difference_key(r, g, b, splat(backing_.r, r), splat(backing_.g, r), splat(backing_.b, r),
                                             splat(gain_over_screen_, r), terms_, fr, fg, fb);
    }

    KeyerSettings settings_;
    Rgb backing_;
    float screen_level_;
    float gain_over_screen_;
    keying::Terms terms_;
};

// The keyer as the grid tracker's matte (alpha_planar), sharing the keyer: the tracker masks
// points on the talent with exactly the matte the compositor keys with.
tracking::MatteFunction matte_function(std::shared_ptr<const LinearKeyer> keyer);

}  // namespace vset::render
