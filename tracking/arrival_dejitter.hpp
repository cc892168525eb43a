// Timestamps for a source that sends at a regular rate but carries no time of its own (FreeD
// over UDP is sent at field rate, locked to the studio reference).
//
// A datagram's kernel receive time is its sample instant plus the device latency plus a delay
// that is never negative: the sender woke late, the network queued it. The earliest arrivals of
// a window therefore show the true phase. This keeps the sample grid t_k = phase + k * period,
// estimates the phase as the lower envelope of (arrival - k * period) over a sliding window of
// samples, and stamps each sample with its grid instant, so one late datagram no longer puts the
// camera at the wrong time. The grid follows a device clock that runs a little fast or slow (the
// window moves), and re-locks after a gap or a jump. Datagrams of a burst (held up together)
// share the slot of the burst's first arrival.
#pragma once

#include <array>
#include <cstdint>

#include "core/time.hpp"

namespace vset::tracking {

struct DejitterCounters {
    std::uint64_t samples = 0;
    std::uint64_t relocks = 0;  // the grid was (re)established: first sample, gap, jump
    std::uint64_t late = 0;     // arrivals more than a quarter period after their grid instant
    std::uint64_t early = 0;    // arrivals before the grid: the phase estimate moved earlier
};

class ArrivalDejitter {
public:
    static constexpr std::size_t kWindow = 64;  // about 1 s at field rate

    // `rate`: the device's nominal sample rate.
    explicit ArrivalDejitter(Rational rate);

    // The sample instant for a datagram received at `arrival` (latency not yet subtracted).
    MonoInstant stamp(MonoInstant arrival);
    const DejitterCounters& counters() const { return counters_; }
    // Arrival minus grid instant of the last sample: the delay this sample suffered (>= 0 once locked).
    Duration last_delay() const { return Duration{last_delay_ns_}; }

private:
    void relock(std::int64_t arrival_ns);

    std::int64_t period_num_;  // period = period_num_ / period_den_ ns, exact
    std::int64_t period_den_;
    std::int64_t base_ns_ = 0;  // arrival of the sample that started the grid (k = 0)
    std::int64_t k_last_ = -1;
    std::array<std::int64_t, kWindow> offsets_{};  // arrival - grid(k), per slot k % kWindow
    std::array<std::int64_t, kWindow> slot_k_{};
    std::int64_t phase_ns_ = 0;  // current lower envelope of the offsets
    std::int64_t last_delay_ns_ = 0;
    bool locked_ = false;
    DejitterCounters counters_;

    std::int64_t grid_ns(std::int64_t k) const;
};

}  // namespace vset::tracking
