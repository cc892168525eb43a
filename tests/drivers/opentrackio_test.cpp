// The OpenTrackIO codec (drivers/opentrackio.hpp): header vectors computed by hand from
// shared/reference/protocols.md, every rejection, segmentation edge cases, and payloads written
// by hand in JSON and CBOR.
#include "drivers/opentrackio.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <numeric>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "tracking/camera.hpp"

namespace vset::drivers::opentrackio {
namespace {

using Bytes = std::vector<std::uint8_t>;

Bytes bytes_of(const std::string& s) {
    return Bytes(s.begin(), s.end());
}

Bytes cat(Bytes a, const Bytes& b) {
    a.insert(a.end(), b.begin(), b.end());
    return a;
}

// ---- Header and checksum: vectors computed by hand ----

// protocols.md: the header for the JSON payload `{}`, sequence 0, single segment.
const Bytes kSpecHeader = {0x4f, 0x54, 0x72, 0x6b, 0x00, 0x01, 0x00, 0x00,
                           0x00, 0x00, 0x00, 0x00, 0x80, 0x02, 0x0b, 0xfb};

TEST(OpenTrackioHeader, SpecVectorForEmptyJsonObject) {
    const Bytes datagram = cat(kSpecHeader, bytes_of("{}"));
    EXPECT_EQ(encode_datagram(0x01, 0, 0, true, bytes_of("{}")), datagram);
    const ParsedDatagram d = parse_datagram(datagram);
    ASSERT_TRUE(d.ok()) << reject_reason(d.reject);
    EXPECT_EQ(d.header.encoding, 0x01);
    EXPECT_EQ(d.header.sequence, 0);
    EXPECT_EQ(d.header.segment_offset, 0u);
    EXPECT_TRUE(d.header.last_segment);
    EXPECT_EQ(d.header.payload_length, 2);
    EXPECT_EQ(d.header.checksum, 0x0bfb);
    EXPECT_EQ(std::string(d.payload.begin(), d.payload.end()), "{}");
}

TEST(OpenTrackioHeader, ChecksumIsFletcherMod256OverHeaderAndPayload) {
    // sum1 = (0x4f+0x54+0x72+0x6b+0x01+0x80+0x02+0x7b+0x7d) mod 256 = 0xfb; sum2 (the running sum
    // of sum1 over all 16 bytes) mod 256 = 0x0b: stored (sum2 << 8) | sum1.
    const Bytes h14(kSpecHeader.begin(), kSpecHeader.begin() + 14);
    EXPECT_EQ(checksum(h14, bytes_of("{}")), 0x0bfb);
    EXPECT_EQ(checksum(h14, bytes_of("{}"), ChecksumVariant::swapped), 0xfb0b);
    EXPECT_EQ(checksum(h14, bytes_of("{}"), ChecksumVariant::mod255), 0x24fd);
    EXPECT_EQ(checksum({}, {}), 0x0000);
    // 255 bytes of 0xFF: mod 255 every byte adds nothing; mod 256 sum1 = 255*255 mod 256 = 1.
    const Bytes ff(255, 0xFF);
    EXPECT_EQ(checksum(ff, {}, ChecksumVariant::mod255), 0x0000);
    EXPECT_EQ(checksum(ff, {}) & 0xFF, 0x01);
}

struct Vector {
    std::uint8_t encoding;
    std::uint16_t sequence;
    std::uint32_t offset;
    bool last;
    std::string payload;
    Bytes header;  // by hand
};

TEST(OpenTrackioHeader, MoreVectorsByHand) {
    const std::vector<Vector> vectors = {
        // Not the last segment, offset 256, sequence 0x1234.
        {0x01,
         0x1234,
         0x100,
         false,
         "abc",
         {0x4f, 0x54, 0x72, 0x6b, 0x00, 0x01, 0x12, 0x34, 0x00, 0x00, 0x01, 0x00, 0x00, 0x03, 0x3e, 0xf1}},
        // CBOR, sequence 65535, the empty map A0.
        {0x02,
         0xFFFF,
         0,
         true,
         "\xa0",
         {0x4f, 0x54, 0x72, 0x6b, 0x00, 0x02, 0xff, 0xff, 0x00, 0x00, 0x00, 0x00, 0x80, 0x01, 0x2c, 0xa1}},
        // Every offset byte distinct, so a byte-order slip shows.
        {0x01,
         7,
         0x01020304,
         true,
         "{\"a\":1}",
         {0x4f, 0x54, 0x72, 0x6b, 0x00, 0x01, 0x00, 0x07, 0x01, 0x02, 0x03, 0x04, 0x80, 0x07, 0xc2, 0x21}},
    };
    for (const Vector& v : vectors) {
        const Bytes datagram = cat(v.header, bytes_of(v.payload));
        EXPECT_EQ(encode_datagram(v.encoding, v.sequence, v.offset, v.last, bytes_of(v.payload)), datagram);
        const ParsedDatagram d = parse_datagram(datagram);
        ASSERT_TRUE(d.ok()) << reject_reason(d.reject);
        EXPECT_EQ(d.header.encoding, v.encoding);
        EXPECT_EQ(d.header.sequence, v.sequence);
        EXPECT_EQ(d.header.segment_offset, v.offset);
        EXPECT_EQ(d.header.last_segment, v.last);
        EXPECT_EQ(d.header.payload_length, v.payload.size());
    }
}

TEST(OpenTrackioHeader, ChecksumVariantsAreSelectable) {
    Bytes swapped = cat(kSpecHeader, bytes_of("{}"));
    swapped[14] = 0xfb;
    swapped[15] = 0x0b;
    Bytes mod255 = cat(kSpecHeader, bytes_of("{}"));
    mod255[14] = 0x24;
    mod255[15] = 0xfd;
    EXPECT_EQ(parse_datagram(swapped).reject, Reject::bad_checksum);
    EXPECT_TRUE(parse_datagram(swapped, ChecksumVariant::swapped).ok());
    EXPECT_EQ(parse_datagram(mod255).reject, Reject::bad_checksum);
    EXPECT_TRUE(parse_datagram(mod255, ChecksumVariant::mod255).ok());
    EXPECT_EQ(parse_datagram(cat(kSpecHeader, bytes_of("{}")), ChecksumVariant::swapped).reject, Reject::bad_checksum);
    EXPECT_EQ(encode_datagram(1, 0, 0, true, bytes_of("{}"), ChecksumVariant::swapped), swapped);
    EXPECT_EQ(encode_datagram(1, 0, 0, true, bytes_of("{}"), ChecksumVariant::mod255), mod255);

    ChecksumVariant v = ChecksumVariant::standard;
    EXPECT_TRUE(parse_checksum_variant("fletcher16-swapped", v));
    EXPECT_EQ(v, ChecksumVariant::swapped);
    EXPECT_TRUE(parse_checksum_variant("fletcher16-mod255", v));
    EXPECT_EQ(v, ChecksumVariant::mod255);
    EXPECT_FALSE(parse_checksum_variant("crc32", v));
}

// ---- Rejections ----

TEST(OpenTrackioHeader, ShortHeader) {
    const Bytes full = cat(kSpecHeader, bytes_of("{}"));
    for (std::size_t n = 0; n < kHeaderSize; ++n) {
        EXPECT_EQ(parse_datagram(std::span<const std::uint8_t>(full.data(), n)).reject, Reject::short_header) << n;
    }
    EXPECT_EQ(reject_reason(Reject::short_header), "short header");
}

TEST(OpenTrackioHeader, BadIdentifier) {
    for (int i = 0; i < 4; ++i) {
        Bytes d = cat(kSpecHeader, bytes_of("{}"));
        d[static_cast<std::size_t>(i)] ^= 0x20;  // "oTrk", "OtRk", ...
        EXPECT_EQ(parse_datagram(d).reject, Reject::bad_identifier) << i;
    }
    EXPECT_EQ(reject_reason(Reject::bad_identifier), "bad identifier");
}

TEST(OpenTrackioHeader, LengthMismatch) {
    // The header says 2 bytes: one more or one less is a mismatch, checked before the checksum.
    EXPECT_EQ(parse_datagram(cat(kSpecHeader, bytes_of("{"))).reject, Reject::length_mismatch);
    EXPECT_EQ(parse_datagram(cat(kSpecHeader, bytes_of("{} "))).reject, Reject::length_mismatch);
    EXPECT_EQ(parse_datagram(kSpecHeader).reject, Reject::length_mismatch);
    EXPECT_EQ(reject_reason(Reject::length_mismatch), "length mismatch");
}

TEST(OpenTrackioHeader, BadChecksumOnAnyFlippedBit) {
    const Bytes good = cat(kSpecHeader, bytes_of("{}"));
    for (std::size_t i = 0; i < good.size(); ++i) {
        if (i < 4 || i == 12 || i == 13) {
            continue;  // identifier and length: their own rejections
        }
        for (int bit = 0; bit < 8; ++bit) {
            Bytes d = good;
            d[i] ^= static_cast<std::uint8_t>(1 << bit);
            EXPECT_EQ(parse_datagram(d).reject, Reject::bad_checksum) << "byte " << i << " bit " << bit;
        }
    }
}

TEST(OpenTrackioHeader, EncodingsOtherThanJsonAndCborAreRejectedAfterTheChecksum) {
    // Valid checksums computed by hand for the payload `{}` with another encoding byte.
    const Bytes enc03 = {0x4f, 0x54, 0x72, 0x6b, 0x00, 0x03, 0, 0, 0, 0, 0, 0, 0x80, 0x02, 0x21, 0xfd};
    const Bytes enc00 = {0x4f, 0x54, 0x72, 0x6b, 0x00, 0x00, 0, 0, 0, 0, 0, 0, 0x80, 0x02, 0x00, 0xfa};
    const Bytes enc80 = {0x4f, 0x54, 0x72, 0x6b, 0x00, 0x80, 0, 0, 0, 0, 0, 0, 0x80, 0x02, 0x80, 0x7a};
    const Bytes encff = {0x4f, 0x54, 0x72, 0x6b, 0x00, 0xff, 0, 0, 0, 0, 0, 0, 0x80, 0x02, 0xf5, 0xf9};
    EXPECT_EQ(parse_datagram(cat(enc03, bytes_of("{}"))).reject, Reject::unsupported_encoding);
    EXPECT_EQ(parse_datagram(cat(enc00, bytes_of("{}"))).reject, Reject::unsupported_encoding);
    EXPECT_EQ(parse_datagram(cat(enc80, bytes_of("{}"))).reject, Reject::vendor_encoding);
    EXPECT_EQ(parse_datagram(cat(encff, bytes_of("{}"))).reject, Reject::vendor_encoding);
    EXPECT_EQ(reject_reason(Reject::vendor_encoding), "vendor-specific encoding");
    EXPECT_EQ(reject_reason(Reject::unsupported_encoding), "unsupported encoding");
    // The encoding byte changed in transit (checksum not recomputed) is a bad checksum.
    Bytes d = cat(kSpecHeader, bytes_of("{}"));
    d[5] = 0x03;
    EXPECT_EQ(parse_datagram(d).reject, Reject::bad_checksum);
}

TEST(OpenTrackioHeader, ReservedByteIsIgnored) {
    const Bytes reserved = {0x4f, 0x54, 0x72, 0x6b, 0x5a, 0x01, 0, 0, 0, 0, 0, 0, 0x80, 0x02, 0x43, 0x55};
    const ParsedDatagram d = parse_datagram(cat(reserved, bytes_of("{}")));
    ASSERT_TRUE(d.ok()) << reject_reason(d.reject);
    EXPECT_EQ(d.header.reserved, 0x5a);
}

TEST(OpenTrackioHeader, EncodeRefusesPayloadsBeyondTheLengthField) {
    const Bytes big(kMaxSegmentPayload + 1, 'x');
    EXPECT_THROW(encode_datagram(1, 0, 0, true, big), std::invalid_argument);
    const Bytes max(kMaxSegmentPayload, 'x');
    const Bytes d = encode_datagram(1, 0, 0, true, max);
    EXPECT_EQ(d[12], 0xFF);  // last flag + 0x7FFF
    EXPECT_EQ(d[13], 0xFF);
    EXPECT_TRUE(parse_datagram(d).ok());
}

// ---- Segmentation ----

Bytes payload_of(std::size_t n, std::uint8_t seed = 1) {
    Bytes p(n);
    for (std::size_t i = 0; i < n; ++i) {
        p[i] = static_cast<std::uint8_t>(seed + i * 7);
    }
    return p;
}

ParsedDatagram parsed(const Bytes& d) {
    ParsedDatagram p = parse_datagram(d);
    EXPECT_TRUE(p.ok()) << reject_reason(p.reject);
    return p;
}

Bytes segment(std::uint16_t seq, std::uint32_t offset, bool last, const Bytes& payload, std::uint8_t enc = 1) {
    return encode_datagram(enc, seq, offset, last, payload);
}

Bytes slice(const Bytes& p, std::size_t from, std::size_t to) {
    return Bytes(p.begin() + static_cast<std::ptrdiff_t>(from), p.begin() + static_cast<std::ptrdiff_t>(to));
}

using Status = Reassembler::Status;

TEST(OpenTrackioSegments, EncodeSegmentsSplitsAtTheLimitAndMarksTheLast) {
    const Bytes p = payload_of(1000);
    const auto segs = encode_segments(1, 9, p, 300);
    ASSERT_EQ(segs.size(), 4u);
    const std::uint32_t offsets[] = {0, 300, 600, 900};
    for (std::size_t i = 0; i < segs.size(); ++i) {
        const ParsedDatagram d = parsed(segs[i]);
        EXPECT_EQ(d.header.sequence, 9);
        EXPECT_EQ(d.header.segment_offset, offsets[i]);
        EXPECT_EQ(d.header.last_segment, i == 3);
        EXPECT_EQ(d.header.payload_length, i == 3 ? 100 : 300);
    }
    EXPECT_EQ(encode_segments(1, 0, {}, 300).size(), 1u);  // an empty payload: one empty last segment
    EXPECT_EQ(encode_segments(1, 0, p, 1000).size(), 1u);
    EXPECT_THROW(encode_segments(1, 0, p, 0), std::invalid_argument);
}

TEST(OpenTrackioSegments, SingleSegmentIsCompleteAtOnce) {
    Reassembler r;
    const Bytes d = cat(kSpecHeader, bytes_of("{}"));
    const ParsedDatagram p = parsed(d);
    const auto o = r.add(p);
    EXPECT_EQ(o.status, Status::complete);
    EXPECT_EQ(o.segments, 1u);
    EXPECT_EQ(std::string(o.payload.begin(), o.payload.end()), "{}");
    EXPECT_FALSE(r.in_progress());
}

TEST(OpenTrackioSegments, EveryOrderOfThreeSegmentsReassembles) {
    const Bytes p = payload_of(250);
    const Bytes s[3] = {segment(40, 0, false, slice(p, 0, 100)), segment(40, 100, false, slice(p, 100, 200)),
                        segment(40, 200, true, slice(p, 200, 250))};
    std::vector<int> order = {0, 1, 2};
    std::uint16_t seq = 40;
    do {
        Reassembler r;
        // Each permutation under its own sequence number would need new segments; a fresh
        // reassembler per order keeps the bytes fixed.
        for (std::size_t i = 0; i < 3; ++i) {
            const auto o = r.add(parsed(s[order[i]]));
            if (i < 2) {
                EXPECT_EQ(o.status, Status::pending);
                EXPECT_TRUE(r.in_progress());
            } else {
                ASSERT_EQ(o.status, Status::complete);
                EXPECT_EQ(o.segments, 3u);
                EXPECT_EQ(o.sequence, seq);
                EXPECT_EQ(Bytes(o.payload.begin(), o.payload.end()), p);
            }
        }
    } while (std::next_permutation(order.begin(), order.end()));
}

TEST(OpenTrackioSegments, DuplicateSegmentIsReportedAndHarmless) {
    const Bytes p = payload_of(20);
    Reassembler r;
    const Bytes a = segment(3, 0, false, slice(p, 0, 10));
    EXPECT_EQ(r.add(parsed(a)).status, Status::pending);
    EXPECT_EQ(r.add(parsed(a)).status, Status::duplicate);
    const auto o = r.add(parsed(segment(3, 10, true, slice(p, 10, 20))));
    ASSERT_EQ(o.status, Status::complete);
    EXPECT_EQ(o.segments, 2u);
    EXPECT_EQ(Bytes(o.payload.begin(), o.payload.end()), p);
    // The whole payload again, after completion: stale, not a second payload.
    EXPECT_EQ(r.add(parsed(a)).status, Status::stale);
}

TEST(OpenTrackioSegments, OverlapsAreRejected) {
    const Bytes p = payload_of(30);
    Reassembler r;
    EXPECT_EQ(r.add(parsed(segment(3, 0, false, slice(p, 0, 10)))).status, Status::pending);
    // Straddles stored bytes.
    EXPECT_EQ(r.add(parsed(segment(3, 5, false, slice(p, 5, 15)))).status, Status::overlapping);
    // Same place, other bytes.
    EXPECT_EQ(r.add(parsed(segment(3, 0, false, payload_of(10, 99)))).status, Status::overlapping);
    // Inside stored bytes and the same bytes: nothing new, a duplicate; other bytes: an overlap.
    EXPECT_EQ(r.add(parsed(segment(3, 2, false, slice(p, 2, 4)))).status, Status::duplicate);
    EXPECT_EQ(r.add(parsed(segment(3, 2, false, payload_of(2, 99)))).status, Status::overlapping);
    // The payload is still intact and completes.
    EXPECT_EQ(r.add(parsed(segment(3, 10, false, slice(p, 10, 20)))).status, Status::pending);
    const auto o = r.add(parsed(segment(3, 20, true, slice(p, 20, 30))));
    ASSERT_EQ(o.status, Status::complete);
    EXPECT_EQ(Bytes(o.payload.begin(), o.payload.end()), p);
}

TEST(OpenTrackioSegments, SegmentsBeyondTheLastAreOutOfRange) {
    const Bytes p = payload_of(40);
    {
        Reassembler r;
        EXPECT_EQ(r.add(parsed(segment(5, 10, true, slice(p, 10, 20)))).status, Status::pending);
        EXPECT_EQ(r.add(parsed(segment(5, 20, false, slice(p, 20, 30)))).status, Status::out_of_range);
        EXPECT_EQ(r.add(parsed(segment(5, 15, false, slice(p, 15, 25)))).status, Status::out_of_range);
        // A second, different last segment.
        EXPECT_EQ(r.add(parsed(segment(5, 0, true, slice(p, 0, 10)))).status, Status::out_of_range);
        const auto o = r.add(parsed(segment(5, 0, false, slice(p, 0, 10))));
        ASSERT_EQ(o.status, Status::complete);
        EXPECT_EQ(Bytes(o.payload.begin(), o.payload.end()), slice(p, 0, 20));
    }
    {
        // Bytes already stored beyond a last segment that arrives later.
        Reassembler r;
        EXPECT_EQ(r.add(parsed(segment(6, 30, false, slice(p, 30, 40)))).status, Status::pending);
        EXPECT_EQ(r.add(parsed(segment(6, 0, true, slice(p, 0, 10)))).status, Status::out_of_range);
    }
}

TEST(OpenTrackioSegments, OversizedOffsetsAreRefusedWithoutAllocating) {
    Reassembler r(1024);
    const Bytes p = payload_of(24);
    EXPECT_EQ(r.add(parsed(segment(1, 0xFFFFFFF0u, false, p))).status, Status::too_large);
    EXPECT_EQ(r.add(parsed(segment(2, 0xFFFFFFFFu, true, p))).status, Status::too_large);
    // offset + length wrapping 32 bits is not a small offset.
    EXPECT_EQ(r.add(parsed(segment(3, 0xFFFFFFF0u, true, payload_of(32)))).status, Status::too_large);
    // Exactly at the bound fits; one byte more does not.
    EXPECT_EQ(r.add(parsed(segment(4, 1000, true, p))).status, Status::pending);
    EXPECT_EQ(r.add(parsed(segment(5, 1001, true, p))).status, Status::too_large);
    EXPECT_EQ(r.max_payload(), 1024u);
}

TEST(OpenTrackioSegments, TooLargeAbandonsItsPayloadAndLaterPiecesAreStale) {
    Reassembler r(100);
    const Bytes p = payload_of(60);
    EXPECT_EQ(r.add(parsed(segment(8, 0, false, slice(p, 0, 30)))).status, Status::pending);
    const auto o = r.add(parsed(segment(8, 90, true, slice(p, 0, 30))));
    EXPECT_EQ(o.status, Status::too_large);
    EXPECT_TRUE(o.abandoned);
    EXPECT_EQ(o.abandoned_sequence, 8);
    EXPECT_FALSE(r.in_progress());
    EXPECT_EQ(r.add(parsed(segment(8, 30, true, slice(p, 30, 60)))).status, Status::stale);
}

TEST(OpenTrackioSegments, NewSequenceAbandonsAnIncompletePayload) {
    const Bytes p = payload_of(20);
    Reassembler r;
    EXPECT_EQ(r.add(parsed(segment(5, 0, false, slice(p, 0, 10)))).status, Status::pending);
    const auto o = r.add(parsed(segment(6, 0, true, p)));
    EXPECT_TRUE(o.abandoned);
    EXPECT_EQ(o.abandoned_sequence, 5);
    EXPECT_EQ(o.status, Status::complete);
    // The late rest of 5 does not start a payload that could never complete.
    const auto late = r.add(parsed(segment(5, 10, true, slice(p, 10, 20))));
    EXPECT_EQ(late.status, Status::stale);
    EXPECT_FALSE(late.abandoned);
    EXPECT_FALSE(r.in_progress());
}

TEST(OpenTrackioSegments, StaleSegmentDoesNotDisturbThePayloadInProgress) {
    const Bytes p = payload_of(20);
    Reassembler r;
    EXPECT_EQ(r.add(parsed(segment(1, 0, true, p))).status, Status::complete);
    EXPECT_EQ(r.add(parsed(segment(2, 0, false, slice(p, 0, 10)))).status, Status::pending);
    const auto stale = r.add(parsed(segment(1, 10, true, slice(p, 10, 20))));
    EXPECT_EQ(stale.status, Status::stale);
    EXPECT_FALSE(stale.abandoned);
    EXPECT_TRUE(r.in_progress());
    EXPECT_EQ(r.add(parsed(segment(2, 10, true, slice(p, 10, 20)))).status, Status::complete);
}

TEST(OpenTrackioSegments, SequenceWrapsAt65535) {
    const Bytes p = payload_of(20);
    Reassembler r;
    EXPECT_EQ(r.add(parsed(segment(65534, 0, true, p))).status, Status::complete);
    EXPECT_EQ(r.add(parsed(segment(65535, 10, true, slice(p, 10, 20)))).status, Status::pending);
    EXPECT_EQ(r.add(parsed(segment(65535, 0, false, slice(p, 0, 10)))).status, Status::complete);
    // 0 follows 65535: a new payload, not a stale one.
    EXPECT_EQ(r.add(parsed(segment(0, 0, false, slice(p, 0, 10)))).status, Status::pending);
    const auto o = r.add(parsed(segment(0, 10, true, slice(p, 10, 20))));
    ASSERT_EQ(o.status, Status::complete);
    EXPECT_EQ(o.sequence, 0);
    EXPECT_EQ(r.add(parsed(segment(1, 0, true, p))).status, Status::complete);
    // 65535 in progress, then 0: 65535 is abandoned.
    Reassembler w;
    EXPECT_EQ(w.add(parsed(segment(65535, 0, false, slice(p, 0, 10)))).status, Status::pending);
    const auto a = w.add(parsed(segment(0, 0, true, p)));
    EXPECT_TRUE(a.abandoned);
    EXPECT_EQ(a.abandoned_sequence, 65535);
    EXPECT_EQ(a.status, Status::complete);
}

TEST(OpenTrackioSegments, StaleMemoryIsShortSoARestartedSenderRecovers) {
    const Bytes p = payload_of(8);
    Reassembler r;
    for (std::uint16_t s = 0; s < 20; ++s) {
        EXPECT_EQ(r.add(parsed(segment(s, 0, true, p))).status, Status::complete);
    }
    // The sender restarts at 0: older than the last kRecent sequences, so it is new again.
    EXPECT_EQ(r.add(parsed(segment(0, 0, false, slice(p, 0, 4)))).status, Status::pending);
    EXPECT_EQ(r.add(parsed(segment(0, 4, true, slice(p, 4, 8)))).status, Status::complete);
    EXPECT_EQ(r.add(parsed(segment(19, 4, true, slice(p, 4, 8)))).status, Status::stale);
}

TEST(OpenTrackioSegments, WholePayloadsAreNeverStaleSoAStuckSequenceNumberWorks) {
    // Some senders leave the sequence number at 0: every single-segment payload still counts.
    Reassembler r;
    for (std::uint8_t i = 0; i < 20; ++i) {
        const Bytes p = payload_of(8, i);
        const auto o = r.add(parsed(segment(0, 0, true, p)));
        ASSERT_EQ(o.status, Status::complete) << int(i);
        EXPECT_EQ(Bytes(o.payload.begin(), o.payload.end()), p);
    }
    // A late piece of a segmented payload of such a sequence is still stale.
    EXPECT_EQ(r.add(parsed(segment(0, 8, true, payload_of(8)))).status, Status::stale);
}

TEST(OpenTrackioSegments, BadSegments) {
    const Bytes p = payload_of(20);
    Reassembler r;
    // An empty segment that is not the last says nothing.
    EXPECT_EQ(r.add(parsed(segment(1, 0, false, {}))).status, Status::bad_segment);
    EXPECT_EQ(r.add(parsed(segment(1, 0, false, slice(p, 0, 10), 1))).status, Status::pending);
    // A sibling in another encoding.
    EXPECT_EQ(r.add(parsed(segment(1, 10, true, slice(p, 10, 20), 2))).status, Status::bad_segment);
    // An empty last segment ending the payload is fine.
    EXPECT_EQ(r.add(parsed(segment(1, 10, false, slice(p, 10, 20), 1))).status, Status::pending);
    const auto o = r.add(parsed(segment(1, 20, true, {})));
    ASSERT_EQ(o.status, Status::complete);
    EXPECT_EQ(Bytes(o.payload.begin(), o.payload.end()), p);
}

TEST(OpenTrackioSegments, FlushGivesUpThePayloadInProgress) {
    const Bytes p = payload_of(20);
    Reassembler r;
    EXPECT_FALSE(r.flush());
    EXPECT_EQ(r.add(parsed(segment(4, 0, false, slice(p, 0, 10)))).status, Status::pending);
    EXPECT_TRUE(r.flush());
    EXPECT_FALSE(r.in_progress());
    EXPECT_EQ(r.add(parsed(segment(4, 10, true, slice(p, 10, 20)))).status, Status::stale);
    // The next payload reassembles from clean state (no coverage left over).
    EXPECT_EQ(r.add(parsed(segment(5, 10, true, slice(p, 10, 20)))).status, Status::pending);
    EXPECT_EQ(r.add(parsed(segment(5, 0, false, slice(p, 0, 10)))).status, Status::complete);
}

TEST(OpenTrackioDuplicates, IdenticalDatagramsAreCaughtWithinTheWindow) {
    DuplicateFilter f;
    const Bytes a = cat(kSpecHeader, bytes_of("{}"));
    const Bytes b = encode_datagram(1, 1, 0, true, bytes_of("{}"));  // same payload, next sequence
    EXPECT_FALSE(f.repeated(a));
    EXPECT_TRUE(f.repeated(a));
    EXPECT_FALSE(f.repeated(b));
    for (std::uint16_t s = 2; s < 2 + DuplicateFilter::kWindow; ++s) {
        EXPECT_FALSE(f.repeated(encode_datagram(1, s, 0, true, bytes_of("{}"))));
    }
    EXPECT_FALSE(f.repeated(a));  // forgotten after kWindow others
    f.clear();
    EXPECT_FALSE(f.repeated(b));
}

// ---- Payloads ----

constexpr const char* kFullJson = R"({
  "protocol": {"name": "OpenTrackIO", "version": [1, 0, 0]},
  "sourceNumber": 3,
  "unknownMember": {"deep": [1, 2, {"x": null}]},
  "timing": {
    "mode": "internal",
    "sampleRate": {"num": 60000, "denom": 1001},
    "sampleTimestamp": {"seconds": 1718806554, "nanoseconds": 500000000},
    "sequenceNumber": 42,
    "synchronization": {"locked": true, "present": true, "source": "ptp", "ptp": {"domain": 127}},
    "timecode": {"hours": 1, "minutes": 2, "seconds": 3, "frames": 4, "frameRate": {"num": 30000, "denom": 1001}}
  },
  "transforms": [
    {"id": "Stage", "translation": {"x": 1, "y": 2, "z": 0}, "rotation": {"pan": 90, "tilt": 0, "roll": 0}},
    {"id": "Camera", "translation": {"x": 0, "y": 1.5, "z": 0.25}, "rotation": {"pan": 0, "tilt": -10.5, "roll": 0},
     "scale": {"x": 1, "y": 1, "z": 1}}
  ],
  "lens": {
    "pinholeFocalLength": 18.0, "focusDistance": 3.5, "entrancePupilOffset": 0.12, "fStop": 2.8,
    "encoders": {"focus": 0.25, "iris": 0.5, "zoom": 0.75},
    "distortion": [{"model": "Brown-Conrady D-U", "radial": [0.1, -0.02, 0.003], "tangential": [0.0001, -0.0002],
                    "overscan": 1.05}]
  },
  "static": {
    "camera": {"activeSensorPhysicalDimensions": {"width": 36.0, "height": 24.0},
               "activeSensorResolution": {"width": 3840, "height": 2160}, "make": "CameraMaker", "model": "Model20"},
    "lens": {"nominalFocalLength": 18}
  }
})";

TEST(OpenTrackioPayload, ReadsEveryFieldOfAHandWrittenJsonSample) {
    const PayloadResult r = decode_payload(0x01, bytes_of(kFullJson));
    ASSERT_TRUE(r.ok) << r.error;
    const Sample& s = r.sample;
    EXPECT_EQ(s.source_number, 3);
    EXPECT_EQ(s.timing.mode, "internal");
    ASSERT_TRUE(s.timing.sample_rate);
    EXPECT_EQ(s.timing.sample_rate->num, 60000);
    EXPECT_EQ(s.timing.sample_rate->denom, 1001);
    ASSERT_TRUE(s.timing.sample_timestamp);
    EXPECT_EQ(s.timing.sample_timestamp->seconds, 1718806554);
    EXPECT_EQ(s.timing.sample_timestamp->nanoseconds, 500000000u);
    EXPECT_EQ(s.timing.sequence_number, 42);
    ASSERT_TRUE(s.timing.synchronization);
    EXPECT_EQ(s.timing.synchronization->locked, true);
    EXPECT_EQ(s.timing.synchronization->present, true);
    EXPECT_EQ(s.timing.synchronization->source, "ptp");
    ASSERT_TRUE(s.timing.timecode);
    EXPECT_EQ(s.timing.timecode->hours, 1);
    EXPECT_EQ(s.timing.timecode->minutes, 2);
    EXPECT_EQ(s.timing.timecode->seconds, 3);
    EXPECT_EQ(s.timing.timecode->frames, 4);
    ASSERT_TRUE(s.timing.timecode->frame_rate);
    EXPECT_EQ(s.timing.timecode->frame_rate->num, 30000);

    ASSERT_EQ(s.transforms.size(), 2u);
    EXPECT_EQ(s.transforms[0].id, "Stage");
    EXPECT_EQ(s.transforms[0].x, 1.0);
    EXPECT_EQ(s.transforms[0].pan_deg, 90.0);
    EXPECT_EQ(s.transforms[1].id, "Camera");
    EXPECT_EQ(s.transforms[1].y, 1.5);
    EXPECT_EQ(s.transforms[1].z, 0.25);
    EXPECT_EQ(s.transforms[1].tilt_deg, -10.5);

    ASSERT_TRUE(s.lens);
    EXPECT_EQ(s.lens->pinhole_focal_length_mm, 18.0);
    EXPECT_EQ(s.lens->focus_distance_m, 3.5);
    EXPECT_EQ(s.lens->entrance_pupil_offset_m, 0.12);
    EXPECT_EQ(s.lens->f_stop, 2.8);
    EXPECT_EQ(s.lens->encoders.focus, 0.25);
    EXPECT_EQ(s.lens->encoders.iris, 0.5);
    EXPECT_EQ(s.lens->encoders.zoom, 0.75);
    ASSERT_EQ(s.lens->distortion.size(), 1u);
    EXPECT_EQ(s.lens->distortion[0].model, "Brown-Conrady D-U");
    EXPECT_EQ(s.lens->distortion[0].radial, (std::vector<double>{0.1, -0.02, 0.003}));
    EXPECT_EQ(s.lens->distortion[0].tangential, (std::vector<double>{0.0001, -0.0002}));
    EXPECT_EQ(s.lens->distortion[0].overscan, 1.05);

    ASSERT_TRUE(s.static_data);
    EXPECT_EQ(s.static_data->sensor_width_mm, 36.0);
    EXPECT_EQ(s.static_data->sensor_height_mm, 24.0);
    EXPECT_EQ(s.static_data->resolution_width, 3840);
    EXPECT_EQ(s.static_data->resolution_height, 2160);
    EXPECT_EQ(s.static_data->nominal_focal_length_mm, 18.0);
    EXPECT_EQ(s.static_data->make, "CameraMaker");
    EXPECT_EQ(s.static_data->model, "Model20");

    // 18 mm on a 36 mm wide sensor: 2 atan(1) = 90 degrees.
    EXPECT_NEAR(tracking::rad_to_deg(tracking::hfov_from_focal_length(*s.lens->pinhole_focal_length_mm,
                                                                      *s.static_data->sensor_width_mm)),
                90.0, 1e-12);
}

TEST(OpenTrackioPayload, TransformsComposeInOrder) {
    const PayloadResult r = decode_payload(0x01, bytes_of(kFullJson));
    ASSERT_TRUE(r.ok) << r.error;
    const tracking::Pose p = camera_pose(r.sample.transforms);
    // The stage frame sits at (1, 2, 0) turned 90 degrees right: its forward (+Y) is world +X and
    // its +X is world -Y. The camera 1.5 m forward and 0.25 m up in it is at (2.5, 2, 0.25).
    EXPECT_NEAR(p.position.x, 2.5, 1e-12);
    EXPECT_NEAR(p.position.y, 2.0, 1e-12);
    EXPECT_NEAR(p.position.z, 0.25, 1e-12);
    // It looks along world +X, 10.5 degrees down: pan 90, tilt -10.5.
    const tracking::PanTiltRoll a = tracking::ptr_from_orientation(p.orientation);
    EXPECT_NEAR(tracking::rad_to_deg(a.pan), 90.0, 1e-9);
    EXPECT_NEAR(tracking::rad_to_deg(a.tilt), -10.5, 1e-9);
    EXPECT_NEAR(tracking::rad_to_deg(a.roll), 0.0, 1e-9);
    EXPECT_EQ(camera_pose({}).position, glm::dvec3(0.0));
}

TEST(OpenTrackioPayload, RotationIsVsetsIntrinsicZxy) {
    Transform t;
    t.pan_deg = 30.0;
    t.tilt_deg = 10.0;
    t.roll_deg = 5.0;
    const tracking::Pose p = camera_pose({t});
    // Camera forward (0, 1, 0) in the world: (sin p cos t, cos p cos t, sin t) whatever the roll.
    const glm::dvec3 fwd = p.orientation * glm::dvec3(0, 1, 0);
    const double pr = tracking::deg_to_rad(30.0), tr = tracking::deg_to_rad(10.0), rr = tracking::deg_to_rad(5.0);
    EXPECT_NEAR(fwd.x, std::sin(pr) * std::cos(tr), 1e-12);
    EXPECT_NEAR(fwd.y, std::cos(pr) * std::cos(tr), 1e-12);
    EXPECT_NEAR(fwd.z, std::sin(tr), 1e-12);
    // Camera right (1, 0, 0) has world height -cos t sin r (positive roll: clockwise from behind).
    const glm::dvec3 right = p.orientation * glm::dvec3(1, 0, 0);
    EXPECT_NEAR(right.z, -std::cos(tr) * std::sin(rr), 1e-12);
}

TEST(OpenTrackioPayload, ReadsHandWrittenCbor) {
    // {"sourceNumber": 200, "transforms": [{"translation": {"x": 1.5, "y": -2, "z": 0.25},
    //  "rotation": {"pan": 90, "tilt": -10.5, "roll": 0}}], "lens": {"fStop": 4}}
    // with half (f9), single (fa) and double (fb) floats and integers of several widths.
    const Bytes cbor = {
        0xa3,                                                                               // map(3)
        0x6c, 's',  'o',  'u',  'r',  'c',  'e',  'N',  'u',  'm',  'b', 'e', 'r',          // "sourceNumber"
        0x18, 0xc8,                                                                         // 200
        0x6a, 't',  'r',  'a',  'n',  's',  'f',  'o',  'r',  'm',  's',                    // "transforms"
        0x81, 0xa2,                                                                         // [ {2 members
        0x6b, 't',  'r',  'a',  'n',  's',  'l',  'a',  't',  'i',  'o', 'n', 0xa3,         // "translation": {3
        0x61, 'x',  0xf9, 0x3e, 0x00,                                                       // "x": 1.5 (half)
        0x61, 'y',  0x21,                                                                   // "y": -2
        0x61, 'z',  0xfa, 0x3e, 0x80, 0x00, 0x00,                                           // "z": 0.25 (single)
        0x68, 'r',  'o',  't',  'a',  't',  'i',  'o',  'n',  0xa3,                         // "rotation": {3
        0x63, 'p',  'a',  'n',  0x18, 0x5a,                                                 // "pan": 90
        0x64, 't',  'i',  'l',  't',  0xf9, 0xc9, 0x40,                                     // "tilt": -10.5 (half)
        0x64, 'r',  'o',  'l',  'l',  0x00,                                                 // "roll": 0
        0x64, 'l',  'e',  'n',  's',  0xa1,                                                 // "lens": {1
        0x65, 'f',  'S',  't',  'o',  'p',  0xfb, 0x40, 0x10, 0,    0,   0,   0,    0, 0};  // "fStop": 4.0 (double)
    const PayloadResult r = decode_payload(0x02, cbor);
    ASSERT_TRUE(r.ok) << r.error;
    EXPECT_EQ(r.sample.source_number, 200);
    ASSERT_EQ(r.sample.transforms.size(), 1u);
    const Transform& t = r.sample.transforms[0];
    EXPECT_EQ(t.x, 1.5);
    EXPECT_EQ(t.y, -2.0);
    EXPECT_EQ(t.z, 0.25);
    EXPECT_EQ(t.pan_deg, 90.0);
    EXPECT_EQ(t.tilt_deg, -10.5);
    EXPECT_EQ(t.roll_deg, 0.0);
    ASSERT_TRUE(r.sample.lens);
    EXPECT_EQ(r.sample.lens->f_stop, 4.0);
    // The same bytes as JSON are not JSON.
    EXPECT_FALSE(decode_payload(0x01, cbor).ok);
}

struct Bad {
    std::uint8_t encoding;
    Bytes payload;
    std::string error;
};

TEST(OpenTrackioPayload, MalformedPayloadsNameWhatIsWrong) {
    const std::vector<Bad> cases = {
        {1, bytes_of("{"), "not valid JSON"},
        {1, bytes_of(""), "not valid JSON"},
        {1, bytes_of("{} trailing"), "not valid JSON"},
        {1, bytes_of("[1, 2]"), "the payload is not an object"},
        {1, bytes_of("42"), "the payload is not an object"},
        {1, bytes_of(R"({"transforms": {}})"), "transforms is not an array"},
        {1, bytes_of(R"({"transforms": [7]})"), "transforms[0] is not an object"},
        {1, bytes_of(R"({"transforms": [{"rotation": {"pan": 0, "tilt": 0, "roll": 0}}]})"),
         "transforms[0].translation is missing"},
        {1, bytes_of(R"({"transforms": [{"translation": {"x": 0, "y": 0, "z": 0}}]})"),
         "transforms[0].rotation is missing"},
        {1,
         bytes_of(
             R"({"transforms": [{"translation": {"x": 0, "y": 0}, "rotation": {"pan": 0, "tilt": 0, "roll": 0}}]})"),
         "transforms[0].translation.z is missing"},
        {1,
         bytes_of(
             R"({"transforms": [{"translation": {"x": 0, "y": 0, "z": 0}, "rotation": {"pan": "90", "tilt": 0, "roll": 0}}]})"),
         "transforms[0].rotation.pan is not a number"},
        {1, bytes_of(R"({"timing": {"sampleTimestamp": {"seconds": 1, "nanoseconds": 1000000000}}})"),
         "timing.sampleTimestamp.nanoseconds is out of range (0..999999999)"},
        {1, bytes_of(R"({"timing": {"sampleTimestamp": {"seconds": -1, "nanoseconds": 0}}})"),
         "timing.sampleTimestamp.seconds is out of range (0..281474976710656)"},
        {1, bytes_of(R"({"timing": {"sampleTimestamp": {"seconds": 1.5, "nanoseconds": 0}}})"),
         "timing.sampleTimestamp.seconds is not an integer"},
        {1, bytes_of(R"({"timing": {"sampleRate": {"num": 0, "denom": 1}}})"),
         "timing.sampleRate.num is out of range (1..9223372036854775807)"},
        {1, bytes_of(R"({"timing": "now"})"), "timing is not an object"},
        {1, bytes_of(R"({"timing": {"synchronization": {"locked": 1}}})"),
         "timing.synchronization.locked is not a boolean"},
        {1, bytes_of(R"({"timing": {"timecode": {"hours": 24, "minutes": 0, "seconds": 0, "frames": 0}}})"),
         "timing.timecode.hours is out of range (0..23)"},
        {1, bytes_of(R"({"lens": {"pinholeFocalLength": [18]}})"), "lens.pinholeFocalLength is not a number"},
        {1, bytes_of(R"({"lens": {"distortion": [{"radial": [0.1, "x"]}]}})"),
         "lens.distortion[0].radial[1] is not a number"},
        {1, bytes_of(R"({"static": {"camera": {"activeSensorPhysicalDimensions": {"width": "36"}}}})"),
         "static.camera.activeSensorPhysicalDimensions.width is not a number"},
        {1, bytes_of(R"({"sourceNumber": -1})"), "sourceNumber is out of range (0..4294967295)"},
        {2, {0xff}, "not valid CBOR"},
        {2, {}, "not valid CBOR"},
        {2, {0xa1, 0x61}, "not valid CBOR"},                                            // cut short
        {2, {0xa0, 0xa0}, "not valid CBOR"},                                            // trailing bytes (strict)
        {2, {0x9b, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff}, "not valid CBOR"},  // a 2^64-element array
        {2, {0x80}, "the payload is not an object"},
        // {"lens": {"fStop": NaN}}
        {2,
         {0xa1, 0x64, 'l', 'e', 'n', 's', 0xa1, 0x65, 'f', 'S', 't', 'o', 'p', 0xf9, 0x7e, 0x00},
         "lens.fStop is not finite"},
        {3, bytes_of("{}"), "unsupported encoding"},
    };
    for (const Bad& c : cases) {
        const PayloadResult r = decode_payload(c.encoding, c.payload);
        EXPECT_FALSE(r.ok) << c.error;
        EXPECT_EQ(r.error, c.error);
    }
}

TEST(OpenTrackioPayload, NullAndUnknownMembersAreIgnored) {
    const PayloadResult r = decode_payload(
        1, bytes_of(R"({"lens": null, "timing": {"mode": null, "future": 1}, "transforms": [], "customThing": [1]})"));
    ASSERT_TRUE(r.ok) << r.error;
    EXPECT_FALSE(r.sample.lens);
    EXPECT_TRUE(r.sample.timing.mode.empty());
    EXPECT_TRUE(r.sample.transforms.empty());
    EXPECT_FALSE(r.sample.static_data);
    // Integral floats are integers.
    const PayloadResult f = decode_payload(1, bytes_of(R"({"timing": {"sequenceNumber": 7.0}})"));
    ASSERT_TRUE(f.ok) << f.error;
    EXPECT_EQ(f.sample.timing.sequence_number, 7);
}

Sample rich_sample() {
    Sample s;
    s.source_number = 12;
    s.timing.mode = "internal";
    s.timing.sample_rate = FrameRate{60000, 1001};
    s.timing.sample_timestamp = Timestamp{1'800'000'000, 123'456'789};
    s.timing.sequence_number = 65535;
    s.timing.synchronization = Synchronization{true, false, "genlock"};
    s.timing.timecode = Timecode{23, 59, 58, 29, FrameRate{30000, 1001}};
    Transform a;
    a.id = "Stage \"A\"\n";
    a.x = 0.1;
    a.y = -1e-7;
    a.z = 1e300;
    a.pan_deg = -179.99999999999997;
    a.tilt_deg = 1.0 / 3.0;
    a.roll_deg = -0.0;
    Transform b;
    b.x = 5e-324;  // the smallest subnormal survives
    b.pan_deg = 123456.789;
    s.transforms = {a, b};
    Lens l;
    l.pinhole_focal_length_mm = 13.216;
    l.focus_distance_m = 2.0;
    l.f_stop = 2.8;
    l.encoders.zoom = 0.3;
    l.distortion.push_back(Distortion{"Brown-Conrady D-U", {0.1, 0.2}, {0.01}, 1.1});
    s.lens = l;
    Static st;
    st.sensor_width_mm = 9.59;
    st.sensor_height_mm = 5.39;
    st.resolution_width = 1920;
    st.resolution_height = 1080;
    st.make = "vset";
    s.static_data = st;
    return s;
}

void expect_same(const Sample& a, const Sample& b) {
    EXPECT_EQ(a.source_number, b.source_number);
    EXPECT_EQ(a.timing.mode, b.timing.mode);
    EXPECT_EQ(a.timing.sample_rate->num, b.timing.sample_rate->num);
    EXPECT_EQ(a.timing.sample_timestamp->seconds, b.timing.sample_timestamp->seconds);
    EXPECT_EQ(a.timing.sample_timestamp->nanoseconds, b.timing.sample_timestamp->nanoseconds);
    EXPECT_EQ(a.timing.sequence_number, b.timing.sequence_number);
    EXPECT_EQ(a.timing.synchronization->locked, b.timing.synchronization->locked);
    EXPECT_EQ(a.timing.synchronization->present, b.timing.synchronization->present);
    EXPECT_EQ(a.timing.synchronization->source, b.timing.synchronization->source);
    EXPECT_EQ(a.timing.timecode->hours, b.timing.timecode->hours);
    EXPECT_EQ(a.timing.timecode->frames, b.timing.timecode->frames);
    ASSERT_EQ(a.transforms.size(), b.transforms.size());
    for (std::size_t i = 0; i < a.transforms.size(); ++i) {
        const Transform& x = a.transforms[i];
        const Transform& y = b.transforms[i];
        EXPECT_EQ(x.id, y.id);
        // Bit for bit: shortest round-trip JSON and float64 CBOR are exact.
        EXPECT_EQ(std::bit_cast<std::uint64_t>(x.x), std::bit_cast<std::uint64_t>(y.x));
        EXPECT_EQ(x.y, y.y);
        EXPECT_EQ(x.z, y.z);
        EXPECT_EQ(x.pan_deg, y.pan_deg);
        EXPECT_EQ(x.tilt_deg, y.tilt_deg);
        EXPECT_EQ(x.roll_deg, y.roll_deg);
    }
    EXPECT_EQ(a.lens->pinhole_focal_length_mm, b.lens->pinhole_focal_length_mm);
    EXPECT_EQ(a.lens->encoders.zoom, b.lens->encoders.zoom);
    EXPECT_FALSE(b.lens->encoders.focus);
    EXPECT_EQ(a.lens->distortion[0].radial, b.lens->distortion[0].radial);
    EXPECT_EQ(a.lens->distortion[0].overscan, b.lens->distortion[0].overscan);
    EXPECT_EQ(a.static_data->sensor_width_mm, b.static_data->sensor_width_mm);
    EXPECT_EQ(a.static_data->resolution_height, b.static_data->resolution_height);
    EXPECT_EQ(a.static_data->make, b.static_data->make);
}

TEST(OpenTrackioPayload, WriterAndReaderAgreeExactlyInJsonAndCbor) {
    const Sample s = rich_sample();
    for (const Encoding e : {Encoding::json, Encoding::cbor}) {
        const Bytes bytes = encode_payload(s, e);
        const PayloadResult r = decode_payload(static_cast<std::uint8_t>(e), bytes);
        ASSERT_TRUE(r.ok) << r.error;
        expect_same(s, r.sample);
    }
}

TEST(OpenTrackioPayload, JsonWriterOutputIsTheExpectedText) {
    Sample s;
    Transform t;
    t.id = "Camera";
    t.x = 1.5;
    t.y = -2.0;
    t.z = 0.1;
    t.pan_deg = 90.0;
    t.tilt_deg = -10.5;
    t.roll_deg = 0.0;
    s.transforms = {t};
    s.timing.sequence_number = 7;
    const Bytes j = encode_payload(s, Encoding::json);
    EXPECT_EQ(std::string(j.begin(), j.end()),
              R"({"protocol":{"name":"OpenTrackIO","version":[1,0,0]},"timing":{"sequenceNumber":7},)"
              R"("transforms":[{"id":"Camera","translation":{"x":1.5,"y":-2,"z":0.1},)"
              R"("rotation":{"pan":90,"tilt":-10.5,"roll":0}}]})");
}

TEST(OpenTrackioPayload, CborWriterOutputIsTheExpectedBytes) {
    Sample s;
    s.source_number = 300;  // needs a 2-byte integer
    const Bytes c = encode_payload(s, Encoding::cbor);
    const Bytes want = {0xa2,                                                  // map(2)
                        0x68, 'p',  'r', 'o', 't', 'o',  'c', 'o', 'l', 0xa2,  // "protocol": {2
                        0x64, 'n',  'a', 'm', 'e', 0x6b, 'O', 'p', 'e', 'n',  'T',  'r',  'a',  'c',  'k',  'I',
                        'O',  0x67, 'v', 'e', 'r', 's',  'i', 'o', 'n', 0x83, 0x01, 0x00, 0x00,  // "version": [1,0,0]
                        0x6c, 's',  'o', 'u', 'r', 'c',  'e', 'N', 'u', 'm',  'b',  'e',  'r',  0x19, 0x01, 0x2c};
    EXPECT_EQ(c, want);
}

TEST(OpenTrackioPayload, HfovFromFocalLength) {
    EXPECT_NEAR(tracking::hfov_from_focal_length(18.0, 36.0), tracking::deg_to_rad(90.0), 1e-15);
    // 9.59 mm wide at 13.2 mm: 2 atan(9.59 / 26.4).
    EXPECT_NEAR(tracking::hfov_from_focal_length(13.2, 9.59), 2.0 * std::atan(9.59 / 26.4), 1e-15);
    EXPECT_EQ(tracking::hfov_from_focal_length(0.0, 36.0), 0.0);
    EXPECT_EQ(tracking::hfov_from_focal_length(18.0, 0.0), 0.0);
    EXPECT_EQ(tracking::hfov_from_focal_length(-1.0, 36.0), 0.0);
}

}  // namespace
}  // namespace vset::drivers::opentrackio
