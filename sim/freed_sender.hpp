// The simulated FreeD device: sends the ground-truth camera as D1 datagrams over UDP.
//
// Sample k describes the camera at t_k = k / rate seconds on CLOCK_MONOTONIC (ticks aligned to
// epoch 0, like the field clock), and is sent at t_k + latency. Everything random (noise, drops,
// corruption) is a pure function of (seed, k), so a datagram can be predicted exactly by a test.
// The spare field carries k mod 65536, so a receiver can tell which sample instant it got.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <sys/socket.h>

#include "core/time.hpp"
#include "drivers/freed.hpp"
#include "drivers/freed_profile.hpp"
#include "sim/camera_script.hpp"
#include "sim/sim_device.hpp"
#include "tracking/lens.hpp"

namespace vset::config {
class Table;
}

namespace vset::sim {

struct FreedSenderSettings {
    std::string host = "127.0.0.1";  // name or address (IPv4 or IPv6)
    std::uint16_t port = 40000;
    Rational rate{60000, 1001};      // samples per second
    double latency_ms = 0.0;         // sent this long after the instant the sample describes
    double noise_angle_deg = 0.0;    // Gaussian sigma added to pan, tilt and roll
    double noise_position_mm = 0.0;  // Gaussian sigma added to x, y and z
    std::uint64_t seed = 1;
    std::uint8_t camera_id = 1;
    // The vendor's meaning of zoom, focus and spare (drivers/freed_profile.hpp). generic: spare
    // carries k mod 65536; sony, z-cam: the 4-bit counter (k mod 16) and the iris; panasonic:
    // the iris; z-cam sends the focal length (from hfov and sensor_width_mm) and the true focus.
    drivers::FreedProfile profile = drivers::FreedProfile::generic;
    tracking::LensTable lens = default_lens();  // hfov -> zoom value (zoom_for_hfov); empty for z-cam
    std::uint32_t focus_counts = 0;             // sent as is except by z-cam: no focus model
    double sensor_width_mm = 23.76;             // z-cam
    double iris_fstop = 2.8;                    // sony, z-cam, panasonic
    double drop_probability = 0.0;              // sample not sent at all
    double corrupt_probability = 0.0;           // sent with a wrong checksum
    double truncate_probability = 0.0;          // sent cut short (kTruncatedSize bytes)
    // Silence: every silence_every_s seconds of the move's clock, send nothing for silence_s
    // (a cable pulled and put back, a tracker losing its markers). 0: never.
    double silence_every_s = 0.0;
    double silence_s = 0.0;
    // Bursts: hold samples back and send burst_length of them at once, back to back (a congested
    // switch, a device that batches). 0 or 1: every sample on time.
    int burst_length = 0;

    // The daemon's default FreeD lens (drivers::default_freed_lens), so an uncalibrated daemon
    // reads the simulator's zoom correctly.
    static tracking::LensTable default_lens();
};

// Reads [sim.freed]: host, port, rate ("59.94", "50", "60000/1001"), latency_ms,
// noise_angle_deg, noise_position_mm, seed, camera_id, profile, focus_counts, sensor_width_mm,
// iris_fstop, drop_probability, corrupt_probability, truncate_probability, silence_every_s,
// silence_s, burst_length, and an optional [sim.freed.lens]
// (zoom = [...], hfov_deg = [...]; absent: the profile's default lens).
// Rejects unknown keys; throws config::ConfigError at the offending key.
FreedSenderSettings freed_sender_settings_from(config::Table& t);

struct FreedSenderCounters {
    std::uint64_t sent = 0;       // datagrams handed to the kernel (corrupted ones included)
    std::uint64_t dropped = 0;    // samples deliberately not sent
    std::uint64_t corrupted = 0;  // datagrams sent with a bad checksum
    std::uint64_t skipped = 0;    // samples whose send time had passed (the thread fell behind)
    std::uint64_t truncated = 0;  // datagrams sent cut short
    std::uint64_t silenced = 0;   // samples inside a silence
    std::uint64_t send_errors = 0;
};

// What the device does with one sample.
struct FreedSample {
    std::int64_t k = 0;
    MonoInstant t;  // the instant the sample describes
    drivers::freed::D1 message;
    std::array<std::uint8_t, drivers::freed::kD1Size> bytes{};  // as sent (corrupted if so)
    bool drop = false;
    bool corrupt = false;
    bool truncate = false;  // send only the first kTruncatedSize bytes
    bool silent = false;    // inside a silence: not sent
};

constexpr std::size_t kTruncatedSize = 20;

class FreedSender final : public SimulatedDevice {
public:
    // Resolves the destination; throws std::runtime_error naming host:port on failure.
    FreedSender(CameraScript script, FreedSenderSettings settings);
    ~FreedSender() override;
    FreedSender(const FreedSender&) = delete;
    FreedSender& operator=(const FreedSender&) = delete;

    // Starts the sending thread from the next sample whose send time is still ahead; idempotent.
    void start() override;
    // Stops within one sample period; idempotent.
    void stop() override;
    std::string describe() const override;
    std::string summary() const override;
    FreedSenderCounters counters() const;
    const FreedSenderSettings& settings() const { return settings_; }
    Rational rate() const { return clock_.rate(); }

    // Sample k exactly as the thread would send it (pure; used by the thread and by tests).
    FreedSample sample(std::int64_t k) const;

private:
    void run(std::int64_t first_k);
    void send(const FreedSample& s);

    CameraScript script_;
    FreedSenderSettings settings_;
    TickClock clock_;
    int fd_ = -1;
    sockaddr_storage dest_{};
    unsigned dest_len_ = 0;
    std::thread thread_;
    std::atomic<bool> stop_{false};
    std::atomic<std::uint64_t> sent_{0}, dropped_{0}, corrupted_{0}, skipped_{0}, send_errors_{0}, truncated_{0},
        silenced_{0};
};

// The sim device table's factory for [[sim.freed]].
std::unique_ptr<SimulatedDevice> make_freed_sender(const CameraScript& script, config::Table& settings);

// Splits "host:port" or "[v6]:port"; throws std::invalid_argument with a clear message.
void parse_host_port(const std::string& text, std::string& host, std::uint16_t& port);

}  // namespace vset::sim
