#include "drivers/sample_publisher.hpp"

namespace vset::drivers {

SamplePublisher::SamplePublisher(SourceTiming timing, tracking::MountTransform mount) : timing_(timing), mount_(mount) {
    restart_timing();
}

void SamplePublisher::restart_timing() {
    dejitter_.reset();
    if (timing_.sample_rate) {
        dejitter_.emplace(*timing_.sample_rate);
    }
}

void SamplePublisher::publish(tracking::TrackingSample s, MonoInstant received,
                              std::optional<MonoInstant> device_time) {
    s.pose = mount_.apply(s.pose);
    s.received = received;
    MonoInstant base = received;
    if (device_time) {
        base = *device_time;
    } else if (dejitter_) {
        base = dejitter_->stamp(received);
        relocks_.store(dejitter_->counters().relocks, std::memory_order_relaxed);
        late_arrivals_.store(dejitter_->counters().late, std::memory_order_relaxed);
    }
    s.t = base - timing_.latency;
    s.sequence = sequence_++;
    // A "lost" sample tells fusion the source saw nothing usable at t: published, not accepted.
    if (!s.lost) {
        samples_accepted_.fetch_add(1, std::memory_order_relaxed);
        last_sample_ns_.store(s.received.ns, std::memory_order_relaxed);
    }
    if (!queue_.push(s)) {
        queue_overflows_.fetch_add(1, std::memory_order_relaxed);
    }
}

void SamplePublisher::drain(std::vector<tracking::TrackingSample>& out) {
    queue_.consume_all([&out](const tracking::TrackingSample& s) { out.push_back(s); });
}

void SamplePublisher::fill_health(SourceHealth& h) const {
    h.samples_accepted = samples_accepted_.load(std::memory_order_relaxed);
    h.queue_overflows = queue_overflows_.load(std::memory_order_relaxed);
    h.last_sample = MonoInstant{last_sample_ns_.load(std::memory_order_relaxed)};
    if (const auto n = relocks_.load(std::memory_order_relaxed); n != 0) {
        h.events["timestamp relocks"] = n;
    }
    if (const auto n = late_arrivals_.load(std::memory_order_relaxed); n != 0) {
        h.events["late arrivals"] = n;
    }
}

}  // namespace vset::drivers
