#include "tracking/camera.hpp"

#include <cmath>

#include <glm/gtc/quaternion.hpp>

namespace vset::tracking {

glm::dquat orientation_from_ptr(const PanTiltRoll& a) {
    const glm::dquat qz = glm::angleAxis(-a.pan, glm::dvec3(0, 0, 1));
    const glm::dquat qx = glm::angleAxis(a.tilt, glm::dvec3(1, 0, 0));
    const glm::dquat qy = glm::angleAxis(a.roll, glm::dvec3(0, 1, 0));
    return glm::normalize(qz * qx * qy);
}

PanTiltRoll ptr_from_orientation(const glm::dquat& q) {
    // R = Rz(-p) Rx(t) Ry(r). Its second column (camera forward in world) is
    // (sin p cos t, cos p cos t, sin t); its third row is (-cos t sin r, sin t, cos t cos r).
    const glm::dmat3 m = glm::mat3_cast(glm::normalize(q));
    // glm is column-major: m[col][row].
    const double fwd_x = m[1][0];
    const double fwd_y = m[1][1];
    const double fwd_z = m[1][2];
    PanTiltRoll out;
    const double horiz = std::hypot(fwd_x, fwd_y);
    out.tilt = std::atan2(fwd_z, horiz);
    if (horiz < 1e-12) {
        // Looking straight up or down: pan and roll are the same rotation; report it as pan.
        const double right_x = m[0][0];
        const double right_y = m[0][1];
        out.pan = std::atan2(-right_y, right_x);
        out.roll = 0.0;
        return out;
    }
    out.pan = std::atan2(fwd_x, fwd_y);
    const double up_z = m[2][2];     // cos t cos r
    const double right_z = m[0][2];  // -cos t sin r  (row 2 of column 0)
    out.roll = std::atan2(-right_z, up_z);
    return out;
}

Intrinsics Intrinsics::from_hfov(double hfov, int width, int height, double pixel_aspect) {
    Intrinsics k;
    k.fx = (0.5 * width) / std::tan(0.5 * hfov);
    k.fy = k.fx * pixel_aspect;
    k.cx = 0.5 * width;
    k.cy = 0.5 * height;
    return k;
}

namespace {

std::optional<glm::dvec2> project_camera(const Intrinsics& k, const glm::dvec3& c) {
    if (c.y <= 1e-12) {
        return std::nullopt;
    }
    return glm::dvec2(k.cx + k.fx * c.x / c.y, k.cy - k.fy * c.z / c.y);
}

}  // namespace

std::optional<glm::dvec2> project_direction(const Intrinsics& k, const glm::dquat& orientation,
                                            const glm::dvec3& world_direction) {
    return project_camera(k, glm::conjugate(orientation) * world_direction);
}

std::optional<glm::dvec2> project_point(const Intrinsics& k, const Pose& pose, const glm::dvec3& world_point) {
    return project_camera(k, glm::conjugate(pose.orientation) * (world_point - pose.position));
}

glm::dvec3 ray_direction(const Intrinsics& k, const glm::dquat& orientation, double u, double v) {
    const glm::dvec3 c((u - k.cx) / k.fx, 1.0, -(v - k.cy) / k.fy);
    return glm::normalize(orientation * c);
}

double hfov_from_focal_length(double focal_length_mm, double sensor_width_mm) {
    if (!(focal_length_mm >= 1.0) || !(sensor_width_mm > 0.0) || !std::isfinite(focal_length_mm) ||
        !std::isfinite(sensor_width_mm)) {
        return 0.0;
    }
    return 2.0 * std::atan(sensor_width_mm / (2.0 * focal_length_mm));
}

}  // namespace vset::tracking
