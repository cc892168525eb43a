#include "sim/sim_camera_input.hpp"

#include <sys/resource.h>
#include <unistd.h>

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
      clock_error_(clock_error) {
    try {
        // Validates the error now, not on the render thread.
        static_cast<void>(CameraFieldClock(Rational{50, 1}, clock_error_));
    } catch (const std::invalid_argument&) {
        throw drivers::DeviceError(name_ + ": the camera clock error must be finite, under 1e5 ppm");
    }
    if (ring_size < 2) {
        throw drivers::DeviceError(name_ + ": the field ring needs at least 2 slots");
    }
    for (int i = 0; i < ring_size; ++i) {
        ring_.push_back(std::make_unique<Slot>());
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
    const int rows = format_.field_height();
    for (auto& s : ring_) {
        std::lock_guard lock(s->m);
        s->index = -1;
        s->field.image.create(format_.width, rows);
        if (keep_alpha_) {
            s->alpha.create(rows, format_.width, CV_32FC1);
        }
    }
    spare_.image.create(format_.width, rows);
    if (keep_alpha_) {
        spare_alpha_.create(rows, format_.width, CV_32FC1);
    }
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
        camera_->render_field(script_, n, t, spare_, keep_alpha_ ? &spare_alpha_ : nullptr);
        Slot& slot = *ring_[static_cast<std::size_t>(n % static_cast<std::int64_t>(ring_.size()))];
        {
            // Swap, not copy: the slot's old buffers become the next spare.
            std::lock_guard lock(slot.m);
            std::swap(slot.field, spare_);
            if (keep_alpha_) {
                std::swap(slot.alpha, spare_alpha_);
            }
            slot.index = n;
        }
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
    if (index >= 0 && !ring_.empty()) {
        Slot& slot = *ring_[static_cast<std::size_t>(index % static_cast<std::int64_t>(ring_.size()))];
        std::lock_guard lock(slot.m);
        if (slot.index == index) {
            out.index = slot.field.index;
            out.parity = slot.field.parity;
            out.interlaced = slot.field.interlaced;
            out.capture = slot.field.capture;
            slot.field.image.copy_to(out.image);
            return true;
        }
    }
    missing_.fetch_add(1, std::memory_order_relaxed);
    return false;
}

bool SimCameraInput::take_alpha(std::int64_t index, cv::Mat& out) {
    if (!keep_alpha_ || index < 0) {
        return false;
    }
    Slot& slot = *ring_[static_cast<std::size_t>(index % static_cast<std::int64_t>(ring_.size()))];
    std::lock_guard lock(slot.m);
    if (slot.index != index) {
        return false;
    }
    slot.alpha.copyTo(out);
    return true;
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
