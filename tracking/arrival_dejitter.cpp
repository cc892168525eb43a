#include "tracking/arrival_dejitter.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace vset::tracking {

namespace {

// A gap longer than this many periods, or an arrival this far off the grid, re-locks.
constexpr std::int64_t kRelockPeriods = 8;

}  // namespace

ArrivalDejitter::ArrivalDejitter(Rational rate) : period_num_(rate.den * 1'000'000'000), period_den_(rate.num) {}

std::int64_t ArrivalDejitter::grid_ns(std::int64_t k) const {
    return base_ns_ + static_cast<std::int64_t>(static_cast<int128>(k) * period_num_ / period_den_);
}

void ArrivalDejitter::relock(std::int64_t arrival_ns) {
    base_ns_ = arrival_ns;
    k_last_ = 0;
    offsets_.fill(0);
    slot_k_.fill(std::numeric_limits<std::int64_t>::min());
    slot_k_[0] = 0;
    phase_ns_ = 0;
    locked_ = true;
    ++counters_.relocks;
}

MonoInstant ArrivalDejitter::stamp(MonoInstant arrival) {
    ++counters_.samples;
    const std::int64_t period_ns = period_num_ / period_den_;
    if (!locked_) {
        relock(arrival.ns);
        last_delay_ns_ = 0;
        return arrival;
    }
    // Which grid slot this arrival belongs to. Delays are one-sided, so the slot is the last
    // grid instant at or before the arrival; a quarter period of margin absorbs a phase estimate
    // that is slightly late. Delays up to three quarters of a period are placed exactly.
    const double rel = static_cast<double>(arrival.ns - base_ns_ - phase_ns_ + period_ns / 4) *
                       static_cast<double>(period_den_) / static_cast<double>(period_num_);
    std::int64_t k = static_cast<std::int64_t>(std::floor(rel));
    if (k < k_last_) {
        // Part of a burst held up on the way: without a sequence number it cannot be placed
        // earlier than the slot already taken, so it shares it (the pose history keeps the
        // newest sample of a slot). Never a step backwards, never a push of later samples.
        k = k_last_;
    }
    const std::int64_t offset = arrival.ns - grid_ns(k);
    if (k - k_last_ > kRelockPeriods || offset - phase_ns_ > kRelockPeriods * period_ns ||
        offset - phase_ns_ < -kRelockPeriods * period_ns) {
        relock(arrival.ns);
        last_delay_ns_ = 0;
        return arrival;
    }
    k_last_ = k;
    const std::size_t slot = static_cast<std::size_t>(k % static_cast<std::int64_t>(kWindow));
    offsets_[slot] = offset;
    slot_k_[slot] = k;
    // The lower envelope over the samples of the last kWindow slots.
    std::int64_t env = offset;
    for (std::size_t i = 0; i < kWindow; ++i) {
        if (slot_k_[i] > k - static_cast<std::int64_t>(kWindow)) {
            env = std::min(env, offsets_[i]);
        }
    }
    if (env < phase_ns_) {
        ++counters_.early;
    }
    phase_ns_ = env;
    last_delay_ns_ = offset - phase_ns_;
    if (last_delay_ns_ > period_ns / 4) {
        ++counters_.late;
    }
    return MonoInstant{grid_ns(k) + phase_ns_};
}

}  // namespace vset::tracking
