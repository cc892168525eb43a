// vset::parallel_for (core/parallel.hpp): the sub-ranges cover the range exactly once; on a
// thread that set serial_here, one call with the whole range on that thread (it never enters
// OpenCV's pool, whose busy flag is process-wide).
#include "core/parallel.hpp"

#include <gtest/gtest.h>

#include <algorithm>
#include <mutex>
#include <thread>
#include <vector>

namespace vset {
namespace {

struct Calls {
    std::mutex mutex;
    std::vector<cv::Range> ranges;
    std::vector<std::thread::id> threads;
    void record(const cv::Range& r) {
        const std::lock_guard lock(mutex);
        ranges.push_back(r);
        threads.push_back(std::this_thread::get_id());
    }
};

TEST(ParallelFor, SubRangesCoverTheRangeOnce) {
    Calls calls;
    parallel_for(cv::Range(3, 67), [&](const cv::Range& r) { calls.record(r); });
    std::vector<int> hits(67, 0);
    for (const cv::Range& r : calls.ranges) {
        for (int i = r.start; i < r.end; ++i) {
            ++hits[static_cast<std::size_t>(i)];
        }
    }
    for (int i = 0; i < 67; ++i) {
        EXPECT_EQ(hits[static_cast<std::size_t>(i)], i < 3 ? 0 : 1) << i;
    }
}

TEST(ParallelFor, ASerialThreadRunsTheWholeRangeItself) {
    Calls calls;
    std::thread::id worker;
    std::thread t([&] {
        serial_here = true;
        worker = std::this_thread::get_id();
        parallel_for(
            cv::Range(0, 64), [&](const cv::Range& r) { calls.record(r); }, 64.0);
    });
    t.join();
    ASSERT_EQ(calls.ranges.size(), 1u);
    EXPECT_EQ(calls.ranges[0], cv::Range(0, 64));
    EXPECT_EQ(calls.threads[0], worker);
    // The flag is the thread's own: this thread is not serial.
    EXPECT_FALSE(serial_here);
}

}  // namespace
}  // namespace vset
