#include "render/video_polygon.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>

namespace vset::render {

namespace {

// Below this horizontal distance (metres) from the base centre the polygon has no facing: the
// camera is in its plane, whatever the plane.
constexpr double kMinFacingDistance = 1e-3;
// |det| / |H|^3 below this: a homography that maps a plane onto a line (rounding leaves ~1e-17).
constexpr double kMinRelativeDet = 1e-12;

}  // namespace

void check_talent(const TalentSettings& t, const char* effect) {
    const auto size_ok = [](double v) { return v >= kMinTalentSizeM && v <= kMaxTalentSizeM; };
    if (!size_ok(t.width_m) || !size_ok(t.height_m) || !size_ok(t.depth_m)) {
        throw std::invalid_argument(std::string(effect) +
                                    ": talent width_m, height_m and depth_m must be in 0.01..100 metres");
    }
    if (!std::isfinite(t.position.x) || !std::isfinite(t.position.y)) {
        throw std::invalid_argument(std::string(effect) + ": talent position must be finite");
    }
}

VideoPolygon video_polygon(const TalentSettings& talent, const glm::dvec3& camera_position) {
    VideoPolygon p;
    p.base = glm::dvec3(talent.position, 0.0);
    const glm::dvec2 to_camera = glm::dvec2(camera_position) - talent.position;
    const double distance = glm::length(to_camera);
    if (!(distance >= kMinFacingDistance) || !std::isfinite(distance)) {
        return p;
    }
    const glm::dvec2 n = to_camera / distance;
    p.normal = glm::dvec3(n, 0.0);
    p.along = glm::dvec3(-n.y, n.x, 0.0);  // (-n) x z: the camera's right
    p.valid = true;
    return p;
}

bool finite_matrix(const cv::Matx33d& m) {
    for (double v : m.val) {
        if (!std::isfinite(v)) {
            return false;
        }
    }
    return true;
}

bool well_formed_homography(const cv::Matx33d& m) {
    if (!finite_matrix(m)) {
        return false;
    }
    const double n = cv::norm(m);
    return n > 0.0 && std::abs(cv::determinant(m)) > kMinRelativeDet * n * n * n;
}

cv::Matx33d translation_matrix(double tx, double ty) {
    return {1.0, 0.0, tx, 0.0, 1.0, ty, 0.0, 0.0, 1.0};
}

cv::Matx33d plane_to_frame(const tracking::Intrinsics& k, const tracking::Pose& pose, const glm::dvec3& origin,
                           const glm::dvec3& axis_a, const glm::dvec3& axis_b) {
    // u = cx + fx x / y, v = cy - fy z / y in camera axes.
    const glm::dquat to_camera = glm::conjugate(glm::normalize(pose.orientation));
    const glm::dvec3 cols[3] = {to_camera * axis_a, to_camera * axis_b, to_camera * (origin - pose.position)};
    cv::Matx33d m;
    for (int c = 0; c < 3; ++c) {
        const glm::dvec3& p = cols[c];
        m(0, c) = k.fx * p.x + k.cx * p.y;
        m(1, c) = k.cy * p.y - k.fy * p.z;
        m(2, c) = p.y;
    }
    return m;
}

FieldLines field_lines(const VideoFormat& format, int parity) {
    if (!format.interlaced()) {
        return {};
    }
    return {2.0, (parity != 0 ? 1.0 : 0.0) - 0.5};
}

cv::Matx33d frame_from_low(double sx, double sy, const FieldLines& l) {
    return {sx, 0.0, 0.0, 0.0, l.a * sy, l.b, 0.0, 0.0, 1.0};
}

tracking::Intrinsics intrinsics_of(const tracking::CameraState& camera, const VideoFormat& format) {
    return tracking::Intrinsics::from_hfov(camera.hfov, format.width, format.height, format.pixel_aspect.value());
}

bool camera_usable(const tracking::CameraState& c) {
    const glm::dvec3& p = c.pose.position;
    const glm::dquat& q = c.pose.orientation;
    return std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z) && std::isfinite(q.w) && std::isfinite(q.x) &&
           std::isfinite(q.y) && std::isfinite(q.z) && glm::length(q) > 0.5 && std::isfinite(c.hfov) && c.hfov > 1e-4 &&
           c.hfov < 3.1;
}

int clip_in_front(const cv::Matx33d& d, const std::array<cv::Vec2d, 4>& quad, double near_clip,
                  std::array<cv::Vec2d, 8>& clipped) {
    const auto depth = [&](const cv::Vec2d& p) { return d(2, 0) * p[0] + d(2, 1) * p[1] + d(2, 2); };
    int n = 0;
    for (std::size_t i = 0; i < quad.size(); ++i) {
        const cv::Vec2d& a = quad[i];
        const cv::Vec2d& b = quad[(i + 1) % quad.size()];
        const double da = depth(a) - near_clip;
        const double db = depth(b) - near_clip;
        if (da >= 0.0) {
            clipped[static_cast<std::size_t>(n++)] = a;
        }
        if ((da >= 0.0) != (db >= 0.0)) {
            clipped[static_cast<std::size_t>(n++)] = a + (b - a) * (da / (da - db));
        }
    }
    return n;
}

cv::Rect projected_bounds(const cv::Matx33d& to_raster, const std::array<cv::Vec2d, 4>& quad, double near_clip,
                          int margin) {
    std::array<cv::Vec2d, 8> clipped;
    const int n = clip_in_front(to_raster, quad, near_clip, clipped);
    if (n == 0) {
        return {};
    }
    double min_x = 1e300, max_x = -1e300, min_y = 1e300, max_y = -1e300;
    for (int i = 0; i < n; ++i) {
        const cv::Vec2d& p = clipped[static_cast<std::size_t>(i)];
        const cv::Vec3d q = to_raster * cv::Vec3d(p[0], p[1], 1.0);
        min_x = std::min(min_x, q[0] / q[2]);
        max_x = std::max(max_x, q[0] / q[2]);
        min_y = std::min(min_y, q[1] / q[2]);
        max_y = std::max(max_y, q[1] / q[2]);
    }
    const auto to_int = [](double v) { return static_cast<int>(std::clamp(v, -1e7, 1e7)); };
    return {cv::Point(to_int(std::floor(min_x)) - margin, to_int(std::floor(min_y)) - margin),
            cv::Point(to_int(std::ceil(max_x)) + margin, to_int(std::ceil(max_y)) + margin)};
}

ReducedRaster reduced_raster(const VideoFormat& format, int resolution, const char* effect) {
    ReducedRaster r;
    r.width = format.width;
    r.rows = format.field_height();
    if (r.width <= 0 || r.rows <= 0 || resolution < 1) {
        throw std::invalid_argument(std::string(effect) + ": format " + format.name + " has no raster");
    }
    r.low_w = (r.width + resolution - 1) / resolution;
    r.low_h = (r.rows + resolution - 1) / resolution;
    r.scale_x = static_cast<double>(r.width) / r.low_w;  // cv::resize's own mapping
    r.scale_y = static_cast<double>(r.rows) / r.low_h;
    return r;
}

LinearTap linear_tap(double pos, int n) {
    const double i = std::floor(pos);
    if (pos <= 0.0) {
        return {0, 0, 0.f};
    }
    if (i >= n - 1) {
        return {n - 1, n - 1, 0.f};
    }
    const int i0 = static_cast<int>(i);
    return {i0, i0 + 1, static_cast<float>(pos - i)};
}

}  // namespace vset::render
