// A device's own clock on this host's CLOCK_MONOTONIC.
//
// A device that stamps its samples (a free-running tick counter, a tracker's own nanosecond
// clock) tells us when it measured, but on its own time base: another origin, a crystal a few
// ppm off, a counter that wraps every minute. This maps such timestamps to host time with a
// running offset-and-skew fit against the host receive times of the same samples.
//
// Model: receive = host(device) + delay, delay >= 0 (USB polling, the network, a late reader
// thread), never negative. host(device) = device + offset + skew * device is therefore the LOWER
// envelope of the (device, receive) points. Over a sliding window (the lowest point of each time
// slot, so the window is long and its cost fixed) the fit takes the line under
// every point whose summed distance to the points is least: the edge of the window's lower
// convex hull above the mean device time (the classic linear-programming skew estimate, exact,
// no iteration and no tuning), its slope clamped to the configured skew bound. Until the window
// has enough points and span the skew is not trusted: the line keeps the previous skew (0 at
// first) and only its offset follows the points, min(receive - skew * device).
//
// With an unsynchronised clock, the constant part of the device's delay (its own processing,
// the shortest transport) cannot be told from the clock offset: the mapped instant is when the
// sample would have arrived with the least delay seen. The source's configured latency still
// applies on top; what the map removes is the jitter and the drift.
//
// Jumps reset the fit (and are counted by reason):
//   backwards: the device time went back by more than jump_threshold (a reset device clock);
//              smaller steps back are "reordered": mapped with the current line, not fitted;
//   jump:      a point more than jump_threshold BELOW the line (the device clock leapt ahead:
//              a negative delay is impossible), or points more than jump_threshold above it for
//              `persist` of device time without one coming back (the clock stepped back by less
//              than the gap between samples, or the host's delay floor moved); one burst of late
//              arrivals is shorter than that and leaves the fit alone;
//   gap:       no sample for longer than the window span (the device time or the host time).
// After a reset the line starts again from the new point, keeping the last fitted skew.
//
// Clamps on the output (counted): never later than the receive time (a sample cannot describe
// the future), and within one fit never earlier than the previous sample's mapped instant when
// the device says it is not earlier (the line may be re-fitted between two samples).
//
// Arithmetic: device times are converted to nanoseconds from a base tick in 128-bit integers,
// points are int64 nanoseconds from the fit's base, and doubles only ever see differences from
// the window's oldest point (under the window span), so a year of uptime loses nothing.
// Cost per sample: O(window) integer work over preallocated arrays, no allocation.
#pragma once

#include <atomic>
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "core/time.hpp"

namespace vset::config {
class Table;
}

namespace vset::tracking {

// Widens an N-bit wrapping counter (N = 8..64) to int64. Each value is taken as the step from
// the previous one that is shortest modulo 2^N: a step forward of less than half the range is a
// forward step (crossing 2^N - 1 -> 0 is a wrap, counted); anything else, including a forward
// jump of more than half the range (which cannot be told from a small step back), is a step
// BACK: reported as a reversal and widened to a smaller value, never taken for a wrap. The
// widened value so tracks the device's own count; a DeviceClockMap decides what a step back or
// a jump means for time.
class CounterWidener {
public:
    explicit CounterWidener(unsigned bits);  // throws std::invalid_argument outside 8..64

    // Only the low `bits` bits of `raw` are used. The first value after construction or
    // restart() is `raw` itself.
    std::int64_t widen(std::uint64_t raw);
    // The next value starts a new run (a re-plugged device restarts its counter).
    void restart() { started_ = false; }

    unsigned bits() const { return bits_; }
    bool last_reversed() const { return last_reversed_; }
    std::uint64_t wraps() const { return wraps_; }
    std::uint64_t reversals() const { return reversals_; }

private:
    unsigned bits_;
    std::uint64_t mask_;
    bool started_ = false;
    bool last_reversed_ = false;
    std::uint64_t last_raw_ = 0;
    std::uint64_t value_ = 0;  // unsigned: two's complement wrap of the int64 result is defined
    std::uint64_t wraps_ = 0;
    std::uint64_t reversals_ = 0;
};

struct DeviceClockSettings {
    // The device's tick rate: ticks per device second (1e9 for a nanosecond clock). num and den
    // at most 2^40 and 2^31.
    Rational ticks_per_second{1'000'000'000, 1};
    double max_skew_ppm = 500.0;          // |skew| bound of the fit, 0.1..10000
    Duration jump_threshold{20'000'000};  // 20 ms: departures from the line that are jumps
    Duration persist{1'000'000'000};      // how long points may sit above the line by that much
    // The fit's window: the lowest point of each of `window` equal time slots (8..4096,
    // allocated once) over the last window_span of device time (at most a day). The span sets
    // the skew's accuracy: 20 s keep 100 Hz samples with 1 ms mean jitter within ~15 us.
    std::size_t window = 256;
    Duration window_span{20'000'000'000};
    // The skew is fitted once the window holds this many points over this much device time.
    std::size_t min_fit_points = 16;
    Duration min_fit_span{1'000'000'000};
};

// Reads the optional limits max_skew_ppm (0.1..10000) and jump_ms (1..10000) from `t` into `s`;
// throws config::ConfigError at the key.
void device_clock_limits_from(config::Table& t, DeviceClockSettings& s);

struct DeviceClockCounters {
    std::uint64_t samples = 0;
    std::uint64_t resets_jump = 0;
    std::uint64_t resets_backwards = 0;
    std::uint64_t resets_gap = 0;
    std::uint64_t reordered = 0;         // device time a little back: mapped with the line, not fitted
    std::uint64_t clamped_future = 0;    // the line put the sample after its receive time
    std::uint64_t clamped_previous = 0;  // the line put the sample before the previous one
    std::uint64_t skew_limited = 0;      // fits whose envelope wanted more than max_skew_ppm
    std::uint64_t resets() const { return resets_jump + resets_backwards + resets_gap; }
};

struct DeviceClockFit {
    bool fitted = false;  // the skew comes from the window (else: the last one, offset only)
    double skew_ppm = 0;  // how fast the device clock runs against the host's: + is fast
    std::size_t points = 0;
    Duration span;           // device time the window covers
    Duration residual_mean;  // mean delay above the line over the window: the jitter
    Duration residual_max;   // the largest
};

class DeviceClockMap {
public:
    // Throws std::invalid_argument for settings out of the ranges above.
    explicit DeviceClockMap(DeviceClockSettings settings);

    // The host instant of a sample the device stamped `device_ticks` and this host received at
    // `received` (both of the same sample). Never later than `received`.
    MonoInstant map(std::int64_t device_ticks, MonoInstant received);
    // Forgets the fit (a new run: the source restarted, the device was re-plugged); keeps the
    // counters and the last skew. Not counted as a reset.
    void restart() { started_ = false; }

    const DeviceClockCounters& counters() const { return counters_; }
    const DeviceClockFit& fit() const { return fit_; }
    const DeviceClockSettings& settings() const { return settings_; }

private:
    struct Point {
        std::int64_t x;  // device ns from the base
        std::int64_t y;  // (receive - host base) - x: the offset this point saw
    };
    enum class Reset : std::uint8_t { jump, backwards, gap };

    void begin(std::int64_t device_ticks, MonoInstant received);
    MonoInstant reset(Reset why, std::int64_t device_ticks, MonoInstant received);
    bool to_ns(std::int64_t device_ticks, std::int64_t& x) const;
    void push(Point p);
    void refit();
    double line_at(std::int64_t x) const { return a_ + b_ * static_cast<double>(x - x_ref_); }
    MonoInstant host_at(std::int64_t x) const;

    DeviceClockSettings settings_;
    std::int64_t ns_per_tick_num_;  // ns = ticks * num / den, exact
    std::int64_t ns_per_tick_den_;
    double max_skew_;
    bool started_ = false;
    std::int64_t tick_base_ = 0;
    std::int64_t host_base_ = 0;
    std::vector<Point> ring_;  // window, chronological from head_
    std::size_t head_ = 0, count_ = 0;
    std::int64_t slot_ns_ = 1;       // window_span / window
    std::vector<std::size_t> hull_;  // scratch: lower hull vertices (indices into ring_)
    std::int64_t x_ref_ = 0;         // the line is a_ + b_ (x - x_ref_)
    double a_ = 0.0, b_ = 0.0;
    double prior_b_ = 0.0;  // the last fitted slope, kept across resets
    std::int64_t last_x_ = 0;
    std::int64_t last_received_ = 0;
    std::int64_t last_mapped_ = 0;
    double jitter_mean_ = 0.0, jitter_peak_ = 0.0;
    bool departing_ = false;
    std::int64_t departing_since_ = 0;
    DeviceClockCounters counters_;
    DeviceClockFit fit_;
};

// A DeviceClockMap's figures for SourceHealth, written by the source's I/O thread and read by
// any thread.
class DeviceClockHealth {
public:
    void store(const DeviceClockMap& m);
    // Adds the non-zero events: "device clock resets" (all reasons) and by reason "device clock
    // jumps", "device clock steps back", "device clock gaps"; "device clock reordered", "device
    // clock clamped" (after the receive time).
    void fill(std::map<std::string, std::uint64_t>& events) const;
    double skew_ppm() const;
    bool fitted() const { return fitted_.load(std::memory_order_relaxed); }

private:
    std::atomic<std::uint64_t> jumps_{0}, backwards_{0}, gaps_{0}, reordered_{0}, clamped_{0};
    std::atomic<std::int64_t> skew_ppb_{0};
    std::atomic<bool> fitted_{false};
};

}  // namespace vset::tracking
