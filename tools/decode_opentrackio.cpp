// vset-decode, protocol "opentrackio": OpenTrackIO datagrams (UDP), reassembled and decoded.
#include <cstdio>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "drivers/opentrackio.hpp"
#include "tools/decode_common.hpp"
#include "tools/decoders.hpp"
#include "tracking/camera.hpp"

namespace vset::decode {
namespace {

namespace otio = vset::drivers::opentrackio;

std::string opt_fixed(const std::optional<double>& v) {
    return v ? fixed(*v) : "null";
}

std::string two(int v) {
    char buf[16];
    std::snprintf(buf, sizeof buf, "%02d", v);
    return buf;
}

class OpenTrackioPrinter {
public:
    explicit OpenTrackioPrinter(otio::ChecksumVariant v) : variant_(v) {}

    void datagram(std::uint64_t offset, std::span<const std::uint8_t> bytes) {
        const std::uint64_t n = n_++;
        const otio::ParsedDatagram p = otio::parse_datagram(bytes, variant_);
        if (!p.ok()) {
            emit(head(n, offset) + ",\"reject\":\"" + std::string(otio::reject_reason(p.reject)) + "\"" + tail(bytes));
            return;
        }
        const std::string seq = ",\"sequence\":" + std::to_string(p.header.sequence);
        if (duplicates_.repeated(bytes)) {
            emit(head(n, offset) + ",\"reject\":\"duplicate\"" + seq + tail(bytes));
            return;
        }
        const otio::Reassembler::Outcome o = reassembler_.add(p);
        if (o.abandoned) {
            emit(head(n, offset) +
                 ",\"reject\":\"incomplete payload\",\"sequence\":" + std::to_string(o.abandoned_sequence) + "}");
        }
        using Status = otio::Reassembler::Status;
        if (o.status == Status::pending) {
            emit(head(n, offset) + ",\"segment\":" + std::to_string(p.header.sequence) + ",\"segment_offset\":" +
                 std::to_string(p.header.segment_offset) + ",\"length\":" + std::to_string(p.payload.size()) +
                 ",\"last\":" + (p.header.last_segment ? "true" : "false") + "}");
            return;
        }
        if (o.status != Status::complete) {
            const std::string why =
                o.status == Status::duplicate ? "duplicate" : std::string(otio::Reassembler::status_name(o.status));
            emit(head(n, offset) + ",\"reject\":\"" + why + "\"" + seq + tail(bytes));
            return;
        }
        const otio::PayloadResult r = otio::decode_payload(o.encoding, o.payload);
        if (!r.ok) {
            emit(head(n, offset) + ",\"reject\":\"malformed payload\"" + seq + ",\"detail\":" + quoted(r.error) +
                 tail(o.payload));
            return;
        }
        const otio::Sample& m = r.sample;
        if (m.static_data && m.static_data->sensor_width_mm && *m.static_data->sensor_width_mm > 0.0) {
            sensor_width_mm_ = *m.static_data->sensor_width_mm;
        }
        if (m.transforms.empty() && !m.static_data) {
            emit(head(n, offset) + ",\"reject\":\"no transform\"" + seq + tail(o.payload));
            return;
        }
        sample(n, offset, o, m);
    }

    void end() {
        if (reassembler_.in_progress()) {
            const std::uint16_t seq = reassembler_.in_progress_sequence();
            reassembler_.flush();
            emit("{\"reject\":\"incomplete payload\",\"sequence\":" + std::to_string(seq) + ",\"at_end\":true}");
        }
    }

private:
    static std::string head(std::uint64_t n, std::uint64_t offset) {
        return "{\"n\":" + std::to_string(n) + ",\"offset\":" + std::to_string(offset);
    }
    static std::string tail(std::span<const std::uint8_t> bytes) {
        return ",\"length\":" + std::to_string(bytes.size()) + ",\"bytes\":\"" + hex(bytes) + "\"}";
    }

    void sample(std::uint64_t n, std::uint64_t offset, const otio::Reassembler::Outcome& o, const otio::Sample& m) {
        const otio::Timing& t = m.timing;
        std::string line = head(n, offset) + ",\"sequence\":" + std::to_string(o.sequence) + ",\"encoding\":\"" +
                           std::string(otio::encoding_name(o.encoding)) +
                           "\",\"segments\":" + std::to_string(o.segments);
        line += ",\"source_number\":" + (m.source_number ? std::to_string(*m.source_number) : "null");
        line += ",\"mode\":" + (t.mode.empty() ? "null" : quoted(t.mode));
        line += ",\"sample_rate\":" + (t.sample_rate ? "\"" + std::to_string(t.sample_rate->num) + "/" +
                                                           std::to_string(t.sample_rate->denom) + "\""
                                                     : "null");
        if (t.sample_timestamp) {
            char ns[16];
            std::snprintf(ns, sizeof ns, "%09u", t.sample_timestamp->nanoseconds);
            line += ",\"timestamp\":\"" + std::to_string(t.sample_timestamp->seconds) + "." + ns + "\"";
        } else {
            line += ",\"timestamp\":null";
        }
        line += ",\"sequence_number\":" + (t.sequence_number ? std::to_string(*t.sequence_number) : "null");
        if (t.timecode) {
            const otio::Timecode& c = *t.timecode;
            line += ",\"timecode\":\"" + two(c.hours) + ":" + two(c.minutes) + ":" + two(c.seconds) + ":" +
                    two(c.frames) + "\"";
        } else {
            line += ",\"timecode\":null";
        }
        line += ",\"transforms\":" + std::to_string(m.transforms.size());
        if (m.transforms.empty()) {
            line += ",\"x_m\":null,\"y_m\":null,\"z_m\":null,\"pan_deg\":null,\"tilt_deg\":null,\"roll_deg\":null";
        } else {
            const tracking::Pose p = otio::camera_pose(m.transforms);
            const tracking::PanTiltRoll a = tracking::ptr_from_orientation(p.orientation);
            line += ",\"x_m\":" + fixed(p.position.x) + ",\"y_m\":" + fixed(p.position.y) +
                    ",\"z_m\":" + fixed(p.position.z) + ",\"pan_deg\":" + fixed(tracking::rad_to_deg(a.pan)) +
                    ",\"tilt_deg\":" + fixed(tracking::rad_to_deg(a.tilt)) +
                    ",\"roll_deg\":" + fixed(tracking::rad_to_deg(a.roll));
        }
        std::optional<double> focal, focus, fstop, zoom;
        if (m.lens) {
            focal = m.lens->pinhole_focal_length_mm;
            focus = m.lens->focus_distance_m;
            fstop = m.lens->f_stop;
            zoom = m.lens->encoders.zoom;
        }
        line += ",\"focal_mm\":" + opt_fixed(focal) + ",\"focus_m\":" + opt_fixed(focus) +
                ",\"fstop\":" + opt_fixed(fstop) + ",\"zoom\":" + opt_fixed(zoom);
        line += ",\"static\":" + std::string(m.static_data ? "true" : "false");
        line += ",\"sensor_width_mm\":" + (sensor_width_mm_ > 0.0 ? fixed(sensor_width_mm_) : std::string("null"));
        const double hfov = focal ? tracking::hfov_from_focal_length(*focal, sensor_width_mm_) : 0.0;
        line += ",\"hfov_deg\":" + (hfov > 0.0 ? fixed(tracking::rad_to_deg(hfov)) : std::string("null")) + "}";
        emit(line);
    }

    otio::ChecksumVariant variant_;
    otio::DuplicateFilter duplicates_;
    otio::Reassembler reassembler_;
    double sensor_width_mm_ = 0.0;
    std::uint64_t n_ = 0;
};

int run_opentrackio(const Options& options, Reader& in) {
    const std::string format = options.format.empty() ? "datagrams" : options.format;
    if (format != "datagrams") {
        throw UsageError("unknown format \"" + format + "\" for opentrackio (known: datagrams)");
    }
    otio::ChecksumVariant variant = otio::ChecksumVariant::standard;
    if (!options.profile.empty() && !otio::parse_checksum_variant(options.profile, variant)) {
        throw UsageError("unknown profile \"" + options.profile +
                         "\" for opentrackio (known: fletcher16, fletcher16-swapped, fletcher16-mod255)");
    }
    OpenTrackioPrinter out(variant);
    try {
        for_each_datagram(in, [&out](std::uint64_t offset, std::span<const std::uint8_t> datagram) {
            out.datagram(offset, datagram);
            std::fflush(stdout);
        });
    } catch (const InputError&) {
        out.end();
        throw;
    }
    out.end();
    return 0;
}

}  // namespace

const Protocol kOpenTrackioProtocol = {
    "opentrackio", "OpenTrackIO (SMPTE RIS OSVP) datagrams: JSON or CBOR samples, segmented or not",
    R"(  --format FORMAT      datagrams (the only one, the default): a sequence of records, each a
                       2-byte big-endian length N followed by N bytes, one UDP datagram (a
                       16-byte OpenTrackIO header and its payload). Nothing else: no file header.
  --profile PROFILE    the checksum: fletcher16 (default; the 1.0 documents: mod 256, sum2 in the
                       high byte), fletcher16-swapped (an early draft), fletcher16-mod255
  --help               this text

Datagrams go through what the opentrackio source does: header checks, duplicate suppression
(an identical datagram among the last 64), reassembly by sequence number and segment offset,
then the JSON or CBOR payload. The static block's sensor width is remembered for later samples.
Output, one line each (n counts the datagrams from 0; offset is that of the datagram's first
byte in the input):
  {"n":0,"offset":2,"sequence":0,"encoding":"json","segments":1,"source_number":1,
   "mode":"internal","sample_rate":"60000/1001","timestamp":"1718806554.500000000",
   "sequence_number":0,"timecode":"01:02:03:04","transforms":1,"x_m":1.5,"y_m":-2.0,"z_m":1.2,
   "pan_deg":30.0,"tilt_deg":-5.0,"roll_deg":0.0,"focal_mm":18.0,"focus_m":3.5,"fstop":2.8,
   "zoom":0.5,"static":true,"sensor_width_mm":36.0,"hfov_deg":90.0}    (one line in the output)
      a sample, printed by the datagram that completed it (segments: how many made it). The pose
      is the transforms composed in order, in metres and degrees (pan, tilt, roll: intrinsic
      Z-X-Y) with at most 6 decimals; hfov_deg = 2 atan(sensor width / 2 focal length) with the
      latest static block's width. Absent members are null; a static-only message has
      "transforms":0 and a null pose.
  {"n":3,"offset":95,"segment":7,"segment_offset":0,"length":1400,"last":false}
      a segment stored until its payload is complete.
  {"n":5,"offset":140,"reject":"bad checksum","length":18,"bytes":"4f 54 ..."}
      a datagram rejected: "short header", "bad identifier", "length mismatch", "bad checksum",
      "unsupported encoding", "vendor-specific encoding"; after the header also "sequence", and
      the reasons "duplicate", "stale segment", "overlapping segment", "segment out of range",
      "payload too large", "bad segment", "no transform", and "malformed payload" (with
      "detail"; its bytes are then the payload's). Bytes in hex, the first 64, then "...".
  {"n":9,"offset":300,"reject":"incomplete payload","sequence":7}
      a segmented payload given up because datagram n brought another sequence (printed before
      datagram n's own line); at the end of the input, with "at_end":true instead of n and offset.

)",
    run_opentrackio};

}  // namespace vset::decode
