// The simulated Modbus encoder head: a Modbus server whose registers hold the ground-truth camera
// (CameraScript) encoded through a register map (drivers/modbus_map.hpp) exactly as a real head's
// encoders would be: counts quantised to whole counts, optional Gaussian noise, refreshed at the
// instant each request is answered (or on a fixed update grid).
//
// The registers live in a libmodbus modbus_mapping_t and every answer is made by libmodbus's own
// modbus_reply / modbus_reply_exception, so the bytes are those of a real libmodbus server:
//   TCP: a listening socket on host:port (port 0: the kernel picks one, see port()), each client
//        read with modbus_receive on this device's own thread.
//   RTU: a pseudo-terminal (sim/pty_device.hpp) whose slave side the daemon opens as its serial
//        port. Requests are framed from the pty's bytes by CRC-16 (drivers/modbus_map.hpp
//        scan_rtu); modbus_reply writes its answer into a socketpair, from where it is copied to
//        the pty. Why not libmodbus's RTU server on the pty itself: it would own the tty and its
//        blocking reads, which rules out PtyDevice's unplug/replug and by-id link and, above all,
//        byte-level faults: garbage between frames, a corrupted CRC and a truncated answer can
//        only be made between modbus_reply and the line.
//
// Timing: with update_rate_hz = 0 (the default) the registers describe the camera at
// (instant of answering - latency_ms); otherwise at t_k = k / update_rate_hz for the last k with
// t_k + latency <= the instant of answering (an encoder interface refreshing its registers on a
// grid). Noise is a pure function of (seed, k), k being the update tick, or the request number
// when update_rate_hz = 0; the faults drawn by probability are pure functions of (seed, request
// number).
//
// Fault injection, at run time (tests) and by probability (config): silence (requests read and
// never answered), exception responses, dropped connections / an unplugged device (TCP: every
// client closed, and no listening socket until replug(); RTU: PtyDevice unplug/replug), and on
// RTU garbage bytes before answers, a corrupted CRC, a truncated answer, raw injected bytes.
//
// Config ([[sim.modbus]]), every key optional except the register map:
//   transport = "tcp"        "tcp" or "rtu"
//   host = "127.0.0.1"       tcp: the address to listen on
//   port = 502               tcp: 0..65535 (0: any free port, printed by describe())
//   link = ""                rtu: a symlink kept pointing at the pty's slave side while plugged
//                            (as udev keeps /dev/serial/by-id links); the daemon opens this
//   unit_id = 1              rtu: 1..247, tcp: 0..255; requests for another unit are ignored
//                            (rtu) or answered with exception 11 (tcp, as a gateway does)
//   update_rate_hz = 0       0..10000; 0: the camera at the instant of answering
//   latency_ms = 0           0..1000: the registers lag the camera by this much
//   noise_angle_deg = 0      0..10: Gaussian sigma added to pan, tilt, roll before quantising
//   noise_position_mm = 0    0..1000: the same for height, x, y
//   seed = 1                 the noise and fault generator's seed
//   focus_counts = 0         the focus register's value (the simulated lens has no focus model)
//   drop_probability = 0     0..1: a request is not answered (the client times out)
//   exception_probability = 0  0..1: a request is answered with exception 6 (server busy)
//   corrupt_probability = 0  rtu, 0..1: an answer's CRC is corrupted
//   truncate_probability = 0 rtu, 0..1: an answer is cut to half its length
//   garbage_probability = 0  rtu, 0..1: noise bytes are written before an answer (a master
//                            cannot resynchronise inside an answer: that poll fails)
//   garbage_bytes = 8        rtu, 1..64: how many noise bytes
//   [sim.modbus.pan], ...    the register map, as in [[source]] (drivers/modbus_map.hpp)
//   [sim.modbus.lens]        hfov -> zoom counts (tracking/lens.hpp zoom_for_hfov); default the
//                            generic 0..65536 -> 60..5 degrees a [[source]] without a lens uses
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <span>
#include <string>
#include <thread>
#include <vector>

#include "core/time.hpp"
#include "drivers/modbus_map.hpp"
#include "sim/camera_script.hpp"
#include "sim/pty_device.hpp"
#include "sim/sim_device.hpp"
#include "tracking/lens.hpp"

namespace vset::config {
class Table;
}

namespace vset::sim {

enum class ModbusSimTransport : std::uint8_t { tcp, rtu };

struct ModbusDeviceSettings {
    ModbusSimTransport transport = ModbusSimTransport::tcp;
    std::string host = "127.0.0.1";
    std::uint16_t port = 502;
    std::string link;
    int unit_id = 1;
    drivers::modbus::RegisterMap map;
    double update_rate_hz = 0.0;
    double latency_ms = 0.0;
    double noise_angle_deg = 0.0;
    double noise_position_mm = 0.0;
    std::uint64_t seed = 1;
    double focus_counts = 0.0;
    double drop_probability = 0.0;
    double exception_probability = 0.0;
    double corrupt_probability = 0.0;
    double truncate_probability = 0.0;
    double garbage_probability = 0.0;
    std::size_t garbage_bytes = 8;
    tracking::LensTable lens = default_lens();

    static tracking::LensTable default_lens();
};

// Reads [[sim.modbus]] (and its sub-tables), finishing every table; throws config::ConfigError.
ModbusDeviceSettings modbus_device_settings_from(config::Table& t);

struct ModbusDeviceCounters {
    std::uint64_t requests = 0;     // complete requests read (any unit)
    std::uint64_t answers = 0;      // normal responses written
    std::uint64_t exceptions = 0;   // exception responses written (injected or by libmodbus)
    std::uint64_t silenced = 0;     // requests deliberately not answered
    std::uint64_t other_unit = 0;   // requests for another unit id
    std::uint64_t corrupted = 0;    // rtu answers with a broken CRC
    std::uint64_t truncated = 0;    // rtu answers cut short
    std::uint64_t garbage = 0;      // rtu noise bytes written
    std::uint64_t bad_input = 0;    // rtu: bytes that were no request
    std::uint64_t connections = 0;  // tcp clients accepted
    std::uint64_t saturated = 0;    // axis values outside their register's range
};

class ModbusDevice final : public SimulatedDevice, private PtyBehaviour {
public:
    // TCP: binds and listens (so port() is known at once); RTU: opens the pty. Throws
    // std::runtime_error naming what failed.
    ModbusDevice(CameraScript script, ModbusDeviceSettings settings);
    ~ModbusDevice() override;
    ModbusDevice(const ModbusDevice&) = delete;
    ModbusDevice& operator=(const ModbusDevice&) = delete;

    void start() override;  // idempotent
    void stop() override;   // idempotent
    std::string describe() const override;
    std::string summary() const override;

    const ModbusDeviceSettings& settings() const { return settings_; }
    const CameraScript& script() const { return script_; }
    std::uint16_t port() const { return bound_port_; }  // tcp: the listening port
    std::string slave_path() const;                     // rtu: the pty slave ("/dev/pts/N")
    ModbusDeviceCounters counters() const;

    // Faults.
    void set_silent(bool silent) { silent_.store(silent); }
    void set_exception(std::uint8_t code) { exception_.store(code); }  // 0: answer normally
    void set_corrupt_crc(bool on) { corrupt_.store(on); }              // rtu
    void set_truncate(bool on) { truncate_.store(on); }                // rtu
    void inject(std::span<const std::uint8_t> bytes);                  // rtu: before the next answer
    void drop_connections();  // tcp: close every client (they may reconnect); rtu: unplug + replug
    void unplug();            // tcp: also stop listening; rtu: close the pty
    void replug();            // tcp: listen again on the same port; rtu: a fresh pty
    bool plugged() const;

    // What the registers hold when request number `n` is answered at `answered`: the instant
    // they describe, and every mapped axis's value before quantising (noise included). Pure.
    struct Reading {
        MonoInstant described;
        drivers::modbus::AxisValues values;
    };
    Reading reading(MonoInstant answered, std::int64_t n) const;
    // The register words of one axis for a value (quantised, saturated); pure.
    std::vector<std::uint16_t> words_for(const drivers::modbus::AxisMap& m, double value) const;

private:
    struct Server;  // libmodbus context, mapping, sockets

    void on_plug() override;
    void on_input(std::span<const std::uint8_t> bytes, PtyDevice& device) override;
    MonoInstant on_tick(MonoInstant now, PtyDevice& device) override;

    void listen_tcp();
    void close_tcp(bool listener_too);
    void run_tcp();
    // Loads the registers for request n and decides the faults; returns false to stay silent.
    enum class Answer : std::uint8_t { silent, normal, exception };
    Answer prepare(std::int64_t n, std::uint8_t unit, std::uint8_t& exception_code);
    void answer_rtu(std::span<const std::uint8_t> request, PtyDevice& device);

    CameraScript script_;
    ModbusDeviceSettings settings_;
    std::unique_ptr<Server> server_;
    std::uint16_t bound_port_ = 0;
    std::unique_ptr<PtyDevice> pty_;  // rtu
    std::thread thread_;              // tcp
    std::atomic<bool> stop_{false};
    mutable std::mutex mutex_;         // tcp: guards the sockets; rtu: PtyDevice's lock covers the rest
    std::vector<std::uint8_t> input_;  // rtu, device thread
    MonoInstant last_input_;           // rtu, device thread
    std::int64_t next_request_ = 0;    // device thread
    std::atomic<bool> silent_{false}, corrupt_{false}, truncate_{false};
    std::atomic<std::uint8_t> exception_{0};
    std::atomic<std::uint64_t> requests_{0}, answers_{0}, exceptions_{0}, silenced_{0}, other_unit_{0}, corrupted_{0},
        truncated_{0}, garbage_{0}, bad_input_{0}, connections_{0}, saturated_{0};
};

// The sim device table's factory for [[sim.modbus]].
std::unique_ptr<SimulatedDevice> make_modbus_device(const CameraScript& script, config::Table& settings);

}  // namespace vset::sim
