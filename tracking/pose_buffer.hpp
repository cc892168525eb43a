// A short, time-ordered history of one source's samples, evaluated at arbitrary instants (the
// instant of each video field).
//
// Storage is a ring allocated once at construction; insert() and evaluate() never allocate, so
// the field loop can own one per source. Not thread-safe: one thread inserts and evaluates.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

#include "core/time.hpp"
#include "tracking/camera.hpp"
#include "tracking/sample.hpp"

namespace vset::tracking {

enum class Interpolation : std::uint8_t { nearest, linear };

enum class PoseStatus : std::uint8_t {
    interpolated,       // between two samples, blended (linear mode)
    exact,              // a sample lies exactly at t
    nearest,            // between two samples, the closer one taken (nearest mode)
    held_after_newest,  // t is later than the newest sample: the newest is held, not extrapolated
    before_oldest,      // t is earlier than the oldest sample: the oldest is held
    empty,              // no samples: `camera` is default-constructed
};

struct PoseQuery {
    using Status = PoseStatus;

    CameraState camera;
    Status status = Status::empty;
    Duration gap;  // |t - the nearest sample used|; 0 when exact or empty
};

enum class InsertResult : std::uint8_t {
    appended,         // newer than everything held (the usual case)
    inserted,         // out of order, placed by time
    replaced,         // same t as a held sample, which it replaced
    dropped_too_old,  // full, and older than the whole history
    ignored_lost,     // a "lost" sample (the source saw no camera): nothing to interpolate
};

struct PoseBufferCounters {
    std::uint64_t appended = 0;
    std::uint64_t out_of_order = 0;  // inserted in place
    std::uint64_t duplicates = 0;    // replaced a sample with the same t
    std::uint64_t dropped_too_old = 0;
    std::uint64_t evicted = 0;  // oldest sample pushed out by a newer one when full
    std::uint64_t lost = 0;     // "lost" samples ignored
};

class PoseBuffer {
public:
    static constexpr std::size_t kDefaultCapacity = 256;

    // capacity >= 2 (an interpolating history needs two samples); throws std::invalid_argument.
    explicit PoseBuffer(std::size_t capacity = kDefaultCapacity);

    InsertResult insert(const TrackingSample& s);
    PoseQuery evaluate(MonoInstant t, Interpolation mode) const;

    std::size_t size() const { return size_; }
    std::size_t capacity() const { return ring_.size(); }
    bool empty() const { return size_ == 0; }
    // nullptr when empty; valid until the next insert or clear.
    const TrackingSample* newest() const { return empty() ? nullptr : &at(size_ - 1); }
    const TrackingSample* oldest() const { return empty() ? nullptr : &at(0); }
    // The i-th sample in time order (0 = oldest); i < size().
    const TrackingSample& operator[](std::size_t i) const { return at(i); }
    const PoseBufferCounters& counters() const { return counters_; }
    // Forgets the samples (e.g. on a source restart); the counters keep counting.
    void clear();

private:
    const TrackingSample& at(std::size_t i) const { return ring_[(head_ + i) % ring_.size()]; }
    TrackingSample& at(std::size_t i) { return ring_[(head_ + i) % ring_.size()]; }
    // Index of the first sample with t >= `t` (size_ when none).
    std::size_t lower_bound(MonoInstant t) const;

    std::vector<TrackingSample> ring_;
    std::size_t head_ = 0;  // ring index of the oldest sample
    std::size_t size_ = 0;
    PoseBufferCounters counters_;
};

// Shortest-arc slerp that stays finite and unit for antipodal and nearly identical inputs.
glm::dquat slerp_shortest(const glm::dquat& a, const glm::dquat& b, double u);

}  // namespace vset::tracking
