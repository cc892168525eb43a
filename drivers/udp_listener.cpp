#include "drivers/udp_listener.hpp"

#include <chrono>
#include <memory>
#include <system_error>

namespace vset::drivers {

UdpListener::~UdpListener() {
    stop();
}

void UdpListener::start(const UdpReceiverOptions& options, Callbacks callbacks) {
    if (thread_.joinable()) {
        return;
    }
    auto rx = std::make_unique<UdpReceiver>(options);
    bound_port_.store(rx->port(), std::memory_order_release);
    stop_requested_.store(false, std::memory_order_relaxed);
    state_.store(State::waiting, std::memory_order_relaxed);
    thread_ = std::thread([this, r = std::move(rx), c = std::move(callbacks)] { run(*r, c); });
}

void UdpListener::stop() {
    if (!thread_.joinable()) {
        return;
    }
    stop_requested_.store(true, std::memory_order_relaxed);
    thread_.join();
    bound_port_.store(0, std::memory_order_release);
    state_.store(State::stopped, std::memory_order_relaxed);
}

void UdpListener::run(UdpReceiver& rx, const Callbacks& callbacks) {
    Datagram d;
    while (!stop_requested_.load(std::memory_order_relaxed)) {
        const ReceiveStatus st = rx.receive(d, kPollTimeoutMs);
        kernel_drops_.store(rx.counters().kernel_drops, std::memory_order_relaxed);
        switch (st) {
            case ReceiveStatus::timeout:
                if (callbacks.idle) {
                    callbacks.idle();
                }
                continue;
            case ReceiveStatus::error:
                last_errno_.store(rx.last_error(), std::memory_order_relaxed);
                state_.store(State::receive_error, std::memory_order_relaxed);
                // A persistent error returns at once; pausing keeps it from spinning a core.
                std::this_thread::sleep_for(std::chrono::milliseconds(kPollTimeoutMs));
                continue;
            case ReceiveStatus::sender_not_allowed:
            case ReceiveStatus::truncated:
                frames_received_.fetch_add(1, std::memory_order_relaxed);
                callbacks.refused(st);
                continue;
            case ReceiveStatus::datagram:
                break;
        }
        frames_received_.fetch_add(1, std::memory_order_relaxed);
        callbacks.datagram(d);
    }
}

void UdpListener::fill_events(std::map<std::string, std::uint64_t>& events) const {
    if (const std::uint64_t n = kernel_drops(); n > 0) {
        events["receive buffer overflows"] = n;
    }
}

std::string UdpListener::state() const {
    switch (state_.load(std::memory_order_relaxed)) {
        case State::stopped:
            return "stopped";
        case State::waiting:
            return "waiting for data";
        case State::running:
            return "running";
        case State::receive_error:
            break;
    }
    return "receive error: " +
           std::error_code(last_errno_.load(std::memory_order_relaxed), std::system_category()).message();
}

}  // namespace vset::drivers
