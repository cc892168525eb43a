// The I/O thread of a UDP tracking source: one receive loop, shared by every driver that reads
// datagrams (FreeD over UDP, OpenTrackIO), so the stop flag, the error back-off, the counting of
// refused datagrams and the health state text are the same code for all of them.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <thread>

#include "drivers/udp_socket.hpp"

namespace vset::drivers {

class UdpListener {
public:
    // How long the thread waits in poll() before looking at the stop flag (and calling `idle`).
    static constexpr int kPollTimeoutMs = 20;

    // Called on the I/O thread only.
    struct Callbacks {
        // A datagram from an allowed sender that fitted the buffer; its bytes are valid during the call.
        std::function<void(const Datagram&)> datagram;
        // A datagram the socket refused: ReceiveStatus::sender_not_allowed or ReceiveStatus::truncated.
        std::function<void(ReceiveStatus)> refused;
        // Optional: a poll that timed out with nothing.
        std::function<void()> idle;
    };

    UdpListener() = default;
    ~UdpListener();
    UdpListener(const UdpListener&) = delete;
    UdpListener& operator=(const UdpListener&) = delete;

    // Binds (and joins) on the caller's thread, so a failure reaches the caller as DeviceError,
    // then starts the thread. No-op while running.
    void start(const UdpReceiverOptions& options, Callbacks callbacks);
    // Joins the thread (within one poll timeout). No-op while stopped.
    void stop();
    bool running() const { return thread_.joinable(); }

    // The source accepted a message: the state becomes "running". I/O thread.
    void mark_running() { state_.store(State::running, std::memory_order_relaxed); }

    // Any thread:
    std::uint16_t bound_port() const { return bound_port_.load(std::memory_order_acquire); }
    // Every datagram read, refused ones included.
    std::uint64_t frames_received() const { return frames_received_.load(std::memory_order_relaxed); }
    // Datagrams the kernel dropped with the receive buffer full (UdpReceiverCounters::kernel_drops).
    std::uint64_t kernel_drops() const { return kernel_drops_.load(std::memory_order_relaxed); }
    // Adds the listener's events that occurred ("receive buffer overflows") to a source's health.
    void fill_events(std::map<std::string, std::uint64_t>& events) const;
    // "stopped", "waiting for data", "running" or "receive error: <the system's message>".
    std::string state() const;

private:
    enum class State : std::uint8_t { stopped, waiting, running, receive_error };

    void run(UdpReceiver& rx, const Callbacks& callbacks);

    std::thread thread_;
    std::atomic<bool> stop_requested_{false};
    std::atomic<std::uint16_t> bound_port_{0};
    std::atomic<State> state_{State::stopped};
    std::atomic<int> last_errno_{0};
    std::atomic<std::uint64_t> frames_received_{0};
    std::atomic<std::uint64_t> kernel_drops_{0};
};

}  // namespace vset::drivers
