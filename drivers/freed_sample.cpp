#include "drivers/freed_sample.hpp"

#include "tracking/camera.hpp"

namespace vset::drivers {

tracking::TrackingSample sample_from_d1(const freed::D1& m, const tracking::LensTable& lens, bool* lens_clamped) {
    tracking::TrackingSample s;
    // FreeD's studio axes (X right, Y forward, Z up) are ours; only the units change.
    s.pose.position = glm::dvec3(m.x_mm, m.y_mm, m.z_mm) * 1e-3;
    s.pose.orientation = tracking::orientation_from_ptr(
        {tracking::deg_to_rad(m.pan_deg), tracking::deg_to_rad(m.tilt_deg), tracking::deg_to_rad(m.roll_deg)});
    bool clamped = false;
    s.hfov = lens.hfov_for_zoom(static_cast<double>(m.zoom), &clamped);
    if (lens_clamped != nullptr) {
        *lens_clamped = clamped;
    }
    s.focus_m = 0.0;  // FreeD focus counts are vendor-specific; no focus model yet
    s.zoom_raw = static_cast<double>(m.zoom);
    s.focus_raw = static_cast<double>(m.focus);
    return s;
}

}  // namespace vset::drivers
