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
#include "drivers/freed_profile.hpp"
#include "drivers/sample_publisher.hpp"
#include "drivers/source.hpp"
#include "tracking/lens.hpp"
#include "tracking/mount.hpp"
#include "tracking/sample.hpp"

namespace vset::drivers {

// What every FreeD source has, whatever the transport. Config keys (in the [[source]] table):
//   camera_id = 255       0..255; 255 accepts every camera
//   latency_ms, sample_rate, [source.mount]   drivers/source_settings.hpp
//   profile = "generic"   the vendor's meaning of zoom, focus and spare: generic, sony, panasonic,
//                         z-cam, stype (or ncam), signed (drivers/freed_profile.hpp)
//   sensor_width_mm = 23.76  z-cam only, without a lens table: hfov from the reported focal length
//   [source.lens]         zoom = [...], hfov_deg = [...] (tracking/lens.hpp) over the profile's zoom
//                         value; absent: the profile's default (default_lens_for)
struct FreedCommonSettings {
    std::uint8_t camera_id = freed::kAnyCamera;
    Duration latency{0};
    // The device's send rate, when it sends on a regular, genlocked grid (most FreeD heads send
    // at field rate): sample instants are then taken from that grid, fitted to the earliest
    // arrivals, instead of from each datagram's jittery receive time. Unset: receive time.
    std::optional<Rational> sample_rate;
    FreedProfile profile = FreedProfile::generic;
    tracking::LensTable lens;        // empty: hfov from the focal length (z-cam), else 0 ("not reported")
    double sensor_width_mm = 23.76;  // Super 35 (Z-CAM E2-S6/F6); the M4's four thirds is 18.96
    tracking::MountTransform mount;

    SourceTiming timing() const { return {latency, sample_rate}; }
};

// The generic FreeD zoom range 0..0x10000 mapped linearly to 60..5 degrees (default_lens_for
// generic). Real lenses are far from linear; this only keeps an uncalibrated setup usable until a
// [source.lens] table is written.
tracking::LensTable default_freed_lens();

// Reads the keys above (and finishes [source.lens] and [source.mount]).
void read_freed_common(config::Table& t, FreedCommonSettings& s);

// Fills pose (the device's report: the mount is applied by the publisher), hfov (the profile's
// zoom value through `s.lens`, `*lens_clamped` set when it lay outside the table; or from the
// focal length), focus_m and iris where the profile reports them, and the raw zoom/focus
// counts. Leaves t, received and sequence at their defaults.
tracking::TrackingSample sample_from_d1(const freed::D1& m, const FreedCommonSettings& s, bool* lens_clamped);

// FreeD's lens step in front of the shared SamplePublisher.
class FreedPublisher {
public:
    static constexpr std::size_t kQueueCapacity = SamplePublisher::kQueueCapacity;

    explicit FreedPublisher(const FreedCommonSettings& settings);

    void restart_timing() {
        publisher_.restart_timing();
        last_counter_.reset();
    }
    // I/O thread only: converts, stamps, counts and queues the sample.
    void publish(const freed::D1& m, MonoInstant received);
    void drain(std::vector<tracking::TrackingSample>& out) { publisher_.drain(out); }
    // SamplePublisher's health and the events "lens clamped" and "frame counter gaps" (sony,
    // z-cam: the 4-bit counter in spare skipped a value: messages lost on the way).
    void fill_health(SourceHealth& h) const;
    std::uint64_t lens_clamped() const { return lens_clamped_.load(std::memory_order_relaxed); }

private:
    FreedCommonSettings settings_;
    SamplePublisher publisher_;
    std::optional<unsigned> last_counter_;  // I/O thread only
    std::atomic<std::uint64_t> lens_clamped_{0};
    std::atomic<std::uint64_t> counter_gaps_{0};
};

}  // namespace vset::drivers
