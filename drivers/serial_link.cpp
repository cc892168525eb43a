#include "drivers/serial_link.hpp"

#include <algorithm>
#include <array>
#include <chrono>
#include <vector>

namespace vset::drivers {

SerialLink::SerialLink(SerialSettings settings, SerialProtocol& protocol)
    : settings_(std::move(settings)), protocol_(protocol) {}

SerialLink::~SerialLink() {
    stop();
}

std::string SerialLink::device_error() const {
    return status_.error();
}

bool SerialLink::try_open() {
    try {
        port_ = std::make_unique<SerialPort>(settings_);
    } catch (const DeviceError& e) {
        status_.set_error(e.what());
        return false;
    }
    status_.set_error("");
    if (opened_once_) {
        events_.add(Event::reconnects);
    }
    opened_once_ = true;
    status_.set(DeviceStatus::State::waiting_data);
    protocol_.on_open(*this);
    return true;
}

void SerialLink::start() {
    if (thread_.joinable()) {
        return;
    }
    stop_requested_.store(false, std::memory_order_relaxed);
    opened_once_ = false;
    // Tried here so the state is meaningful as soon as start() returns; a tty opened with
    // O_NONBLOCK never blocks the caller.
    status_.set(DeviceStatus::State::waiting_device);
    (void)try_open();
    thread_ = std::thread([this] { run(); });
}

void SerialLink::stop() {
    if (!thread_.joinable()) {
        return;
    }
    stop_requested_.store(true, std::memory_order_relaxed);
    thread_.join();
    port_.reset();
    status_.set(DeviceStatus::State::stopped);
}

bool SerialLink::write(std::span<const std::uint8_t> bytes) {
    if (!port_ || !port_->write(bytes)) {
        events_.add(Event::write_errors);
        return false;
    }
    return true;
}

void SerialLink::run() {
    while (!stop_requested_.load(std::memory_order_relaxed)) {
        if (port_) {
            session();
            if (port_) {
                protocol_.on_close(*this);  // stopping, not a lost device
            }
            port_.reset();
            continue;
        }
        // Waiting for the device: sleep in short slices so stop() stays prompt.
        const MonoInstant retry_at = now_monotonic() + Duration::from_ms(kRetryMs);
        while (!stop_requested_.load(std::memory_order_relaxed) && now_monotonic() < retry_at) {
            std::this_thread::sleep_for(std::chrono::milliseconds(kPollTimeoutMs));
        }
        if (!stop_requested_.load(std::memory_order_relaxed)) {
            (void)try_open();
        }
    }
}

void SerialLink::session() {
    std::array<std::uint8_t, 512> buffer{};
    while (!stop_requested_.load(std::memory_order_relaxed)) {
        int timeout = kPollTimeoutMs;
        const MonoInstant now = now_monotonic();
        if (const std::optional<MonoInstant> next = protocol_.on_idle(*this, now)) {
            const std::int64_t ms = (*next - now_monotonic()).ns / 1'000'000;
            timeout = static_cast<int>(std::clamp<std::int64_t>(ms, 0, kPollTimeoutMs));
        }
        std::size_t n = 0;
        const SerialRead st = port_->read(buffer, n, timeout);
        switch (st) {
            case SerialRead::timeout:
                continue;
            case SerialRead::error:
                events_.add(Event::read_errors);
                std::this_thread::sleep_for(std::chrono::milliseconds(kPollTimeoutMs));
                continue;
            case SerialRead::closed:
                events_.add(Event::device_lost);
                status_.set_error("serial device " + port_->path() + ": device went away");
                status_.set(DeviceStatus::State::waiting_device);
                port_.reset();
                return;
            case SerialRead::data:
                break;
        }
        const MonoInstant read_time = now_monotonic();
        protocol_.on_bytes(std::span<const std::uint8_t>(buffer.data(), n), read_time);
    }
}

void SerialLink::fill_health(SourceHealth& h) const {
    events_.fill(h.events);
    h.state = status_.state_text();
}

}  // namespace vset::drivers
