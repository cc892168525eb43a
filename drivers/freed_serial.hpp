// FreeD D1 over a serial line (RS-232/422/485 head or USB adapter; shared/reference/protocols.md).
//
// Config ([[source]] table):
//   type = "freed-serial", name = "..."  (read by the caller)
//   device = "/dev/ttyUSB0"               required; a by-id symlink survives re-plugging best
//   baud = 38400                          9600, 19200, 38400, 57600, 115200 or 230400
//   parity = "odd"                        "odd", "none" or "even"
//   data_bits = 8                         7 or 8
//   stop_bits = 1                         1 or 2
//   mode = "stream"                       "stream": send D0 start-stream on every open (and D0
//                                         stop on stop()); "poll": send a D0 poll every interval
//   poll_interval_ms = 33                 1..1000, poll mode only
//   camera_id = 255                       0..255; 255 accepts every camera (and addresses D0 to all)
//   latency_ms = 0                        0..1000; sample.t = read time - latency
//   sample_rate = "29.97"                 optional, as for freed-udp (tracking/arrival_dejitter.hpp)
//   [source.lens]                         as for freed-udp; absent: default_freed_lens()
//
// The byte stream is scanned for 0xD1 frames validated by their checksum; on a bad checksum the
// scanner moves on ONE byte, so a valid frame right behind a stray 0xD1 is never lost. Rejections
// are counted by reason: "bad checksum" (per candidate frame), "garbage bytes" (per byte skipped
// outside any frame), "camera id mismatch". A serial port has no kernel receive timestamps: a
// frame is stamped with CLOCK_MONOTONIC right after the read() that completed it.
//
// A missing or vanished device is not an error: config errors throw from the factory, but
// start() never throws for the device. When the device cannot be opened, or goes away (EOF, EIO,
// hang-up), the state becomes "waiting for device" and the I/O thread retries the open every
// kRetryMs; events count "device lost" and "reconnects" (successful re-opens after the first
// open). A studio engineer can start the daemon before plugging in the USB adapter.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>


#include "core/time.hpp"
#include "drivers/freed.hpp"
#include "drivers/freed_sample.hpp"
#include "drivers/serial_port.hpp"
#include "drivers/source.hpp"
#include "tracking/arrival_dejitter.hpp"
#include "tracking/lens.hpp"
#include "tracking/sample.hpp"

namespace vset::drivers {

enum class FreedSerialMode : std::uint8_t { stream, poll };

struct FreedSerialSettings {
    SerialSettings port;  // path required; 38400 8O1 by default
    FreedSerialMode mode = FreedSerialMode::stream;
    Duration poll_interval = Duration::from_ms(33.0);
    std::uint8_t camera_id = freed::kAnyCamera;
    Duration latency{0};
    tracking::LensTable lens;
    std::optional<Rational> sample_rate;
};

// Reads the settings from a [[source]] table (and its [source.lens]) and calls finish() on both;
// throws config::ConfigError at the offending key.
FreedSerialSettings freed_serial_settings_from(config::Table& t);

// The 4-byte D0 command `D0 <cam> <cmd> <checksum>`.
namespace freed_d0 {
constexpr std::uint8_t kType = 0xD0;
constexpr std::uint8_t kStop = 0x00;
constexpr std::uint8_t kStart = 0x01;
constexpr std::uint8_t kPoll = 0xD1;
std::array<std::uint8_t, 4> encode(std::uint8_t camera, std::uint8_t command);
}  // namespace freed_d0

class FreedSerialSource final : public TrackingSource {
public:
    static constexpr std::size_t kQueueCapacity = FreedPublisher::kQueueCapacity;
    static constexpr int kPollTimeoutMs = 20;  // longest wait before looking at the stop flag
    static constexpr int kRetryMs = 500;       // re-open interval while the device is missing

    FreedSerialSource(std::string name, FreedSerialSettings settings);
    ~FreedSerialSource() override;
    FreedSerialSource(const FreedSerialSource&) = delete;
    FreedSerialSource& operator=(const FreedSerialSource&) = delete;

    const std::string& name() const override { return name_; }
    // Tries the device once (non-blocking) and starts the I/O thread. Does not throw when the
    // device is missing: the state is then "waiting for device". No-op if running.
    void start() override;
    void stop() override;
    void drain(std::vector<tracking::TrackingSample>& out) override;  // one consumer thread only
    SourceHealth health() const override;

    // Why the device is not open (the last DeviceError message), empty while it is.
    std::string device_error() const;
    const FreedSerialSettings& settings() const { return settings_; }

    enum class Reason : std::uint8_t { bad_checksum, garbage, camera_mismatch, count_ };
    static const char* reason_text(Reason r);

private:
    enum class State : std::uint8_t { stopped, waiting_device, waiting_data, running };

    bool try_open();  // on success port_ is set; on failure device_error_ is
    void run();
    void session();  // reads until the device goes or stop is requested
    void scan(std::vector<std::uint8_t>& pending, MonoInstant read_time);
    void accept(const freed::D1& m, MonoInstant read_time);
    void send_command(std::uint8_t command);
    void reject(Reason r, std::uint64_t n = 1) {
        rejected_[static_cast<std::size_t>(r)].fetch_add(n, std::memory_order_relaxed);
    }

    std::string name_;
    FreedSerialSettings settings_;
    FreedPublisher publisher_;
    std::thread thread_;
    std::unique_ptr<SerialPort> port_;  // I/O thread only once started
    std::atomic<bool> stop_requested_{false};
    std::atomic<State> state_{State::stopped};
    mutable std::mutex error_mutex_;
    std::string device_error_;
    bool opened_once_ = false;  // I/O thread only
    std::atomic<std::uint64_t> frames_received_{0};
    std::atomic<std::uint64_t> device_lost_{0};
    std::atomic<std::uint64_t> reconnects_{0};
    std::atomic<std::uint64_t> write_errors_{0};
    std::atomic<std::uint64_t> read_errors_{0};
    std::array<std::atomic<std::uint64_t>, static_cast<std::size_t>(Reason::count_)> rejected_{};
};

// The registry's factory for type "freed-serial".
std::unique_ptr<TrackingSource> make_freed_serial(const std::string& name, config::Table& settings);

}  // namespace vset::drivers
