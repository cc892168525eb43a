#include "core/simd.hpp"

#include <atomic>
#include <cstdlib>

namespace vset::simd {

namespace {

bool detect() {
#if defined(VSET_AVX2_KERNELS) && (defined(__x86_64__) || defined(__i386__))
    // This runs from a static initialiser, perhaps before libgcc's own; the check also asks
    // whether the OS saves the YMM registers.
    __builtin_cpu_init();
    return __builtin_cpu_supports("avx2") != 0;
#else
    return false;
#endif
}

const bool kAvailable = detect();
// VSET_NO_AVX2 (set, any value) starts a process on the SSE2 path: to measure it, or to rule the
// AVX2 kernels out.
std::atomic<bool> enabled{kAvailable && std::getenv("VSET_NO_AVX2") == nullptr};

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
