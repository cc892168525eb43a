#include "tracking/device_clock.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <stdexcept>

#include "config/reader.hpp"

namespace vset::tracking {
namespace {

// Beyond this a device time is not representable next to the base without risking overflow in
// the fit's sums: a jump.
constexpr std::int64_t kMaxRelativeNs = std::int64_t{1} << 62;
constexpr double kJitterSamples = 256.0;

}  // namespace

CounterWidener::CounterWidener(unsigned bits)
    : bits_(bits), mask_(bits >= 64 ? ~std::uint64_t{0} : (std::uint64_t{1} << bits) - 1) {
    if (bits < 8 || bits > 64) {
        throw std::invalid_argument("counter width must be 8..64 bits, got " + std::to_string(bits));
    }
}

std::int64_t CounterWidener::widen(std::uint64_t raw) {
    raw &= mask_;
    if (!started_) {
        started_ = true;
        last_raw_ = raw;
        value_ = raw;
        last_reversed_ = false;
        return static_cast<std::int64_t>(value_);
    }
    // The step modulo 2^bits, sign-extended from `bits`: [-2^(bits-1), 2^(bits-1)).
    const unsigned shift = 64 - bits_;
    const std::int64_t step = static_cast<std::int64_t>(((raw - last_raw_) & mask_) << shift) >> shift;
    last_reversed_ = step < 0;
    if (last_reversed_) {
        ++reversals_;
    } else if (raw < last_raw_) {
        ++wraps_;
    }
    value_ += static_cast<std::uint64_t>(step);
    last_raw_ = raw;
    return static_cast<std::int64_t>(value_);
}

void device_clock_limits_from(config::Table& t, DeviceClockSettings& s) {
    s.max_skew_ppm = t.number("max_skew_ppm", s.max_skew_ppm, 0.1, 10000.0);
    if (t.has("jump_ms")) {
        s.jump_threshold = Duration::from_ms(t.number("jump_ms", 0.0, 1.0, 10000.0));
    }
}

DeviceClockMap::DeviceClockMap(DeviceClockSettings settings) : settings_(settings) {
    const Rational r = settings_.ticks_per_second;
    if (r.num < 1 || r.num > (std::int64_t{1} << 40) || r.den < 1 || r.den > (std::int64_t{1} << 31)) {
        throw std::invalid_argument("device clock: tick rate " + r.str() + " out of range");
    }
    if (!(settings_.max_skew_ppm >= 0.1 && settings_.max_skew_ppm <= 10000.0) || settings_.jump_threshold.ns <= 0 ||
        settings_.persist.ns <= 0 || settings_.window < 8 || settings_.window > 4096 || settings_.window_span.ns <= 0 ||
        settings_.window_span.ns > 86'400'000'000'000 || settings_.min_fit_points < 2 ||
        settings_.min_fit_points > settings_.window || settings_.min_fit_span.ns < 0) {
        throw std::invalid_argument("device clock: settings out of range");
    }
    // ns per tick = 1e9 den / num, kept exact in lowest terms.
    const std::int64_t num = 1'000'000'000 * r.den;
    const std::int64_t g = std::gcd(num, r.num);
    ns_per_tick_num_ = num / g;
    ns_per_tick_den_ = r.num / g;
    max_skew_ = settings_.max_skew_ppm * 1e-6;
    slot_ns_ = std::max<std::int64_t>(1, settings_.window_span.ns / static_cast<std::int64_t>(settings_.window));
    ring_.resize(settings_.window);
    hull_.reserve(settings_.window);
}

bool DeviceClockMap::to_ns(std::int64_t device_ticks, std::int64_t& x) const {
    const int128 ns = (static_cast<int128>(device_ticks) - tick_base_) * ns_per_tick_num_ / ns_per_tick_den_;
    if (ns > kMaxRelativeNs || ns < -kMaxRelativeNs) {
        return false;
    }
    x = static_cast<std::int64_t>(ns);
    return true;
}

void DeviceClockMap::begin(std::int64_t device_ticks, MonoInstant received) {
    started_ = true;
    tick_base_ = device_ticks;
    host_base_ = received.ns;
    head_ = 0;
    count_ = 0;
    last_x_ = 0;
    last_received_ = received.ns;
    last_mapped_ = received.ns;
    departing_ = false;
    jitter_mean_ = 0.0;
    jitter_peak_ = 0.0;
    push({0, 0});
    refit();
}

MonoInstant DeviceClockMap::reset(Reset why, std::int64_t device_ticks, MonoInstant received) {
    switch (why) {
        case Reset::jump:
            ++counters_.resets_jump;
            break;
        case Reset::backwards:
            ++counters_.resets_backwards;
            break;
        case Reset::gap:
            ++counters_.resets_gap;
            break;
    }
    begin(device_ticks, received);
    return received;
}

MonoInstant DeviceClockMap::host_at(std::int64_t x) const {
    return MonoInstant{host_base_ + x + std::llround(line_at(x))};
}

MonoInstant DeviceClockMap::map(std::int64_t device_ticks, MonoInstant received) {
    ++counters_.samples;
    if (!started_) {
        begin(device_ticks, received);
        return received;
    }
    if (received.ns - last_received_ > settings_.window_span.ns) {
        return reset(Reset::gap, device_ticks, received);
    }
    std::int64_t x = 0;
    if (!to_ns(device_ticks, x)) {
        return reset(Reset::jump, device_ticks, received);
    }
    if (x < last_x_) {
        if (last_x_ - x > settings_.jump_threshold.ns) {
            return reset(Reset::backwards, device_ticks, received);
        }
        ++counters_.reordered;
        const MonoInstant m = host_at(x);
        if (m > received) {
            ++counters_.clamped_future;
            return received;
        }
        return m;
    }
    if (x - last_x_ > settings_.window_span.ns) {
        return reset(Reset::gap, device_ticks, received);
    }
    const std::int64_t y = (received.ns - host_base_) - x;
    const double residual = static_cast<double>(y) - line_at(x);
    const double jump = static_cast<double>(settings_.jump_threshold.ns);
    if (residual < -jump) {
        return reset(Reset::jump, device_ticks, received);
    }
    if (residual > jump) {
        if (!departing_) {
            departing_ = true;
            departing_since_ = x;
        } else if (x - departing_since_ >= settings_.persist.ns) {
            return reset(Reset::jump, device_ticks, received);
        }
    } else {
        departing_ = false;
    }
    push({x, y});
    refit();
    std::int64_t mapped = host_at(x).ns;
    if (mapped < last_mapped_) {
        ++counters_.clamped_previous;
        mapped = last_mapped_;
    }
    if (mapped > received.ns) {
        ++counters_.clamped_future;
        mapped = received.ns;
    }
    last_x_ = x;
    last_received_ = received.ns;
    last_mapped_ = mapped;
    // The jitter over roughly the last kJitterSamples samples: mean and decaying peak.
    const double delay = static_cast<double>(received.ns - mapped);
    jitter_mean_ += (delay - jitter_mean_) / kJitterSamples;
    jitter_peak_ = std::max(delay, jitter_peak_ * (1.0 - 1.0 / kJitterSamples));
    fit_.residual_mean = Duration{std::llround(jitter_mean_)};
    fit_.residual_max = Duration{std::llround(jitter_peak_)};
    return MonoInstant{mapped};
}

void DeviceClockMap::push(Point p) {
    const std::size_t w = ring_.size();
    // One point per time slot of window_span / window: the lowest (against the current slope).
    if (count_ > 0) {
        Point& newest = ring_[(head_ + count_ - 1) % w];
        if (p.x / slot_ns_ == newest.x / slot_ns_) {
            if (static_cast<double>(p.y) - b_ * static_cast<double>(p.x - newest.x) < static_cast<double>(newest.y)) {
                newest = p;
            }
            return;
        }
    }
    if (count_ == w) {
        head_ = (head_ + 1) % w;
        --count_;
    }
    ring_[(head_ + count_) % w] = p;
    ++count_;
    while (count_ > 1 && p.x - ring_[head_].x > settings_.window_span.ns) {
        head_ = (head_ + 1) % w;
        --count_;
    }
}

void DeviceClockMap::refit() {
    const std::size_t w = ring_.size();
    const auto at = [&](std::size_t i) -> const Point& { return ring_[(head_ + i) % w]; };
    x_ref_ = at(0).x;
    // Lower convex hull, left to right (points are in device-time order; of equal times the
    // lowest point counts). Cross products in 128 bits: exact.
    hull_.clear();
    std::int64_t sum_dx = 0;
    for (std::size_t i = 0; i < count_; ++i) {
        const Point& p = at(i);
        sum_dx += p.x - x_ref_;
        if (!hull_.empty() && at(hull_.back()).x == p.x) {
            if (p.y >= at(hull_.back()).y) {
                continue;
            }
            hull_.pop_back();
        }
        while (hull_.size() >= 2) {
            const Point& o = at(hull_[hull_.size() - 2]);
            const Point& a = at(hull_.back());
            const int128 cross =
                static_cast<int128>(a.x - o.x) * (p.y - o.y) - static_cast<int128>(a.y - o.y) * (p.x - o.x);
            if (cross > 0) {
                break;
            }
            hull_.pop_back();
        }
        hull_.push_back(i);
    }
    const double mean_dx = static_cast<double>(sum_dx) / static_cast<double>(count_);
    const std::int64_t span = at(count_ - 1).x - x_ref_;
    const bool fitted = count_ >= settings_.min_fit_points && span >= settings_.min_fit_span.ns && hull_.size() >= 2;
    b_ = prior_b_;
    if (fitted) {
        // The hull edge above the mean device time: the line under all points nearest to them.
        std::size_t j = 0;
        while (j + 2 < hull_.size() && static_cast<double>(at(hull_[j + 1]).x - x_ref_) < mean_dx) {
            ++j;
        }
        const Point& p0 = at(hull_[j]);
        const Point& p1 = at(hull_[j + 1]);
        const double slope = static_cast<double>(p1.y - p0.y) / static_cast<double>(p1.x - p0.x);
        b_ = std::clamp(slope, -max_skew_, max_skew_);
        if (b_ != slope) {
            ++counters_.skew_limited;
        }
        prior_b_ = b_;
    }
    // The lowest line of that slope under every point touches the hull.
    a_ = std::numeric_limits<double>::infinity();
    for (const std::size_t i : hull_) {
        const Point& p = at(i);
        a_ = std::min(a_, static_cast<double>(p.y) - b_ * static_cast<double>(p.x - x_ref_));
    }
    fit_.fitted = fitted;
    fit_.skew_ppm = -b_ / (1.0 + b_) * 1e6;  // host = (1 + b) device: the device runs 1 / (1 + b)
    fit_.points = count_;
    fit_.span = Duration{span};
}

void DeviceClockHealth::store(const DeviceClockMap& m) {
    const DeviceClockCounters& c = m.counters();
    jumps_.store(c.resets_jump, std::memory_order_relaxed);
    backwards_.store(c.resets_backwards, std::memory_order_relaxed);
    gaps_.store(c.resets_gap, std::memory_order_relaxed);
    reordered_.store(c.reordered, std::memory_order_relaxed);
    clamped_.store(c.clamped_future, std::memory_order_relaxed);
    skew_ppb_.store(std::llround(m.fit().skew_ppm * 1000.0), std::memory_order_relaxed);
    fitted_.store(m.fit().fitted, std::memory_order_relaxed);
}

void DeviceClockHealth::fill(std::map<std::string, std::uint64_t>& events) const {
    const auto put = [&events](const char* name, std::uint64_t n) {
        if (n != 0) {
            events[name] = n;
        }
    };
    const std::uint64_t jumps = jumps_.load(std::memory_order_relaxed);
    const std::uint64_t backwards = backwards_.load(std::memory_order_relaxed);
    const std::uint64_t gaps = gaps_.load(std::memory_order_relaxed);
    put("device clock resets", jumps + backwards + gaps);
    put("device clock jumps", jumps);
    put("device clock steps back", backwards);
    put("device clock gaps", gaps);
    put("device clock reordered", reordered_.load(std::memory_order_relaxed));
    put("device clock clamped", clamped_.load(std::memory_order_relaxed));
}

double DeviceClockHealth::skew_ppm() const {
    return static_cast<double>(skew_ppb_.load(std::memory_order_relaxed)) * 1e-3;
}

}  // namespace vset::tracking
