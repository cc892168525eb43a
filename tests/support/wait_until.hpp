// Polls a condition until it holds or a generous deadline passes: tests wait for I/O threads
// without fixed sleeps, so a slow or loaded machine only makes them wait longer, never fail.
#pragma once

#include <chrono>
#include <thread>

#include "core/time.hpp"

namespace vset::test_support {

template <typename F>
bool wait_until(F done, double seconds = 5.0) {
    const MonoInstant deadline = now_monotonic() + Duration::from_seconds(seconds);
    while (now_monotonic() < deadline) {
        if (done()) {
            return true;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    return done();
}

}  // namespace vset::test_support
