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
//   camera_id, latency_ms, sample_rate, [source.lens], [source.mount]: drivers/freed_sample.hpp
//                                         (camera_id 255 also addresses D0 commands to all)
//
// The byte stream is scanned for 0xD1 frames validated by their checksum; on a bad checksum the
// scanner moves on ONE byte, so a valid frame right behind a stray 0xD1 is never lost. Rejections
// are counted by reason: "bad checksum" (per candidate frame), "garbage bytes" (per byte skipped
// outside any frame), "camera id mismatch". A frame is stamped with CLOCK_MONOTONIC right after
// the read() that completed it.
//
// The device may be missing or vanish and return: drivers/serial_link.hpp.
#pragma once

#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "core/time.hpp"
#include "drivers/freed.hpp"
#include "drivers/freed_sample.hpp"
#include "drivers/named_counters.hpp"
#include "drivers/serial_link.hpp"
#include "drivers/serial_port.hpp"
#include "drivers/source.hpp"
#include "tracking/arrival_dejitter.hpp"
#include "tracking/lens.hpp"
#include "tracking/sample.hpp"

namespace vset::drivers {

enum class FreedSerialMode : std::uint8_t { stream, poll };

struct FreedSerialSettings : FreedCommonSettings {
    SerialSettings port;  // path required; 38400 8O1 by default
    FreedSerialMode mode = FreedSerialMode::stream;
    Duration poll_interval = Duration::from_ms(33.0);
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

class FreedSerialSource final : public TrackingSource, private SerialProtocol {
public:
    static constexpr std::size_t kQueueCapacity = FreedPublisher::kQueueCapacity;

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
    std::string device_error() const { return link_.device_error(); }
    const FreedSerialSettings& settings() const { return settings_; }

    enum class Reason : std::uint8_t { bad_checksum, garbage, camera_mismatch };

private:
    void on_open(SerialLink& link) override;
    void on_bytes(std::span<const std::uint8_t> bytes, MonoInstant read_time) override;
    std::optional<MonoInstant> on_idle(SerialLink& link, MonoInstant now) override;
    void on_close(SerialLink& link) override;
    void send_command(SerialLink& link, std::uint8_t command);

    std::string name_;
    FreedSerialSettings settings_;
    FreedPublisher publisher_;
    std::vector<std::uint8_t> pending_;  // I/O thread only: bytes not yet scanned into frames
    MonoInstant next_poll_;              // I/O thread only
    std::atomic<std::uint64_t> frames_received_{0};
    NamedCounters rejected_{"bad checksum", "garbage bytes", "camera id mismatch"};
    SerialLink link_;  // last: its thread calls the members above
};

// The registry's factory for type "freed-serial".
std::unique_ptr<TrackingSource> make_freed_serial(const std::string& name, config::Table& settings);

}  // namespace vset::drivers
