// Encoder heads over Modbus: absolute encoders (and motion heads) whose positions sit in holding
// or input registers, read by polling with libmodbus, over TCP ("modbus-tcp") or RTU on a serial
// line ("modbus-rtu").
//
// Config ([[source]] table):
//   type = "modbus-tcp" | "modbus-rtu", name = "..."   (read by the caller)
// modbus-tcp:
//   host = "192.168.10.30"     required: the device's address or host name
//   port = 502                 1..65535
// modbus-rtu:
//   device = "/dev/ttyUSB0"    required; a /dev/serial/by-id link survives re-plugging best
//   baud = 19200               9600, 19200, 38400, 57600, 115200 or 230400
//   parity = "even"            "even", "none" or "odd" (19200 8E1 is the Modbus default line)
//   data_bits = 8              7 or 8
//   stop_bits = 1              1 or 2
// both:
//   unit_id = 1                the slave address (RTU, 1..247) or unit identifier (TCP, 0..255)
//   poll_rate_hz = 50          1..1000: polls per second (a poll reads every mapped register)
//   response_timeout_ms = 100  1..10000: how long a request may wait for its whole response
//   max_gap_registers = 0      0..32: read across up to this many unmapped registers rather than
//                              make another request (only if the device answers for them)
//   latency_ms = 0             0..1000: how long before the middle of the round trip the device
//                              sampled its encoders (see below)
//   [source.pan], [source.tilt], ... the register map: drivers/modbus_map.hpp
//   [source.lens]              zoom counts -> field of view (tracking/lens.hpp); only with a zoom
//                              axis; absent: the generic 0..65536 -> 60..5 degrees FreeD uses
//   [source.mount]             where the head sits (tracking/mount.hpp)
// sample_rate (drivers/source_settings.hpp) is rejected: a polled device has no send grid.
//
// Axes become the sample: pan, tilt, roll (degrees -> radians, tracking/camera.hpp conventions),
// x, y, height (metres; height is Z) as the head's report, then the mount; zoom -> zoom_raw and
// through the lens table to hfov (0, "not reported", without a zoom axis); focus -> focus_raw.
//
// Polling: every 1 / poll_rate_hz the I/O thread reads the map's blocks (contiguous registers,
// one request each, drivers/modbus_map.hpp plan_blocks), after discarding any stale input (a
// late answer to an earlier request must never be read as the answer to this one). A poll that
// overruns its period is counted ("poll overruns") and the next starts at once.
//
// Sample time: the middle of the poll's round trip (just before the first request is written,
// just after the last response is read), minus latency_ms. A device answers with the value it
// read somewhere between receiving the request and sending the response; on a link whose two
// directions take about as long, the middle is the best single estimate and its error is at most
// half the round trip (on TCP to a local head, tens of microseconds; on RTU at 19200 baud, a few
// milliseconds). A constant device-side delay (an encoder interface that refreshes its registers
// every few milliseconds) is what latency_ms takes away.
//
// Failures never block the field loop (the I/O is on the source's own thread; drain() and
// health() only read atomics and a lock-free queue). A failed poll gives no sample and is
// counted in SourceHealth.rejected by reason, from libmodbus's errno:
//   "timeout"             no (complete) response within response_timeout_ms
//   "exception response"  the device answered with a Modbus exception (device_error() names it,
//                         e.g. "Illegal data address": a register the device does not have)
//   "bad crc"             RTU: the response's CRC-16 was wrong
//   "bad response"        a response of the wrong slave, function, length or transaction
//   "connection lost"     the connection closed or the serial device vanished
//   "other error"         anything else (device_error() has the text)
// Events: "disconnects" (an open connection or device closed after an error, or on TCP after
// kTimeoutsBeforeReconnect timeouts in a row: a dead peer looks exactly like silence),
// "reconnects" (opened again after a disconnect), "connect failures" (attempts that failed),
// "poll overruns", "lens clamped". Re-opening backs off from 0.1 s, doubling to 2 s (TCP) or
// 0.5 s (RTU, as drivers/serial_link.hpp), and starts again from 0.1 s after a good poll.
// State: "stopped", "connecting" (TCP) / "waiting for device" (RTU), "waiting for data",
// "running" (the last poll succeeded), "not answering" (it failed).
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "core/time.hpp"
#include "drivers/modbus_map.hpp"
#include "drivers/named_counters.hpp"
#include "drivers/sample_publisher.hpp"
#include "drivers/serial_port.hpp"
#include "drivers/source.hpp"
#include "tracking/lens.hpp"
#include "tracking/mount.hpp"
#include "tracking/sample.hpp"

namespace vset::drivers {

enum class ModbusTransport : std::uint8_t { tcp, rtu };

struct ModbusSettings {
    ModbusTransport transport = ModbusTransport::tcp;
    std::string host;                                      // TCP
    std::uint16_t port = 502;                              // TCP
    SerialSettings serial{"", 19200, 8, Parity::even, 1};  // RTU
    int unit_id = 1;
    double poll_rate_hz = 50.0;
    Duration response_timeout = Duration::from_ms(100.0);
    int max_gap = 0;
    modbus::RegisterMap map;
    Duration latency{0};
    tracking::LensTable lens;  // empty without a zoom axis
    tracking::MountTransform mount;
};

// Read a [[source]] table (and its sub-tables) and finish() them all; throw config::ConfigError
// at the offending key, before anything is opened.
ModbusSettings modbus_tcp_settings_from(config::Table& t);
ModbusSettings modbus_rtu_settings_from(config::Table& t);

// The sample for a poll's axis values (pose as the head reports it, before the mount; hfov, raw
// counts). `lens_clamped` is set when the zoom lay outside the lens table.
tracking::TrackingSample sample_from_axes(const modbus::AxisValues& v, const tracking::LensTable& lens,
                                          bool* lens_clamped);

class ModbusSource final : public TrackingSource {
public:
    static constexpr int kTimeoutsBeforeReconnect = 5;
    static constexpr std::int64_t kBackoffInitialMs = 100;
    static constexpr std::int64_t kBackoffMaxTcpMs = 2000;
    static constexpr std::int64_t kBackoffMaxRtuMs = 500;

    ModbusSource(std::string name, ModbusSettings settings);
    ~ModbusSource() override;
    ModbusSource(const ModbusSource&) = delete;
    ModbusSource& operator=(const ModbusSource&) = delete;

    const std::string& name() const override { return name_; }
    // Starts the I/O thread, which connects (and keeps reconnecting); never throws for a device
    // that is missing or not answering. No-op if running.
    void start() override;
    // Stops the thread (within about one response timeout) and closes the connection; idempotent.
    void stop() override;
    void drain(std::vector<tracking::TrackingSample>& out) override;  // one consumer thread only
    SourceHealth health() const override;

    // The last failure's text (libmodbus's modbus_strerror, prefixed with what was tried); empty
    // until something fails.
    std::string device_error() const;
    const ModbusSettings& settings() const { return settings_; }

    enum class Reason : std::uint8_t { timeout, exception, bad_crc, bad_response, connection_lost, other };
    // The reason for a libmodbus errno.
    static Reason classify(int err);

private:
    enum class State : std::uint8_t { stopped, connecting, waiting_data, running, not_answering };
    enum class Event : std::uint8_t { disconnects, reconnects, connect_failures, overruns, lens_clamped };
    enum class PollResult : std::uint8_t { ok, timeout, failed, lost };
    struct Link;  // the libmodbus context, I/O thread only

    void run();
    bool open_link();
    void close_link();
    PollResult poll();  // failures counted
    bool sleep_until_or_stop(MonoInstant t);
    void set_error(std::string e);

    std::string name_;
    ModbusSettings settings_;
    SamplePublisher publisher_;
    std::unique_ptr<Link> link_;
    std::vector<std::uint16_t> registers_;  // I/O thread only
    std::thread thread_;
    std::mutex wake_mutex_;
    std::condition_variable wake_;
    bool stop_requested_ = false;  // guarded by wake_mutex_
    std::atomic<State> state_{State::stopped};
    std::atomic<std::uint64_t> frames_received_{0};
    mutable std::mutex error_mutex_;
    std::string device_error_;
    NamedCounters rejected_{"timeout",      "exception response", "bad crc",
                            "bad response", "connection lost",    "other error"};
    NamedCounters events_{"disconnects", "reconnects", "connect failures", "poll overruns", "lens clamped"};
};

// The registry's factories for types "modbus-tcp" and "modbus-rtu".
std::unique_ptr<TrackingSource> make_modbus_tcp(const std::string& name, config::Table& settings);
std::unique_ptr<TrackingSource> make_modbus_rtu(const std::string& name, config::Table& settings);

}  // namespace vset::drivers
