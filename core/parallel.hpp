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

// As cv::parallel_for_(range, f, nstripes): f(cv::Range) called for sub-ranges on the pool's
// threads, returning when all are done.
template <class F>
void parallel_for(const cv::Range& range, const F& f, double nstripes = -1.0) {
    cv::parallel_for_(range, detail::LoopBodyRef<F>(f), nstripes);
}

}  // namespace vset
