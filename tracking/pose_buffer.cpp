#include "tracking/pose_buffer.hpp"

#include <cmath>
#include <stdexcept>

#include <glm/gtc/quaternion.hpp>

namespace vset::tracking {

namespace {

CameraState camera_from(const TrackingSample& s) {
    CameraState c;
    c.pose = s.pose;
    c.hfov = s.hfov;
    c.focus_m = s.focus_m;
    return c;
}

bool finite(const glm::dquat& q) {
    return std::isfinite(q.w) && std::isfinite(q.x) && std::isfinite(q.y) && std::isfinite(q.z);
}

// 0 means "not reported" for both hfov and focus: blending a reported value with 0 would invent
// a lens state, so the nearer sample's value is used unless both report one.
double lerp_reported(double a, double b, double u) {
    if (a > 0.0 && b > 0.0) {
        return a + (b - a) * u;
    }
    return u < 0.5 ? a : b;
}

}  // namespace

glm::dquat slerp_shortest(const glm::dquat& a, const glm::dquat& b, double u) {
    // q and -q are the same rotation; aligning hemispheres makes the arc the short one (glm does
    // this too, but its nearly-parallel branch returns an unnormalised lerp, fixed below).
    const glm::dquat bb = glm::dot(a, b) < 0.0 ? -b : b;
    glm::dquat q = glm::slerp(a, bb, u);
    const double len = glm::length(q);
    if (!(len > 0.0) || !std::isfinite(len)) {
        return u < 0.5 ? a : bb;
    }
    q = q / len;
    return finite(q) ? q : (u < 0.5 ? a : bb);
}

PoseBuffer::PoseBuffer(std::size_t capacity) : ring_(capacity) {
    if (capacity < 2) {
        throw std::invalid_argument("PoseBuffer capacity must be at least 2");
    }
}

void PoseBuffer::clear() {
    head_ = 0;
    size_ = 0;
}

std::size_t PoseBuffer::lower_bound(MonoInstant t) const {
    std::size_t lo = 0;
    std::size_t hi = size_;
    while (lo < hi) {
        const std::size_t mid = lo + (hi - lo) / 2;
        if (at(mid).t < t) {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    return lo;
}

InsertResult PoseBuffer::insert(const TrackingSample& s) {
    if (s.lost) {
        ++counters_.lost;
        return InsertResult::ignored_lost;
    }
    const std::size_t cap = ring_.size();
    if (size_ == 0 || s.t > at(size_ - 1).t) {
        if (size_ == cap) {
            head_ = (head_ + 1) % cap;
            --size_;
            ++counters_.evicted;
        }
        at(size_) = s;
        ++size_;
        ++counters_.appended;
        return InsertResult::appended;
    }
    std::size_t pos = lower_bound(s.t);
    if (pos < size_ && at(pos).t == s.t) {
        at(pos) = s;
        ++counters_.duplicates;
        return InsertResult::replaced;
    }
    if (size_ == cap) {
        if (pos == 0) {
            ++counters_.dropped_too_old;
            return InsertResult::dropped_too_old;
        }
        // Make room by dropping the oldest; everything shifts down one logical slot.
        head_ = (head_ + 1) % cap;
        --size_;
        --pos;
        ++counters_.evicted;
    }
    // Shift the newer samples up one slot (late samples are rare and land near the end).
    for (std::size_t i = size_; i > pos; --i) {
        at(i) = at(i - 1);
    }
    at(pos) = s;
    ++size_;
    ++counters_.out_of_order;
    return InsertResult::inserted;
}

PoseQuery PoseBuffer::evaluate(MonoInstant t, Interpolation mode) const {
    PoseQuery q;
    if (size_ == 0) {
        q.status = PoseQuery::Status::empty;
        return q;
    }
    const TrackingSample& last = at(size_ - 1);
    if (t > last.t) {
        q.camera = camera_from(last);
        q.status = PoseQuery::Status::held_after_newest;
        q.gap = t - last.t;
        return q;
    }
    const std::size_t hi = lower_bound(t);  // < size_, since t <= last.t
    const TrackingSample& b = at(hi);
    if (b.t == t) {
        q.camera = camera_from(b);
        q.status = PoseQuery::Status::exact;
        return q;
    }
    if (hi == 0) {
        q.camera = camera_from(b);
        q.status = PoseQuery::Status::before_oldest;
        q.gap = b.t - t;
        return q;
    }
    const TrackingSample& a = at(hi - 1);
    const Duration to_a = t - a.t;
    const Duration to_b = b.t - t;
    const Duration span = b.t - a.t;
    // Samples are strictly ordered, so span > 0; the guard keeps a corrupted order from dividing by 0.
    if (mode == Interpolation::nearest || span.ns <= 0) {
        const bool take_a = to_a <= to_b;  // ties go to the earlier sample
        q.camera = camera_from(take_a ? a : b);
        q.status = PoseQuery::Status::nearest;
        q.gap = take_a ? to_a : to_b;
        return q;
    }
    const double u = static_cast<double>(to_a.ns) / static_cast<double>(span.ns);
    q.camera.pose.position = a.pose.position + (b.pose.position - a.pose.position) * u;
    q.camera.pose.orientation = slerp_shortest(a.pose.orientation, b.pose.orientation, u);
    q.camera.hfov = lerp_reported(a.hfov, b.hfov, u);
    q.camera.focus_m = lerp_reported(a.focus_m, b.focus_m, u);
    q.status = PoseQuery::Status::interpolated;
    q.gap = to_a <= to_b ? to_a : to_b;
    return q;
}

}  // namespace vset::tracking
