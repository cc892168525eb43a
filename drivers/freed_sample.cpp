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

namespace vset::drivers {

FreedPublisher::FreedPublisher(tracking::LensTable lens, Duration latency, std::optional<Rational> sample_rate)
    : lens_(std::move(lens)), latency_(latency), sample_rate_(sample_rate) {
    restart_timing();
}

void FreedPublisher::restart_timing() {
    dejitter_.reset();
    if (sample_rate_) {
        dejitter_.emplace(*sample_rate_);
    }
}

void FreedPublisher::publish(const freed::D1& m, MonoInstant received) {
    bool clamped = false;
    tracking::TrackingSample s = sample_from_d1(m, lens_, &clamped);
    s.received = received;
    s.t = (dejitter_ ? dejitter_->stamp(received) : received) - latency_;
    s.sequence = sequence_++;
    if (clamped) {
        lens_clamped_.fetch_add(1, std::memory_order_relaxed);
    }
    samples_accepted_.fetch_add(1, std::memory_order_relaxed);
    last_sample_ns_.store(s.received.ns, std::memory_order_relaxed);
    if (dejitter_) {
        relocks_.store(dejitter_->counters().relocks, std::memory_order_relaxed);
        late_arrivals_.store(dejitter_->counters().late, std::memory_order_relaxed);
    }
    if (!queue_.push(s)) {
        queue_overflows_.fetch_add(1, std::memory_order_relaxed);
    }
}

void FreedPublisher::drain(std::vector<tracking::TrackingSample>& out) {
    queue_.consume_all([&out](const tracking::TrackingSample& s) { out.push_back(s); });
}

void FreedPublisher::fill_health(SourceHealth& h) const {
    h.samples_accepted = samples_accepted_.load(std::memory_order_relaxed);
    h.queue_overflows = queue_overflows_.load(std::memory_order_relaxed);
    h.last_sample = MonoInstant{last_sample_ns_.load(std::memory_order_relaxed)};
    for (const auto& [what, counter] :
         {std::pair<const char*, const std::atomic<std::uint64_t>*>{"lens clamped", &lens_clamped_},
          {"timestamp relocks", &relocks_},
          {"late arrivals", &late_arrivals_}}) {
        if (const std::uint64_t n = counter->load(std::memory_order_relaxed); n != 0) {
            h.events[what] = n;
        }
    }
}

}  // namespace vset::drivers
