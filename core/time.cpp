#include "core/time.hpp"

#include <cerrno>
#include <cmath>
#include <ctime>
#include <numeric>
#include <stdexcept>

namespace vset {

namespace {

std::int64_t read_clock(clockid_t id) {
    timespec ts{};
    clock_gettime(id, &ts);
    return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

// floor(a / b) for b > 0, on 128-bit values.
int128 floor_div(int128 a, int128 b) {
    int128 q = a / b;
    if ((a % b != 0) && (a < 0)) {
        --q;
    }
    return q;
}

}  // namespace

MonoInstant now_monotonic() {
    return MonoInstant{read_clock(CLOCK_MONOTONIC)};
}
TaiInstant now_tai() {
    return TaiInstant{read_clock(CLOCK_TAI)};
}

void sleep_until(MonoInstant t) {
    timespec ts{};
    ts.tv_sec = static_cast<time_t>(t.ns / 1'000'000'000);
    ts.tv_nsec = static_cast<long>(t.ns % 1'000'000'000);
    while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
    }
}

Rational Rational::make(std::int64_t num, std::int64_t den) {
    if (den == 0) {
        throw std::invalid_argument("rational with zero denominator");
    }
    if (den < 0) {
        num = -num;
        den = -den;
    }
    const std::int64_t g = std::gcd(num < 0 ? -num : num, den);
    return Rational{num / (g == 0 ? 1 : g), den / (g == 0 ? 1 : g)};
}

std::string Rational::str() const {
    return den == 1 ? std::to_string(num) : std::to_string(num) + "/" + std::to_string(den);
}

Rational parse_rate(const std::string& text) {
    auto bad = [&]() {
        return std::invalid_argument("not a rate: '" + text + "' (expected e.g. 50, 59.94 or 60000/1001)");
    };
    if (text.empty()) {
        throw bad();
    }
    const auto slash = text.find('/');
    try {
        if (slash != std::string::npos) {
            std::size_t used_n = 0;
            std::size_t used_d = 0;
            const long long n = std::stoll(text.substr(0, slash), &used_n);
            const long long d = std::stoll(text.substr(slash + 1), &used_d);
            if (used_n != slash || used_d != text.size() - slash - 1 || n <= 0 || d <= 0) {
                throw bad();
            }
            return Rational::make(n, d);
        }
        static const struct {
            const char* name;
            std::int64_t num, den;
        } ntsc[] = {{"23.976", 24000, 1001},
                    {"23.98", 24000, 1001},
                    {"29.97", 30000, 1001},
                    {"59.94", 60000, 1001},
                    {"119.88", 120000, 1001}};
        for (const auto& e : ntsc) {
            if (text == e.name) {
                return Rational::make(e.num, e.den);
            }
        }
        std::size_t used = 0;
        const long long n = std::stoll(text, &used);
        if (used != text.size() || n <= 0) {
            throw bad();
        }
        return Rational::make(n, 1);
    } catch (const std::invalid_argument&) {
        throw bad();
    } catch (const std::out_of_range&) {
        throw bad();
    }
}

TickClock::TickClock(Rational ticks_per_second) : rate_(ticks_per_second) {
    if (rate_.num <= 0 || rate_.den <= 0) {
        throw std::invalid_argument("tick rate must be positive");
    }
}

std::int64_t TickClock::instant_ns(std::int64_t n) const {
    // n ticks at num/den per second last n * den / num seconds.
    const int128 v = static_cast<int128>(n) * rate_.den * 1'000'000'000;
    return static_cast<std::int64_t>(floor_div(v, rate_.num));
}

std::int64_t TickClock::last_tick_at_or_before(std::int64_t t_ns) const {
    // Largest n with floor(n*den*1e9/num) <= t  <=>  n*den*1e9 < (t+1)*num  <=>  n <= floor(((t+1)*num - 1) /
    // (den*1e9)).
    const int128 num = static_cast<int128>(t_ns + 1) * rate_.num - 1;
    return static_cast<std::int64_t>(floor_div(num, static_cast<int128>(rate_.den) * 1'000'000'000));
}

std::int64_t TickClock::first_tick_at_or_after(std::int64_t t_ns) const {
    const std::int64_t n = last_tick_at_or_before(t_ns);
    return instant_ns(n) == t_ns ? n : n + 1;
}

Duration TickClock::nominal_period() const {
    return Duration{instant_ns(1'000'000) / 1'000'000};
}

}  // namespace vset
