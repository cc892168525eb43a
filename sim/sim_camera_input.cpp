#include "sim/sim_camera_input.hpp"

#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <utility>

#include "drivers/source.hpp"

namespace vset::sim {

CameraFieldClock::CameraFieldClock(Rational field_rate, CameraClockError error)
    : nominal_(field_rate),
      phase_ns_(std::llround(error.phase_ms * 1e6)),
      scale_(1.0 / (1.0 + error.rate_ppm * 1e-6)),
      exact_(error.rate_ppm == 0.0) {
    if (!(std::fabs(error.rate_ppm) < 1e5) || !std::isfinite(error.phase_ms)) {
        throw std::invalid_argument("camera clock error out of range");
    }
}

MonoInstant CameraFieldClock::capture_instant(std::int64_t n) const {
    const std::int64_t own = nominal_.instant_ns(n);
    return MonoInstant{phase_ns_ + (exact_ ? own : std::llround(static_cast<double>(own) * scale_))};
}

std::int64_t CameraFieldClock::last_field_at_or_before(MonoInstant t) const {
    if (exact_) {
        return nominal_.last_tick_at_or_before(t.ns - phase_ns_);
    }
    // Invert in doubles, then settle on the exact rule (the rounding may put it a field off).
    std::int64_t n = nominal_.last_tick_at_or_before(std::llround(static_cast<double>(t.ns - phase_ns_) / scale_));
    while (capture_instant(n) > t) {
        --n;
    }
    while (capture_instant(n + 1) <= t) {
        ++n;
    }
    return n;
}

std::int64_t CameraFieldClock::first_field_at_or_after(MonoInstant t) const {
    const std::int64_t n = last_field_at_or_before(t);
    return capture_instant(n) == t ? n : n + 1;
}

SimCameraInput::SimCameraInput(std::string name, CameraScript script, SceneSettings scene, int ring_size,
                               bool keep_alpha, CameraClockError clock_error)
    : name_(std::move(name)),
      script_(std::move(script)),
      scene_(scene),
      keep_alpha_(keep_alpha),
      clock_error_(clock_error),
      ring_(std::max(ring_size, 2)) {
    try {
        // Validates the error now, not on the render thread.
        static_cast<void>(CameraFieldClock(Rational{50, 1}, clock_error_));
    } catch (const std::invalid_argument&) {
        throw drivers::DeviceError(name_ + ": the camera clock error must be finite, under 1e5 ppm");
    }
    if (ring_size < 2) {
        throw drivers::DeviceError(name_ + ": the field ring needs at least 2 slots");
    }
}

SimCameraInput::~SimCameraInput() {
    stop();
}

void SimCameraInput::start(const VideoFormat& format) {
    if (thread_.joinable()) {
        throw drivers::DeviceError(name_ + ": already started");
    }
    if (format.width <= 0 || format.width % 2 != 0 || format.height <= 0) {
        throw drivers::DeviceError(name_ + ": format " + format.name + " needs an even, positive width");
    }
    format_ = format;
    camera_ = std::make_unique<SyntheticCamera>(format_, scene_);
    camera_->set_parallel(false);
    // Allocate every buffer now so the render thread never allocates.
    ring_.allocate(format_.width, format_.field_height(), keep_alpha_);
    const CameraFieldClock clock(format_.field_rate(), clock_error_);
    const std::int64_t first = clock.first_field_at_or_after(now_monotonic());
    stop_.store(false);
    latest_.store(-1);
    running_.store(true);
    thread_ = std::thread([this, first] { run(first); });
}

void SimCameraInput::stop() {
    stop_.store(true);
    if (thread_.joinable()) {
        thread_.join();
    }
    running_.store(false);
}

void SimCameraInput::run(std::int64_t n) {
    // The simulated camera stands in for hardware outside the daemon: when both share two cores,
    // the field loop must win, so this thread runs at a lower priority (per-thread nice). If it
    // then falls behind, fields go missing at the loop and are counted, as with a real camera.
    setpriority(PRIO_PROCESS, static_cast<id_t>(gettid()), 10);
    const CameraFieldClock clock(format_.field_rate(), clock_error_);
    while (!stop_.load(std::memory_order_relaxed)) {
        const MonoInstant t = clock.capture_instant(n);
        sleep_until(t);
        if (stop_.load(std::memory_order_relaxed)) {
            break;
        }
        camera_->render_field(script_, n, t, ring_.spare(), keep_alpha_ ? &ring_.spare_alpha() : nullptr);
        ring_.publish(n);
        latest_.store(n);
        captured_.fetch_add(1, std::memory_order_relaxed);
        // A camera does not replay the past: if rendering fell behind, resume at the newest field.
        const std::int64_t latest = clock.last_field_at_or_before(now_monotonic());
        if (latest > n + 1) {
            skipped_.fetch_add(static_cast<std::uint64_t>(latest - n - 1), std::memory_order_relaxed);
            n = latest;
        } else {
            ++n;
        }
    }
}

bool SimCameraInput::take_field(std::int64_t index, VideoField& out) {
    if (ring_.take(index, out)) {
        return true;
    }
    missing_.fetch_add(1, std::memory_order_relaxed);
    return false;
}

bool SimCameraInput::take_alpha(std::int64_t index, cv::Mat& out) {
    return keep_alpha_ && ring_.take_alpha(index, out);
}

drivers::VideoInputHealth SimCameraInput::health() const {
    drivers::VideoInputHealth h;
    h.fields_captured = captured_.load();
    h.fields_missing = missing_.load();
    h.state = running_.load() ? "running (simulated camera, " + std::to_string(skipped_.load()) + " fields skipped)"
                              : "stopped";
    return h;
}

}  // namespace vset::sim
