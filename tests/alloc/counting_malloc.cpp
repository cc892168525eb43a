#include "counting_malloc.hpp"

#include <cerrno>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include <dlfcn.h>
#include <execinfo.h>
#include <link.h>
#include <unistd.h>

// glibc's own entry points, which the replacements below forward to.
extern "C" {
void* __libc_malloc(std::size_t size);
void* __libc_calloc(std::size_t n, std::size_t size);
void* __libc_realloc(void* p, std::size_t size);
void* __libc_memalign(std::size_t alignment, std::size_t size);
void __libc_free(void* p);
}

namespace {

// Plain globals touched with the builtins: the allocator runs before any constructor, on every
// thread, and must not allocate or take locks itself.
bool g_counting = false;
std::uint64_t g_allocations = 0;
std::uint64_t g_own = 0;
std::uint64_t g_library = 0;
std::uint64_t g_largest = 0;
// VSET_ALLOC_TRACE=N: the call stacks of the first N allocations attributed to our code go to
// stderr (backtrace_symbols_fd does not allocate); resolve them with addr2line.
long g_trace_left = 0;
thread_local bool t_inside = false;

// Executable mappings, read from /proc/self/maps before counting starts.
struct Range {
    std::uintptr_t lo = 0;
    std::uintptr_t hi = 0;
};
enum class Kind : std::uint8_t { runtime, opencv_core, library };
struct Mapping {
    Range range;
    Kind kind;
};
Mapping g_maps[128];
int g_map_count = 0;

void load_mappings() {
    g_map_count = 0;
    std::FILE* f = std::fopen("/proc/self/maps", "r");
    if (f == nullptr) {
        return;
    }
    char line[512];
    while (g_map_count < 128 && std::fgets(line, sizeof line, f) != nullptr) {
        unsigned long lo = 0;
        unsigned long hi = 0;
        char perms[8] = {};
        if (std::sscanf(line, "%lx-%lx %7s", &lo, &hi, perms) != 3 || perms[2] != 'x') {
            continue;
        }
        Kind kind;
        if (std::strstr(line, "libstdc++") || std::strstr(line, "libc.so") || std::strstr(line, "libgcc_s")) {
            kind = Kind::runtime;
        } else if (std::strstr(line, "libopencv_core")) {
            kind = Kind::opencv_core;
        } else if (std::strstr(line, "libopencv") || std::strstr(line, "libtbb")) {
            kind = Kind::library;
        } else {
            continue;
        }
        g_maps[g_map_count++] = {{lo, hi}, kind};
    }
    std::fclose(f);
}

// -1: our code (or unknown); otherwise the mapping's kind.
int kind_of(void* address) {
    const auto a = reinterpret_cast<std::uintptr_t>(address);
    for (int i = 0; i < g_map_count; ++i) {
        if (a >= g_maps[i].range.lo && a < g_maps[i].range.hi) {
            return static_cast<int>(g_maps[i].kind);
        }
    }
    return -1;
}

// A standard-library template instantiated in this program (std::vector<int>::_M_default_append
// that OpenCV's inline code calls lands here too): exported, because a library refers to it.
bool std_template_here(void* address) {
    Dl_info info{};
    void* extra = nullptr;
    if (dladdr1(address, &info, &extra, RTLD_DL_SYMENT) == 0 || extra == nullptr || info.dli_sname == nullptr) {
        return false;
    }
    const auto* sym = static_cast<const ElfW(Sym)*>(extra);
    const auto a = reinterpret_cast<std::uintptr_t>(address);
    const auto start = reinterpret_cast<std::uintptr_t>(info.dli_saddr);
    if (a < start || a >= start + sym->st_size) {
        return false;  // the nearest exported symbol, not the function the address is in
    }
    const char* n = info.dli_sname;
    return std::strncmp(n, "_ZNSt", 5) == 0 || std::strncmp(n, "_ZNKSt", 6) == 0 || std::strncmp(n, "_ZSt", 4) == 0 ||
           std::strncmp(n, "_ZN9__gnu_cxx", 13) == 0;
}

// Who asked: the first frame above the allocator that is neither the C/C++ runtime nor one of
// OpenCV core's allocation helpers (fastMalloc, Mat::create, ...) nor a standard-library
// template. Our code: own.
bool asked_by_library(void** frames, int n) {
    // frames[0..]: attribute(), count(), malloc() (or its relatives), then the callers.
    for (int i = 3; i < n; ++i) {
        const int k = kind_of(frames[i]);
        if (k == static_cast<int>(Kind::runtime) || k == static_cast<int>(Kind::opencv_core) ||
            (k < 0 && std_template_here(frames[i]))) {
            continue;
        }
        return k == static_cast<int>(Kind::library);
    }
    return false;
}

__attribute__((noinline)) void attribute() {
    void* frames[40];
    const int n = backtrace(frames, 40);
    if (asked_by_library(frames, n)) {
        __atomic_fetch_add(&g_library, 1, __ATOMIC_RELAXED);
        return;
    }
    __atomic_fetch_add(&g_own, 1, __ATOMIC_RELAXED);
    if (__atomic_fetch_sub(&g_trace_left, 1, __ATOMIC_RELAXED) > 0) {
        static const char kHeader[] = "-- allocation by our code:\n";
        (void)!write(2, kHeader, sizeof kHeader - 1);
        backtrace_symbols_fd(frames, n, 2);
    }
}

__attribute__((noinline)) void count(std::size_t size) {
    if (!__atomic_load_n(&g_counting, __ATOMIC_RELAXED) || t_inside) {
        return;
    }
    t_inside = true;
    __atomic_fetch_add(&g_allocations, 1, __ATOMIC_RELAXED);
    std::uint64_t seen = __atomic_load_n(&g_largest, __ATOMIC_RELAXED);
    while (size > seen &&
           !__atomic_compare_exchange_n(&g_largest, &seen, size, true, __ATOMIC_RELAXED, __ATOMIC_RELAXED)) {
    }
    attribute();
    t_inside = false;
}

}  // namespace

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
namespace vset::testing {
bool allocation_counting_available() {
    return false;
}
}  // namespace vset::testing
#else
namespace vset::testing {
bool allocation_counting_available() {
    return true;
}
}  // namespace vset::testing

extern "C" {
void* malloc(std::size_t size) {
    count(size);
    return __libc_malloc(size);
}
void* calloc(std::size_t n, std::size_t size) {
    count(n * size);
    return __libc_calloc(n, size);
}
void* realloc(void* p, std::size_t size) {
    count(size);
    return __libc_realloc(p, size);
}
void free(void* p) {
    __libc_free(p);
}
void* memalign(std::size_t alignment, std::size_t size) {
    count(size);
    return __libc_memalign(alignment, size);
}
void* aligned_alloc(std::size_t alignment, std::size_t size) {
    count(size);
    return __libc_memalign(alignment, size);
}
int posix_memalign(void** out, std::size_t alignment, std::size_t size) {
    if (alignment < sizeof(void*) || (alignment & (alignment - 1)) != 0) {
        return EINVAL;
    }
    count(size);
    void* p = __libc_memalign(alignment, size);
    if (p == nullptr) {
        return ENOMEM;
    }
    *out = p;
    return 0;
}
void* valloc(std::size_t size) {
    count(size);
    return __libc_memalign(4096, size);
}
}
#endif

namespace vset::testing {

CountingScope::CountingScope() {
    // Everything that allocates happens here, before counting: the mappings (a library loaded
    // later is attributed to our code, the strict side), and backtrace's first call, which
    // loads libgcc_s.
    load_mappings();
    void* warm[4];
    (void)backtrace(warm, 4);
    const char* env = std::getenv("VSET_ALLOC_TRACE");
    __atomic_store_n(&g_trace_left, env ? std::atol(env) : 0L, __ATOMIC_RELAXED);
    __atomic_store_n(&g_allocations, 0, __ATOMIC_RELAXED);
    __atomic_store_n(&g_own, 0, __ATOMIC_RELAXED);
    __atomic_store_n(&g_library, 0, __ATOMIC_RELAXED);
    __atomic_store_n(&g_largest, 0, __ATOMIC_RELAXED);
    __atomic_store_n(&g_counting, true, __ATOMIC_SEQ_CST);
}

CountingScope::~CountingScope() {
    __atomic_store_n(&g_counting, false, __ATOMIC_SEQ_CST);
}

std::uint64_t CountingScope::allocations() const {
    return __atomic_load_n(&g_allocations, __ATOMIC_RELAXED);
}

std::uint64_t CountingScope::own() const {
    return __atomic_load_n(&g_own, __ATOMIC_RELAXED);
}

std::uint64_t CountingScope::library() const {
    return __atomic_load_n(&g_library, __ATOMIC_RELAXED);
}

std::uint64_t CountingScope::largest() const {
    return __atomic_load_n(&g_largest, __ATOMIC_RELAXED);
}

}  // namespace vset::testing
