// libFuzzer target: the OpenTrackIO codec (drivers/opentrackio.hpp).
//
// Every input is used three ways:
// - as one datagram: classified exactly as protocols.md says (short header, identifier, length,
//   Fletcher-16 in each variant, then the encoding), and a valid one re-encodes to the same bytes;
// - as a script of segments fed to a Reassembler with a small bound: a completed payload holds every
//   segment that was accepted for it at its offset, is never larger than the bound, and ends where
//   the last segment ends;
// - as a JSON and as a CBOR payload (nlohmann's parsers, exceptions disabled): never a crash or an
//   escaping exception; what reads as a sample writes back (JSON and CBOR) to the same sample.
//
// A violated invariant is __builtin_trap(), so libFuzzer reports it as a crash with the input.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>
#include <vector>

#include "drivers/opentrackio.hpp"
#include "tracking/camera.hpp"

namespace otio = vset::drivers::opentrackio;

namespace {

void check(bool ok) {
    if (!ok) {
        __builtin_trap();
    }
}

// Fletcher-16 straight from the spec, for the classification check.
std::uint16_t spec_checksum(const std::uint8_t* d, std::size_t n, otio::ChecksumVariant v) {
    const unsigned m = v == otio::ChecksumVariant::mod255 ? 255 : 256;
    unsigned s1 = 0, s2 = 0;
    for (std::size_t i = 0; i < n; ++i) {
        s1 = (s1 + d[i]) % m;
        s2 = (s2 + s1) % m;
    }
    return static_cast<std::uint16_t>(v == otio::ChecksumVariant::swapped ? (s1 << 8 | s2) : (s2 << 8 | s1));
}

void check_datagram(const std::uint8_t* data, std::size_t size) {
    for (const auto v :
         {otio::ChecksumVariant::standard, otio::ChecksumVariant::swapped, otio::ChecksumVariant::mod255}) {
        const otio::ParsedDatagram p = otio::parse_datagram(std::span<const std::uint8_t>(data, size), v);
        otio::Reject want = otio::Reject::none;
        if (size < 16) {
            want = otio::Reject::short_header;
        } else if (std::memcmp(data, "OTrk", 4) != 0) {
            want = otio::Reject::bad_identifier;
        } else if (size - 16 != (static_cast<std::size_t>(data[12] << 8 | data[13]) & 0x7FFF)) {
            want = otio::Reject::length_mismatch;
        } else {
            std::vector<std::uint8_t> covered(data, data + 14);
            covered.insert(covered.end(), data + 16, data + size);
            if (spec_checksum(covered.data(), covered.size(), v) != (data[14] << 8 | data[15])) {
                want = otio::Reject::bad_checksum;
            } else if (data[5] >= 0x80) {
                want = otio::Reject::vendor_encoding;
            } else if (data[5] != 1 && data[5] != 2) {
                want = otio::Reject::unsupported_encoding;
            }
        }
        check(p.reject == want);
        check(!otio::reject_reason(p.reject).empty());
        if (!p.ok()) {
            continue;
        }
        check(p.payload.size() == size - 16);
        check(p.header.sequence == (data[6] << 8 | data[7]));
        const auto again = otio::encode_datagram(p.header.encoding, p.header.sequence, p.header.segment_offset,
                                                 p.header.last_segment, p.payload, v);
        check(again.size() == size);
        check(std::memcmp(again.data(), data, 4) == 0 && std::memcmp(again.data() + 5, data + 5, size - 5) == 0);
    }
}

// The input as segments: [control][offset][length][bytes...] repeated. control: bits 0..2 the
// sequence, bit 3 the last flag, bit 4 the encoding (JSON/CBOR), bits 5..7 the offset's high bits.
void check_reassembly(const std::uint8_t* data, std::size_t size) {
    constexpr std::size_t kBound = 1024;
    otio::Reassembler r(kBound);
    struct Stored {
        std::size_t offset;
        std::vector<std::uint8_t> bytes;
        bool last;
    };
    std::vector<Stored> stored;  // the accepted segments of the payload in progress
    std::size_t at = 0;
    while (at + 3 <= size) {
        const std::uint8_t control = data[at];
        const std::size_t offset = static_cast<std::size_t>(data[at + 1]) | static_cast<std::size_t>(control >> 5) << 8;
        const std::size_t length = std::min<std::size_t>(data[at + 2], size - at - 3);
        const std::uint32_t wide_offset =
            (control & 0xE0) == 0xE0 ? 0xFFFFFF00u + data[at + 1] : static_cast<std::uint32_t>(offset * 4);
        const std::span<const std::uint8_t> bytes(data + at + 3, length);
        at += 3 + length;
        const auto d =
            otio::encode_datagram((control & 0x10) ? 2 : 1, control & 7, wide_offset, (control & 8) != 0, bytes);
        const otio::ParsedDatagram p = otio::parse_datagram(d);
        check(p.ok());
        const bool was_active = r.in_progress();
        const std::uint16_t was_seq = r.in_progress_sequence();
        const otio::Reassembler::Outcome o = r.add(p);
        if (o.abandoned) {
            check(was_active);
            check(o.abandoned_sequence == was_seq);
            stored.clear();
        }
        using Status = otio::Reassembler::Status;
        switch (o.status) {
            case Status::pending:
                check(r.in_progress());
                stored.push_back(
                    {wide_offset, std::vector<std::uint8_t>(bytes.begin(), bytes.end()), (control & 8) != 0});
                break;
            case Status::complete: {
                check(!r.in_progress());
                check(o.payload.size() <= kBound);
                stored.push_back(
                    {wide_offset, std::vector<std::uint8_t>(bytes.begin(), bytes.end()), (control & 8) != 0});
                std::size_t total = 0;
                int lasts = 0;
                for (const Stored& s : stored) {
                    if (s.last) {
                        ++lasts;
                        check(s.offset + s.bytes.size() == o.payload.size());  // ends where the last segment ends
                    }
                    check(s.offset + s.bytes.size() <= o.payload.size());
                    check(std::equal(s.bytes.begin(), s.bytes.end(),
                                     o.payload.begin() + static_cast<std::ptrdiff_t>(s.offset)));
                    total += s.bytes.size();
                }
                check(lasts == 1);
                check(total == o.payload.size());  // no overlaps, no gaps
                check(o.segments == stored.size());
                stored.clear();
                break;
            }
            case Status::too_large:
                check(!r.in_progress());
                stored.clear();
                break;
            default:
                check(!otio::Reassembler::status_name(o.status).empty());
                break;
        }
        if (!r.in_progress()) {
            stored.clear();
        }
    }
    r.flush();
    check(!r.in_progress());
}

bool same_transforms(const otio::Sample& a, const otio::Sample& b) {
    if (a.transforms.size() != b.transforms.size()) {
        return false;
    }
    for (std::size_t i = 0; i < a.transforms.size(); ++i) {
        const otio::Transform& x = a.transforms[i];
        const otio::Transform& y = b.transforms[i];
        if (x.id != y.id || x.x != y.x || x.y != y.y || x.z != y.z || x.pan_deg != y.pan_deg ||
            x.tilt_deg != y.tilt_deg || x.roll_deg != y.roll_deg) {
            return false;
        }
    }
    return a.source_number == b.source_number && a.lens.has_value() == b.lens.has_value() &&
           a.static_data.has_value() == b.static_data.has_value();
}

void check_payload(const std::uint8_t* data, std::size_t size) {
    const std::span<const std::uint8_t> bytes(data, size);
    for (const std::uint8_t enc : {std::uint8_t{1}, std::uint8_t{2}}) {
        const otio::PayloadResult r = otio::decode_payload(enc, bytes);
        check(r.ok == r.error.empty());
        if (!r.ok) {
            continue;
        }
        // JSON text is valid UTF-8 (nlohmann checks), so it writes back as JSON; CBOR text is not
        // checked, so a CBOR sample is only written back as CBOR.
        for (const otio::Encoding e : {otio::Encoding::cbor, otio::Encoding::json}) {
            if (enc == 2 && e == otio::Encoding::json) {
                continue;
            }
            const otio::PayloadResult back =
                otio::decode_payload(static_cast<std::uint8_t>(e), otio::encode_payload(r.sample, e));
            check(back.ok);
            check(same_transforms(r.sample, back.sample));
        }
        const vset::tracking::Pose p = otio::camera_pose(r.sample.transforms);
        (void)p;
        if (r.sample.lens && r.sample.lens->pinhole_focal_length_mm) {
            const double h = vset::tracking::hfov_from_focal_length(*r.sample.lens->pinhole_focal_length_mm, 36.0);
            check(h >= 0.0 && h < 3.1415926536);
        }
    }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    check_datagram(data, size);
    check_reassembly(data, size);
    check_payload(data, size);
    otio::DuplicateFilter f;
    check(!f.repeated(std::span<const std::uint8_t>(data, size)));
    check(f.repeated(std::span<const std::uint8_t>(data, size)));
    return 0;
}
