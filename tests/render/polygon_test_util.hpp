// Helpers of the image-based effects' tests (shadow, reflection): small formats, cameras that look
// at a point, the field <-> frame rows (written here on their own, not the library's), config errors.
#pragma once

#include <cmath>
#include <string>

#include <glm/vec3.hpp>

#include "config/reader.hpp"
#include "core/video_format.hpp"
#include "sim/look_at.hpp"
#include "tracking/camera.hpp"

namespace vset::render::test {

inline VideoFormat test_format(int width, int height, bool interlaced) {
    VideoFormat f;
    f.name = interlaced ? "test-i" : "test-p";
    f.width = width;
    f.height = height;
    f.frame_rate = Rational{25, 1};
    f.scan = interlaced ? Scan::interlaced : Scan::progressive;
    f.field_order = interlaced ? FieldOrder::top_first : FieldOrder::none;
    return f;
}

using sim::look_at;

// Frame row of the centre of field row r (tracking/camera.hpp: field row r of parity p is frame row 2r + p).
inline double frame_v(const VideoFormat& f, int parity, double field_y) {
    return f.interlaced() ? 2.0 * field_y + parity - 0.5 : field_y;
}
inline double field_y_of(const VideoFormat& f, int parity, double v) {
    return f.interlaced() ? (v - parity + 0.5) / 2.0 : v;
}

inline tracking::Intrinsics intrinsics(const VideoFormat& f, const tracking::CameraState& c) {
    return tracking::Intrinsics::from_hfov(c.hfov, f.width, f.height, f.pixel_aspect.value());
}

// The key a config reader's error names when `f` reads a bad table; "(no error)" when it does not throw.
template <typename F>
std::string config_error_key(F&& f) {
    try {
        f();
    } catch (const config::ConfigError& e) {
        return e.key;
    }
    return "(no error)";
}

// A pose at `p` turned by pan, tilt and roll in degrees.
inline tracking::Pose pose_at(const glm::dvec3& p, double pan_deg = 0.0, double tilt_deg = 0.0, double roll_deg = 0.0) {
    tracking::Pose pose;
    pose.position = p;
    pose.orientation = tracking::orientation_from_ptr(
        {tracking::deg_to_rad(pan_deg), tracking::deg_to_rad(tilt_deg), tracking::deg_to_rad(roll_deg)});
    return pose;
}

// A camera at `pose` with horizontal field of view `hfov` (radians).
inline tracking::CameraState camera_at(const tracking::Pose& pose, double hfov) {
    tracking::CameraState c;
    c.pose = pose;
    c.hfov = hfov;
    return c;
}

}  // namespace vset::render::test
