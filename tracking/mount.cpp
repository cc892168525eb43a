#include "tracking/mount.hpp"

#include "config/reader.hpp"

namespace vset::tracking {

Pose compose(const Pose& a, const Pose& b) {
    Pose r;
    r.position = a.position + a.orientation * b.position;
    r.orientation = glm::normalize(a.orientation * b.orientation);
    return r;
}

Pose inverse(const Pose& p) {
    Pose r;
    r.orientation = glm::conjugate(p.orientation);
    r.position = -(r.orientation * p.position);
    return r;
}

bool MountTransform::is_identity() const {
    const Pose id;
    return base.position == id.position && camera.position == id.position && base.orientation == id.orientation &&
           camera.orientation == id.orientation;
}

namespace {

Pose pose_from(config::Table& t, std::string_view position_key, std::string_view rotation_key) {
    Pose p;
    if (t.has(position_key)) {
        const auto v = t.numbers(position_key, 3, 3, -1000.0, 1000.0);
        p.position = glm::dvec3(v[0], v[1], v[2]);
    }
    if (t.has(rotation_key)) {
        const auto a = t.numbers(rotation_key, 3, 3, -360.0, 360.0);
        p.orientation = orientation_from_ptr({deg_to_rad(a[0]), deg_to_rad(a[1]), deg_to_rad(a[2])});
    }
    return p;
}

}  // namespace

MountTransform mount_transform_from(config::Table& t) {
    MountTransform m;
    m.base = pose_from(t, "position", "rotation_deg");
    m.camera = pose_from(t, "camera_position", "camera_rotation_deg");
    t.finish();
    return m;
}

}  // namespace vset::tracking
