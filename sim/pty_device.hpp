// A simulated serial device: a pseudo-terminal whose slave side the daemon opens as its serial
// port, and a thread that plays the device on the master side. The device's behaviour (what it
// answers, what it streams) is a PtyBehaviour; this class owns the pty, the thread and the faults
// every serial device can suffer.
//
// Fault injection: inject() writes raw bytes ahead of the device's next write; unplug() closes
// the pty (the daemon's reads then fail with EIO and the slave path disappears); replug() opens a
// fresh pty, whose slave path differs: point a symlink at it (as udev's /dev/serial/by-id links
// do) to test reconnection.
#pragma once

#include <atomic>
#include <cstdint>
#include <mutex>
#include <span>
#include <string>
#include <thread>
#include <vector>

#include "core/time.hpp"

namespace vset::sim {

class PtyDevice;

// Called on the device thread with the device's lock held: do not call PtyDevice's public
// methods from here except write().
class PtyBehaviour {
public:
    virtual ~PtyBehaviour() = default;
    // A fresh pty (first open, replug): forget half-read commands, stop streaming.
    virtual void on_plug() {}
    // Bytes the daemon wrote to the device.
    virtual void on_input(std::span<const std::uint8_t> bytes, PtyDevice& device) = 0;
    // Called once the instant it returned last time has come (at once the first time), and
    // after every on_input (so possibly early: check the schedule). Returns when it next wants
    // to be called; the wait is capped at 10 ms, but a tick comes only when that instant is due.
    virtual MonoInstant on_tick(MonoInstant now, PtyDevice& device) = 0;
};

class PtyDevice {
public:
    // Opens the pty; throws std::runtime_error naming `what` and the failing call. `behaviour`
    // must outlive the device. `link`, when not empty, is a symlink kept pointing at the slave
    // while the device is plugged and removed while it is not, as udev keeps /dev/serial/by-id
    // links: a daemon configured with device = `link` finds the device across replugs.
    PtyDevice(std::string what, PtyBehaviour& behaviour, std::string link = "");
    ~PtyDevice();
    PtyDevice(const PtyDevice&) = delete;
    PtyDevice& operator=(const PtyDevice&) = delete;

    // The path the daemon opens ("/dev/pts/N"); changes on replug().
    std::string slave_path() const;
    void start();  // the device thread; idempotent
    void stop();   // idempotent

    void inject(std::span<const std::uint8_t> bytes);  // written before the device's next write
    void unplug();
    void replug();
    bool plugged() const;

    // From behaviour callbacks only: writes pending injected bytes, then `bytes`, to the daemon.
    // False (and counted) when the pty is closed or its buffer is full (nobody reading).
    bool write(std::span<const std::uint8_t> bytes);
    std::uint64_t write_errors() const { return write_errors_.load(std::memory_order_relaxed); }

private:
    void open_pty();
    void close_pty();
    void run();
    bool write_all(std::span<const std::uint8_t> bytes);

    std::string what_;
    PtyBehaviour& behaviour_;
    mutable std::mutex mutex_;  // guards the fds, path and injected bytes; held during callbacks
    int master_ = -1;
    int slave_hold_ = -1;  // keeps the slave side from hanging up before the daemon opens it
    std::string slave_path_;
    std::string link_;
    std::vector<std::uint8_t> injected_;
    std::thread thread_;
    std::atomic<bool> stop_{false};
    std::atomic<std::uint64_t> write_errors_{0};
};

}  // namespace vset::sim
