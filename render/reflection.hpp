// Reflections on the floor, in image space (issue 6, the image-based sets): the keyed live
// element mirrored in a glossy floor in front of the talent, at partial opacity.
//
// The talent is the video polygon (render/video_polygon.hpp) standing on the floor z = 0. The
// camera sees, where its view ray meets the reflective floor, the mirror image of the polygon
// through the floor plane: output pixel -> the mirrored polygon (s, h) -> the polygon point
// (s, h) -> the image of that point in the camera that keyed it. Each map is plane to plane, so
// the chain is one homography per field, composed exactly from the two pinholes; the keyed
// foreground and alpha, reduced to the reflection's resolution where the polygon is, are warped
// with cv::warpPerspective. Per reflection pixel a mask keeps what the polygon (not the rest of the
// frame) mirrors, in front of both cameras (a homography alone would mirror points behind the
// camera into the picture) and on the reflective part of the floor (extent_m: a limit on the
// height h of the mirrored point, h (d - extent) <= extent z for a camera at height z and
// horizontal distance d in front of the polygon). The mirrored points are below the floor, so
// the reflection is never seen above the horizon.
//
// Blend into the set behind the talent, premultiplied: bg = bg (1 - k a) + k fg with
// k = opacity * (1 - h / fade_m). blur_px (the floor's roughness) is one Gaussian on the reduced
// warp; the reduced map is upsampled bilinearly (horizontally in begin_field, vertically per row).
//
// One field of lag, by design, as the shadow: the reflection needs the foreground and alpha of
// points elsewhere in the same field, and the row-banded compositor keys and composites row by
// row, so the reflection of field n mirrors the foreground of field n - 1 (PreviousField, as the
// compositor composited it: after every pass, colour matched); the geometry is exact: that
// foreground is unprojected with the camera it was keyed with and projected with the current one.
//
// Pipeline order: after the shadow (the shadow takes the scene's light off the floor; the
// mirrored talent is the talent's own light and must not be darkened by it), before colour_match
// (which works on this field's foreground, not the set).
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "core/video_format.hpp"
#include "render/pipeline.hpp"
#include "render/reflection_settings.hpp"
#include "render/shadow_settings.hpp"
#include "render/video_polygon.hpp"
#include "tracking/camera.hpp"

namespace vset::render {

// This field's continuous field pixel coordinates (x, y; pixel centres at + 0.5) -> those of the
// keyed field, through the floor mirror: the polygon faces the keyed camera. Empty when there is
// no such map (a camera at or below the floor, the polygon edge-on, a degenerate pinhole).
std::optional<cv::Matx33d> reflection_homography(const TalentSettings& talent, const VideoFormat& format,
                                                 const tracking::CameraState& camera, int parity,
                                                 const tracking::CameraState& keyed, int keyed_parity);

struct ReflectionStats {
    std::uint64_t fields = 0;               // begin_field calls
    std::uint64_t reflected = 0;            // fields with some reflection in the picture
    std::uint64_t no_foreground = 0;        // no previous foreground yet (the first field)
    std::uint64_t skipped_below_floor = 0;  // the camera at or below the floor: it sees no reflection
    std::uint64_t skipped_edge_on = 0;      // the polygon edge-on to the keyed camera, or this camera behind it
    std::uint64_t skipped_degenerate = 0;   // no finite homography (a bad field of view)
    std::uint64_t out_of_view = 0;          // the mirror image lies behind the camera or off the picture
    std::uint64_t nothing_reflected = 0;    // the foreground is transparent where it is mirrored
};

class ReflectionPass final : public RowPass {
public:
    // Throws std::invalid_argument naming the setting when one is out of range.
    ReflectionPass(const ReflectionSettings& reflection, const TalentSettings& talent, const VideoFormat& format);

    std::string_view name() const override { return "reflection"; }
    std::string describe() const override;
    std::unique_ptr<RowPass> at_quality(const QualityLevel& level) const override;
    int previous_foreground_step() const override { return settings_.resolution; }

    // The foreground the next begin_field mirrors: CV_32FC4 premultiplied (r, g, b, a) of field
    // rows x ceil(width / step) (PreviousField::foreground), keyed with the camera and parity of
    // the last begin_field (before the first: those of the next one). Kept as a header, not
    // copied: begin_field reduces the rows of the part the mirror image needs, so the caller must
    // not write it before then. An empty one clears it. Throws std::invalid_argument for another
    // size, type or step.
    void set_foreground(const cv::Mat& foreground, int step);
    // The same, with the camera and parity it was keyed with.
    void set_foreground(const cv::Mat& foreground, int step, const tracking::CameraState& keyed_with, int parity);

    // RowPass: mirrors the previous field's foreground for this field's camera and parity.
    void begin_field(const tracking::CameraState& camera, int parity, const PreviousField& previous) override;
    // Mirrors the foreground set last; with parity < 0 the parity alternates from the first field.
    void begin_field(const tracking::CameraState& camera, int parity = -1);
    // bg = bg (1 - k a) + k fg on the row; a row without reflection returns at once. Thread-safe.
    void run(const KeyedRow& row) const override;

    std::string status() const override;
    const ReflectionStats& stats() const { return stats_; }
    const ReflectionSettings& settings() const { return settings_; }
    bool active() const { return active_; }
    // k fg and k a at the reflection's resolution (CV_32FC4, low_res_size()), of the last field.
    const cv::Mat& low_res_reflection() const { return map_; }
    cv::Size low_res_size() const { return {raster_.low_w, raster_.low_h}; }

private:
    bool reflect(const tracking::CameraState& camera, int parity, const tracking::CameraState& keyed, int keyed_parity);
    void reduce_source(const cv::Rect& window);
    void upsample_rows();

    ReflectionSettings settings_;
    TalentSettings talent_;
    VideoFormat format_;
    ReducedRaster raster_;
    int margin_cap_x_ = 0;  // how far (low-res pixels) beyond the picture the reflection is warped (the blur)
    int margin_cap_y_ = 0;

    // The previous field's foreground as given (a header), and reduced: field columns /
    // source_step_, field rows / resolution (box means), only where the polygon is.
    cv::Mat pending_;
    cv::Mat source_;
    int source_step_ = 0;
    bool have_source_ = false;
    bool source_camera_known_ = false;
    tracking::CameraState source_camera_;
    int source_parity_ = 0;
    bool last_known_ = false;
    tracking::CameraState last_camera_;
    int last_parity_ = 0;
    int next_parity_ = 0;

    cv::Mat warped_buf_, blurred_buf_;  // CV_32FC4 at capacity (the picture and the margins)
    cv::Mat map_;                       // CV_32FC4 low_h x low_w; zero outside map_area_
    cv::Rect map_area_;
    // CV_32FC4 low_h x width: map_ rows upsampled horizontally (map_area_'s rows, the span's
    // columns; zero elsewhere).
    cv::Mat rows_h_;
    int span_begin_ = 0;  // field columns the reflection reaches (4-aligned)
    int span_end_ = 0;
    std::vector<LinearTap> col_taps_;  // per field column
    std::vector<LinearTap> row_taps_;  // per field row
    bool active_ = false;
    ReflectionStats stats_;
};

// The foreground and alpha as the compositor keeps them for the next field (PreviousField): from
// a premultiplied CV_32FC3 foreground and a CV_32FC1 alpha at the field raster (the simulator's
// ground truth), at `step`.
cv::Mat pack_foreground(const cv::Mat& foreground, const cv::Mat& alpha, int step);

// ---- Reference and accuracy (tests and the accuracy bench; slow) ----------------------------

// The reflection (k fg, k a; CV_32FC4 at the field raster) computed per pixel: the view ray meets
// the floor (inside the reflective region), is mirrored, meets the polygon (facing `keyed`) and
// is projected into the keyed camera (tracking::ray_direction and project_point), where the
// full-resolution `foreground` (CV_32FC3 premultiplied) and `alpha` (CV_32FC1) are sampled
// bilinearly; then blurred with cv::GaussianBlur (blur_px) at full resolution.
cv::Mat reference_reflection(const ReflectionSettings& reflection, const TalentSettings& talent,
                             const VideoFormat& format, const tracking::CameraState& camera, int parity,
                             const tracking::CameraState& keyed, int keyed_parity, const cv::Mat& foreground,
                             const cv::Mat& alpha);

struct ReflectionError {
    double mean_abs = 0.0;  // of the composite on grey 0.5, over pixels where either has k a > 0.002
    double max_abs = 0.0;
    long pixels = 0;
};

// The pass (foreground packed at its resolution, keyed with `keyed`) on a grey background against
// `reference` (reference_reflection's output) on the same background.
ReflectionError reflection_error(const ReflectionSettings& reflection, const TalentSettings& talent,
                                 const VideoFormat& format, const tracking::CameraState& camera, int parity,
                                 const tracking::CameraState& keyed, int keyed_parity, const cv::Mat& foreground,
                                 const cv::Mat& alpha, const cv::Mat& reference);

}  // namespace vset::render
