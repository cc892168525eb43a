#include "core/simd.hpp"

#include <atomic>

namespace vset::simd {

namespace {

bool detect() {
#if defined(VSET_AVX2_KERNELS) && (defined(__x86_64__) || defined(__i386__))
    return __builtin_cpu_supports("avx2") != 0;
#else
    return false;
#endif
}

const bool kAvailable = detect();
std::atomic<bool> enabled{kAvailable};

}  // namespace

bool avx2() {
    return enabled.load(std::memory_order_relaxed);
}

bool set_avx2(bool on) {
    return enabled.exchange(on && kAvailable, std::memory_order_relaxed);
}

bool avx2_available() {
    return kAvailable;
}

}  // namespace vset::simd
