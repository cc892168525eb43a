// Counts every heap allocation of the process (all threads) while a CountingScope is alive: the
// test program replaces malloc and its relatives (counting_malloc.cpp), so operator new,
// std::vector, cv::Mat (cv::fastMalloc) and the OpenCV pool's workers are all seen.
//
// Each allocation is also attributed, from its call stack: "own" when the code that asked for
// the memory is ours (the program's own code, including a cv::Mat it creates or an OpenCV core
// function it calls that allocates), "library" when it is scratch that an OpenCV function other
// than the core's allocation helpers (warpPerspective, resize, remap, ...) or TBB takes inside.
#pragma once

#include <cstdint>

namespace vset::testing {

// False in builds where the allocator cannot be replaced (sanitizers bring their own).
bool allocation_counting_available();

class CountingScope {
public:
    CountingScope();
    ~CountingScope();
    CountingScope(const CountingScope&) = delete;
    CountingScope& operator=(const CountingScope&) = delete;
    // Allocations (malloc, calloc, realloc, memalign and friends) since the scope began.
    std::uint64_t allocations() const;
    std::uint64_t own() const;      // asked for by our code
    std::uint64_t library() const;  // scratch inside an OpenCV or TBB function
    // The size of the largest of them, in bytes (what to look for when the count is not 0).
    std::uint64_t largest() const;
};

}  // namespace vset::testing
