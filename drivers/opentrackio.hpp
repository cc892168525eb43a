// OpenTrackIO (SMPTE RIS OSVP, protocol 1.0.x): the codec. Facts: shared/reference/protocols.md.
//
// Pure functions and two small state machines, no I/O: the UDP source, the simulator, the
// decoding tool and the fuzzer all use them.
//
// A datagram is a 16-byte big-endian header and a payload:
//   0  4  identifier "OTrk"                 8  4  segment offset (0 for a single segment)
//   4  1  reserved (ignored)               12  2  bit 15 last segment; bits 14..0 payload length
//   5  1  encoding 0x01 JSON, 0x02 CBOR    14  2  Fletcher-16 over bytes 0..13 and the payload
//   6  2  sequence number (wraps)
// Checks, in this order: short header (< 16 bytes), bad identifier, length mismatch (the length
// field against the datagram's size), bad checksum, then the encoding (0x80..0xFF
// vendor-specific, anything else but 0x01/0x02 unsupported): a corrupted header is a bad checksum,
// not an odd encoding.
//
// Segmentation: the segments of one payload share a sequence number; each carries its byte offset
// in the payload; the one with the last-segment flag ends it. The Reassembler takes segments in
// any order, keeps one payload in progress in bounded memory, abandons it (counted) when a segment
// of another sequence arrives, and rejects duplicates, overlaps, segments beyond the end and late
// segments of the last 8 sequences it finished. A single-segment payload (offset 0, last) is
// always taken: senders that never advance the sequence number work; identical repeats are for
// the DuplicateFilter.
//
// The payload (JSON or CBOR, same structure) is read into a Sample in the units of the wire:
// translations in metres, rotations in degrees (pan, tilt, roll; intrinsic Z-X-Y, exactly
// tracking/camera.hpp's convention), focal length and sensor size in millimetres, focus distance
// in metres. camera_pose() composes the transforms, tracking::hfov_from_focal_length() turns a pinhole focal
// length and the sensor width of the static block into a field of view.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "tracking/camera.hpp"

namespace vset::drivers::opentrackio {

constexpr std::size_t kHeaderSize = 16;
constexpr std::uint16_t kDefaultPort = 55555;
constexpr std::array<std::uint8_t, 4> kIdentifier = {0x4F, 0x54, 0x72, 0x6B};  // "OTrk"
constexpr std::size_t kMaxSegmentPayload = 0x7FFF;                             // 15-bit length field
// The Reassembler's default bound on one payload: far above any real sample (a few KiB with a
// full static block and distortion), small enough that garbage offsets cannot exhaust memory.
constexpr std::size_t kDefaultMaxPayload = 256 * 1024;

enum class Encoding : std::uint8_t { json = 0x01, cbor = 0x02 };
std::string_view encoding_name(std::uint8_t encoding);  // "json", "cbor", "vendor", "unknown"

// How the checksum is computed and stored. The 1.0 documents say Fletcher-16 mod 256 stored
// (sum2 << 8) | sum1; one earlier draft stored (sum1 << 8) | sum2, one used mod 255.
enum class ChecksumVariant : std::uint8_t { standard, swapped, mod255 };
// "fletcher16", "fletcher16-swapped", "fletcher16-mod255".
std::string_view checksum_variant_name(ChecksumVariant v);
bool parse_checksum_variant(std::string_view name, ChecksumVariant& out);

// The checksum over the first 14 header bytes and the payload.
std::uint16_t checksum(std::span<const std::uint8_t> header14, std::span<const std::uint8_t> payload,
                       ChecksumVariant v = ChecksumVariant::standard);

struct Header {
    std::uint8_t reserved = 0;
    std::uint8_t encoding = 0x01;
    std::uint16_t sequence = 0;
    std::uint32_t segment_offset = 0;
    bool last_segment = true;
    std::uint16_t payload_length = 0;  // 0..0x7FFF
    std::uint16_t checksum = 0;        // as stored
};

enum class Reject : std::uint8_t {
    none,
    short_header,
    bad_identifier,
    length_mismatch,
    bad_checksum,
    unsupported_encoding,
    vendor_encoding,
};
// "short header", "bad identifier", "length mismatch", "bad checksum", "unsupported encoding",
// "vendor-specific encoding".
std::string_view reject_reason(Reject r);

struct ParsedDatagram {
    Reject reject = Reject::none;
    Header header;                          // filled as far as the bytes allow
    std::span<const std::uint8_t> payload;  // into the datagram
    bool ok() const { return reject == Reject::none; }
};

ParsedDatagram parse_datagram(std::span<const std::uint8_t> bytes, ChecksumVariant v = ChecksumVariant::standard);

// One datagram: header (checksum computed) and payload; payload.size() must be <= 0x7FFF
// (std::invalid_argument otherwise).
std::vector<std::uint8_t> encode_datagram(std::uint8_t encoding, std::uint16_t sequence, std::uint32_t offset,
                                          bool last, std::span<const std::uint8_t> payload,
                                          ChecksumVariant v = ChecksumVariant::standard);
// The payload split into segments of at most max_segment (1..0x7FFF) bytes, in order; an empty
// payload is one empty last segment.
std::vector<std::vector<std::uint8_t>> encode_segments(std::uint8_t encoding, std::uint16_t sequence,
                                                       std::span<const std::uint8_t> payload, std::size_t max_segment,
                                                       ChecksumVariant v = ChecksumVariant::standard);

// Drops a datagram identical to one of the last kWindow datagrams it was shown (identical bytes:
// the sender's redundancy, or a network duplicate). Compares 64-bit hashes of the whole datagram.
class DuplicateFilter {
public:
    static constexpr std::size_t kWindow = 64;
    // True when `datagram` repeats a recent one; otherwise remembers it.
    bool repeated(std::span<const std::uint8_t> datagram);
    void clear();

private:
    std::array<std::uint64_t, kWindow> hashes_{};
    std::array<std::uint32_t, kWindow> sizes_{};
    std::size_t next_ = 0;
    std::size_t count_ = 0;
};

class Reassembler {
public:
    enum class Status : std::uint8_t {
        complete,      // `payload` holds a whole payload
        pending,       // stored; more segments are needed
        duplicate,     // every byte of it is already stored, with the same value
        stale,         // a segment of a payload already completed or abandoned (never a whole one)
        overlapping,   // overlaps stored bytes of the payload in progress differently
        out_of_range,  // ends beyond the payload's last segment, or a second, different last segment
        too_large,     // the payload would exceed max_payload (the payload is abandoned)
        bad_segment,   // an empty segment that is not the last, or another encoding than its siblings
    };
    // "complete", "pending", "duplicate segment", "stale segment", "overlapping segment",
    // "segment out of range", "payload too large", "bad segment".
    static std::string_view status_name(Status s);

    struct Outcome {
        Status status = Status::pending;
        // An incomplete payload was given up because of this segment (a new sequence, or too large).
        bool abandoned = false;
        std::uint16_t abandoned_sequence = 0;
        // complete only: valid until the next add() or flush().
        std::span<const std::uint8_t> payload;
        std::uint8_t encoding = 0;
        std::uint16_t sequence = 0;
        std::uint32_t segments = 0;  // how many segments made it
    };

    // max_payload is allocated lazily, as segments need it, and never exceeded.
    explicit Reassembler(std::size_t max_payload = kDefaultMaxPayload);

    // `d` must be ok().
    Outcome add(const ParsedDatagram& d);
    // Gives up the payload in progress (a silent sender, the end of a capture); true if there was one.
    bool flush();
    bool in_progress() const { return active_; }
    std::uint16_t in_progress_sequence() const { return sequence_; }
    std::size_t max_payload() const { return max_payload_; }

    // How many recently finished sequences are remembered as stale.
    static constexpr std::size_t kRecent = 8;

private:
    void finish(std::uint16_t sequence);
    bool recent(std::uint16_t sequence) const;
    void reset_buffers();

    std::size_t max_payload_;
    bool active_ = false;
    std::uint16_t sequence_ = 0;
    std::uint8_t encoding_ = 0;
    std::optional<std::size_t> total_;  // known once the last segment arrived
    std::size_t received_ = 0;
    std::size_t high_ = 0;  // the highest end of any stored segment
    std::uint32_t segments_ = 0;
    std::vector<std::uint8_t> buffer_;
    std::vector<std::uint8_t> covered_;  // per byte of buffer_: 1 when stored
    std::array<std::uint16_t, kRecent> recent_{};
    std::size_t recent_count_ = 0;
    std::size_t recent_next_ = 0;
};

// ---- The sample ----

struct FrameRate {
    std::int64_t num = 0;
    std::int64_t denom = 1;
};
struct Timestamp {  // PTP time: TAI seconds and nanoseconds since 1970-01-01 TAI
    std::int64_t seconds = 0;
    std::uint32_t nanoseconds = 0;
};
struct Timecode {
    int hours = 0, minutes = 0, seconds = 0, frames = 0;
    std::optional<FrameRate> frame_rate;
};
struct Synchronization {
    std::optional<bool> locked;
    std::optional<bool> present;
    std::string source;  // "genlock", "videoIn", "ptp", "ntp", ... ("" absent)
};
struct Timing {
    std::string mode;  // "internal", "external" ("" absent)
    std::optional<FrameRate> sample_rate;
    std::optional<Timestamp> sample_timestamp;
    std::optional<std::int64_t> sequence_number;
    std::optional<Synchronization> synchronization;
    std::optional<Timecode> timecode;
};
struct Transform {
    std::string id;
    double x = 0.0, y = 0.0, z = 0.0;                      // metres
    double pan_deg = 0.0, tilt_deg = 0.0, roll_deg = 0.0;  // degrees, intrinsic Z-X-Y
};
struct Distortion {
    std::string model;
    std::vector<double> radial;
    std::vector<double> tangential;
    std::optional<double> overscan;
};
struct Encoders {  // normalised 0..1
    std::optional<double> focus, iris, zoom;
};
struct Lens {
    std::optional<double> pinhole_focal_length_mm;
    std::optional<double> focus_distance_m;
    std::optional<double> entrance_pupil_offset_m;
    std::optional<double> f_stop;
    Encoders encoders;
    std::vector<Distortion> distortion;
};
struct Static {
    std::optional<double> sensor_width_mm;  // camera.activeSensorPhysicalDimensions
    std::optional<double> sensor_height_mm;
    std::optional<std::int64_t> resolution_width;  // camera.activeSensorResolution
    std::optional<std::int64_t> resolution_height;
    std::optional<double> nominal_focal_length_mm;  // lens.nominalFocalLength
    std::string make;                               // camera.make
    std::string model;                              // camera.model
};
struct Sample {
    std::optional<std::int64_t> source_number;
    Timing timing;
    std::vector<Transform> transforms;
    std::optional<Lens> lens;
    std::optional<Static> static_data;  // "static"
};

struct PayloadResult {
    bool ok = false;
    std::string error;  // why not ok: "not JSON", "transforms[1].rotation.pan is not a number", ...
    Sample sample;
};

// Reads a JSON (0x01) or CBOR (0x02) payload. Never throws: anything that is not a well-formed
// document of the expected shape is !ok with a reason. Unknown members are ignored; known members
// of the wrong type, non-finite numbers, a transform without translation or rotation, and a
// nanoseconds value outside 0..999999999 are errors. A sample without transforms is ok (the caller
// decides: a static-only message, or "no transform").
PayloadResult decode_payload(std::uint8_t encoding, std::span<const std::uint8_t> payload);

// Writes a Sample as JSON or CBOR (for the simulator and tests; no JSON library involved, so the
// reader is checked against an independent writer). Numbers are written exactly: doubles in their
// shortest round-trip form (JSON) or as float64 (CBOR).
std::vector<std::uint8_t> encode_payload(const Sample& s, Encoding e);

// The transforms composed in order (the first is outermost; the last places the camera): the
// camera's pose in the stage frame. Empty: the identity.
tracking::Pose camera_pose(const std::vector<Transform>& transforms);
tracking::Pose transform_pose(const Transform& t);

}  // namespace vset::drivers::opentrackio
