#include "drivers/camera_wire.hpp"

#include <cmath>
#include <numbers>

namespace vset::drivers {

double pinhole_focal_length_mm(double hfov_rad, double sensor_width_mm) {
    if (!(hfov_rad > 0.0 && hfov_rad < std::numbers::pi) || !(sensor_width_mm > 0.0) ||
        !std::isfinite(sensor_width_mm)) {
        return 0.0;
    }
    return sensor_width_mm / (2.0 * std::tan(0.5 * hfov_rad));
}

void write_freed_lens_for_hfov(FreedProfile profile, const tracking::LensTable& lens, double sensor_width_mm,
                               double hfov_rad, double focus, unsigned counter, double iris_fstop, freed::D1& m) {
    const double zoom = profile == FreedProfile::zcam && lens.empty()
                            ? pinhole_focal_length_mm(hfov_rad, sensor_width_mm)
                            : lens.zoom_for_hfov(hfov_rad);
    write_lens_fields(profile, zoom, focus, counter, iris_fstop, m);
}

namespace opentrackio {

Transform transform_from_pose(const tracking::Pose& pose, std::string id) {
    Transform t;
    t.id = std::move(id);
    t.x = pose.position.x;
    t.y = pose.position.y;
    t.z = pose.position.z;
    const tracking::PanTiltRoll a = tracking::ptr_from_orientation(pose.orientation);
    t.pan_deg = tracking::rad_to_deg(a.pan);
    t.tilt_deg = tracking::rad_to_deg(a.tilt);
    t.roll_deg = tracking::rad_to_deg(a.roll);
    return t;
}

Timestamp timestamp_from_tai_ns(std::int64_t tai_ns) {
    if (tai_ns <= 0) {
        return {};
    }
    return Timestamp{tai_ns / 1'000'000'000, static_cast<std::uint32_t>(tai_ns % 1'000'000'000)};
}

}  // namespace opentrackio
}  // namespace vset::drivers
