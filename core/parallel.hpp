// Rows (or any range) over OpenCV's thread pool without touching the heap: cv::parallel_for_
// given a lambda wraps it in a std::function (and copies that once more), an allocation per call
// whenever the lambda captures more than two pointers, i.e. several per field. Here the body is
// a ParallelLoopBody on the stack that refers to the caller's callable.
#pragma once

#include <opencv2/core/utility.hpp>

namespace vset {

namespace detail {
template <class F>
class LoopBodyRef final : public cv::ParallelLoopBody {
public:
    explicit LoopBodyRef(const F& f) : f_(f) {}
    void operator()(const cv::Range& r) const override { f_(r); }

private:
    const F& f_;
};
}  // namespace detail

// True on a thread whose loops run serially (set_serial_here): see parallel_for.
inline thread_local bool serial_here = false;

// As cv::parallel_for_(range, f, nstripes): f(cv::Range) called for sub-ranges on the pool's
// threads, returning when all are done. On a thread that set serial_here, f(range) on that thread
// alone: OpenCV's "inside a parallel region" flag is process-wide, so while any thread is in one
// every other thread's parallel_for_ runs serially; a background thread working beside the field
// loop (a live reload building and warming up a compositor) must not take the pool from it.
template <class F>
void parallel_for(const cv::Range& range, const F& f, double nstripes = -1.0) {
    if (serial_here) {
        f(range);
        return;
    }
    cv::parallel_for_(range, detail::LoopBodyRef<F>(f), nstripes);
}

}  // namespace vset
