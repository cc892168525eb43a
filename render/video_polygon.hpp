// The geometry the image-based effects share (render/shadow.hpp, render/reflection.hpp): the video
// polygon and the pinhole as plane-to-plane matrices, so that a chain of maps between the floor,
// the polygon and a camera's field raster composes into one homography.
//
// The video polygon is a rectangle standing on the floor (z = 0) at the talent's position, facing
// a camera: its normal is the horizontal direction from its base centre to the camera, `along` is
// the camera's right. Polygon coordinates: s right of the centre line, h above the floor.
#pragma once

#include <array>

#include <glm/vec3.hpp>
#include <opencv2/core.hpp>

#include "core/video_format.hpp"
#include "render/shadow_settings.hpp"
#include "tracking/camera.hpp"

namespace vset::render {

struct VideoPolygon {
    bool valid = false;  // false: the camera is (nearly) above the base centre, the polygon edge-on
    glm::dvec3 base{0.0};
    glm::dvec3 along{0.0};   // horizontal, to the camera's right
    glm::dvec3 normal{0.0};  // horizontal, towards the camera
};
// Throws std::invalid_argument "<effect>: ..." when the talent's sizes (0.01..100 m) or position
// (finite) are out of range.
void check_talent(const TalentSettings& talent, const char* effect);

// The polygon of `talent` facing a camera at `camera_position`.
VideoPolygon video_polygon(const TalentSettings& talent, const glm::dvec3& camera_position);

// Every element finite.
bool finite_matrix(const cv::Matx33d& m);
// A homography that is finite and maps planes onto planes (not onto a line).
bool well_formed_homography(const cv::Matx33d& m);
cv::Matx33d translation_matrix(double tx, double ty);

// World plane coordinates (a, b) -> homogeneous frame coordinates (u w, v w, w), w = depth: the
// matrix form of tracking::project_point's pinhole applied to origin + a axis_a + b axis_b.
cv::Matx33d plane_to_frame(const tracking::Intrinsics& k, const tracking::Pose& pose, const glm::dvec3& origin,
                           const glm::dvec3& axis_a, const glm::dvec3& axis_b);

// Frame rows of field rows: v = a y + b (field y continuous, pixel centres at + 0.5).
struct FieldLines {
    double a = 1.0;
    double b = 0.0;
};
FieldLines field_lines(const VideoFormat& format, int parity);

// Reduced-resolution continuous coordinates (sx, sy field pixels per reduced pixel) -> frame
// coordinates.
cv::Matx33d frame_from_low(double sx, double sy, const FieldLines& lines);

tracking::Intrinsics intrinsics_of(const tracking::CameraState& camera, const VideoFormat& format);
// A camera whose pose and field of view give a pinhole (finite, a unit-ish quaternion, 0 < hfov < 3.1).
bool camera_usable(const tracking::CameraState& camera);

// `quad` (polygon or floor coordinates) clipped to where the plane-to-frame map `to_frame` (its
// third row: the depth) puts it at least `near_clip` metres in front of the camera; the number of
// vertices written to `clipped` (0: all behind).
int clip_in_front(const cv::Matx33d& to_frame, const std::array<cv::Vec2d, 4>& quad, double near_clip,
                  std::array<cv::Vec2d, 8>& clipped);

// The integer raster rectangle that holds the image under the plane-to-raster map `to_raster` of
// the part of `quad` at least `near_clip` in front of the camera, grown by `margin` pixels; empty
// when all of it is behind. Coordinates are clamped to +-1e7.
cv::Rect projected_bounds(const cv::Matx33d& to_raster, const std::array<cv::Vec2d, 4>& quad, double near_clip,
                          int margin);

// A field raster and its reduction by `resolution` per axis (cv::resize's mapping: a reduced pixel
// covers scale_x x scale_y field pixels).
struct ReducedRaster {
    int width = 0;  // the field raster
    int rows = 0;
    int low_w = 0;  // ceil(width / resolution)
    int low_h = 0;
    double scale_x = 1.0;  // field pixels per reduced pixel
    double scale_y = 1.0;
};
// Throws std::invalid_argument "<effect>: format ... has no raster" for an empty format.
ReducedRaster reduced_raster(const VideoFormat& format, int resolution, const char* effect);

// The bilinear taps of one output coordinate of an upsampling: `pos` in input index coordinates
// (output centre mapped back, minus 0.5), clamped at both ends of `n` inputs.
struct LinearTap {
    int i0 = 0;
    int i1 = 0;
    float w = 0.f;  // weight of i1
};
LinearTap linear_tap(double pos, int n);

}  // namespace vset::render
