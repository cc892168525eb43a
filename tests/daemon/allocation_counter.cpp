// Replaces the global operator new of test_daemon to count each thread's allocations, for tests
// that check a path does not allocate (status_snapshot_test.cpp). Its own file: the compiler
// checks new/delete pairs within one translation unit.
#include <cstdint>
#include <cstdlib>
#include <new>

thread_local std::uint64_t g_allocations = 0;

void* operator new(std::size_t n) {
    ++g_allocations;
    if (void* p = std::malloc(n ? n : 1)) {
        return p;
    }
    throw std::bad_alloc();
}

void operator delete(void* p) noexcept {
    std::free(p);
}

void operator delete(void* p, std::size_t) noexcept {
    std::free(p);
}
