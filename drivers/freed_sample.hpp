// The half every FreeD transport (UDP, serial) shares: a decoded D1 becomes a stamped
// TrackingSample, crosses to the field loop through a bounded lock-free queue, and is counted.
// The transports keep only what is theirs: their bytes, their rejections, their device state.
#pragma once

#include <atomic>
#include <cstdint>
#include <optional>
#include <vector>

#include <boost/lockfree/spsc_queue.hpp>

#include "core/time.hpp"
#include "drivers/freed.hpp"
#include "drivers/source.hpp"
#include "tracking/arrival_dejitter.hpp"
#include "tracking/lens.hpp"
#include "tracking/sample.hpp"

namespace vset::drivers {

// Fills pose, hfov (from `lens`; `*lens_clamped` set when the zoom lay outside the table), focus
// and the raw zoom/focus counts. Leaves t, received and sequence at their defaults.
tracking::TrackingSample sample_from_d1(const freed::D1& m, const tracking::LensTable& lens, bool* lens_clamped);

class FreedPublisher {
public:
    static constexpr std::size_t kQueueCapacity = 1024;

    // `sample_rate`: the device's regular send rate, if it has one (see tracking/arrival_dejitter.hpp).
    FreedPublisher(tracking::LensTable lens, Duration latency, std::optional<Rational> sample_rate);

    // At start(): forget the previous run's timestamp grid.
    void restart_timing();
    // I/O thread only: stamps (grid or `received`, minus latency), counts and queues the sample.
    void publish(const freed::D1& m, MonoInstant received);
    // Field loop only (single consumer); never blocks.
    void drain(std::vector<tracking::TrackingSample>& out);
    // Any thread: samples, overflows, last sample, and the events "lens clamped",
    // "timestamp relocks", "late arrivals" (only those that occurred).
    void fill_health(SourceHealth& h) const;
    std::uint64_t lens_clamped() const { return lens_clamped_.load(std::memory_order_relaxed); }

private:
    tracking::LensTable lens_;
    Duration latency_;
    std::optional<Rational> sample_rate_;
    boost::lockfree::spsc_queue<tracking::TrackingSample> queue_{kQueueCapacity};
    std::optional<tracking::ArrivalDejitter> dejitter_;  // I/O thread only
    std::uint32_t sequence_ = 0;                         // I/O thread only
    std::atomic<std::uint64_t> samples_accepted_{0};
    std::atomic<std::uint64_t> queue_overflows_{0};
    std::atomic<std::uint64_t> lens_clamped_{0};
    std::atomic<std::uint64_t> relocks_{0};
    std::atomic<std::uint64_t> late_arrivals_{0};
    std::atomic<std::int64_t> last_sample_ns_{0};
};

}  // namespace vset::drivers
