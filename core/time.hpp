// Instants, durations and exact field timing.
//
// Every instant in vset is an int64 count of nanoseconds on a named clock. The clock is part of
// the type, so a monotonic instant cannot be compared with a TAI one by accident. Rates are exact
// rationals; the instant of field n is computed from n, never accumulated, so a year of fields
// has exactly zero drift against the rational.
#pragma once

#include <cmath>
#include <compare>
#include <cstdint>
#include <string>

namespace vset {

// 128-bit intermediate for exact rate arithmetic (GCC/Clang; __extension__ keeps -Wpedantic quiet).
__extension__ typedef __int128 int128;

enum class ClockId : std::uint8_t { monotonic, tai };

struct Duration {
    std::int64_t ns = 0;

    // Rounded to the nearest nanosecond (4.35 ms is 4 350 000 ns, not one less).
    static Duration from_seconds(double s) { return Duration{std::llround(s * 1e9)}; }
    static Duration from_ms(double ms) { return Duration{std::llround(ms * 1e6)}; }
    constexpr double seconds() const { return static_cast<double>(ns) * 1e-9; }
    constexpr double ms() const { return static_cast<double>(ns) * 1e-6; }
    constexpr auto operator<=>(const Duration&) const = default;
    constexpr Duration operator+(Duration o) const { return {ns + o.ns}; }
    constexpr Duration operator-(Duration o) const { return {ns - o.ns}; }
    constexpr Duration operator-() const { return {-ns}; }
};

template <ClockId C>
struct Instant {
    std::int64_t ns = 0;

    constexpr auto operator<=>(const Instant&) const = default;
    constexpr Instant operator+(Duration d) const { return {ns + d.ns}; }
    constexpr Instant operator-(Duration d) const { return {ns - d.ns}; }
    constexpr Duration operator-(Instant o) const { return {ns - o.ns}; }
};

using MonoInstant = Instant<ClockId::monotonic>;
using TaiInstant = Instant<ClockId::tai>;

// Reads CLOCK_MONOTONIC (or CLOCK_TAI).
MonoInstant now_monotonic();
TaiInstant now_tai();

// Sleeps until an absolute monotonic instant (clock_nanosleep TIMER_ABSTIME), resuming after signals.
void sleep_until(MonoInstant t);

// An exact positive rational, always stored in lowest terms with den > 0.
struct Rational {
    std::int64_t num = 0;
    std::int64_t den = 1;

    static Rational make(std::int64_t num, std::int64_t den);  // normalises; throws on den == 0
    constexpr bool operator==(const Rational&) const = default;
    double value() const { return static_cast<double>(num) / static_cast<double>(den); }
    Rational inverse() const { return make(den, num); }
    Rational operator*(std::int64_t k) const { return make(num * k, den); }
    std::string str() const;  // "60000/1001"
};

// Parses "60000/1001", "50" or "59.94" (the usual decimal names map to their exact NTSC rationals:
// 23.976, 29.97, 59.94, 119.88). Throws std::invalid_argument on anything else.
Rational parse_rate(const std::string& text);

// A regular tick at an exact rate, aligned to the clock's epoch: tick n happens at
// n / rate seconds after the epoch (the ST 2059-1 alignment rule, with epoch 0 of the clock).
class TickClock {
public:
    explicit TickClock(Rational ticks_per_second);

    Rational rate() const { return rate_; }
    // Exact instant of tick n, rounded down to the nanosecond (128-bit arithmetic).
    std::int64_t instant_ns(std::int64_t n) const;
    // The first tick whose instant is >= t_ns.
    std::int64_t first_tick_at_or_after(std::int64_t t_ns) const;
    // The last tick whose instant is <= t_ns.
    std::int64_t last_tick_at_or_before(std::int64_t t_ns) const;
    // Nominal period, rounded to the nanosecond; for reporting only, never for stepping.
    Duration nominal_period() const;

private:
    Rational rate_;
};

}  // namespace vset
