// The simulated serial FreeD head: a pseudo-terminal whose slave side the daemon opens as its
// serial device, answering D0 commands like a head (shared/reference/protocols.md).
//
// D0 <cam> 01 starts the stream: FreedSender::sample(k).bytes for k = 0, 1, 2, ... at `rate`
// (k restarts at 0 on each start); D0 <cam> D1 sends the next sample once; D0 <cam> 00 stops.
// Commands addressed to another camera than the sender's camera_id (and not to 0xFF) are ignored.
// Every frame sent is recorded, so a test can compare what arrived with the exact ground truth.
//
// Fault injection: `garbage_bytes` bytes (never 0xD1) before each frame, and the faults of every
// simulated serial device (sim/pty_device.hpp: inject, unplug, replug).
#pragma once

#include <atomic>
#include <cstdint>
#include <mutex>
#include <span>
#include <string>
#include <vector>

#include "core/time.hpp"
#include "sim/freed_sender.hpp"
#include "sim/pty_device.hpp"

namespace vset::sim {

struct FreedSerialDeviceOptions {
    Rational rate{30, 1};           // stream mode messages per second (about 30 on serial heads)
    std::size_t garbage_bytes = 0;  // noise bytes before every frame
    std::string link;               // a by-id style symlink kept at the slave while plugged ("": none)
};

struct FreedSerialDeviceCounters {
    std::uint64_t commands = 0;      // valid D0 commands received
    std::uint64_t bad_commands = 0;  // D0 with a wrong checksum
    std::uint64_t frames = 0;        // D1 frames written
    std::uint64_t garbage = 0;       // noise bytes written
    std::uint64_t write_errors = 0;  // nobody reading: the pty buffer was full
};

class FreedSerialDevice final : private PtyBehaviour {
public:
    // Opens the pty; throws std::runtime_error naming the failing call. `sender` provides the
    // frames (its UDP side is never started) and must outlive the device.
    FreedSerialDevice(const FreedSender& sender, FreedSerialDeviceOptions options);
    ~FreedSerialDevice() override;
    FreedSerialDevice(const FreedSerialDevice&) = delete;
    FreedSerialDevice& operator=(const FreedSerialDevice&) = delete;

    // The path the daemon opens ("/dev/pts/N"); changes on replug().
    std::string slave_path() const { return pty_.slave_path(); }
    void start() { pty_.start(); }  // the head thread; idempotent
    void stop() { pty_.stop(); }    // idempotent

    void inject(std::span<const std::uint8_t> bytes) { pty_.inject(bytes); }  // written before the next frame
    void unplug() { pty_.unplug(); }
    void replug() { pty_.replug(); }
    bool plugged() const { return pty_.plugged(); }

    bool streaming() const { return streaming_.load(std::memory_order_relaxed); }
    FreedSerialDeviceCounters counters() const;
    // The k of every frame written, in order.
    std::vector<std::int64_t> sent() const;

private:
    void on_plug() override;
    void on_input(std::span<const std::uint8_t> bytes, PtyDevice& device) override;
    MonoInstant on_tick(MonoInstant now, PtyDevice& device) override;
    void send_frame(PtyDevice& device);

    const FreedSender& sender_;
    FreedSerialDeviceOptions options_;
    Duration period_;
    mutable std::mutex mutex_;  // guards sent_ (the rest is the device thread's)
    std::vector<std::uint8_t> input_;
    std::vector<std::int64_t> sent_;
    std::int64_t next_k_ = 0;
    MonoInstant next_send_;
    std::atomic<bool> streaming_{false};
    std::atomic<std::uint64_t> commands_{0}, bad_commands_{0}, frames_{0}, garbage_{0};
    PtyDevice pty_;  // last: its thread calls the members above
};

}  // namespace vset::sim
