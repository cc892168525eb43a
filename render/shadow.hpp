// Shadows by silhouette reprojection, in image space (thesis chapter 5, the image-based sets).
//
// The talent is a "video polygon": a rectangle standing on the floor (z = 0) at a configured
// position, facing the camera (its normal is the horizontal direction to the camera). Its
// silhouette (the matte) is cast onto the floor by a directional light and subtracted from the
// set as a negative light: background *= 1 - strength * shadow.
//
// Per field, from the camera: each matte pixel -> its point on the polygon (view ray meets the
// polygon's plane) -> along the light onto the floor -> into the camera image. Both maps are
// plane to plane, so the whole chain is one homography, composed exactly from the pinhole and the
// light, and the low-resolution matte is warped with cv::warpPerspective. Per shadow pixel a
// hard mask keeps what the polygon (not the rest of the frame) casts and what is in front of both
// cameras (a homography alone would mirror points behind the camera into the picture).
//
// Softness: the penumbra grows with the height of the talent point that casts it (0 at the
// contact line): sigma = min(max_sigma_m, softness * h) metres on the floor, made an isotropic
// image sigma by the local floor scale (the area-equivalent circle of the floor's foreshortening).
// A few pre-blurred levels of the hard shadow (sigmas 0, s, 2s, ... up to the field's largest;
// large ones blurred on an area-downsampled copy) are blended per pixel between the two levels
// bracketing the wanted sigma, with the weight that gives the blend exactly the wanted variance
// (the thesis's mip levels with a per-pixel lookup bias).
//
// One field of lag, by design: the shadow needs the whole matte before any row is composited, and
// the row-banded compositor keys and composites row by row in one pass, so the shadow of field n
// is cast from the matte of field n - 1 (one field, 17 or 20 ms, of talent motion; the geometry is
// exact: that matte is unprojected with the camera it was keyed with, the shadow projected with
// the current one).
//
// A light in (or near) the polygon's plane, straight overhead for instance, would collapse the
// flat polygon's shadow to a line at the feet; a real body has depth, so the shadow is never made
// thinner on the floor than the talent's depth_m (widened about the thin band's centre).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include <glm/vec2.hpp>
#include <glm/vec3.hpp>
#include <opencv2/core.hpp>

#include "config/reader.hpp"
#include "core/video_format.hpp"
#include "render/pipeline.hpp"
#include "render/shadow_settings.hpp"
#include "render/video_polygon.hpp"
#include "tracking/camera.hpp"

namespace vset::render {

// How the polygon casts its shadow for a camera at `camera_position`: floor point of polygon
// coordinates (s right of the centre line as the camera sees it, h above the floor)
//   F(s, h) = base + offset * normal + s * along + h * (shift_along * along + shift_normal * normal).
struct ShadowCaster {
    bool valid = false;    // false: the camera is (nearly) above the base centre, the polygon edge-on
    bool widened = false;  // the light is near the polygon's plane: the shadow was given depth_m
    glm::dvec3 base{0.0};
    glm::dvec3 along{0.0};   // horizontal, to the camera's right
    glm::dvec3 normal{0.0};  // horizontal, towards the camera
    double shift_along = 0.0;
    double shift_normal = 0.0;  // never below depth_m / height_m in magnitude
    double offset = 0.0;
};
ShadowCaster shadow_caster(const ShadowSettings& shadow, const TalentSettings& talent,
                           const glm::dvec3& camera_position);

struct ShadowStats {
    std::uint64_t fields = 0;              // begin_field calls
    std::uint64_t shadowed = 0;            // fields with some shadow in the picture
    std::uint64_t no_matte = 0;            // no previous matte yet (the first field)
    std::uint64_t skipped_edge_on = 0;     // the matte's camera in the polygon's plane: no homography
    std::uint64_t skipped_degenerate = 0;  // no finite homography (a camera on the floor, a bad field of view)
    std::uint64_t out_of_view = 0;         // the shadow lies behind the camera or off the picture
    std::uint64_t nothing_cast = 0;        // the matte is empty on the polygon, or what it casts is not in view
    std::uint64_t widened = 0;             // fields where the light was near the polygon's plane
};

class ShadowPass final : public RowPass {
public:
    // Throws std::invalid_argument naming the setting when one is out of range.
    ShadowPass(const ShadowSettings& shadow, const TalentSettings& talent, const VideoFormat& format);

    std::string_view name() const override { return "shadow"; }
    std::string describe() const override;
    std::unique_ptr<RowPass> at_quality(const QualityLevel& level) const override;

    // The matte the next begin_field casts: CV_8UC1 at the field raster, 255 = opaque, keyed with
    // the camera and parity of the last begin_field (before the first: those of the next one).
    // Reduced to the shadow's resolution at once (cv::resize INTER_AREA, by halvings), so the
    // caller's buffer may be overwritten afterwards. An empty matte clears it. Throws
    // std::invalid_argument for a matte of another size or type.
    void set_matte(const cv::Mat& matte_u8);
    // The same, with the camera and parity it was keyed with.
    void set_matte(const cv::Mat& matte_u8, const tracking::CameraState& keyed_with, int parity);

    // RowPass: casts the previous field's matte (set_matte, keyed with the last field's camera)
    // for this field's camera and parity.
    void begin_field(const tracking::CameraState& camera, int parity, const PreviousField& previous) override;
    // The same with the matte alone.
    void begin_field(const tracking::CameraState& camera, int parity, const cv::Mat& previous_matte);
    // Casts the matte set last for this field's camera and parity; with parity < 0 the parity
    // alternates from the format's first field.
    void begin_field(const tracking::CameraState& camera, int parity = -1);
    // Background row *= 1 - strength * shadow; a row without shadow returns at once. Thread-safe
    // (reads only what begin_field prepared).
    void run(const KeyedRow& row) const override;

    std::string status() const override;
    const ShadowStats& stats() const { return stats_; }
    const ShadowSettings& settings() const { return shadow_; }
    const TalentSettings& talent() const { return talent_; }
    // Whether the last begin_field left any shadow to apply.
    bool active() const { return active_; }
    // strength * shadow at the shadow's resolution (size low_res_size()), of the last field.
    const cv::Mat& low_res_shadow() const { return map_; }
    cv::Size low_res_size() const { return {raster_.low_w, raster_.low_h}; }
    // The level sigmas of the last field (low-resolution horizontal pixels), for reports.
    const std::vector<float>& level_sigmas() const { return level_sigmas_; }

private:
    struct RowTap {
        int j0 = 0;
        int j1 = 0;
        float wy = 0.f;
    };
    struct Span {
        int begin = 0;
        int end = 0;
    };

    // Fills hard_ and (as sigmas) pos_ over roi_ for this field's camera from the matte keyed
    // with `keyed`; false (and counted) when nothing is cast.
    bool cast(const tracking::CameraState& camera, int parity, const tracking::CameraState& keyed, int keyed_parity);
    void blur_level(float sigma_x, cv::Mat& dst);
    void combine();
    void upsample_rows();

    ShadowSettings shadow_;
    TalentSettings talent_;
    VideoFormat format_;
    ReducedRaster raster_;
    int margin_cap_x_ = 0;  // how far (low-res pixels) beyond the picture the hard shadow is cast
    int margin_cap_y_ = 0;

    // The matte of the previous field at low resolution, and what it was keyed with.
    cv::Mat matte_low_;              // CV_8UC1 (the last of halvings_ unless resolution is 1)
    std::vector<cv::Mat> halvings_;  // the matte halved once, twice, ...
    bool have_matte_ = false;
    bool matte_camera_known_ = false;
    tracking::CameraState matte_camera_;
    int matte_parity_ = 0;
    // The last field's camera and parity (the camera of the next set_matte).
    bool last_known_ = false;
    tracking::CameraState last_camera_;
    int last_parity_ = 0;
    int next_parity_ = 0;

    // Working area: low-res raster coordinates of roi_'s origin may be negative (cast beyond the
    // picture). Buffers are allocated at capacity once; the field uses views.
    cv::Rect roi_;
    cv::Mat warped_buf_, hard_buf_, pos_buf_, acc_buf_, level_buf_, coarse_a_buf_, coarse_b_buf_;
    cv::Mat hard_, pos_, acc_;
    float max_sigma_x_ = 0.f;           // largest wanted sigma in the roi, low-res horizontal pixels
    float sigma_y_per_x_ = 1.f;         // the vertical sigma for a horizontal one (pixel shape, field rows)
    float representative_sigma_ = 0.f;  // levels = 1: the shadow-weighted mean sigma
    std::vector<float> level_sigmas_;

    cv::Mat map_;  // CV_32FC1 low_h x low_w, strength * shadow; zero outside map_area_
    cv::Rect map_area_;
    cv::Mat rows_h_;                // CV_32FC1 low_h x width: map_ rows upsampled horizontally
    std::vector<Span> low_span_;    // per low-res row: full-res columns its shadow reaches (4-aligned)
    std::vector<Span> ready_span_;  // per low-res row: columns of rows_h_ that are valid
    std::vector<int> col_x0_;       // per field column: left tap, right tap, weight
    std::vector<int> col_x1_;
    std::vector<float> col_wx_;
    std::vector<int> reach_begin_;  // per low-res column: the field columns that read it
    std::vector<int> reach_end_;
    std::vector<RowTap> row_taps_;  // per field row
    bool active_ = false;
    float strength_ = 0.f;
    ShadowStats stats_;
};

// Several shadow modes at once (a scene's [shadow] modes, render/shadow_modes.hpp): one ShadowPass
// per mode, each casting the same matte with its own light and strength, applied in turn
// (background *= (1 - strength_1 shadow_1) (1 - strength_2 shadow_2) ...). Each mode costs a
// ShadowPass.
class ShadowModesPass final : public RowPass {
public:
    // Two or more modes; throws std::invalid_argument as ShadowPass does, naming the mode.
    ShadowModesPass(const std::vector<ShadowSettings>& modes, const TalentSettings& talent, const VideoFormat& format);

    std::string_view name() const override { return "shadow"; }
    // The first mode's (every mode sees the same fields and geometry).
    std::string status() const override;
    std::string describe() const override;
    std::unique_ptr<RowPass> at_quality(const QualityLevel& level) const override;
    void begin_field(const tracking::CameraState& camera, int parity, const PreviousField& previous) override;
    void run(const KeyedRow& row) const override;

    const std::vector<std::unique_ptr<ShadowPass>>& modes() const { return modes_; }

private:
    std::vector<std::unique_ptr<ShadowPass>> modes_;
    TalentSettings talent_;
    VideoFormat format_;
};

// ---- Reference and accuracy (tests and the accuracy bench; slow) ----------------------------

// The shadow (0..1, before strength) at every field pixel, computed directly: per pixel the view
// ray meets the floor, goes back along the (effective) light to the polygon and into the matte's
// camera (tracking::ray_direction and project_point, bilinear matte), and the hard shadow is then
// convolved per output pixel with its own Gaussian (sigma from the height of its polygon point and
// the floor scale by finite differences), truncated at 4 sigma. CV_32FC1, field raster.
cv::Mat reference_shadow(const ShadowSettings& shadow, const TalentSettings& talent, const VideoFormat& format,
                         const tracking::CameraState& camera, int parity, const cv::Mat& matte_u8);

struct ShadowError {
    double mean_abs = 0.0;  // over pixels where the reference or the pass has some shadow (> 0.002)
    double max_abs = 0.0;
    double rms = 0.0;
    long pixels = 0;
};

// The shadow the pass applies (1 - background after run() on a white background, strength forced
// to 1, the matte keyed with the same camera) against `reference` (reference_shadow's output).
ShadowError shadow_error(const ShadowSettings& shadow, const TalentSettings& talent, const VideoFormat& format,
                         const tracking::CameraState& camera, int parity, const cv::Mat& matte_u8,
                         const cv::Mat& reference);

}  // namespace vset::render
