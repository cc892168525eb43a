// The simulated serial FreeD head: a pseudo-terminal whose slave side the daemon opens as its
// serial device, answering D0 commands like a head (shared/reference/protocols.md).
//
// D0 <cam> 01 starts the stream: FreedSender::sample(k).bytes for k = 0, 1, 2, ... at `rate`
// (k restarts at 0 on each start); D0 <cam> D1 sends the next sample once; D0 <cam> 00 stops.
// Commands addressed to another camera than the sender's camera_id (and not to 0xFF) are ignored.
// Every frame sent is recorded, so a test can compare what arrived with the exact ground truth.
//
// Fault injection: `garbage_bytes` bytes (never 0xD1) before each frame; inject() writes raw bytes
// ahead of the next frame; unplug() closes the pty (the daemon's reads then fail with EIO and the
// slave path disappears); replug() opens a fresh pty, whose slave path differs: point a symlink
// at it (as udev's /dev/serial/by-id links do) to test reconnection.
#pragma once

#include <atomic>
#include <cstdint>
#include <mutex>
#include <span>
#include <string>
#include <thread>
#include <vector>

#include "core/time.hpp"
#include "sim/freed_sender.hpp"

namespace vset::sim {

struct FreedSerialDeviceOptions {
    Rational rate{30, 1};           // stream mode messages per second (about 30 on serial heads)
    std::size_t garbage_bytes = 0;  // noise bytes before every frame
};

struct FreedSerialDeviceCounters {
    std::uint64_t commands = 0;      // valid D0 commands received
    std::uint64_t bad_commands = 0;  // D0 with a wrong checksum
    std::uint64_t frames = 0;        // D1 frames written
    std::uint64_t garbage = 0;       // noise bytes written
    std::uint64_t write_errors = 0;  // nobody reading: the pty buffer was full
};

class FreedSerialDevice {
public:
    // Opens the pty; throws std::runtime_error naming the failing call. `sender` provides the
    // frames (its UDP side is never started) and must outlive the device.
    FreedSerialDevice(const FreedSender& sender, FreedSerialDeviceOptions options);
    ~FreedSerialDevice();
    FreedSerialDevice(const FreedSerialDevice&) = delete;
    FreedSerialDevice& operator=(const FreedSerialDevice&) = delete;

    // The path the daemon opens ("/dev/pts/N"); changes on replug().
    std::string slave_path() const;
    void start();  // the head thread; idempotent
    void stop();   // idempotent

    void inject(std::span<const std::uint8_t> bytes);  // written before the next frame
    void unplug();
    void replug();
    bool plugged() const;

    bool streaming() const { return streaming_.load(std::memory_order_relaxed); }
    FreedSerialDeviceCounters counters() const;
    // The k of every frame written, in order.
    std::vector<std::int64_t> sent() const;

private:
    void open_pty();
    void close_pty();
    void run();
    void handle_input();
    void send_frame();
    bool write_bytes(std::span<const std::uint8_t> bytes);

    const FreedSender& sender_;
    FreedSerialDeviceOptions options_;
    mutable std::mutex mutex_;  // guards the fds, path, injected bytes and sent list
    int master_ = -1;
    int slave_hold_ = -1;  // keeps the slave side from hanging up before the daemon opens it
    std::string slave_path_;
    std::vector<std::uint8_t> injected_;
    std::vector<std::uint8_t> input_;
    std::vector<std::int64_t> sent_;
    std::int64_t next_k_ = 0;
    std::thread thread_;
    std::atomic<bool> stop_{false};
    std::atomic<bool> streaming_{false};
    std::atomic<std::uint64_t> commands_{0}, bad_commands_{0}, frames_{0}, garbage_{0}, write_errors_{0};
};

}  // namespace vset::sim
