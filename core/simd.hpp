// Which vector kernels the per-field hot loops run. The build's baseline is x86-64's SSE2
// (OpenCV's 128-bit universal intrinsics); the hottest row kernels also have an AVX2 version
// (files named *_avx2.cpp, the only ones compiled with -mavx2, holding nothing but those
// kernels), chosen at run time where the CPU has AVX2, so the same binary runs on a machine
// without it. The AVX2 kernels do the same arithmetic in the same order as the SSE2 path (mul
// then add, never a fused multiply-add, which SSE2 lacks), so both give the same bits.
#pragma once

namespace vset::simd {

// Whether the AVX2 kernels run: the CPU has AVX2 and they have not been switched off (set_avx2,
// or the environment variable VSET_NO_AVX2 at start).
bool avx2();
// Switches the AVX2 kernels off (false) or back on (true: only where the CPU has them, and the
// build has them); returns the previous avx2(). For tests and benchmarks that compare the two
// paths; between fields only (the kernels read it per row).
bool set_avx2(bool on);
// Whether this CPU and build could run them at all.
bool avx2_available();

}  // namespace vset::simd
