// The half every FreeD transport (UDP, serial) shares: a decoded D1 becomes a stamped
// TrackingSample, crosses to the field loop through a bounded lock-free queue, and is counted.
// The transports keep only what is theirs: their bytes, their rejections, their device state.
#pragma once

#include <atomic>
#include <cstdint>
#include <optional>
#include <vector>

#include "core/time.hpp"
#include "drivers/freed.hpp"
#include "drivers/sample_publisher.hpp"
#include "drivers/source.hpp"
#include "tracking/lens.hpp"
#include "tracking/mount.hpp"
#include "tracking/sample.hpp"

namespace vset::drivers {

// What every FreeD source has, whatever the transport. Config keys (in the [[source]] table):
//   camera_id = 255       0..255; 255 accepts every camera
//   latency_ms, sample_rate, [source.mount]   drivers/source_settings.hpp
//   [source.lens]         zoom = [...], hfov_deg = [...] (tracking/lens.hpp); absent:
//                         default_freed_lens()
struct FreedCommonSettings {
    std::uint8_t camera_id = freed::kAnyCamera;
    Duration latency{0};
    // The device's send rate, when it sends on a regular, genlocked grid (most FreeD heads send
    // at field rate): sample instants are then taken from that grid, fitted to the earliest
    // arrivals, instead of from each datagram's jittery receive time. Unset: receive time.
    std::optional<Rational> sample_rate;
    tracking::LensTable lens;  // empty: hfov reported as 0 ("not reported")
    tracking::MountTransform mount;

    SourceTiming timing() const { return {latency, sample_rate}; }
};

// The generic FreeD zoom range 0..0x10000 mapped linearly to 60..5 degrees. Real lenses are far
// from linear; this only keeps an uncalibrated setup usable until a [source.lens] table is written.
tracking::LensTable default_freed_lens();

// Reads the keys above (and finishes [source.lens] and [source.mount]).
void read_freed_common(config::Table& t, FreedCommonSettings& s);

// Fills pose, hfov (from `lens`; `*lens_clamped` set when the zoom lay outside the table), focus
// and the raw zoom/focus counts. Leaves t, received and sequence at their defaults.
tracking::TrackingSample sample_from_d1(const freed::D1& m, const tracking::LensTable& lens, bool* lens_clamped);

// FreeD's lens step in front of the shared SamplePublisher.
class FreedPublisher {
public:
    static constexpr std::size_t kQueueCapacity = SamplePublisher::kQueueCapacity;

    FreedPublisher(tracking::LensTable lens, SourceTiming timing, tracking::MountTransform mount);

    void restart_timing() { publisher_.restart_timing(); }
    // I/O thread only: converts, stamps, counts and queues the sample.
    void publish(const freed::D1& m, MonoInstant received);
    void drain(std::vector<tracking::TrackingSample>& out) { publisher_.drain(out); }
    // SamplePublisher's health and the event "lens clamped".
    void fill_health(SourceHealth& h) const;
    std::uint64_t lens_clamped() const { return lens_clamped_.load(std::memory_order_relaxed); }

private:
    tracking::LensTable lens_;
    SamplePublisher publisher_;
    std::atomic<std::uint64_t> lens_clamped_{0};
};

}  // namespace vset::drivers
