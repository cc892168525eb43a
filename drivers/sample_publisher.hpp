// The half every source shares: a decoded device report becomes a stamped TrackingSample in the
// studio world, crosses from the source's I/O thread to the field loop through a bounded
// lock-free queue, and is counted. Sources keep only what is theirs: bytes, rejections, device
// state.
#pragma once

#include <atomic>
#include <cstdint>
#include <optional>
#include <vector>

#include <boost/lockfree/spsc_queue.hpp>

#include "core/time.hpp"
#include "drivers/source.hpp"
#include "drivers/source_settings.hpp"
#include "tracking/arrival_dejitter.hpp"
#include "tracking/mount.hpp"
#include "tracking/sample.hpp"

namespace vset::drivers {

class SamplePublisher {
public:
    static constexpr std::size_t kQueueCapacity = 1024;

    SamplePublisher(SourceTiming timing, tracking::MountTransform mount);

    // At start(): forget the previous run's timestamp grid.
    void restart_timing();
    // I/O thread only. `s.pose` is the device's report (its moving frame in its reference frame);
    // the mount transform is applied here, and t, received and sequence are set:
    //   t = (device_time if given, else the arrival grid if a sample_rate is set, else received)
    //       - latency
    // `device_time` is the device's own sample instant already on CLOCK_MONOTONIC (e.g. a PTP
    // timestamp mapped through the host's clock offset).
    void publish(tracking::TrackingSample s, MonoInstant received, std::optional<MonoInstant> device_time = {});
    // Field loop only (single consumer); never blocks.
    void drain(std::vector<tracking::TrackingSample>& out);
    // Any thread: samples_accepted and last_sample (neither counts "lost" samples),
    // queue_overflows, and the events
    // "timestamp relocks" and "late arrivals" (only those that occurred).
    void fill_health(SourceHealth& h) const;

    const tracking::MountTransform& mount() const { return mount_; }

private:
    SourceTiming timing_;
    tracking::MountTransform mount_;
    boost::lockfree::spsc_queue<tracking::TrackingSample> queue_{kQueueCapacity};
    std::optional<tracking::ArrivalDejitter> dejitter_;  // I/O thread only
    std::uint32_t sequence_ = 0;                         // I/O thread only
    std::atomic<std::uint64_t> samples_accepted_{0};
    std::atomic<std::uint64_t> queue_overflows_{0};
    std::atomic<std::uint64_t> relocks_{0};
    std::atomic<std::uint64_t> late_arrivals_{0};
    std::atomic<std::int64_t> last_sample_ns_{0};
};

}  // namespace vset::drivers
