// Randomness for simulated devices that a test can predict: every random number of sample k is
// a pure function of (seed, k), so turning one fault on never changes another sample's noise.
#pragma once

#include <cmath>
#include <cstdint>

namespace vset::sim {

inline std::uint64_t splitmix64(std::uint64_t x) {
    x += 0x9e3779b97f4a7c15ULL;
    x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
    x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
    return x ^ (x >> 31);
}

// A tiny counter-based generator: the random numbers of sample k depend on (seed, k) only, or on
// (seed, k, stream) where one sample needs several independent draws (noise, faults, per node).
class SampleRandom {
public:
    SampleRandom(std::uint64_t seed, std::int64_t k)
        : state_(splitmix64(seed ^ splitmix64(static_cast<std::uint64_t>(k)))) {}
    SampleRandom(std::uint64_t seed, std::int64_t k, std::uint64_t stream)
        : state_(splitmix64(seed ^ splitmix64(static_cast<std::uint64_t>(k) ^ splitmix64(stream)))) {}
    std::uint64_t bits() { return state_ = splitmix64(state_); }
    std::uint8_t byte() { return static_cast<std::uint8_t>(bits() >> 56); }
    double uniform() {  // in (0, 1)
        state_ = splitmix64(state_);
        return (static_cast<double>(state_ >> 11) + 0.5) * (1.0 / 9007199254740992.0);
    }
    double gaussian() {  // Box-Muller
        const double u1 = uniform();
        const double u2 = uniform();
        return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
    }

private:
    std::uint64_t state_;
};

inline double wrap_degrees(double a) {
    a = std::fmod(a, 360.0);
    if (a > 180.0) {
        a -= 360.0;
    } else if (a <= -180.0) {
        a += 360.0;
    }
    return a;
}

}  // namespace vset::sim
