// The Flock of Birds byte codec (drivers/flock_of_birds.hpp). Every expected value is worked out
// by hand from the protocol reference (shared/reference/protocols.md):
//   w = int16(((lo & 0x7F) << 1 | hi << 8) << 1)
//   position = w * 36 / 32768 inches (x 144 / 32768 extended), angle = w * 180 / 32768 degrees,
//   quaternion component = w / 32768.
#include "drivers/flock_of_birds.hpp"

#include <cmath>
#include <cstdint>
#include <random>
#include <stdexcept>
#include <vector>

#include <gtest/gtest.h>

namespace vset::drivers::flock {
namespace {

using Kind = RecordScanner::Event::Kind;

TEST(FlockWord, SpecVector) {
    // `80 20`: (0x00 << 1 | 0x20 << 8) << 1 = 0x4000 = 16384 -> 90 degrees.
    EXPECT_EQ(decode_word(0x80, 0x20), 16384);
    EXPECT_DOUBLE_EQ(angle_degrees(decode_word(0x80, 0x20)), 90.0);
}

TEST(FlockWord, HandComputedVectors) {
    // (0x7F << 1 | 0x7F << 8) << 1 = 0xFFFC = -4: the smallest negative step.
    EXPECT_EQ(decode_word(0xFF, 0x7F), -4);
    EXPECT_EQ(decode_word(0x7F, 0x7F), -4);  // the phasing bit carries no data
    // (0 | 0x40 << 8) << 1 = 0x8000 = -32768.
    EXPECT_EQ(decode_word(0x00, 0x40), -32768);
    // (0x7F << 1 | 0x3F << 8) << 1 = 0x7FFC = 32764: the largest word.
    EXPECT_EQ(decode_word(0x7F, 0x3F), 32764);
    // (1 << 1) << 1 = 4: the smallest positive step.
    EXPECT_EQ(decode_word(0x01, 0x00), 4);
    // (0 | 0x60 << 8) << 1 = 0xC000 = -16384.
    EXPECT_EQ(decode_word(0x00, 0x60), -16384);
    // (1 << 1 | 0x10 << 8) << 1 = 0x2004 = 8196.
    EXPECT_EQ(decode_word(0x81, 0x10), 8196);
    EXPECT_EQ(decode_word(0x00, 0x00), 0);
    EXPECT_EQ(decode_word(0x80, 0x00), 0);
    // Bit 7 of hi is never set on the wire; it is ignored like the phasing bit.
    EXPECT_EQ(decode_word(0x80, 0xA0), 16384);
}

TEST(FlockWord, Scaling) {
    EXPECT_DOUBLE_EQ(angle_degrees(-32768), -180.0);
    EXPECT_DOUBLE_EQ(angle_degrees(32764), 179.97802734375);  // 32764 * 180 / 32768
    EXPECT_DOUBLE_EQ(angle_degrees(-4), -0.02197265625);
    EXPECT_DOUBLE_EQ(angle_degrees(-16384), -90.0);
    EXPECT_DOUBLE_EQ(position_inches(16384, PositionScale::standard), 18.0);
    EXPECT_DOUBLE_EQ(position_inches(-32768, PositionScale::standard), -36.0);
    EXPECT_DOUBLE_EQ(position_inches(4, PositionScale::standard), 0.00439453125);  // 4 * 36 / 32768
    EXPECT_DOUBLE_EQ(position_inches(8196, PositionScale::standard), 9.00439453125);
    EXPECT_DOUBLE_EQ(position_inches(16384, PositionScale::extended), 72.0);
    EXPECT_DOUBLE_EQ(position_inches(-32768, PositionScale::extended), -144.0);
    EXPECT_DOUBLE_EQ(position_inches(8196, PositionScale::extended), 36.017578125);  // 8196 * 144 / 32768
    EXPECT_DOUBLE_EQ(quaternion_component(16384), 0.5);
    EXPECT_DOUBLE_EQ(quaternion_component(-32768), -1.0);
    EXPECT_DOUBLE_EQ(quaternion_component(32764), 0.9998779296875);
    EXPECT_DOUBLE_EQ(full_scale_inches(PositionScale::standard), 36.0);
    EXPECT_DOUBLE_EQ(full_scale_inches(PositionScale::extended), 144.0);
}

TEST(FlockWord, EncodeGivesTheHandBytes) {
    const auto a = encode_word(16384, true);
    EXPECT_EQ(a[0], 0x80);
    EXPECT_EQ(a[1], 0x20);
    const auto b = encode_word(16384, false);
    EXPECT_EQ(b[0], 0x00);
    EXPECT_EQ(b[1], 0x20);
    const auto c = encode_word(-4, false);
    EXPECT_EQ(c[0], 0x7F);
    EXPECT_EQ(c[1], 0x7F);
    const auto d = encode_word(-32768, true);
    EXPECT_EQ(d[0], 0x80);
    EXPECT_EQ(d[1], 0x40);
    const auto e = encode_word(8196, true);
    EXPECT_EQ(e[0], 0x81);
    EXPECT_EQ(e[1], 0x10);
    // The two lowest bits cannot be sent: 8199 goes out as 8196.
    const auto f = encode_word(8199, false);
    EXPECT_EQ(decode_word(f[0], f[1]), 8196);
}

TEST(FlockWord, EveryWireWordRoundTrips) {
    for (int hi = 0; hi < 128; ++hi) {
        for (int lo = 0; lo < 128; ++lo) {
            const std::int16_t w = decode_word(static_cast<std::uint8_t>(lo), static_cast<std::uint8_t>(hi));
            EXPECT_EQ(w % 4, 0);
            const auto b = encode_word(w, true);
            ASSERT_EQ(b[0], lo | 0x80);
            ASSERT_EQ(b[1], hi);
        }
    }
}

TEST(FlockWord, NearestWordForValues) {
    EXPECT_EQ(position_word(18.0, PositionScale::standard), 16384);
    EXPECT_EQ(position_word(72.0, PositionScale::extended), 16384);
    EXPECT_EQ(position_word(-36.0, PositionScale::standard), -32768);
    EXPECT_EQ(position_word(36.0, PositionScale::standard), 32764);  // saturates
    EXPECT_EQ(position_word(500.0, PositionScale::standard), 32764);
    EXPECT_EQ(position_word(-500.0, PositionScale::standard), -32768);
    // 0.0022 in is 2.0025 counts: nearest multiple of 4 is 4; 0.0021 in is 1.911 counts: 0.
    EXPECT_EQ(position_word(0.0022, PositionScale::standard), 4);
    EXPECT_EQ(position_word(0.0021, PositionScale::standard), 0);
    EXPECT_EQ(position_word(std::nan(""), PositionScale::standard), 0);
    EXPECT_EQ(angle_word(90.0), 16384);
    EXPECT_EQ(angle_word(-90.0), -16384);
    EXPECT_EQ(angle_word(180.0), -32768);  // wraps: the same angle as -180
    EXPECT_EQ(angle_word(-180.0), -32768);
    EXPECT_EQ(angle_word(405.0), 8192);   // 45 degrees
    EXPECT_EQ(angle_word(-315.0), 8192);  // 45 degrees
    EXPECT_EQ(angle_word(270.0), -16384);
    // 179.99 degrees is nearer to 180 (= -180) than to 179.978.
    EXPECT_EQ(angle_word(179.99), -32768);
    EXPECT_EQ(angle_word(179.975), 32764);
    EXPECT_EQ(angle_word(INFINITY), 0);
    EXPECT_EQ(quaternion_word(0.5), 16384);
    EXPECT_EQ(quaternion_word(1.0), 32764);  // +1 is one step beyond the word
    EXPECT_EQ(quaternion_word(-1.0), -32768);
}

// x 9.00439453125 in, y -18 in, z 0.00439453125 in; azimuth 90, elevation -90, roll -0.02197265625.
const std::vector<std::uint8_t> kAnglesRecord = {0x81, 0x10, 0x00, 0x60, 0x01, 0x00,
                                                 0x00, 0x20, 0x00, 0x60, 0x7F, 0x7F};
// The same position; q = (0.5, -0.5, 0.5, -0.5).
const std::vector<std::uint8_t> kQuaternionRecord = {0x81, 0x10, 0x00, 0x60, 0x01, 0x00, 0x00,
                                                     0x20, 0x00, 0x60, 0x00, 0x20, 0x00, 0x60};

TEST(FlockRecord, Sizes) {
    EXPECT_EQ(record_words(RecordFormat::position_angles), 6u);
    EXPECT_EQ(record_words(RecordFormat::position_quaternion), 7u);
    EXPECT_EQ(record_bytes(RecordFormat::position_angles, false), 12u);
    EXPECT_EQ(record_bytes(RecordFormat::position_quaternion, false), 14u);
    EXPECT_EQ(record_bytes(RecordFormat::position_angles, true), 13u);
    EXPECT_EQ(record_bytes(RecordFormat::position_quaternion, true), 15u);
    EXPECT_EQ(format_name(RecordFormat::position_angles), "position-angles");
    EXPECT_EQ(format_name(RecordFormat::position_quaternion), "position-quaternion");
}

TEST(FlockRecord, DecodesPositionAngles) {
    const Record r = decode_record(kAnglesRecord, RecordFormat::position_angles, false, PositionScale::standard);
    EXPECT_DOUBLE_EQ(r.x_in, 9.00439453125);
    EXPECT_DOUBLE_EQ(r.y_in, -18.0);
    EXPECT_DOUBLE_EQ(r.z_in, 0.00439453125);
    EXPECT_DOUBLE_EQ(r.azimuth_deg, 90.0);
    EXPECT_DOUBLE_EQ(r.elevation_deg, -90.0);
    EXPECT_DOUBLE_EQ(r.roll_deg, -0.02197265625);
    EXPECT_FALSE(r.has_address);
    EXPECT_EQ(r.words[0], 8196);
    EXPECT_EQ(r.words[5], -4);

    const Record e = decode_record(kAnglesRecord, RecordFormat::position_angles, false, PositionScale::extended);
    EXPECT_DOUBLE_EQ(e.x_in, 36.017578125);
    EXPECT_DOUBLE_EQ(e.y_in, -72.0);
    EXPECT_DOUBLE_EQ(e.azimuth_deg, 90.0);  // angles do not scale
}

TEST(FlockRecord, DecodesPositionQuaternion) {
    const Record r =
        decode_record(kQuaternionRecord, RecordFormat::position_quaternion, false, PositionScale::standard);
    EXPECT_DOUBLE_EQ(r.x_in, 9.00439453125);
    EXPECT_DOUBLE_EQ(r.qw, 0.5);
    EXPECT_DOUBLE_EQ(r.qx, -0.5);
    EXPECT_DOUBLE_EQ(r.qy, 0.5);
    EXPECT_DOUBLE_EQ(r.qz, -0.5);
}

TEST(FlockRecord, GroupModeAddressFollows) {
    std::vector<std::uint8_t> b = kAnglesRecord;
    b.push_back(0x03);
    const Record r = decode_record(b, RecordFormat::position_angles, true, PositionScale::standard);
    EXPECT_TRUE(r.has_address);
    EXPECT_EQ(r.address, 3);
    EXPECT_DOUBLE_EQ(r.azimuth_deg, 90.0);
    std::vector<std::uint8_t> q = kQuaternionRecord;
    q.push_back(0x0E);
    EXPECT_EQ(decode_record(q, RecordFormat::position_quaternion, true, PositionScale::standard).address, 14);
}

TEST(FlockRecord, WrongSizeIsRefused) {
    EXPECT_THROW((void)decode_record(kAnglesRecord, RecordFormat::position_angles, true, PositionScale::standard),
                 std::invalid_argument);
    EXPECT_THROW((void)decode_record(kAnglesRecord, RecordFormat::position_quaternion, false, PositionScale::standard),
                 std::invalid_argument);
}

TEST(FlockRecord, EncodeMakesTheHandRecord) {
    const std::int16_t angles[] = {8196, -16384, 4, 16384, -16384, -4};
    EXPECT_EQ(encode_record(angles, false, 0), kAnglesRecord);
    std::vector<std::uint8_t> group = kAnglesRecord;
    group.push_back(0x02);
    EXPECT_EQ(encode_record(angles, true, 2), group);
    const std::int16_t quat[] = {8196, -16384, 4, 16384, -16384, 16384, -16384};
    EXPECT_EQ(encode_record(quat, false, 0), kQuaternionRecord);
}

TEST(FlockCommands, Bytes) {
    EXPECT_EQ(command::kPoint, 0x42);
    EXPECT_EQ(command::kStream, 0x40);
    EXPECT_EQ(command::format(RecordFormat::position_angles), 0x59);      // 'Y'
    EXPECT_EQ(command::format(RecordFormat::position_quaternion), 0x5D);  // ']'
    EXPECT_EQ(command::to_bird(1), 0xF1);
    EXPECT_EQ(command::to_bird(14), 0xFE);
    EXPECT_THROW((void)command::to_bird(0), std::invalid_argument);
    EXPECT_THROW((void)command::to_bird(15), std::invalid_argument);
    const auto on = command::group_mode(true);
    EXPECT_EQ(on[0], 0x50);  // 'P'
    EXPECT_EQ(on[1], 35);
    EXPECT_EQ(on[2], 1);
    EXPECT_EQ(command::group_mode(false)[2], 0);
}

struct Seen {
    Kind kind;
    std::uint64_t offset;
    std::vector<std::uint8_t> bytes;
};

std::vector<Seen> scan(RecordScanner& s, const std::vector<std::uint8_t>& in, std::size_t chunk = 0) {
    std::vector<Seen> out;
    const auto sink = [&](const RecordScanner::Event& e) {
        out.push_back({e.kind, e.offset, std::vector<std::uint8_t>(e.bytes.begin(), e.bytes.end())});
    };
    if (chunk == 0) {
        s.feed(in, sink);
    } else {
        for (std::size_t i = 0; i < in.size(); i += chunk) {
            s.feed(std::span<const std::uint8_t>(in).subspan(i, std::min(chunk, in.size() - i)), sink);
        }
    }
    return out;
}

std::vector<std::uint8_t> cat(std::initializer_list<std::vector<std::uint8_t>> parts) {
    std::vector<std::uint8_t> out;
    for (const auto& p : parts) {
        out.insert(out.end(), p.begin(), p.end());
    }
    return out;
}

TEST(FlockScanner, BackToBackRecords) {
    RecordScanner s(12);
    const auto ev = scan(s, cat({kAnglesRecord, kAnglesRecord}));
    ASSERT_EQ(ev.size(), 2u);
    EXPECT_EQ(ev[0].kind, Kind::record);
    EXPECT_EQ(ev[0].offset, 0u);
    EXPECT_EQ(ev[0].bytes, kAnglesRecord);
    EXPECT_EQ(ev[1].kind, Kind::record);
    EXPECT_EQ(ev[1].offset, 12u);
    EXPECT_EQ(s.pending(), 0u);
    EXPECT_EQ(s.offset(), 24u);
}

TEST(FlockScanner, GarbageBeforeTheFirstPhasingBitIsSkipped) {
    RecordScanner s(12);
    const auto ev = scan(s, cat({{0x00, 0x11, 0x7F}, kAnglesRecord}));
    ASSERT_EQ(ev.size(), 2u);
    EXPECT_EQ(ev[0].kind, Kind::skipped);
    EXPECT_EQ(ev[0].offset, 0u);
    EXPECT_EQ(ev[0].bytes, (std::vector<std::uint8_t>{0x00, 0x11, 0x7F}));
    EXPECT_EQ(ev[1].kind, Kind::record);
    EXPECT_EQ(ev[1].offset, 3u);
}

TEST(FlockScanner, TruncatedRecordIsDroppedAndTheNextKept) {
    RecordScanner s(12);
    const std::vector<std::uint8_t> cut(kAnglesRecord.begin(), kAnglesRecord.begin() + 7);
    const auto ev = scan(s, cat({cut, kAnglesRecord}));
    ASSERT_EQ(ev.size(), 2u);
    EXPECT_EQ(ev[0].kind, Kind::phasing_error);
    EXPECT_EQ(ev[0].offset, 0u);
    EXPECT_EQ(ev[0].bytes, cut);
    EXPECT_EQ(ev[1].kind, Kind::record);
    EXPECT_EQ(ev[1].offset, 7u);
    EXPECT_EQ(ev[1].bytes, kAnglesRecord);
}

TEST(FlockScanner, PhasingErrorMidRecord) {
    // Byte 5 of the first record gains a high bit: the record is cut there; bytes 5..11 then look
    // like a record start that the next record's phasing bit cuts short again.
    RecordScanner s(12);
    std::vector<std::uint8_t> bad = kAnglesRecord;
    bad[5] |= 0x80;
    const auto ev = scan(s, cat({bad, kAnglesRecord}));
    ASSERT_EQ(ev.size(), 3u);
    EXPECT_EQ(ev[0].kind, Kind::phasing_error);
    EXPECT_EQ(ev[0].offset, 0u);
    EXPECT_EQ(ev[0].bytes.size(), 5u);
    EXPECT_EQ(ev[1].kind, Kind::phasing_error);
    EXPECT_EQ(ev[1].offset, 5u);
    EXPECT_EQ(ev[1].bytes.size(), 7u);
    EXPECT_EQ(ev[2].kind, Kind::record);
    EXPECT_EQ(ev[2].offset, 12u);
}

TEST(FlockScanner, RecordThatLostItsPhasingBitIsSkipped) {
    RecordScanner s(12);
    std::vector<std::uint8_t> lost = kAnglesRecord;
    lost[0] &= 0x7F;
    const auto ev = scan(s, cat({lost, kAnglesRecord}));
    ASSERT_EQ(ev.size(), 2u);
    EXPECT_EQ(ev[0].kind, Kind::skipped);
    EXPECT_EQ(ev[0].bytes.size(), 12u);
    EXPECT_EQ(ev[1].kind, Kind::record);
    EXPECT_EQ(ev[1].offset, 12u);
}

TEST(FlockScanner, ByteAtATimeGivesTheSameRecords) {
    const std::vector<std::uint8_t> cut(kQuaternionRecord.begin(), kQuaternionRecord.begin() + 3);
    const auto in = cat({{0x01, 0x02}, kQuaternionRecord, cut, kQuaternionRecord, {0x33}});
    RecordScanner whole(14);
    RecordScanner bytewise(14);
    const auto a = scan(whole, in);
    const auto b = scan(bytewise, in, 1);
    // Records and phasing errors are identical; skipped runs may split across feeds.
    std::vector<Seen> a_main;
    std::vector<Seen> b_main;
    std::size_t a_skipped = 0;
    std::size_t b_skipped = 0;
    const auto split = [](const std::vector<Seen>& events, std::vector<Seen>& main, std::size_t& skipped) {
        for (const auto& e : events) {
            if (e.kind == Kind::skipped) {
                skipped += e.bytes.size();
            } else {
                main.push_back(e);
            }
        }
    };
    split(a, a_main, a_skipped);
    split(b, b_main, b_skipped);
    ASSERT_EQ(a_main.size(), 3u);
    ASSERT_EQ(b_main.size(), a_main.size());
    for (std::size_t i = 0; i < a_main.size(); ++i) {
        EXPECT_EQ(a_main[i].kind, b_main[i].kind);
        EXPECT_EQ(a_main[i].offset, b_main[i].offset);
        EXPECT_EQ(a_main[i].bytes, b_main[i].bytes);
    }
    EXPECT_EQ(a_main[0].kind, Kind::record);
    EXPECT_EQ(a_main[1].kind, Kind::phasing_error);
    EXPECT_EQ(a_main[2].kind, Kind::record);
    EXPECT_EQ(a_skipped, 3u);
    EXPECT_EQ(b_skipped, 3u);
}

TEST(FlockScanner, PartialRecordAtTheEndIsPendingUntilReset) {
    RecordScanner s(12);
    const std::vector<std::uint8_t> cut(kAnglesRecord.begin(), kAnglesRecord.begin() + 4);
    const auto ev = scan(s, cat({kAnglesRecord, cut}));
    ASSERT_EQ(ev.size(), 1u);
    EXPECT_EQ(s.pending(), 4u);
    EXPECT_EQ(s.pending_offset(), 12u);
    EXPECT_EQ(std::vector<std::uint8_t>(s.pending_bytes().begin(), s.pending_bytes().end()), cut);
    EXPECT_EQ(s.reset(), 4u);
    EXPECT_EQ(s.pending(), 0u);
    EXPECT_EQ(s.reset(), 0u);
    // After a reset the scanner hunts again: bytes without the phasing bit are skipped.
    const auto after = scan(s, {0x01, 0x02});
    ASSERT_EQ(after.size(), 1u);
    EXPECT_EQ(after[0].kind, Kind::skipped);
    EXPECT_EQ(after[0].offset, 16u);
}

TEST(FlockScanner, EveryByteIsAccountedFor) {
    std::mt19937 gen(7);
    std::uniform_int_distribution<int> byte(0, 255);
    for (const std::size_t size : {12u, 13u, 14u, 15u}) {
        RecordScanner s(size);
        std::vector<std::uint8_t> in(5000);
        for (auto& b : in) {
            b = static_cast<std::uint8_t>(byte(gen));
        }
        std::uint64_t counted = 0;
        std::uint64_t next = 0;
        s.feed(in, [&](const RecordScanner::Event& e) {
            EXPECT_EQ(e.offset, next);  // contiguous, in order
            next += e.bytes.size();
            counted += e.bytes.size();
            if (e.kind == Kind::record) {
                EXPECT_EQ(e.bytes.size(), size);
            }
            if (e.kind != Kind::skipped) {
                EXPECT_NE(e.bytes[0] & 0x80, 0);
                for (std::size_t i = 1; i < e.bytes.size(); ++i) {
                    EXPECT_EQ(e.bytes[i] & 0x80, 0);
                }
            } else {
                for (const auto b : e.bytes) {
                    EXPECT_EQ(b & 0x80, 0);
                }
            }
        });
        EXPECT_EQ(counted + s.pending(), in.size());
    }
}

TEST(FlockScanner, RefusesImpossibleSizes) {
    EXPECT_THROW(RecordScanner(1), std::invalid_argument);
    EXPECT_THROW(RecordScanner(16), std::invalid_argument);
}

}  // namespace
}  // namespace vset::drivers::flock
