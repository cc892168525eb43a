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
#pragma once

#include <algorithm>
#include <memory>

#include <opencv2/core/hal/intrin.hpp>

#include "config/reader.hpp"
#include "core/colour.hpp"
#include "core/video_format.hpp"
#include "tracking/grid_tracker.hpp"

namespace vset::render {

struct KeyerSettings {
    // Linear RGB of the evenly lit backing as the camera sees it: a typical chroma-key green at
    // normal exposure (R'G'B' about 0.26, 0.68, 0.30 on a BT.709 camera).
    Rgb backing{0.08f, 0.45f, 0.10f};
    float gain = 1.0f;          // > 1 also clears a darker (unevenly lit) screen, at the cost of edges
    float black_clip = 0.01f;   // raw alpha at or below this is fully transparent (8-bit screen noise)
    float white_clip = 1.0f;    // raw alpha at or above this is fully opaque
    float spill = 1.0f;         // 0: no spill suppression, 1: G' = min(G, max(R, B))
    float desaturation = 0.5f;  // strength of the edge desaturation (0: none)
};

// Reads [render.keyer]: backing = [r, g, b] (linear, 0..1, with G - max(R, B) >= 0.02), gain,
// black_clip, white_clip, spill, desaturation. Calls finish() on the table.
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

private:
    static float splat(float v, float) { return v; }
    static cv::v_float32x4 splat(float v, const cv::v_float32x4&) { return cv::v_setall_f32(v); }
    static float vmax(float a, float b) { return std::max(a, b); }
    static float vmin(float a, float b) { return std::min(a, b); }
    static cv::v_float32x4 vmax(const cv::v_float32x4& a, const cv::v_float32x4& b) { return cv::v_max(a, b); }
    static cv::v_float32x4 vmin(const cv::v_float32x4& a, const cv::v_float32x4& b) { return cv::v_min(a, b); }

    // The keyer on one value type (float, or 4 float lanes), branch-free.
    template <class V>
    V key_lanes(V r, V g, V b, V& fr, V& fg, V& fb) const {
        const V zero = splat(0.f, r);
        const V one = splat(1.f, r);
        const V d = g - vmax(r, b);
        const V raw = one - vmin(one, vmax(zero, d * splat(gain_over_screen_, r)));
        const V t = one - raw;
        fr = vmax(zero, r - t * splat(backing_.r, r));
        fg = vmax(zero, g - t * splat(backing_.g, r));
        fb = vmax(zero, b - t * splat(backing_.b, r));
        fg = fg - splat(spill_, r) * vmax(zero, fg - vmax(fr, fb));
        const V luma = splat(kr_, r) * fr + splat(kg_, r) * fg + splat(kb_, r) * fb;
        const V s = splat(desaturation_, r) * t;
        fr = fr + s * (luma - fr);
        fg = fg + s * (luma - fg);
        fb = fb + s * (luma - fb);
        const V alpha = vmin(one, vmax(zero, (raw - splat(black_clip_, r)) * splat(inv_clip_range_, r)));
        // Matte levels change opacity, not colour: rescale the premultiplied foreground.
        const V k = alpha / vmax(raw, splat(1e-6f, r));
        fr = fr * k;
        fg = fg * k;
        fb = fb * k;
        return alpha;
    }

    KeyerSettings settings_;
    Rgb backing_;
    float screen_level_;
    float gain_over_screen_;
    float black_clip_;
    float inv_clip_range_;
    float spill_;
    float desaturation_;
    float kr_;
    float kg_;
    float kb_;
};

// The keyer as the grid tracker's matte (alpha_planar), sharing the keyer: the tracker masks
// points on the talent with exactly the matte the compositor keys with.
tracking::MatteFunction matte_function(std::shared_ptr<const LinearKeyer> keyer);

}  // namespace vset::render
