// Simulated CANopen CiA 406 encoders: N encoder nodes on a simulated CAN bus, one per axis,
// following the CameraScript ground truth, seen by the daemon either through a simulated slcan
// (Lawicel) adapter on a pseudo-terminal or on a SocketCAN interface (vcan) where the kernel has
// one. Protocol facts: shared/reference/protocols.md; codecs: drivers/cia406.hpp, drivers/slcan.hpp.
//
// Each node: pre-operational after power-on (a boot-up message 0x700 + id, data 00, when it is
// plugged onto the bus), answers NMT (start, stop, enter pre-operational, reset node /
// communication, addressed to it or to all) and expedited SDO (0x6200 cyclic timer read/write,
// 0x6001 units per revolution, 0x6002 total range, 0x6004 position, 0x6000 read; other objects
// abort), and once operational sends TPDO1 (its COB-ID, the position at its byte offset) every
// cycle (transmission "cyclic": at t_k = k * cycle on CLOCK_MONOTONIC, sent at t_k + latency) or
// on every SYNC it receives (transmission "sync": the position at the SYNC's arrival).
// Positions are the ground truth at t_k through drivers::axis_counts (the inverse of the
// daemon's reading: counts quantised to the node's resolution and wrapped into its total range)
// plus optional Gaussian noise in counts, a pure function of (seed, k, node).
//
// The slcan adapter parses the host's commands like a Lawicel device: S0..S8 and Z0/Z1 only
// while closed, O / L open (with a bit rate set), C closes, F answers "Fxx", V and N answer,
// t/T/r/R transmit onto the bus (answered z / Z); CR = OK, BEL = error. While open it writes the
// bus's frames as t-lines (with a 4-digit ms timestamp after Z1). A bit rate other than the bus's
// opens but receives nothing and reports bus errors in F.
//
// Faults: unplug / replug of the adapter (a fresh pty, the adapter closed and forgetting its
// settings; the nodes keep running), unplug / replug of a node (silent; back with a boot-up
// message, pre-operational, its power-on cycle), garbage bytes (inject(), or at random before a
// set of TPDOs: never CR, LF or BEL), corrupted TPDO lines (a data digit or the length digit
// spoiled), silence (the adapter forwards nothing), bus-off (no frames, BEL to every transmit, F
// reporting bus error and error passive, until the host closes and reopens the channel). Over
// SocketCAN only the node faults and silence apply.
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
#include "drivers/can_encoder_source.hpp"
#include "drivers/can_frame.hpp"
#include "sim/camera_script.hpp"
#include "sim/pty_device.hpp"
#include "sim/sim_device.hpp"
#include "tracking/lens.hpp"

namespace vset::config {
class Table;
}

namespace vset::drivers {
class SocketCan;
}

namespace vset::sim {

struct SimEncoderNode {
    drivers::EncoderNode encoder;    // axis, id, scale, range, sign, offset, COB-ID, mapping;
                                     // encoder.cyclic_timer_ms is the power-on 0x6200 value
    bool sync_transmission = false;  // TPDO on SYNC instead of cyclically
    double noise_counts = 0.0;       // Gaussian sigma, in counts
};

enum class CanTransport : std::uint8_t { slcan, socketcan };

struct CanEncoderDeviceSettings {
    CanTransport transport = CanTransport::slcan;
    std::string link;                 // slcan: a symlink kept pointing at the pty slave ("": none)
    std::string interface = "vcan0";  // socketcan
    std::vector<SimEncoderNode> nodes;
    int bus_bitrate = 500000;  // the simulated bus's bit rate; the adapter must be set to it
    double latency_ms = 0.0;   // cyclic TPDOs are sent this long after the instant they describe
    std::uint64_t seed = 1;
    double garbage_probability = 0.0;           // per set of frames: 1..8 garbage bytes before it (never CR, LF, BEL)
    double corrupt_probability = 0.0;           // per frame line: a hex digit or the length digit spoiled
    std::uint16_t heartbeat_ms = 0;             // heartbeat producer time of every node (0: none)
    double focus_counts_per_metre = 1000.0;     // focus encoder counts = focus distance * this
    tracking::LensTable lens = default_lens();  // hfov -> zoom counts (zoom_for_hfov)

    // drivers::default_freed_lens(), which a canopen source without [source.lens] uses too.
    static tracking::LensTable default_lens();
};

// Reads [[sim.canopen]]: transport ("slcan" | "socketcan"), link (required for slcan),
// interface, bus_bitrate, latency_ms, seed, garbage_probability, corrupt_probability,
// heartbeat_ms, focus_counts_per_metre, [sim.canopen.lens], and [[sim.canopen.node]] tables with
// the keys of a [[source.node]] (axis, id, counts_per_rev / counts_per_metre, total_range, sign,
// offset_*, cob_id, position_offset, position_bytes; cyclic_timer_ms is the power-on cycle,
// default 10) plus transmission ("cyclic" | "sync") and noise_counts. Finishes every table.
CanEncoderDeviceSettings can_encoder_device_settings_from(config::Table& t);

// One set of TPDOs the device delivered to the host: the instant they describe and which nodes
// (bit i: settings().nodes[i]) it delivered intact.
struct SentSet {
    MonoInstant t;
    std::int64_t k = 0;  // the tick (cyclic) or SYNC count
    std::uint32_t nodes = 0;
};

struct CanEncoderDeviceCounters {
    std::uint64_t commands = 0;         // adapter commands (slcan) or frames (socketcan) received
    std::uint64_t bad_commands = 0;     // answered BEL
    std::uint64_t tpdos = 0;            // TPDO frames delivered
    std::uint64_t sdo_requests = 0;     // SDO requests answered
    std::uint64_t nmt_commands = 0;     // NMT frames received
    std::uint64_t boot_ups = 0;         // boot-up messages delivered
    std::uint64_t garbage_bytes = 0;    // random garbage written
    std::uint64_t corrupted_lines = 0;  // frame lines spoiled
    std::uint64_t dropped = 0;          // frames the adapter did not forward (closed, silent, bus-off)
    std::uint64_t write_errors = 0;
};

class CanEncoderDevice final : public SimulatedDevice, private PtyBehaviour {
public:
    // Opens the pty (slcan) or the CAN socket (socketcan); throws std::runtime_error naming the
    // device and what failed (for socketcan: no kernel CAN, no such interface).
    CanEncoderDevice(CameraScript script, CanEncoderDeviceSettings settings);
    ~CanEncoderDevice() override;
    CanEncoderDevice(const CanEncoderDevice&) = delete;
    CanEncoderDevice& operator=(const CanEncoderDevice&) = delete;

    void start() override;
    void stop() override;
    std::string describe() const override;
    std::string summary() const override;

    // slcan: the pty slave ("/dev/pts/N"; changes on replug()) and the adapter faults.
    std::string slave_path() const;
    void unplug();
    void replug();
    bool plugged() const;
    void inject(std::span<const std::uint8_t> bytes);  // written before the next output
    bool adapter_open() const;

    // Any transport.
    void unplug_node(std::size_t i);
    void replug_node(std::size_t i);  // boot-up message at the next tick
    void set_silent(bool silent);
    void bus_off();  // slcan: until the host closes and reopens the channel
    bool in_bus_off() const;

    bool node_operational(std::size_t i) const;
    std::uint16_t node_cycle_ms(std::size_t i) const;
    std::vector<SentSet> sent() const;
    CanEncoderDeviceCounters counters() const;
    const CanEncoderDeviceSettings& settings() const { return settings_; }
    const CameraScript& script() const { return script_; }

    // Ground truth: node i's axis value at instant t, before quantisation and noise (degrees,
    // metres or counts), and the raw position node i sends for (t, k).
    double truth(std::size_t i, MonoInstant t) const;
    std::uint32_t position(std::size_t i, MonoInstant t, std::int64_t k) const;

private:
    struct NodeState {
        bool on_bus = true;
        bool bootup_pending = true;
        std::uint8_t nmt = 0x7F;  // pre-operational
        std::uint16_t cycle_ms = 10;
        std::int64_t next_k = 0;
        bool scheduled = false;
        MonoInstant next_heartbeat;
        std::int64_t sync_count = 0;
    };

    // The simulated bus (state_mutex_ held).
    void bus_receive(const drivers::CanFrame& f, MonoInstant now, std::vector<drivers::CanFrame>& out);
    void node_nmt(std::size_t i, std::uint8_t command, std::vector<drivers::CanFrame>& out);
    void node_sdo(std::size_t i, const drivers::CanFrame& f, std::vector<drivers::CanFrame>& out);
    void emit_sync_tpdos(MonoInstant now, std::vector<drivers::CanFrame>& out, std::vector<std::size_t>& who,
                         SentSet& set);
    // Due TPDOs, boot-ups and heartbeats; returns when the bus next has something to send.
    MonoInstant bus_tick(MonoInstant now, std::vector<drivers::CanFrame>& out, std::vector<std::size_t>& who,
                         SentSet& set);

    // The adapter (PtyDevice thread, its lock held).
    void on_plug() override;
    void on_input(std::span<const std::uint8_t> bytes, PtyDevice& device) override;
    MonoInstant on_tick(MonoInstant now, PtyDevice& device) override;
    void adapter_command(std::string_view line, MonoInstant now, std::string& reply,
                         std::vector<drivers::CanFrame>& bus_out);
    // Writes frames to the host as t-lines; `who[j]` is the node whose TPDO frames[j] is
    // (SIZE_MAX: not a TPDO); records `set` if it has TPDOs.
    void deliver_slcan(PtyDevice& device, const std::vector<drivers::CanFrame>& frames,
                       const std::vector<std::size_t>& who, SentSet set, const std::string& prefix, MonoInstant now);

    void socketcan_run();

    CameraScript script_;
    CanEncoderDeviceSettings settings_;
    mutable std::mutex state_mutex_;  // node and adapter state, sent_, faults
    std::vector<NodeState> nodes_;
    std::vector<SentSet> sent_;
    std::int64_t set_counter_ = 0;
    // adapter
    std::string input_;
    bool open_ = false;
    bool listen_only_ = false;
    bool timestamps_ = false;
    int bitrate_code_ = -1;
    bool bus_off_ = false;
    bool silent_ = false;
    std::atomic<std::uint64_t> commands_{0}, bad_commands_{0}, tpdos_{0}, sdo_requests_{0}, nmt_commands_{0},
        boot_ups_{0}, garbage_{0}, corrupted_{0}, dropped_{0}, write_errors_{0};
    // socketcan
    std::unique_ptr<drivers::SocketCan> socket_;
    std::thread can_thread_;
    std::atomic<bool> can_stop_{false};
    std::unique_ptr<PtyDevice> pty_;  // last: its thread calls the members above
};

// The sim device table's factory for [[sim.canopen]].
std::unique_ptr<SimulatedDevice> make_can_encoder_device(const CameraScript& script, config::Table& settings);

}  // namespace vset::sim
