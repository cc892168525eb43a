// Runs a computation on both vector paths of core/simd.hpp (the AVX2 kernels and the SSE2
// baseline), restoring the process's choice afterwards, so a test can ask that they agree.
#pragma once

#include "core/simd.hpp"

namespace vset::test {

class Avx2Switch {
public:
    explicit Avx2Switch(bool on) : before_(simd::set_avx2(on)) {}
    ~Avx2Switch() { simd::set_avx2(before_); }
    Avx2Switch(const Avx2Switch&) = delete;
    Avx2Switch& operator=(const Avx2Switch&) = delete;

private:
    bool before_;
};

// f() on the SSE2 path, then on the AVX2 path (assign them to compare).
template <class F>
auto on_both_paths(F&& f) {
    struct Both {
        decltype(f()) baseline;
        decltype(f()) avx2;
    };
    Avx2Switch off(false);
    auto baseline = f();
    Avx2Switch on(true);
    return Both{std::move(baseline), f()};
}

}  // namespace vset::test
