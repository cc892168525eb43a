// A serial device kept open by its own I/O thread: the transport half every serial driver
// (FreeD, Flock of Birds, slcan, ...) shares. The driver supplies a SerialProtocol: what to send
// on open and on close, what to do with the bytes, and when it wants to poll.
//
// A missing or vanished device is not an error: start() never throws for the device. When the
// device cannot be opened, or goes away (EOF, EIO, hang-up), the state becomes "waiting for
// device" and the thread retries the open every kRetryMs; events count "device lost" and
// "reconnects" (successful re-opens after the first), "read errors" and "write errors". A
// studio engineer can start the daemon before plugging in the USB adapter.
//
// A serial port has no kernel receive timestamps: bytes are stamped with CLOCK_MONOTONIC right
// after the read() that returned them.
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <thread>

#include "core/time.hpp"
#include "drivers/device_status.hpp"
#include "drivers/named_counters.hpp"
#include "drivers/serial_port.hpp"
#include "drivers/source.hpp"

namespace vset::drivers {

class SerialLink;

// Callbacks run on the link's I/O thread (on_open also once on the caller's thread in start()).
class SerialProtocol {
public:
    virtual ~SerialProtocol() = default;
    // After every successful open: reset the parser, send start-stream commands.
    virtual void on_open(SerialLink& link) = 0;
    // Bytes as read, stamped right after the read.
    virtual void on_bytes(std::span<const std::uint8_t> bytes, MonoInstant read_time) = 0;
    // Between reads while open (at least every kPollTimeoutMs): send polls. Returns when it next
    // wants to be called, if sooner than kPollTimeoutMs from now.
    virtual std::optional<MonoInstant> on_idle(SerialLink& link, MonoInstant now) {
        (void)link;
        (void)now;
        return std::nullopt;
    }
    // Before a deliberate close in stop() (not when the device vanished): stop the stream.
    virtual void on_close(SerialLink& link) { (void)link; }
};

class SerialLink {
public:
    static constexpr int kPollTimeoutMs = 20;  // longest wait before looking at the stop flag
    static constexpr int kRetryMs = 500;       // re-open interval while the device is missing

    // `protocol` must outlive the link.
    SerialLink(SerialSettings settings, SerialProtocol& protocol);
    ~SerialLink();
    SerialLink(const SerialLink&) = delete;
    SerialLink& operator=(const SerialLink&) = delete;

    // Tries the device once (non-blocking) and starts the I/O thread. No-op if running.
    void start();
    void stop();  // idempotent

    // From protocol callbacks: writes a short command; false (and counted) on failure.
    bool write(std::span<const std::uint8_t> bytes);
    // From protocol callbacks: a valid frame arrived, the device is "running".
    void mark_data() { status_.set(DeviceStatus::State::running); }

    // state ("stopped", "waiting for device", "waiting for data", "running") and the events above.
    void fill_health(SourceHealth& h) const;
    // Why the device is not open (the last DeviceError message), empty while it is.
    std::string device_error() const;
    const SerialSettings& settings() const { return settings_; }

private:
    enum class Event : std::uint8_t { device_lost, reconnects, read_errors, write_errors };

    bool try_open();
    void run();
    void session();

    SerialSettings settings_;
    SerialProtocol& protocol_;
    std::thread thread_;
    std::unique_ptr<SerialPort> port_;  // I/O thread only once started
    std::atomic<bool> stop_requested_{false};
    DeviceStatus status_;
    bool opened_once_ = false;  // I/O thread only
    NamedCounters events_{"device lost", "reconnects", "read errors", "write errors"};
};

}  // namespace vset::drivers
