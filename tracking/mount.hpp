// Where a tracking device sits relative to the studio and to the camera it tracks.
//
// A device reports the pose of its own moving frame (a head's tilt platform, a tracker's sensor)
// in its own reference frame (the head's base, the tracker's origin). Two rigid transforms turn
// that into the camera's pose in the studio world (tracking/camera.hpp conventions):
//
//   camera_in_world = base (device reference -> world)
//                   * device report (moving frame -> device reference)
//                   * camera (camera -> moving frame: the lens's offset on the head or sensor)
//
// Config ([source.mount], every key optional; absent is the identity):
//   position = [x, y, z]               metres: the device reference's origin in the world
//   rotation_deg = [pan, tilt, roll]   degrees: the device reference's axes in the world
//   camera_position = [x, y, z]        metres: the camera's entrance pupil in the moving frame
//   camera_rotation_deg = [p, t, r]    degrees: the camera's axes in the moving frame
// A pedestal head 1.2 m above a floor mark at (2, -3): position = [2.0, -3.0, 1.2].
#pragma once

#include "tracking/camera.hpp"

namespace vset::config {
class Table;
}

namespace vset::tracking {

// Rigid-transform composition: (a * b) maps b's frame through a's.
Pose compose(const Pose& a, const Pose& b);
Pose inverse(const Pose& p);

struct MountTransform {
    Pose base;    // device reference frame -> world
    Pose camera;  // camera frame -> device's moving frame

    // The camera's pose in the world for a device report (moving frame -> device reference).
    Pose apply(const Pose& device) const { return compose(compose(base, device), camera); }
    bool is_identity() const;
};

// Reads [source.mount] keys from `t` (the mount table itself) and calls finish() on it.
MountTransform mount_transform_from(config::Table& t);

}  // namespace vset::tracking
