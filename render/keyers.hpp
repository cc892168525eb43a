// The keyers behind one row interface, so a compositor can hold any of them:
//   linear      : LinearKeyer (render/keyer.hpp) through a wrapper; soft edges, the thesis's keyer.
//   binary      : alpha 0 or 1 by the linear keyer's colour difference against a threshold; the
//                 thesis's cheap path (hard edges).
//   clean_plate : an image-based (IBK-style) keyer: the colour difference of each pixel over that of a
//                 clean plate of the empty screen, which cancels uneven screen lighting; with a
//                 shadow matte for shadows the talent casts on the screen.
//
// Rows are planar linear R, G, B, as RowCodec::decode produces them; out come the premultiplied
// foreground (planar), alpha and, for the clean-plate keyer, the shadow matte. The composite over a
// set is  out = fg + (1 - alpha) * (1 - shadow) * set.
// Black and greys, super-white (> 1) ones too, have no colour difference: every keyer takes them
// for foreground (alpha 1, the pixel passed through unclamped; the encoder clamps it).
//
// Every pixel loop is branch-free, four pixels at a time on cv::v_float32x4 with a scalar tail
// that computes the same formula.
#pragma once

#include <cstdint>
#include <memory>
#include <span>

#include <opencv2/core.hpp>

#include "core/image.hpp"
#include "core/row_codec.hpp"
#include "core/video_format.hpp"
#include "render/keyer.hpp"

namespace vset::render {

class Keyer {
public:
    virtual ~Keyer() = default;

    virtual KeyerType type() const = 0;
    // Whether key_planar_row writes a shadow matte that can be non-zero (the clean-plate keyer).
    virtual bool has_shadow_matte() const { return false; }

    // Keys row `field_row` of a field of `parity` (0: top field or progressive, anything else:
    // bottom field): planar linear R, G, B of `width` pixels in; premultiplied foreground
    // (fg_r, fg_g, fg_b), alpha in [0, 1] and, when `shadow` is not null, the shadow matte in
    // [0, 1] out (0 from keyers without one); no row may overlap another. The position matters
    // only to the clean-plate keyer, which throws std::invalid_argument for a row or width outside
    // its plate.
    virtual void key_planar_row(int parity, int field_row, const float* r, const float* g, const float* b, int width,
                                float* fg_r, float* fg_g, float* fg_b, float* alpha, float* shadow) const = 0;
};

// The linear keyer behind the row interface (LinearKeyer itself stays a plain value type, so the
// compositor can keep a copy of it in registers).
class LinearRowKeyer final : public Keyer {
public:
    explicit LinearRowKeyer(const KeyerSettings& settings, Matrix matrix = Matrix::bt709) : keyer_(settings, matrix) {}
    explicit LinearRowKeyer(const LinearKeyer& keyer) : keyer_(keyer) {}

    KeyerType type() const override { return KeyerType::linear; }
    void key_planar_row(int parity, int field_row, const float* r, const float* g, const float* b, int width,
                        float* fg_r, float* fg_g, float* fg_b, float* alpha, float* shadow) const override;
    const LinearKeyer& keyer() const { return keyer_; }

private:
    LinearKeyer keyer_;
};

// Binary chroma key: with d = G - max(R, B) (linear), a pixel is screen (alpha 0, foreground 0)
// where gain * d >= threshold * screen_level, and opaque (alpha 1) below; an opaque pixel's
// foreground is the pixel itself (negative values clamped to 0) with the linear keyer's spill
// suppression. No desaturation (no pixel is partly transparent) and no matte levels. Black and
// super-white greys have d = 0: opaque.
class BinaryKeyer final : public Keyer {
public:
    explicit BinaryKeyer(const KeyerSettings& settings, Matrix matrix = Matrix::bt709);

    // One pixel, or four lanes; the same formula as the rows.
    float key(float r, float g, float b, float& fr, float& fg, float& fb) const {
        return key_lanes(r, g, b, fr, fg, fb);
    }
    cv::v_float32x4 key(cv::v_float32x4 r, cv::v_float32x4 g, cv::v_float32x4 b, cv::v_float32x4& fr,
                        cv::v_float32x4& fg, cv::v_float32x4& fb) const {
        return key_lanes(r, g, b, fr, fg, fb);
    }

    KeyerType type() const override { return KeyerType::binary; }
    void key_planar_row(int parity, int field_row, const float* r, const float* g, const float* b, int width,
                        float* fg_r, float* fg_g, float* fg_b, float* alpha, float* shadow) const override;

    const KeyerSettings& settings() const { return settings_; }
    // The colour difference at and above which a pixel is screen: threshold * screen_level / gain.
    float cut() const { return cut_; }

private:
    static float opaque(float d, float cut) { return d < cut ? 1.f : 0.f; }
    static cv::v_float32x4 opaque(const cv::v_float32x4& d, float cut) {
        return cv::v_select(d < cv::v_setall_f32(cut), cv::v_setall_f32(1.f), cv::v_setall_f32(0.f));
    }

    template <class V>
    V key_lanes(V r, V g, V b, V& fr, V& fg, V& fb) const {
        using keying::splat;
        using keying::vmax;
        const V alpha = opaque(g - vmax(r, b), cut_);
        const V zero = splat(0.f, r);
        fr = vmax(zero, r);
        fg = vmax(zero, g);
        fb = vmax(zero, b);
        fg = keying::suppress_spill(fr, fg, fb, spill_);
        fr = fr * alpha;
        fg = fg * alpha;
        fb = fb * alpha;
        return alpha;
    }

    KeyerSettings settings_;
    float cut_;
    float spill_;
};

// The empty screen as the camera sees it: linear RGB, CV_32FC3 (R, G, B interleaved), one image
// per field parity at the field raster (width x field rows). An empty `odd` means `even` serves
// both parities (progressive formats, or a plate captured from one field).
struct CleanPlate {
    cv::Mat even;
    cv::Mat odd;
};

// Averages captured fields of the empty screen (sensor noise falls with the square root of their
// number) into a clean plate, decoding each with RowCodec as the compositor does. Fields of
// parity 0 make `even`, the others `odd`; when only one parity is given it makes `even` and `odd`
// is left empty (it serves both). Throws std::invalid_argument for no fields or fields of
// different sizes.
CleanPlate clean_plate_from_fields(std::span<const VideoField> fields, Matrix matrix);

// Image-based keyer. Per pixel, with C the plate pixel and d(X) = X.g - max(X.r, X.b):
//   raw    = 1 - clamp(gain * d(pixel) / d(C), 0, 1)
//   fg     = max(0, pixel - (1 - raw) * C), then the linear keyer's spill suppression,
//            desaturation and matte levels (black/white clip), exactly as LinearKeyer with the
//            backing replaced by C.
//   shadow = clamp(1 - Y / ((1 - alpha) * Y(C)), 0, 1), Y the luminance (the matrix's luma weights
//            on linear light). On the screen (alpha 0) this is 1 - Y / Y(C): how much darker than
//            the plate the screen is. Where alpha > 0 the keyer already took part of the darkening
//            as opacity, and the shadow is the part it did not, so that
//            fg + (1 - alpha) * (1 - shadow) * C reproduces a shadowed screen at any gain. Values
//            below shadow_floor are cored to 0 (noise), a ramp to 2 * shadow_floor keeps it
//            continuous, values above are exact.
// A shadow reads like a semi-transparent black foreground (they are the same light): the keyer
// takes the darkening as opacity down to 1 / gain of the plate, so at gain 1 a shadow shows as
// alpha (the linear keyer's behaviour) and the shadow matte stays 0; with gain g, shadows down to
// 1 / g of the plate key clear and land in the shadow matte, deeper ones are split between the two.
// A plate pixel whose own colour difference is below kMinScreenLevel (not screen: a light stand, a
// dead pixel, a NaN) would divide by about 0: the configured backing is used for it instead, and
// such pixels are counted (substituted_pixels()).
// A plate holds for one camera position, orientation and zoom (the screen's lighting varies with
// the view): a locked-off camera, or a plate made for the camera's current view.
class CleanPlateKeyer final : public Keyer {
public:
    // Throws std::invalid_argument for bad settings, an empty plate, a plate that is not CV_32FC3 or
    // an odd plate of a different size.
    CleanPlateKeyer(const KeyerSettings& settings, Matrix matrix, const CleanPlate& plate);

    KeyerType type() const override { return KeyerType::clean_plate; }
    bool has_shadow_matte() const override { return true; }
    void key_planar_row(int parity, int field_row, const float* r, const float* g, const float* b, int width,
                        float* fg_r, float* fg_g, float* fg_b, float* alpha, float* shadow) const override;

    const KeyerSettings& settings() const { return settings_; }
    int width() const { return width_; }
    int rows() const { return rows_; }
    // Plate pixels (both parities) that were not screen-like and were replaced by the backing.
    std::int64_t substituted_pixels() const { return substituted_; }

private:
    const float* plate_row(int parity, int field_row) const;

    KeyerSettings settings_;
    keying::Terms terms_;
    float shadow_floor_;
    float inv_shadow_floor_;
    int width_ = 0;
    int rows_ = 0;
    // Per parity, CV_32FC1, a row of 4 planes per plate row: R, G, B of the plate (after
    // substitution), then gain / d(C). [1] is empty when one plate serves both parities.
    cv::Mat planes_[2];
    std::int64_t substituted_ = 0;
};

// Builds the keyer `settings.type` names. `clean_plate` is needed (and only read) for
// KeyerType::clean_plate; throws std::invalid_argument when it is missing or bad.
std::unique_ptr<Keyer> make_keyer(const KeyerSettings& settings, Matrix matrix,
                                  const CleanPlate* clean_plate = nullptr);

// Keys a whole field (tools, tests, the accuracy bench; the compositor keys its own bands): decodes
// each row with `codec` and writes alpha (CV_32FC1), the premultiplied foreground (CV_32FC3, the
// layout of SyntheticCamera's ground truth) and, if given, the shadow matte (CV_32FC1), each
// reallocated only on a size change. Single-threaded.
void key_field(const Keyer& keyer, const RowCodec& codec, const VideoField& field, cv::Mat& alpha, cv::Mat& foreground,
               cv::Mat* shadow = nullptr);

}  // namespace vset::render
