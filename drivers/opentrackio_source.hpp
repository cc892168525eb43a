// OpenTrackIO over UDP, unicast or multicast (drivers/opentrackio.hpp; shared/reference/protocols.md).
//
// Config ([[source]] table):
//   type = "opentrackio", name = "..."    (read by the caller)
//   port = 55555                          1..65535
//   source_number = 1                     optional, 1..200: the device's OpenTrackIO sourceNumber.
//                                         Selects the recommended multicast group 239.135.1.<n>
//                                         (unless multicast_group says otherwise) and drops samples
//                                         that carry another sourceNumber ("source number mismatch")
//   multicast_group = "239.135.1.1"       optional: join this IPv4 group; "" forces unicast.
//                                         Absent: 239.135.1.<source_number>, or unicast without one
//   interface = "eth0"                    optional, multicast only: the interface to join on (by
//                                         name); absent: the one the kernel routes the group to
//   bind = "127.0.0.1"                    IPv4 address to listen on; "0.0.0.0": every interface.
//                                         Multicast: "0.0.0.0" (the default then) or the group
//   allowed_senders = ["192.168.1.20"]    optional: only these IPv4 senders (others counted)
//   timestamps = "arrival"                "arrival": a sample describes the instant its (last)
//                                         datagram arrived (kernel receive stamp), minus latency_ms,
//                                         or the regular sample_rate grid fitted to arrivals;
//                                         "ptp": the sample's own timing.sampleTimestamp (PTP, TAI)
//                                         mapped to CLOCK_MONOTONIC through this host's CLOCK_TAI
//                                         (see below); samples without one fall back to arrival;
//                                         "device": sampleTimestamp on the tracker's own clock,
//                                         which need not follow ours: mapped to CLOCK_MONOTONIC
//                                         by a running offset-and-skew fit against the arrivals
//                                         (tracking/device_clock.hpp); samples without one fall
//                                         back to arrival
//   [source.device_clock]                 optional, "device" only: max_skew_ppm = 500 (the fit's
//                                         skew bound), jump_ms = 20 (a departure from the fit
//                                         that resets it)
//   checksum = "fletcher16"               "fletcher16" (the 1.0 documents: mod 256, sum2 in the
//                                         high byte), "fletcher16-swapped" (sum1 high: an early
//                                         draft), "fletcher16-mod255" (another draft)
//   sensor_width_mm = 9.59                optional: the camera's active sensor width, used for the
//                                         field of view until the device's static block gives its
//                                         own (static.camera.activeSensorPhysicalDimensions.width)
//   latency_ms, sample_rate, [source.mount]   drivers/source_settings.hpp
//
// Samples: the transforms composed in order give the pose (metres, degrees, tracking/camera.hpp's
// pan/tilt/roll); hfov = 2 atan(sensor_width / (2 pinholeFocalLength)); focus_m from
// lens.focusDistance, iris_fstop from lens.fStop, zoom_raw / focus_raw from lens.encoders (0..1).
//
// PTP timestamps: vset has no PTP hardware clock yet (SMPTE ST 2059 is a later issue). The host's
// CLOCK_TAI stands in for PTP time: sampleTimestamp - (CLOCK_TAI - CLOCK_MONOTONIC), the offset
// read at each sample. That is right when this host's clock follows the same grandmaster as the
// device (ptp4l + phc2sys, or chrony with the kernel TAI offset set); a sample more than 5 s away
// from its arrival is taken as a clock mismatch: it is stamped on arrival and counted
// ("implausible sample timestamp").
//
// Device timestamps: the fit takes the least delay seen as no delay, so the tracker's constant
// processing and transport time is not removed (latency_ms still applies); the arrival jitter
// and the clocks' drift are. Events add "device clock resets" (by reason: "device clock jumps",
// "device clock steps back", "device clock gaps"), "device clock reordered" and "device clock
// clamped"; device_clock_skew_ppm() gives the tracker's clock rate against ours.
//
// Rejections by reason (SourceHealth::rejected): "short header", "bad identifier", "length
// mismatch", "bad checksum", "unsupported encoding", "vendor-specific encoding", "duplicate" (an
// identical datagram or segment repeated), "stale segment", "overlapping segment", "segment out of
// range", "payload too large", "bad segment", "incomplete payload" (a segmented payload given up:
// a segment of a newer sequence arrived, or none for 1 s), "malformed payload", "no transform",
// "source number mismatch", "sender not allowed", "datagram too large".
// Events: "static blocks", "static only" (a message with a static block and no transforms),
// "segmented samples", "hfov unknown" (a focal length but no sensor width yet), "no sample
// timestamp", "implausible sample timestamp", and the publisher's.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/time.hpp"
#include "drivers/named_counters.hpp"
#include "drivers/opentrackio.hpp"
#include "drivers/sample_publisher.hpp"
#include "drivers/source.hpp"
#include "drivers/source_settings.hpp"
#include "drivers/udp_listener.hpp"
#include "tracking/device_clock.hpp"
#include "tracking/mount.hpp"
#include "tracking/sample.hpp"

namespace vset::drivers {

enum class OpenTrackioTimestamps : std::uint8_t { arrival, ptp, device };

struct OpenTrackioSettings {
    std::string bind = "127.0.0.1";
    std::uint16_t port = opentrackio::kDefaultPort;  // 0 (not allowed in config): the kernel picks one
    std::optional<std::uint32_t> source_number;      // 1..200
    std::string multicast_group;                     // empty: unicast
    std::string interface_name;                      // multicast only; empty: the kernel's choice
    std::vector<std::string> allowed_senders;        // IPv4; empty: every sender
    OpenTrackioTimestamps timestamps = OpenTrackioTimestamps::arrival;
    tracking::DeviceClockSettings device_clock;  // timestamps = device (ticks: nanoseconds)
    opentrackio::ChecksumVariant checksum = opentrackio::ChecksumVariant::standard;
    double sensor_width_mm = 0.0;  // 0: none until the static block
    std::size_t max_payload_bytes = opentrackio::kDefaultMaxPayload;
    SourceTiming timing;
    tracking::MountTransform mount;
};

// Reads the settings from a [[source]] table (and its [source.mount]) and calls finish(); throws
// config::ConfigError at the offending key. Nothing is opened.
OpenTrackioSettings opentrackio_settings_from(config::Table& t);

// The recommended multicast group of an OpenTrackIO source number: 239.135.1.<n>.
std::string opentrackio_multicast_group(std::uint32_t source_number);

// CLOCK_TAI - CLOCK_MONOTONIC now, in nanoseconds (the TAI read bracketed by two monotonic reads).
std::int64_t tai_minus_monotonic_ns();
// A PTP (TAI) timestamp on CLOCK_MONOTONIC, given that offset; nullopt when out of range.
std::optional<MonoInstant> ptp_to_monotonic(const opentrackio::Timestamp& ts, std::int64_t tai_minus_monotonic);

class OpenTrackioSource final : public TrackingSource {
public:
    // A datagram can be 16 + 0x7FFF bytes; anything larger is counted as "datagram too large".
    static constexpr std::size_t kReceiveBuffer = opentrackio::kHeaderSize + opentrackio::kMaxSegmentPayload + 1;
    // A segmented payload with no new segment for this long is given up ("incomplete payload").
    static constexpr Duration kIncompleteTimeout{1'000'000'000};
    // A PTP sample instant further than this from its arrival is not believed.
    static constexpr Duration kMaxTimestampSkew{5'000'000'000};

    OpenTrackioSource(std::string name, OpenTrackioSettings settings);
    ~OpenTrackioSource() override;
    OpenTrackioSource(const OpenTrackioSource&) = delete;
    OpenTrackioSource& operator=(const OpenTrackioSource&) = delete;

    const std::string& name() const override { return name_; }
    // Binds and joins (throwing DeviceError naming address, port, group and interface) and starts
    // the I/O thread; no-op if running.
    void start() override;
    void stop() override;
    void drain(std::vector<tracking::TrackingSample>& out) override;
    SourceHealth health() const override;

    std::uint16_t bound_port() const { return listener_.bound_port(); }
    // timestamps = "device": the tracker's clock rate against ours (ppm, + fast). Any thread.
    double device_clock_skew_ppm() const { return clock_health_.skew_ppm(); }
    const OpenTrackioSettings& settings() const { return settings_; }

    enum class Reason : std::uint8_t {
        short_header,
        bad_identifier,
        length_mismatch,
        bad_checksum,
        unsupported_encoding,
        vendor_encoding,
        duplicate,
        stale_segment,
        overlapping_segment,
        segment_out_of_range,
        payload_too_large,
        bad_segment,
        incomplete_payload,
        malformed_payload,
        no_transform,
        source_number_mismatch,
        sender_not_allowed,
        too_large,
    };
    enum class Event : std::uint8_t {
        static_blocks,
        static_only,
        segmented,
        hfov_unknown,
        no_sample_timestamp,
        implausible_timestamp,
    };

    // One datagram through the whole pipeline, as the I/O thread does it. Only while stopped (the
    // I/O thread owns this state while running): tests feed datagrams directly with it.
    void handle_datagram(std::span<const std::uint8_t> bytes, MonoInstant received);

private:
    void handle_sample(const opentrackio::Sample& m, MonoInstant received);
    void reject(Reason r) { rejected_.add(r); }

    std::string name_;
    OpenTrackioSettings settings_;
    SamplePublisher publisher_;
    // I/O thread only:
    opentrackio::DuplicateFilter duplicates_;
    opentrackio::Reassembler reassembler_;
    MonoInstant last_segment_;
    double static_sensor_width_mm_ = 0.0;
    tracking::DeviceClockMap device_clock_;
    tracking::DeviceClockHealth clock_health_;

    NamedCounters rejected_{
        "short header",         "bad identifier",           "length mismatch",   "bad checksum",
        "unsupported encoding", "vendor-specific encoding", "duplicate",         "stale segment",
        "overlapping segment",  "segment out of range",     "payload too large", "bad segment",
        "incomplete payload",   "malformed payload",        "no transform",      "source number mismatch",
        "sender not allowed",   "datagram too large"};
    NamedCounters events_{"static blocks", "static only",         "segmented samples",
                          "hfov unknown",  "no sample timestamp", "implausible sample timestamp"};
    UdpListener listener_;  // last: its thread stops before the members it calls into go
};

// The registry's factory for type "opentrackio".
std::unique_ptr<TrackingSource> make_opentrackio(const std::string& name, config::Table& settings);

}  // namespace vset::drivers
