#include "drivers/freed_sample.hpp"

#include "config/reader.hpp"
#include "tracking/camera.hpp"

namespace vset::drivers {

tracking::LensTable default_freed_lens() {
    return default_lens_for(FreedProfile::generic);
}

void read_freed_common(config::Table& t, FreedCommonSettings& s) {
    s.camera_id = static_cast<std::uint8_t>(t.integer("camera_id", freed::kAnyCamera, 0, 255));
    const SourceTiming timing = source_timing_from(t);
    s.latency = timing.latency;
    s.sample_rate = timing.sample_rate;
    const std::string profile =
        t.choice("profile", "generic", {"generic", "sony", "panasonic", "z-cam", "stype", "ncam", "signed"});
    s.profile = freed_profile_from_name(profile).value_or(FreedProfile::generic);
    s.sensor_width_mm = t.number("sensor_width_mm", s.sensor_width_mm, 1.0, 100.0);
    if (auto lens = t.table("lens")) {
        s.lens = tracking::lens_table_from(*lens);
        lens->finish();
    } else {
        s.lens = default_lens_for(s.profile);
    }
    s.mount = source_mount_from(t);
}

tracking::TrackingSample sample_from_d1(const freed::D1& m, const FreedCommonSettings& settings, bool* lens_clamped) {
    tracking::TrackingSample s;
    // FreeD's studio axes (X right, Y forward, Z up) are ours; only the units change.
    s.pose.position = glm::dvec3(m.x_mm, m.y_mm, m.z_mm) * 1e-3;
    s.pose.orientation = tracking::orientation_from_ptr(
        {tracking::deg_to_rad(m.pan_deg), tracking::deg_to_rad(m.tilt_deg), tracking::deg_to_rad(m.roll_deg)});
    const FreedLensReading r = read_lens_fields(settings.profile, m);
    bool clamped = false;
    if (!settings.lens.empty()) {
        s.hfov = settings.lens.hfov_for_zoom(r.zoom, &clamped);
    } else if (r.focal_length_mm) {
        s.hfov = tracking::hfov_from_focal_length(*r.focal_length_mm, settings.sensor_width_mm);
    }
    if (lens_clamped != nullptr) {
        *lens_clamped = clamped;
    }
    s.focus_m = r.focus_m.value_or(0.0);
    s.iris_fstop = r.iris_fstop.value_or(0.0);
    s.zoom_raw = static_cast<double>(m.zoom);
    s.focus_raw = static_cast<double>(m.focus);
    return s;
}

}  // namespace vset::drivers

namespace vset::drivers {

FreedPublisher::FreedPublisher(const FreedCommonSettings& settings)
    : settings_(settings), publisher_(settings.timing(), settings.mount) {}

void FreedPublisher::publish(const freed::D1& m, MonoInstant received) {
    bool clamped = false;
    const tracking::TrackingSample s = sample_from_d1(m, settings_, &clamped);
    if (clamped) {
        lens_clamped_.fetch_add(1, std::memory_order_relaxed);
    }
    if (const std::optional<unsigned> counter = read_lens_fields(settings_.profile, m).counter) {
        if (last_counter_ && *counter != ((*last_counter_ + 1) & 0xF)) {
            counter_gaps_.fetch_add(1, std::memory_order_relaxed);
        }
        last_counter_ = counter;
    }
    publisher_.publish(s, received);
}

void FreedPublisher::fill_health(SourceHealth& h) const {
    publisher_.fill_health(h);
    if (const std::uint64_t n = lens_clamped_.load(std::memory_order_relaxed); n != 0) {
        h.events["lens clamped"] = n;
    }
    if (const std::uint64_t n = counter_gaps_.load(std::memory_order_relaxed); n != 0) {
        h.events["frame counter gaps"] = n;
    }
}

}  // namespace vset::drivers
