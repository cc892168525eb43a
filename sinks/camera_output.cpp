#include "sinks/camera_output.hpp"

#include <poll.h>
#include <sys/eventfd.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstring>
#include <numbers>
#include <stdexcept>

#include "config/reader.hpp"
#include "drivers/source.hpp"
#include "sinks/freed_output.hpp"
#include "sinks/opentrackio_output.hpp"

namespace vset::sinks {

QueuedCameraOutput::QueuedCameraOutput(std::string name, std::string type)
    : name_(std::move(name)), type_(std::move(type)) {
    wake_fd_ = ::eventfd(0, EFD_NONBLOCK | EFD_CLOEXEC);
    if (wake_fd_ < 0) {
        throw std::runtime_error("tracking output \"" + name_ + "\": eventfd: " + std::strerror(errno));
    }
}

QueuedCameraOutput::~QueuedCameraOutput() {
    // Derived classes stop in their destructors (close() is theirs); this only ends the thread
    // if one forgot, and releases the eventfd.
    if (thread_.joinable()) {
        stop_requested_.store(true);
        thread_.join();
    }
    ::close(wake_fd_);
}

void QueuedCameraOutput::start(const VideoFormat& format) {
    if (thread_.joinable()) {
        return;
    }
    open(format);
    PublishedCamera stale;
    while (queue_.pop(stale)) {
    }
    stop_requested_.store(false);
    running_.store(true, std::memory_order_release);
    thread_ = std::thread([this] { run(); });
}

void QueuedCameraOutput::stop() {
    if (!thread_.joinable()) {
        return;
    }
    running_.store(false, std::memory_order_release);
    stop_requested_.store(true);
    const std::uint64_t one = 1;
    (void)!::write(wake_fd_, &one, sizeof one);
    thread_.join();
    close();
}

void QueuedCameraOutput::publish(const PublishedCamera& camera) {
    published_.fetch_add(1, std::memory_order_relaxed);
    if (!running_.load(std::memory_order_acquire)) {
        drop(Drop::not_running);
        return;
    }
    if (!queue_.push(camera)) {
        drop(Drop::queue_full);
        return;
    }
    // A non-blocking eventfd: at worst (a counter near overflow) the write fails and the writer
    // still finds the field within kIdleMs.
    const std::uint64_t one = 1;
    (void)!::write(wake_fd_, &one, sizeof one);
}

void QueuedCameraOutput::run() {
    PublishedCamera newest;
    PublishedCamera next;
    while (!stop_requested_.load(std::memory_order_relaxed)) {
        pollfd p{wake_fd_, POLLIN, 0};
        if (::poll(&p, 1, kIdleMs) > 0 && (p.revents & POLLIN)) {
            std::uint64_t n = 0;
            (void)!::read(wake_fd_, &n, sizeof n);
        }
        bool have = false;
        while (queue_.pop(next)) {
            if (have) {
                drop(Drop::superseded);
            }
            newest = next;
            have = true;
        }
        if (have) {
            if (newest.predicted) {
                event(Event::predicted);
            }
            if (!publishable(newest.camera)) {
                drop(Drop::invalid_camera);
            } else if (transmit(newest)) {
                sent_.fetch_add(1, std::memory_order_relaxed);
            }
        }
        idle(now_monotonic());
    }
}

CameraOutputHealth QueuedCameraOutput::health() const {
    CameraOutputHealth h;
    h.published = published_.load(std::memory_order_relaxed);
    h.sent = sent_.load(std::memory_order_relaxed);
    drops_.fill(h.dropped);
    events_.fill(h.events);
    h.state = "stopped";
    if (running_.load(std::memory_order_acquire)) {
        fill_health(h);
    }
    return h;
}

QueuedCameraOutput::Drop QueuedCameraOutput::drop_for_send_errno(int e) {
    switch (e) {
        case ECONNREFUSED:
            return Drop::destination_refused;
        case ENETUNREACH:
        case EHOSTUNREACH:
        case ENETDOWN:
        case EHOSTDOWN:
            return Drop::destination_unreachable;
        case EAGAIN:
        case ENOBUFS:
            return Drop::send_buffer_full;
        default:
            return Drop::send_failed;
    }
}

bool publishable(const tracking::CameraState& c) {
    const auto& p = c.pose.position;
    const auto& q = c.pose.orientation;
    const double norm2 = q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z;
    return std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z) && std::isfinite(norm2) &&
           std::abs(norm2 - 1.0) < 2e-6 && c.hfov > 0.0 && c.hfov < std::numbers::pi && std::isfinite(c.focus_m);
}

const std::vector<CameraOutputType>& camera_output_types() {
    static const std::vector<CameraOutputType> types = {
        {"freed-udp", "FreeD D1 datagrams, unicast or multicast", make_freed_udp_output},
        {"freed-serial", "FreeD D1 on a serial line (38400 8O1 by default)", make_freed_serial_output},
        {"opentrackio", "OpenTrackIO samples, multicast to 239.135.1.<source_number> by default",
         make_opentrackio_output},
    };
    return types;
}

std::unique_ptr<CameraOutput> make_camera_output(config::Table& settings) {
    const std::string type = settings.require_choice("type", {"freed-udp", "freed-serial", "opentrackio"});
    std::string name = settings.string("name", type);
    if (name.empty()) {
        settings.fail("name", "must not be empty");
    }
    for (const CameraOutputType& t : camera_output_types()) {
        if (type == t.type) {
            return t.make(std::move(name), settings);
        }
    }
    settings.fail("type", "unknown tracking output type \"" + type + "\"");
}

}  // namespace vset::sinks
