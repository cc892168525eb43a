// Flat quadrilaterals of the studio or the set projected through the tracked camera into the field
// raster: the garbage matte's screens (render/garbage_matte.hpp) and the occlusion's occluders
// (render/occlusion.hpp). One homography per quad (render/video_polygon.hpp's plane_to_frame),
// clipped to what is in front of the camera, then filled by pixel centres.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <span>

#include <glm/vec3.hpp>
#include <opencv2/core.hpp>

#include "render/garbage_matte_settings.hpp"
#include "render/pipeline.hpp"
#include "render/video_polygon.hpp"

namespace vset::render {

// A quad in its own plane: origin (corner a), two orthonormal in-plane axes, the corners in them.
struct QuadPlane {
    glm::dvec3 origin{0.0};
    glm::dvec3 axis_a{0.0};
    glm::dvec3 axis_b{0.0};
    std::array<cv::Vec2d, 4> corners{};
};
// `quad` must be well formed (screen_problem() is null).
QuadPlane quad_plane(const ScreenQuad& quad);

// The part of `plane` at least `near_clip` metres in front of the camera whose plane-to-frame map
// (plane_to_frame) is `to_frame`, as a convex polygon in continuous field raster coordinates
// (pixel centres at + 0.5; `lines` gives the field's frame rows), each coordinate clamped to
// +-1e7; the number of vertices written (< 3: nothing in front).
int quad_in_field(const cv::Matx33d& to_frame, const QuadPlane& plane, const FieldLines& lines, double near_clip,
                  std::array<cv::Point2d, 8>& out);

// Calls span(row, c0, c1) for each raster row of `rows` x `cols` with the columns [c0, c1) whose
// pixel centre lies inside the convex polygon `poly` (continuous raster coordinates). Not
// cv::fillPoly: it fills the outline too, which grows a polygon by up to a pixel (measured against
// a ray-cast coverage in the garbage matte's tests).
template <typename Span>
void for_each_convex_span(std::span<const cv::Point2d> poly, int rows, int cols, Span&& span) {
    if (poly.size() < 3) {
        return;
    }
    double y_min = poly[0].y, y_max = poly[0].y;
    for (const cv::Point2d& p : poly) {
        y_min = std::min(y_min, p.y);
        y_max = std::max(y_max, p.y);
    }
    const int r0 = std::max(0, static_cast<int>(std::floor(y_min)));
    const int r1 = std::min(rows - 1, static_cast<int>(std::ceil(y_max)));
    for (int r = r0; r <= r1; ++r) {
        const double yc = r + 0.5;
        double xl = std::numeric_limits<double>::infinity(), xr = -xl;
        for (std::size_t i = 0; i < poly.size(); ++i) {
            const cv::Point2d& p = poly[i];
            const cv::Point2d& q = poly[(i + 1) % poly.size()];
            if ((p.y <= yc) != (q.y <= yc)) {
                const double x = p.x + (yc - p.y) * (q.x - p.x) / (q.y - p.y);
                xl = std::min(xl, x);
                xr = std::max(xr, x);
            }
        }
        if (!(xl < xr)) {
            continue;
        }
        // Centres x + 0.5 in [xl, xr).
        const int c0 = std::max(0, static_cast<int>(std::ceil(xl - 0.5)));
        const int c1 = std::min(cols, static_cast<int>(std::ceil(xr - 0.5)));
        if (c0 < c1) {
            span(r, c0, c1);
        }
    }
}

// How far along the ray from `eye` in direction `dir` it meets the convex quad (corners in order),
// in units of |dir|; 0 where it does not meet it in front of the eye. Plain ray casting, no
// homography: the references the passes are judged by.
double ray_meets_quad(const glm::dvec3& eye, const glm::dvec3& dir, const ScreenQuad& quad);

// Multiplies the row's foreground, alpha and screen shadow (when there is one) by matte / 255:
// what a matte cuts from the live element is cut from its shadow on the screen too.
void scale_by_matte(const KeyedRow& row, const std::uint8_t* matte, int width);

}  // namespace vset::render
