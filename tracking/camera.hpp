// Camera pose and pinhole projection: the conventions every module shares.
//
// World: right-handed, metres, Z up, Y forward (pan 0 looks along +Y), X to the right.
// Camera axes: x right, y forward (optical axis), z up. A Pose's orientation rotates camera axes
// into world axes. Pan, tilt and roll compose as intrinsic Z-X-Y (OpenTrackIO, FreeD):
//   R = Rz(-pan) * Rx(tilt) * Ry(roll)
// positive pan turns right (clockwise seen from above), positive tilt looks up, positive roll is
// clockwise seen from behind the camera. Euler angles are only for input and output: poses are
// carried and interpolated as unit quaternions.
//
// Image coordinates are continuous frame-raster coordinates: the centre of pixel (col, row) is at
// (col + 0.5, row + 0.5); u grows right, v grows down; the principal point is the raster centre.
// A field of an interlaced frame uses the same frame coordinates (field row r of parity p is
// frame row 2r + p), so both fields of a frame share one camera model.
#pragma once

#include <optional>

#include <glm/gtc/quaternion.hpp>
#include <glm/vec2.hpp>
#include <glm/vec3.hpp>

#include "core/time.hpp"

namespace vset::tracking {

struct Pose {
    glm::dvec3 position{0.0};                    // metres, world
    glm::dquat orientation{1.0, 0.0, 0.0, 0.0};  // camera -> world, unit
};

struct PanTiltRoll {
    double pan = 0.0;  // radians
    double tilt = 0.0;
    double roll = 0.0;
};

glm::dquat orientation_from_ptr(const PanTiltRoll& a);
// Inverse of orientation_from_ptr; at tilt = +-90 degrees pan and roll are not separable and
// roll is reported as 0.
PanTiltRoll ptr_from_orientation(const glm::dquat& q);

// The camera the renderer needs for one field: where it is, where it looks, how wide.
struct CameraState {
    Pose pose;
    double hfov = 0.7;     // horizontal field of view across the full raster width, radians
    double focus_m = 0.0;  // focus distance, metres (0: unknown)
};

struct Intrinsics {
    double fx = 1.0;  // focal length in horizontal pixels
    double fy = 1.0;  // focal length in vertical pixels (fx * pixel aspect)
    double cx = 0.0;  // principal point, frame coordinates
    double cy = 0.0;

    // Pinhole for a raster of width x height pixels of the given aspect (pixel width / height).
    static Intrinsics from_hfov(double hfov, int width, int height, double pixel_aspect = 1.0);
};

// Projects a world direction (a point at infinity) to frame coordinates; nullopt when it lies
// behind the camera.
std::optional<glm::dvec2> project_direction(const Intrinsics& k, const glm::dquat& orientation,
                                            const glm::dvec3& world_direction);
// Projects a world point; nullopt when it lies behind (or on) the camera plane.
std::optional<glm::dvec2> project_point(const Intrinsics& k, const Pose& pose, const glm::dvec3& world_point);
// The unit world direction of the ray through frame coordinates (u, v).
glm::dvec3 ray_direction(const Intrinsics& k, const glm::dquat& orientation, double u, double v);

// Horizontal field of view (radians) of a pinhole of focal length f across a sensor of width w:
// 2 atan(w / 2f). 0 ("not reported") when f is below 1 mm (no broadcast lens; a zero or garbage
// focal field) or w is not positive, or either is not finite.
double hfov_from_focal_length(double focal_length_mm, double sensor_width_mm);

constexpr double deg_to_rad(double d) {
    return d * 0.017453292519943295769;
}
constexpr double rad_to_deg(double r) {
    return r * 57.295779513082320877;
}

}  // namespace vset::tracking
