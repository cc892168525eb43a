// Encoder heads on a CAN bus: CANopen CiA 406 encoders (drivers/cia406.hpp), one per axis, read
// through SocketCAN (type "canopen-socketcan": a kernel CAN interface) or through an slcan
// serial adapter (type "canopen-slcan": a USB-serial Lawicel adapter, no kernel CAN needed).
//
// Config ([[source]] table):
//   type = "canopen-socketcan" | "canopen-slcan", name = "..."   (read by the caller)
//  canopen-socketcan only:
//   interface = "can0"        required: the CAN network interface (can0, vcan0, slcan0); its bit
//                             rate is the interface's (`ip link set can0 type can bitrate 500000`)
//  canopen-slcan only:
//   device = "/dev/ttyACM0"   required: the adapter's serial device; a by-id link survives re-plugging
//   baud = 115200             the serial line (USB CDC adapters ignore it); parity "none",
//                             data_bits 8, stop_bits 1 by default (drivers/source_settings.hpp)
//   bitrate = 500000          CAN bit rate, sent as S0..S8: 10000, 20000, 50000, 100000, 125000,
//                             250000, 500000 (S6, the default), 800000, 1000000
//   timestamps = false        true: Z1, the adapter stamps frames in ms; used to space the frames
//                             of one serial read (the read time stays the reference)
//   listen_only = false       true: open with L (the adapter never acknowledges or sends on the
//                             bus): needs nmt_start = "none", no cyclic_timer_ms, no read_scaling
//   status_poll_ms = 1000     0..60000; poll the adapter's status flags (F) this often (0: never);
//                             a bus error or bus-off restarts the adapter (C, S, O)
//  both:
//   nmt_start = "each"        "each": NMT start (01 <node>) to every node once it is configured;
//                             "all": one NMT start to all nodes (01 00); "none": another master
//                             starts the nodes. Sent on every open, reconnect and node boot-up.
//   cyclic_timer_ms           optional, 1..65535: written to every node's 0x6200 by SDO before it
//                             is started (a node's own cyclic_timer_ms overrides it)
//   read_scaling = false      true: read 0x6001 (units per revolution) and 0x6002 (total range)
//                             from every node by SDO at start; the device's values replace the
//                             configured ones (event "scaling read from device")
//   sync = "all"              when a camera sample is published: "all": once every node has sent a
//                             TPDO since the last sample; "sync": per CANopen SYNC (0x080) round
//   send_sync_ms = 0          sync = "sync" only, 0..1000: this source is the SYNC producer with
//                             this period (0: another device on the bus sends SYNC)
//   restart_after_ms = 1000   0..60000; a node without a TPDO for this long is configured and
//                             started again (event "node restarts"); slcan: with no frame from
//                             any node for twice this (at least 2 s) the adapter is closed and
//                             opened again too (event "adapter restarts"); 0: never
//   latency_ms, sample_rate, [source.mount]: drivers/source_settings.hpp
//   [source.lens]             zoom counts -> hfov (tracking/lens.hpp); only with a zoom axis;
//                             absent: the generic 0..65536 -> 60..5 degrees (default_freed_lens)
//   [[source.node]]           one per encoder, at least one:
//     axis = "pan"            required: pan, tilt, roll (rotary: degrees), x, y, height (linear:
//                             metres, height is z), zoom, focus (raw counts); each axis once
//     id = 1                  required, 1..127: the CANopen node id
//     counts_per_rev          rotary axes, required: measuring steps per revolution (0x6001)
//     counts_per_metre        linear axes, required: steps per metre
//     total_range             optional: the multi-turn total range in steps (0x6002); default
//                             2^(8 * position_bytes). Positions at or above it are rejected.
//     sign = 1                1 or -1: the direction of the axis
//     offset_deg / offset_m / offset_counts = 0: added after the sign (rotary / linear / raw)
//     cob_id                  optional, 1..0x7FF: the TPDO's COB-ID; default 0x180 + id
//     position_offset = 0     0..7: first data byte of the position in the TPDO
//     position_bytes = 4      1..4: its size (little-endian, unsigned)
//     cyclic_timer_ms, read_scaling: override the source's
//
// Reading a position: p (unsigned, 0 <= p < total_range R). Rotary and linear axes read p as
// signed around the range (p >= R/2 means p - R: a head just left of its zero reads a small
// negative angle); rotary: value = sign * p * 360 / counts_per_rev + offset_deg, wrapped into
// (-180, 180]; linear: value = sign * p / counts_per_metre + offset_m; raw (zoom, focus):
// value = sign * p + offset_counts, p unsigned.
//
// Samples (the "sync set"): each node's TPDO is its own CAN frame, so a camera sample is
// assembled. sync = "all": a sample is published when every node has delivered a TPDO since the
// last one, stamped with the receive time of the frame that completed the set; a node that sends
// again before the set is complete ends it early (that node is faster or another is silent): the
// sample is published at once with its new value and the missing axes held at their last value,
// counted ("stale axes", one per axis held), and that value also opens the next set. No sample is published before
// every node has reported once. Give all nodes the same cyclic timer. sync = "sync": a SYNC frame opens a round (its
// receive or send time is the sample instant); the round is published when every node has answered, or with the missing
// axes held (and counted) when the next SYNC comes first. Encoders must then send their TPDO on
// SYNC (transmission type 1..240), which is configured on the encoder, not here.
//
// Rejections by reason: the slcan ones ("malformed slcan line", "bad hex", "wrong length", "bad
// id", "bad timestamp", "garbage bytes" (per byte), "adapter error (BEL)"), and "unknown COB-ID"
// (a frame from no configured node), "TPDO too short", "position beyond total range", "bad SDO
// response", "bad heartbeat". Events: "node boot-ups", "node restarts", "NMT starts sent",
// "SDO aborts", "SDO timeouts", "scaling read from device", "emergency messages",
// "adapter restarts", "bus errors", "error passive", "bus off", "controller errors",
// "stale axes", "lens clamped", and the transport's ("device lost", "reconnects", ...).
//
// Timestamps: slcan frames are stamped with CLOCK_MONOTONIC right after the serial read that
// completed them (with timestamps = true, earlier frames of the same read are moved back by the
// adapter's ms difference); SocketCAN frames carry the kernel's receive stamp.
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <span>
#include <string>
#include <thread>
#include <vector>

#include "core/time.hpp"
#include "drivers/can_frame.hpp"
#include "drivers/cia406.hpp"
#include "drivers/device_status.hpp"
#include "drivers/named_counters.hpp"
#include "drivers/sample_publisher.hpp"
#include "drivers/serial_link.hpp"
#include "drivers/slcan.hpp"
#include "drivers/socketcan.hpp"
#include "drivers/source.hpp"
#include "tracking/lens.hpp"
#include "tracking/mount.hpp"

namespace vset::drivers {

enum class EncoderAxis : std::uint8_t { pan, tilt, roll, x, y, height, zoom, focus };
enum class AxisKind : std::uint8_t { rotary, linear, raw };
AxisKind axis_kind(EncoderAxis a);
std::string_view axis_name(EncoderAxis a);

struct EncoderNode {
    EncoderAxis axis = EncoderAxis::pan;
    std::uint8_t id = 1;            // 1..127
    double counts_per_unit = 1.0;   // per revolution (rotary), per metre (linear), 1 (raw)
    std::uint64_t total_range = 0;  // 0: 2^(8 * position.bytes)
    int sign = 1;                   // 1 or -1
    double offset = 0.0;            // degrees, metres or counts
    std::uint32_t cob_id = 0x181;   // the TPDO carrying the position
    cia406::PositionMapping position;
    std::uint16_t cyclic_timer_ms = 0;  // 0: not written
    bool read_scaling = false;

    // total_range, or 2^(8 * position.bytes) when it is 0.
    std::uint64_t range() const;
};

// The axis value of a raw position (see the header comment); nullopt when raw >= range.
std::optional<double> axis_value(const EncoderNode& n, std::uint32_t raw);
// The inverse, for simulated encoders: the raw position nearest to `value` (wrapped into the
// range for rotary and linear axes, clamped for raw ones).
std::uint32_t axis_counts(const EncoderNode& n, double value);

enum class NmtStartMode : std::uint8_t { each, all, none };
enum class SyncMode : std::uint8_t { all_nodes, sync };

struct CanEncoderSettings {
    std::vector<EncoderNode> nodes;
    NmtStartMode nmt_start = NmtStartMode::each;
    SyncMode sync = SyncMode::all_nodes;
    Duration send_sync{0};  // sync mode: SYNC period when this source produces it; 0: none
    Duration restart_after = Duration::from_ms(1000.0);
    SourceTiming timing;
    tracking::MountTransform mount;
    tracking::LensTable lens;  // used only with a zoom axis
};

struct SlcanEncoderSettings : CanEncoderSettings {
    SerialSettings port;  // 115200 8N1 by default
    int bitrate = 500000;
    bool timestamps = false;
    bool listen_only = false;
    Duration status_poll = Duration::from_ms(1000.0);  // 0: never
};

struct SocketCanEncoderSettings : CanEncoderSettings {
    std::string interface;
};

// Read a [[source]] table (and its sub-tables), finishing every one; throw config::ConfigError
// at the offending key.
SlcanEncoderSettings slcan_encoder_settings_from(config::Table& t);
SocketCanEncoderSettings socketcan_encoder_settings_from(config::Table& t);

// Reads the keys of one [[source.node]] table (not finishing it, so a simulated encoder can add
// its own); the source's cyclic_timer_ms and read_scaling are the defaults. `simulated`: the
// table describes a simulated encoder, which has no read_scaling key.
EncoderNode encoder_node_from(config::Table& n, std::uint16_t default_cyclic, bool default_read_scaling,
                              bool simulated = false);

// The receive times of the frames one serial read completed: each is `read_time`, except that
// with `use_stamps` and adapter timestamps on both, frame i is moved back by its ms distance to
// the last frame (wrapping at 60000, at most 1000 ms); never earlier than the frame before it.
void slcan_frame_times(MonoInstant read_time, std::span<const std::optional<std::uint32_t>> stamps, bool use_stamps,
                       std::span<MonoInstant> out);

// The kernel filters a SocketCAN source sets: every node's TPDO, SDO response, heartbeat and
// EMCY COB-ID, and SYNC in sync mode.
std::vector<CanFilter> can_filters_for(const CanEncoderSettings& s);

// The CANopen master side both transports share: configures and starts the nodes, follows their
// state, decodes positions and assembles camera samples. I/O thread only (health: any thread).
class CanOpenMaster {
public:
    // `send` transmits one frame on the bus (false: not sent, counted by the transport).
    CanOpenMaster(const CanEncoderSettings& settings, SamplePublisher& publisher,
                  std::function<bool(const CanFrame&)> send);

    // A fresh transport session: forget half-done transfers and the current round, and configure
    // and start every node (values from before are kept as the held values).
    void on_open(MonoInstant now);
    void on_frame(const CanFrame& f, MonoInstant received);
    // Timeouts, restarts and SYNC production; returns when it next wants to be called.
    MonoInstant on_idle(MonoInstant now);
    // The newest CAN frame from a configured node (0: none yet).
    MonoInstant last_node_frame() const { return last_node_frame_; }

    void fill_health(SourceHealth& h) const;

    enum class Reason : std::uint8_t { unknown_cob_id, tpdo_short, beyond_range, bad_sdo, bad_heartbeat };
    enum class Event : std::uint8_t {
        boot_ups,
        restarts,
        nmt_starts,
        sdo_aborts,
        sdo_timeouts,
        scaling_read,
        emergencies,
        stale_axes,
        lens_clamped,
    };

private:
    struct PendingSdo {
        bool upload = false;
        std::uint16_t index = 0;
        std::uint32_t value = 0;
        std::uint8_t size = 0;
        bool operator==(const PendingSdo&) const = default;
    };
    struct Node {
        EncoderNode cfg;
        std::optional<double> value;
        bool fresh = false;
        MonoInstant last_tpdo;
        MonoInstant last_config;
        std::vector<PendingSdo> sdo;  // queue, front first
        bool sdo_in_flight = false;
        int sdo_attempts = 0;
        MonoInstant sdo_sent;
        bool start_pending = false;
    };

    void configure(std::size_t i, MonoInstant now);
    void send_next_sdo(std::size_t i, MonoInstant now);
    void sdo_done(std::size_t i, MonoInstant now);
    void maybe_start(MonoInstant now);
    void on_tpdo(std::size_t i, const CanFrame& f, MonoInstant received);
    void on_sdo(std::size_t i, const CanFrame& f, MonoInstant now);
    void on_sync(MonoInstant t);
    void publish(MonoInstant received, std::optional<MonoInstant> sample_time);
    bool can_send() const;

    CanEncoderSettings settings_;
    SamplePublisher& publisher_;
    std::function<bool(const CanFrame&)> send_;
    std::vector<Node> nodes_;
    bool all_start_pending_ = false;
    bool defer_start_ = false;
    std::optional<MonoInstant> round_sync_;  // sync mode: the open round's SYNC instant
    MonoInstant next_sync_;
    MonoInstant last_node_frame_;
    NamedCounters rejected_{"unknown COB-ID", "TPDO too short", "position beyond total range", "bad SDO response",
                            "bad heartbeat"};
    NamedCounters events_{"node boot-ups",      "node restarts", "NMT starts sent",
                          "SDO aborts",         "SDO timeouts",  "scaling read from device",
                          "emergency messages", "stale axes",    "lens clamped"};
};

// type "canopen-slcan".
class SlcanEncoderSource final : public TrackingSource, private SerialProtocol {
public:
    SlcanEncoderSource(std::string name, SlcanEncoderSettings settings);
    ~SlcanEncoderSource() override;
    SlcanEncoderSource(const SlcanEncoderSource&) = delete;
    SlcanEncoderSource& operator=(const SlcanEncoderSource&) = delete;

    const std::string& name() const override { return name_; }
    // Never throws for a missing adapter: the state is then "waiting for device".
    void start() override;
    void stop() override;
    void drain(std::vector<tracking::TrackingSample>& out) override;
    SourceHealth health() const override;
    std::string device_error() const { return link_.device_error(); }
    const SlcanEncoderSettings& settings() const { return settings_; }

    enum class Reason : std::uint8_t { malformed, bad_hex, wrong_length, bad_id, bad_timestamp, garbage, bel };
    enum class Event : std::uint8_t { adapter_restarts, bus_errors, error_passive };

private:
    enum class Sent : std::uint8_t { close, setup, open, transmit, status };
    struct Outstanding {
        Sent what;
        MonoInstant at;
    };

    void on_open(SerialLink& link) override;
    void on_bytes(std::span<const std::uint8_t> bytes, MonoInstant read_time) override;
    std::optional<MonoInstant> on_idle(SerialLink& link, MonoInstant now) override;
    void on_close(SerialLink& link) override;
    void open_adapter(SerialLink& link, MonoInstant now);
    void command(SerialLink& link, std::string_view text, Sent what, MonoInstant now);
    bool send_frame(const CanFrame& f);
    void on_reply(bool ok, MonoInstant now);
    void on_line(const slcan::Line& l);

    std::string name_;
    SlcanEncoderSettings settings_;
    SamplePublisher publisher_;
    CanOpenMaster master_;
    slcan::SlcanSplitter splitter_;         // I/O thread only
    std::vector<Outstanding> outstanding_;  // I/O thread only: commands awaiting a reply
    // I/O thread only: the frames of one read, their adapter timestamps and receive times.
    std::vector<CanFrame> batch_;
    std::vector<std::optional<std::uint32_t>> batch_stamps_;
    std::vector<MonoInstant> batch_times_;
    int consecutive_bels_ = 0;
    std::optional<MonoInstant> restart_at_;
    MonoInstant next_status_;
    MonoInstant opened_at_;
    SerialLink* active_link_ = nullptr;  // set during callbacks, for send_frame
    std::atomic<std::uint64_t> frames_received_{0};
    NamedCounters rejected_{"malformed slcan line", "bad hex",       "wrong length",       "bad id",
                            "bad timestamp",        "garbage bytes", "adapter error (BEL)"};
    NamedCounters events_{"adapter restarts", "bus errors", "error passive"};
    SerialLink link_;  // last: its thread calls the members above
};

// type "canopen-socketcan".
class SocketCanEncoderSource final : public TrackingSource {
public:
    static constexpr int kPollTimeoutMs = 20;
    static constexpr int kRetryMs = 500;

    SocketCanEncoderSource(std::string name, SocketCanEncoderSettings settings);
    ~SocketCanEncoderSource() override;
    SocketCanEncoderSource(const SocketCanEncoderSource&) = delete;
    SocketCanEncoderSource& operator=(const SocketCanEncoderSource&) = delete;

    const std::string& name() const override { return name_; }
    // Never throws for a missing interface or a kernel without CAN: the state is then
    // "waiting for device" and device_error() says why.
    void start() override;
    void stop() override;
    void drain(std::vector<tracking::TrackingSample>& out) override;
    SourceHealth health() const override;
    std::string device_error() const;
    const SocketCanEncoderSettings& settings() const { return settings_; }

    enum class Event : std::uint8_t {
        device_lost,
        reconnects,
        read_errors,
        write_errors,
        bus_off,
        controller_errors,
        bus_errors,
        timestamp_fallbacks
    };

private:
    bool try_open();
    void run();

    std::string name_;
    SocketCanEncoderSettings settings_;
    SamplePublisher publisher_;
    CanOpenMaster master_;
    std::unique_ptr<SocketCan> socket_;  // I/O thread only once started
    std::thread thread_;
    std::atomic<bool> stop_requested_{false};
    DeviceStatus status_;
    bool opened_once_ = false;
    std::atomic<std::uint64_t> frames_received_{0};
    NamedCounters events_{"device lost", "reconnects",        "read errors", "write errors",
                          "bus off",     "controller errors", "bus errors",  "timestamp fallbacks"};
};

// The registry's factories.
std::unique_ptr<TrackingSource> make_canopen_slcan(const std::string& name, config::Table& settings);
std::unique_ptr<TrackingSource> make_canopen_socketcan(const std::string& name, config::Table& settings);

}  // namespace vset::drivers
