// Occlusion of the live element by the set (thesis, "layer interactions": the live video is a
// textured polygon in the set, occlusion is decided per pixel by depth).
//
// The textured polygon: the video polygon (render/video_polygon.hpp), a plane standing on the
// floor at the talent's position facing the camera, with the live field as its texture. The set is
// rendered for the tracked camera, the camera that shot the live field, so that texture maps onto
// the picture pixel for pixel: the polygon adds nothing to the colour, its role is its depth.
// Per pixel that depth is the camera-space depth (metres along the optical axis, as
// Background::depth_row gives the set's) of the point where the pixel's view ray meets the
// polygon's plane: exact, 1 / depth is affine in the pixel coordinates (not a screen-space
// interpolation of the corners' depths).
//
// Where the talent is: everywhere on the polygon's plane, not only in its width_m x height_m
// rectangle. The rectangle is the talent's rough size for the shadow and the reflection; what the
// keyer keeps beyond it (an arm held out, a prop) is still the talent, standing there, and the
// garbage matte has already cut what is not on the screen. Where a view ray does not meet the
// plane in front of the camera the talent cannot be: the key there is left alone.
//
// The occluders: the set's own depth (KeyedRow::set_depth) when the background has geometry (the
// ray-traced glTF set), and the scene's [[occlusion.occluder]] quads, flat set pieces of a
// picture without depth (a panorama, a light field: the desk it shows) or added to a set with
// depth. A quad's depth per pixel is its own ray-plane intersection. The talent is hidden where an
// occluder is nearer than the polygon by more than bias_m (the talent's front is in front of the
// polygon), fully where it is nearer by more than bias_m + feather_m, linearly between; the
// foreground, alpha and the screen shadow (KeyedRow::shadow) are scaled by the visibility, so the
// set shows there. Several occluders: the least of the quads' visibilities, times the set's,
// which for hard edges is "the nearest wins". The quads' visibility is a matte at the field
// raster (filled by pixel centres, Gaussian feather_px, as the garbage matte:
// render/quad_raster.hpp); the set's depth is one sample per pixel, as the set's colour is, so
// its occlusion edges lie on the set's own edges.
//
// Pipeline order: after the garbage matte (what is not on the screen is not the talent), before
// the shadow and the reflection. Those cast the matte and foreground of the field before as the
// compositor composited it, so a hidden part of the talent casts no shadow and no reflection. A
// real hidden leg would cast one, but the shadow and reflection passes do not know the set's depth
// either: a shadow cast from the hidden leg onto the floor behind a desk would darken the desk's
// face in the picture. Leaving the hidden part out errs towards what the viewer sees.
//
// Left alone and counted: an unusable camera, and the polygon edge-on (the camera above the
// talent's position: VideoPolygon::valid false). A camera within bias_m of the plane is inside
// the talent: nothing is nearer than its front, nothing is hidden.
#pragma once

#include <algorithm>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "core/video_format.hpp"
#include "render/occlusion_settings.hpp"
#include "render/pipeline.hpp"
#include "render/quad_raster.hpp"
#include "render/shadow_settings.hpp"
#include "tracking/camera.hpp"

namespace vset::render {

struct OcclusionStats {
    std::uint64_t fields = 0;
    std::uint64_t unusable_camera = 0;  // no pinhole from the camera: the key was left alone
    std::uint64_t edge_on = 0;          // the polygon edge-on to the camera: the key was left alone
};

// The share of the talent that shows at a pixel where an occluder is at camera-space depth
// `occluder` and the polygon at `polygon` (metres): 1 where the occluder is not nearer than
// polygon - bias (or is not a surface in front of the camera: +inf, NaN, <= 0), 0 where it is
// nearer by more than feather more, linear between (feather 0: a step).
inline float occlusion_visibility(float occluder, float polygon, float bias, float feather) {
    const float gap = (polygon - bias) - occluder;  // how far the occluder is in front of the talent
    if (!(occluder > 0.f) || !(gap > 0.f)) {
        return 1.f;
    }
    return feather > 0.f ? std::max(0.f, 1.f - gap / feather) : 0.f;
}

// The reference the pass is judged by, written on its own: per field pixel the mean over rays x rays
// view rays (a regular grid over the pixel) of occlusion_visibility(nearest of `quads` along the
// ray, the polygon's plane along the ray), by ray-plane intersection in the world (a ray that
// does not meet the plane in front of the camera: visible). CV_32FC1 at the field raster; all 1
// when the camera is unusable or the polygon edge-on. Slow: for tests and the accuracy table.
cv::Mat reference_visibility(const OcclusionSettings& settings, const std::vector<ScreenQuad>& quads,
                             const TalentSettings& talent, const VideoFormat& format,
                             const tracking::CameraState& camera, int parity, int rays);

class OcclusionPass final : public RowPass {
public:
    // `set_has_depth`: the background gives its depth (Background::has_depth), the pass asks for
    // it. Throws std::invalid_argument naming the problem for a bad setting, an empty format, or
    // nothing to occlude with (no set depth and no occluder).
    OcclusionPass(const OcclusionSettings& settings, const TalentSettings& talent, const VideoFormat& format,
                  bool set_has_depth);

    std::string_view name() const override { return "occlusion"; }
    std::string describe() const override;
    void begin_field(const tracking::CameraState& camera, int parity, const PreviousField& previous) override;
    bool wants_set_depth() const override { return set_has_depth_; }
    void run(const KeyedRow& row) const override;

    // The field's occluder matte: CV_8UC1 at the field raster, 255 where the quads leave the talent
    // visible (all 255 without quads).
    const cv::Mat& occluder_matte() const { return matte_; }
    std::string status() const override;
    const OcclusionStats& stats() const { return stats_; }

private:
    // 1 / polygon depth at continuous field coordinates (x, y): inv_x x + inv_y y + inv_0.
    double inverse_depth(double x, double y) const { return inv_x_ * x + inv_y_ * y + inv_0_; }
    void clear_matte();

    OcclusionSettings settings_;
    TalentSettings talent_;
    VideoFormat format_;
    bool set_has_depth_ = false;
    std::vector<QuadPlane> occluders_;
    bool active_ = false;  // this field: a usable camera and polygon
    double inv_x_ = 0.0, inv_y_ = 0.0, inv_0_ = 0.0;
    cv::Mat matte_;
    cv::Rect dirty_;                      // where matte_ may differ from 255
    std::vector<std::uint8_t> row_open_;  // 1: the quads hide nothing on the row
    OcclusionStats stats_;
};

}  // namespace vset::render
