#include "drivers/freed_sample.hpp"

#include "config/reader.hpp"
#include "tracking/camera.hpp"

namespace vset::drivers {

tracking::LensTable default_freed_lens() {
    return tracking::LensTable({0.0, 65536.0}, {tracking::deg_to_rad(60.0), tracking::deg_to_rad(5.0)});
}

void read_freed_common(config::Table& t, FreedCommonSettings& s) {
    s.camera_id = static_cast<std::uint8_t>(t.integer("camera_id", freed::kAnyCamera, 0, 255));
    const SourceTiming timing = source_timing_from(t);
    s.latency = timing.latency;
    s.sample_rate = timing.sample_rate;
    if (auto lens = t.table("lens")) {
        s.lens = tracking::lens_table_from(*lens);
        lens->finish();
    } else {
        s.lens = default_freed_lens();
    }
    s.mount = source_mount_from(t);
}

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

namespace vset::drivers {

FreedPublisher::FreedPublisher(tracking::LensTable lens, SourceTiming timing, tracking::MountTransform mount)
    : lens_(std::move(lens)), publisher_(timing, mount) {}

void FreedPublisher::publish(const freed::D1& m, MonoInstant received) {
    bool clamped = false;
    const tracking::TrackingSample s = sample_from_d1(m, lens_, &clamped);
    if (clamped) {
        lens_clamped_.fetch_add(1, std::memory_order_relaxed);
    }
    publisher_.publish(s, received);
}

void FreedPublisher::fill_health(SourceHealth& h) const {
    publisher_.fill_health(h);
    if (const std::uint64_t n = lens_clamped_.load(std::memory_order_relaxed); n != 0) {
        h.events["lens clamped"] = n;
    }
}

}  // namespace vset::drivers
