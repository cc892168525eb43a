// A camera aimed at a point: the views the render tests and the accuracy tables set up.
#pragma once

#include <cmath>

#include <glm/vec3.hpp>

#include "tracking/camera.hpp"

namespace vset::sim {

// A camera at `eye` looking at `target` (not straight up or down), no roll, `hfov` radians.
inline tracking::CameraState look_at(const glm::dvec3& eye, const glm::dvec3& target, double hfov) {
    const glm::dvec3 d = target - eye;
    tracking::CameraState c;
    c.pose.position = eye;
    c.pose.orientation =
        tracking::orientation_from_ptr({std::atan2(d.x, d.y), std::atan2(d.z, std::hypot(d.x, d.y)), 0.0});
    c.hfov = hfov;
    return c;
}

}  // namespace vset::sim
