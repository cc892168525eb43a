// The simulated OpenTrackIO tracker: sends the ground-truth camera as OpenTrackIO samples (JSON or
// CBOR) over UDP, unicast or multicast, with the static block every ~2 s.
//
// Sample k describes the camera at t_k = k / rate seconds on CLOCK_MONOTONIC (ticks aligned to
// epoch 0, like the field clock) and is sent at t_k + latency. Its timing.sampleTimestamp is t_k
// on CLOCK_TAI (PTP time: t_k + (CLOCK_TAI - CLOCK_MONOTONIC) read when it is sent); the header
// sequence number and timing.sequenceNumber are k mod 65536. Everything random (noise, faults) is
// a pure function of (seed, k), so a test can predict every datagram exactly.
//
// [[sim.opentrackio]] keys (all optional):
//   host = "127.0.0.1"          IPv4 destination: unicast, or a multicast group ("239.135.1.1")
//   port = 55555
//   interface = "eth0"          multicast: send through this interface; local_address = "..." the
//                               source address; multicast_ttl = 1; multicast_loopback = true
//   rate = "59.94"              samples per second (at most 1000)
//   latency_ms = 0              sent this long after the instant it describes
//   encoding = "json"           "json" or "cbor"
//   checksum = "fletcher16"     or "fletcher16-swapped", "fletcher16-mod255" (interop tests)
//   source_number = 1           the payload's sourceNumber, 1..200; 0 leaves it out
//   transforms = 1              1: one transform, the camera in the stage; 2: a fixed tracker
//                               origin (1, -2, 0) m turned 30 degrees, then the camera in it
//   static_interval_s = 2.0     the static block rides on the first sample of a run and on every
//                               sample k with k mod round(interval * rate) == 0
//   sensor_width_mm = 9.59, sensor_height_mm = 5.39   the static block's sensor (2/3" 16:9);
//                               pinholeFocalLength = width / (2 tan(hfov / 2))
//   f_stop = 2.8
//   max_segment_bytes = 1400    payload bytes per datagram (64..32767); larger payloads are split
//   noise_angle_deg = 0, noise_position_mm = 0   Gaussian optical jitter on the rotation/translation
//   seed = 1
//   drop_probability = 0        the whole sample is not sent
//   duplicate_probability = 0   every datagram of the sample is sent twice
//   corrupt_probability = 0     one datagram of the sample has its checksum broken
//   segment_drop_probability = 0   (segmented samples) one segment is not sent
//   reorder_probability = 0        (segmented samples) the segments go out last first
#pragma once

#include <atomic>
#include <cstdint>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "core/time.hpp"
#include "drivers/opentrackio.hpp"
#include "sim/camera_script.hpp"
#include "sim/sim_device.hpp"

namespace vset::config {
class Table;
}
namespace vset::drivers {
class UdpSender;
}

namespace vset::sim {

struct OpenTrackioSenderSettings {
    std::string host = "127.0.0.1";
    std::uint16_t port = drivers::opentrackio::kDefaultPort;
    std::string interface_name;
    std::string local_address;
    int multicast_ttl = 1;
    bool multicast_loopback = true;
    Rational rate{60000, 1001};
    double latency_ms = 0.0;
    drivers::opentrackio::Encoding encoding = drivers::opentrackio::Encoding::json;
    drivers::opentrackio::ChecksumVariant checksum = drivers::opentrackio::ChecksumVariant::standard;
    std::uint32_t source_number = 1;  // 0: not in the payload
    int transforms = 1;               // 1 or 2
    double static_interval_s = 2.0;
    double sensor_width_mm = 9.59;
    double sensor_height_mm = 5.39;
    double f_stop = 2.8;
    std::size_t max_segment_bytes = 1400;
    double noise_angle_deg = 0.0;
    double noise_position_mm = 0.0;
    std::uint64_t seed = 1;
    double drop_probability = 0.0;
    double duplicate_probability = 0.0;
    double corrupt_probability = 0.0;
    double segment_drop_probability = 0.0;
    double reorder_probability = 0.0;
};

// Reads [sim.opentrackio] (keys above); rejects unknown keys; throws config::ConfigError.
OpenTrackioSenderSettings opentrackio_sender_settings_from(config::Table& t);

// The tracker origin of `transforms = 2`: 1 m right, 2 m back, turned 30 degrees right.
drivers::opentrackio::Transform opentrackio_sim_origin();

struct OpenTrackioSenderCounters {
    std::uint64_t samples = 0;           // samples sent (some of their datagrams may be faulty)
    std::uint64_t datagrams = 0;         // datagrams handed to the kernel
    std::uint64_t static_blocks = 0;     // samples that carried the static block
    std::uint64_t segmented = 0;         // samples split into 2+ datagrams
    std::uint64_t dropped = 0;           // samples deliberately not sent
    std::uint64_t duplicated = 0;        // samples whose datagrams were all sent twice
    std::uint64_t corrupted = 0;         // samples with one bad checksum
    std::uint64_t segments_dropped = 0;  // samples with one segment missing
    std::uint64_t reordered = 0;         // samples whose segments went out last first
    std::uint64_t skipped = 0;           // samples whose send time had passed (the thread fell behind)
    std::uint64_t send_errors = 0;
};

// What the device does with one sample.
struct OpenTrackioSimSample {
    std::int64_t k = 0;
    MonoInstant t;                                     // the instant it describes
    drivers::opentrackio::Sample message;              // as encoded (noise included)
    std::vector<std::uint8_t> payload;                 // JSON or CBOR
    std::vector<std::vector<std::uint8_t>> segments;   // the datagrams, in payload order, unfaulted
    std::vector<std::vector<std::uint8_t>> datagrams;  // what goes out, in order, faults applied
    bool with_static = false;
    bool drop = false;
    bool duplicate = false;
    bool corrupt = false;
    bool segment_dropped = false;
    bool reordered = false;
};

class OpenTrackioSender final : public SimulatedDevice {
public:
    // Opens the socket; throws std::runtime_error naming the destination on failure.
    OpenTrackioSender(CameraScript script, OpenTrackioSenderSettings settings);
    ~OpenTrackioSender() override;
    OpenTrackioSender(const OpenTrackioSender&) = delete;
    OpenTrackioSender& operator=(const OpenTrackioSender&) = delete;

    void start() override;  // from the next sample whose send time is ahead; idempotent
    void stop() override;   // within one sample period; idempotent
    std::string describe() const override;
    std::string summary() const override;
    OpenTrackioSenderCounters counters() const;
    const OpenTrackioSenderSettings& settings() const { return settings_; }
    Rational rate() const { return clock_.rate(); }

    // Sample k exactly as the thread sends it (pure). `tai_minus_monotonic_ns` turns t_k into the
    // sampleTimestamp (the thread reads it from the clocks at each send).
    OpenTrackioSimSample sample(std::int64_t k, bool with_static, std::int64_t tai_minus_monotonic_ns) const;
    // Whether sample k carries the static block on the regular schedule.
    bool static_due(std::int64_t k) const;

private:
    void run(std::int64_t first_k);

    CameraScript script_;
    OpenTrackioSenderSettings settings_;
    TickClock clock_;
    std::int64_t static_every_ = 1;
    std::unique_ptr<drivers::UdpSender> tx_;
    std::thread thread_;
    std::atomic<bool> stop_{false};
    std::atomic<std::uint64_t> samples_{0}, datagrams_{0}, static_blocks_{0}, segmented_{0}, dropped_{0},
        duplicated_{0}, corrupted_{0}, segments_dropped_{0}, reordered_{0}, skipped_{0}, send_errors_{0};
};

// The sim device table's factory for [[sim.opentrackio]].
std::unique_ptr<SimulatedDevice> make_opentrackio_sender(const CameraScript& script, config::Table& settings);

}  // namespace vset::sim
