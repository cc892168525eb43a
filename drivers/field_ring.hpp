// The few newest fields of a live video input, shared between the input's own thread (the
// producer) and the field loop: the producer fills the spare buffers and publishes them as field
// n, swapped (not copied) into slot n mod size under that slot's lock; take() copies a field out
// under the same lock, so neither side ever waits for more than one copy or swap. Every buffer
// is allocated by allocate(): publishing and taking allocate nothing.
#pragma once

#include <cstdint>
#include <memory>
#include <mutex>
#include <vector>

#include <opencv2/core.hpp>

#include "core/image.hpp"

namespace vset::drivers {

class FieldRing {
public:
    // slots >= 2 (throws std::invalid_argument otherwise).
    explicit FieldRing(int slots);
    int size() const { return static_cast<int>(slots_.size()); }
    // Every slot and the spare at width x rows (and a CV_32FC1 alpha plane each with `alpha`); empties the ring.
    void allocate(int width, int rows, bool alpha = false);
    // The producer's buffers for the next field.
    VideoField& spare() { return spare_; }
    cv::Mat& spare_alpha() { return spare_alpha_; }
    // The spare becomes field `index` (>= 0); the slot's old buffers become the spare.
    void publish(std::int64_t index);
    // Copies field `index` (and its alpha) into `out` if the ring still holds it.
    bool take(std::int64_t index, VideoField& out);
    bool take_alpha(std::int64_t index, cv::Mat& out);

private:
    struct Slot {
        std::mutex m;
        VideoField field;
        cv::Mat alpha;
        std::int64_t index = -1;  // -1: empty
    };
    Slot& slot(std::int64_t index) { return *slots_[static_cast<std::size_t>(index % size())]; }

    std::vector<std::unique_ptr<Slot>> slots_;
    VideoField spare_;
    cv::Mat spare_alpha_;
};

}  // namespace vset::drivers
