// What a source with a device (a serial port, a hidraw node, a CAN socket) reports about it: its
// state, and why the device is not open. Written by the source's I/O thread, read by any thread.
#pragma once

#include <atomic>
#include <cstdint>
#include <mutex>
#include <string>

namespace vset::drivers {

class DeviceStatus {
public:
    enum class State : std::uint8_t { stopped, waiting_device, waiting_data, running };

    void set(State s) { state_.store(s, std::memory_order_relaxed); }
    State state() const { return state_.load(std::memory_order_relaxed); }
    // "stopped", "waiting for device", "waiting for data", "running": SourceHealth::state.
    const char* state_text() const {
        switch (state()) {
            case State::stopped:
                return "stopped";
            case State::waiting_device:
                return "waiting for device";
            case State::waiting_data:
                return "waiting for data";
            case State::running:
                return "running";
        }
        return "unknown";
    }
    // The last DeviceError message while the device is not open; "" clears it.
    void set_error(std::string e) {
        std::lock_guard<std::mutex> lock(mutex_);
        error_ = std::move(e);
    }
    std::string error() const {
        std::lock_guard<std::mutex> lock(mutex_);
        return error_;
    }

private:
    std::atomic<State> state_{State::stopped};
    mutable std::mutex mutex_;
    std::string error_;
};

}  // namespace vset::drivers
