// The Modbus register map and frames (drivers/modbus_map.hpp), against vectors computed by hand
// from the Modbus specification: register words -> counts -> degrees / metres, and CRC-16 frames
// (the published examples "11 03 00 6B 00 03 76 87" and its response "... 49 AD", and
// "01 83 02 C0 F1", reproduce the CRC independently of this code).
#include "drivers/modbus_map.hpp"

#include <cstdint>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "config/reader.hpp"

namespace vset::drivers::modbus {
namespace {

std::vector<std::uint8_t> bytes(std::initializer_list<int> v) {
    std::vector<std::uint8_t> b;
    for (const int x : v) {
        b.push_back(static_cast<std::uint8_t>(x));
    }
    return b;
}

AxisMap angle16(bool is_signed, double cpr) {
    AxisMap m;
    m.axis = Axis::pan;
    m.bits = 16;
    m.is_signed = is_signed;
    m.counts_per_unit = cpr;
    return m;
}

AxisMap with32(AxisMap m, WordOrder order) {
    m.bits = 32;
    m.word_order = order;
    return m;
}

double decode(const AxisMap& m, std::initializer_list<std::uint16_t> words) {
    const std::vector<std::uint16_t> w(words);
    return value_from_counts(m, counts_from_words(m, w));
}

TEST(ModbusCounts, SixteenBitUnsignedAndSigned) {
    const AxisMap u = angle16(false, 65536);
    EXPECT_EQ(counts_from_words(u, std::vector<std::uint16_t>{0xFFFF}), 65535);
    const AxisMap s = angle16(true, 65536);
    EXPECT_EQ(counts_from_words(s, std::vector<std::uint16_t>{0xFFFF}), -1);
    EXPECT_EQ(counts_from_words(s, std::vector<std::uint16_t>{0x8000}), -32768);
    EXPECT_EQ(counts_from_words(s, std::vector<std::uint16_t>{0x7FFF}), 32767);
    // 0xF448 = 62536 = 65536 - 3000.
    EXPECT_EQ(counts_from_words(s, std::vector<std::uint16_t>{0xF448}), -3000);
}

TEST(ModbusCounts, ThirtyTwoBitWordOrders) {
    const AxisMap hi = with32(angle16(false, 4096), WordOrder::high_first);
    const AxisMap lo = with32(angle16(false, 4096), WordOrder::low_first);
    EXPECT_EQ(counts_from_words(hi, std::vector<std::uint16_t>{0x0001, 0x0002}), 0x00010002);
    EXPECT_EQ(counts_from_words(lo, std::vector<std::uint16_t>{0x0001, 0x0002}), 0x00020001);
    EXPECT_EQ(counts_from_words(hi, std::vector<std::uint16_t>{0xFFFF, 0xFFFF}), 4294967295LL);
    // -131077 = -(0x20005) is 0xFFFDFFFB in two's complement.
    const AxisMap shi = with32(angle16(true, 4096), WordOrder::high_first);
    const AxisMap slo = with32(angle16(true, 4096), WordOrder::low_first);
    EXPECT_EQ(counts_from_words(slo, std::vector<std::uint16_t>{0xFFFB, 0xFFFD}), -131077);
    EXPECT_EQ(counts_from_words(shi, std::vector<std::uint16_t>{0xFFFD, 0xFFFB}), -131077);
    // The same words read high-first: 0xFFFBFFFD = -(0x40003).
    EXPECT_EQ(counts_from_words(shi, std::vector<std::uint16_t>{0xFFFB, 0xFFFD}), -262147);
    EXPECT_EQ(counts_from_words(shi, std::vector<std::uint16_t>{0x8000, 0x0000}), -2147483648LL);
}

TEST(ModbusAngles, WrapIntoHalfOpenInterval) {
    const AxisMap m = angle16(false, 65536);
    EXPECT_DOUBLE_EQ(decode(m, {0x0000}), 0.0);
    EXPECT_DOUBLE_EQ(decode(m, {0x4000}), 90.0);
    // Half a turn is +180, never -180: (-180, 180].
    EXPECT_DOUBLE_EQ(decode(m, {0x8000}), 180.0);
    // One count past half a turn: 180 + 360/65536 - 360.
    EXPECT_DOUBLE_EQ(decode(m, {0x8001}), -179.9945068359375);
    EXPECT_DOUBLE_EQ(decode(m, {0xC000}), -90.0);
    EXPECT_DOUBLE_EQ(decode(m, {0xFFFF}), -0.0054931640625);
}

TEST(ModbusAngles, SignedHundredthsOfADegree) {
    const AxisMap m = angle16(true, 36000);  // 0.01 degree per count
    EXPECT_DOUBLE_EQ(decode(m, {0xF448}), -30.0);
    EXPECT_DOUBLE_EQ(decode(m, {0x2328}), 90.0);  // 9000
    AxisMap raw = m;
    raw.wrap = false;
    EXPECT_DOUBLE_EQ(decode(raw, {0xF448}), -30.0);
}

TEST(ModbusAngles, MultiTurnEncoderWrapsAtWholeRevolutions) {
    // 4096 counts per turn; 13.25 turns = 54272 = 0x0000D400.
    AxisMap m = with32(angle16(false, 4096), WordOrder::high_first);
    EXPECT_DOUBLE_EQ(decode(m, {0x0000, 0xD400}), 90.0);
    // The same encoder at its rollover: 2^32 - 1024 counts is a quarter turn short of a whole one.
    EXPECT_DOUBLE_EQ(decode(m, {0xFFFF, 0xFC00}), -90.0);
    m.wrap = false;
    EXPECT_DOUBLE_EQ(decode(m, {0x0000, 0xD400}), 4770.0);  // 13.25 * 360
    // Signed and negative: -13.25 turns.
    AxisMap s = with32(angle16(true, 4096), WordOrder::high_first);
    // -54272 = 0xFFFF2C00.
    EXPECT_DOUBLE_EQ(decode(s, {0xFFFF, 0x2C00}), -90.0);
    s.wrap = false;
    EXPECT_DOUBLE_EQ(decode(s, {0xFFFF, 0x2C00}), -4770.0);
}

TEST(ModbusAngles, GearedHeadWithFractionalCountsPerRevolution) {
    AxisMap m = angle16(false, 4096 * 2.5);  // a 2.5:1 gear on a 12-bit encoder
    EXPECT_DOUBLE_EQ(decode(m, {2560}), 90.0);
    EXPECT_DOUBLE_EQ(decode(m, {7680}), -90.0);  // 270 degrees
}

TEST(ModbusAngles, DirectionAndOffset) {
    AxisMap m = angle16(false, 65536);
    m.direction = -1;
    m.offset = 10.0;
    EXPECT_DOUBLE_EQ(decode(m, {0x4000}), -80.0);  // -90 + 10
    m.direction = 1;
    EXPECT_DOUBLE_EQ(decode(m, {0x8000}), -170.0);  // 180 + 10 = 190 -> -170
    m.offset = -10.0;
    EXPECT_DOUBLE_EQ(decode(m, {0x0000}), -10.0);
}

TEST(ModbusLinearAndRaw, ScaleAndOffset) {
    AxisMap h;
    h.axis = Axis::height;
    h.counts_per_unit = 1000.0;
    h.offset = 0.5;
    h.wrap = false;
    EXPECT_DOUBLE_EQ(decode(h, {1500}), 2.0);
    AxisMap y = with32(h, WordOrder::low_first);
    y.axis = Axis::y;
    y.is_signed = true;
    y.counts_per_unit = 100000.0;
    y.offset = 0.0;
    EXPECT_DOUBLE_EQ(decode(y, {0xFFFB, 0xFFFD}), -1.31077);
    y.direction = -1;
    EXPECT_DOUBLE_EQ(decode(y, {0xFFFB, 0xFFFD}), 1.31077);

    AxisMap z;
    z.axis = Axis::zoom;
    z.bits = 32;
    z.offset = -100.0;
    z.wrap = false;
    EXPECT_DOUBLE_EQ(decode(z, {0x0001, 0x0000}), 65436.0);
}

TEST(ModbusEncode, CountsFromValuesQuantiseWrapAndSaturate) {
    const AxisMap pan = angle16(false, 65536);
    EXPECT_EQ(counts_from_value(pan, 90.0), 16384);
    EXPECT_EQ(counts_from_value(pan, -90.0), 49152);  // an unsigned single-turn encoder: 270 degrees
    EXPECT_EQ(counts_from_value(pan, 450.0), 16384);
    // Half a count (0.00274658 degrees) rounds to the nearest count.
    EXPECT_EQ(counts_from_value(pan, 0.0027), 0);
    EXPECT_EQ(counts_from_value(pan, 0.0028), 1);
    // Just below 0: 65535.8 counts rounds up to a whole turn, which is 0.
    EXPECT_EQ(counts_from_value(pan, -0.001), 0);
    const AxisMap tilt = angle16(true, 36000);
    EXPECT_EQ(counts_from_value(tilt, -30.0), -3000);
    std::vector<std::uint16_t> w(1);
    words_from_counts(tilt, -3000, w);
    EXPECT_EQ(w[0], 0xF448);

    AxisMap h;
    h.axis = Axis::height;
    h.counts_per_unit = 1000.0;
    h.wrap = false;
    bool sat = false;
    EXPECT_EQ(counts_from_value(h, 1.5, &sat), 1500);
    EXPECT_FALSE(sat);
    EXPECT_EQ(counts_from_value(h, -1.0, &sat), 0);
    EXPECT_TRUE(sat);
    EXPECT_EQ(counts_from_value(h, 70.0, &sat), 65535);
    EXPECT_TRUE(sat);

    AxisMap y = with32(h, WordOrder::low_first);
    y.is_signed = true;
    y.counts_per_unit = 100000.0;
    EXPECT_EQ(counts_from_value(y, -1.31077), -131077);
    std::vector<std::uint16_t> w2(2);
    words_from_counts(y, -131077, w2);
    EXPECT_EQ(w2, (std::vector<std::uint16_t>{0xFFFB, 0xFFFD}));
    words_from_counts(with32(y, WordOrder::high_first), -131077, w2);
    EXPECT_EQ(w2, (std::vector<std::uint16_t>{0xFFFD, 0xFFFB}));
}

TEST(ModbusBlocks, ContiguousRegistersShareOneRequest) {
    std::vector<AxisMap> axes(5);
    axes[0] = with32(angle16(true, 4096), WordOrder::high_first);  // pan 0..1
    axes[0].address = 0;
    axes[1] = angle16(true, 36000);  // tilt 2
    axes[1].axis = Axis::tilt;
    axes[1].address = 2;
    axes[2].axis = Axis::zoom;  // zoom 3..4
    axes[2].bits = 32;
    axes[2].address = 3;
    axes[3] = angle16(true, 36000);  // roll 10
    axes[3].axis = Axis::roll;
    axes[3].address = 10;
    axes[4].axis = Axis::height;  // an input register
    axes[4].function = Function::input;
    axes[4].address = 0;
    EXPECT_EQ(plan_blocks(axes, 0),
              (std::vector<Block>{{Function::holding, 0, 5}, {Function::holding, 10, 1}, {Function::input, 0, 1}}));
    EXPECT_EQ(plan_blocks(axes, 5), (std::vector<Block>{{Function::holding, 0, 11}, {Function::input, 0, 1}}));
    EXPECT_EQ(plan_blocks(axes, 4),
              (std::vector<Block>{{Function::holding, 0, 5}, {Function::holding, 10, 1}, {Function::input, 0, 1}}));
}

TEST(ModbusBlocks, AtMost125RegistersPerRequest) {
    std::vector<AxisMap> axes(2);
    axes[0].address = 0;
    axes[1].axis = Axis::tilt;
    axes[1].address = 123;
    axes[1].bits = 32;  // 123..124: exactly 125 registers
    EXPECT_EQ(plan_blocks(axes, 200), (std::vector<Block>{{Function::holding, 0, 125}}));
    axes[1].address = 124;  // 124..125: 126
    EXPECT_EQ(plan_blocks(axes, 200), (std::vector<Block>{{Function::holding, 0, 1}, {Function::holding, 124, 2}}));
}

// ------------------------------------------------------------------------------------------------

config::Table root_of(const std::shared_ptr<config::Document>& doc) {
    return doc->root();
}

TEST(ModbusMapConfig, ReadsAxesWithDefaults) {
    auto doc = config::Document::parse_string(
        "[pan]\naddress = 0\nbits = 32\nword_order = \"low-first\"\nsigned = true\ncounts_per_rev = 1048576\n"
        "[tilt]\naddress = 2\ncounts_per_rev = 36000\nsigned = true\ndirection = -1\noffset_deg = 1.5\n"
        "[height]\naddress = 7\nfunction = \"input\"\ncounts_per_metre = 10000\noffset_m = 1.2\n"
        "[zoom]\naddress = 3\noffset_counts = -5\n",
        "map.toml");
    config::Table t = root_of(doc);
    const RegisterMap map = register_map_from(t, 0);
    t.finish();
    ASSERT_EQ(map.axes.size(), 4u);
    const AxisMap* pan = map.find(Axis::pan);
    ASSERT_NE(pan, nullptr);
    EXPECT_EQ(pan->bits, 32);
    EXPECT_EQ(pan->word_order, WordOrder::low_first);
    EXPECT_TRUE(pan->is_signed);
    EXPECT_TRUE(pan->wrap);
    EXPECT_EQ(pan->function, Function::holding);
    EXPECT_DOUBLE_EQ(pan->counts_per_unit, 1048576.0);
    const AxisMap* tilt = map.find(Axis::tilt);
    ASSERT_NE(tilt, nullptr);
    EXPECT_EQ(tilt->bits, 16);
    EXPECT_EQ(tilt->direction, -1);
    EXPECT_DOUBLE_EQ(tilt->offset, 1.5);
    const AxisMap* h = map.find(Axis::height);
    ASSERT_NE(h, nullptr);
    EXPECT_EQ(h->function, Function::input);
    EXPECT_FALSE(h->is_signed);
    EXPECT_DOUBLE_EQ(h->offset, 1.2);
    EXPECT_DOUBLE_EQ(map.find(Axis::zoom)->offset, -5.0);
    EXPECT_FALSE(map.has(Axis::roll));
    EXPECT_EQ(map.blocks, (std::vector<Block>{{Function::holding, 0, 4}, {Function::input, 7, 1}}));
}

std::string map_error(const std::string& text) {
    try {
        auto doc = config::Document::parse_string(text, "map.toml");
        config::Table t = doc->root();
        (void)register_map_from(t, 0);
        t.finish();
    } catch (const config::ConfigError& e) {
        return e.key + ": " + e.what_expected;
    }
    return "";
}

TEST(ModbusMapConfig, RejectsWhatCannotBeRead) {
    EXPECT_NE(map_error("speed = 1\n").find("at least one axis"), std::string::npos) << map_error("speed = 1\n");
    EXPECT_NE(map_error("x = 1\n").find("expected a table"), std::string::npos);  // x is an axis
    EXPECT_NE(map_error("[pan]\naddress = 0\n").find("counts_per_rev"), std::string::npos);
    EXPECT_NE(map_error("[height]\naddress = 0\n").find("counts_per_metre"), std::string::npos);
    EXPECT_NE(map_error("[pan]\ncounts_per_rev = 4096\n").find("address"), std::string::npos);
    EXPECT_NE(map_error("[pan]\naddress = 65536\ncounts_per_rev = 4096\n").find("address"), std::string::npos);
    EXPECT_NE(map_error("[pan]\naddress = 0\nbits = 24\ncounts_per_rev = 4096\n").find("bits"), std::string::npos);
    EXPECT_NE(map_error("[pan]\naddress = 0\nword_order = \"low-first\"\ncounts_per_rev = 4096\n").find("word_order"),
              std::string::npos);
    EXPECT_NE(
        map_error("[pan]\naddress = 0\nbits = 32\nword_order = \"middle\"\ncounts_per_rev = 4096\n").find("word_order"),
        std::string::npos);
    EXPECT_NE(map_error("[pan]\naddress = 65535\nbits = 32\ncounts_per_rev = 4096\n").find("two registers"),
              std::string::npos);
    EXPECT_NE(map_error("[pan]\naddress = 0\ncounts_per_rev = 0\n").find("counts_per_rev"), std::string::npos);
    EXPECT_NE(map_error("[pan]\naddress = 0\ncounts_per_rev = 4096\ndirection = 0\n").find("direction"),
              std::string::npos);
    EXPECT_NE(map_error("[pan]\naddress = 0\ncounts_per_rev = 4096\nfunction = \"coil\"\n").find("function"),
              std::string::npos);
    EXPECT_NE(map_error("[pan]\naddress = 0\ncounts_per_metre = 4096\n").find("counts_per_metre"), std::string::npos);
    EXPECT_NE(map_error("[zoom]\naddress = 0\nwrap = true\n").find("wrap"), std::string::npos);
    EXPECT_NE(map_error("[pan]\naddress = 0\ncounts_per_rev = 4096\nspeed = 3\n").find("speed"), std::string::npos);
    // Two axes on one register, and a 32-bit value running into the next axis.
    EXPECT_NE(map_error("[pan]\naddress = 4\ncounts_per_rev = 4096\n[tilt]\naddress = 4\ncounts_per_rev = 4096\n")
                  .find("pan's"),
              std::string::npos);
    EXPECT_NE(map_error("[pan]\naddress = 4\nbits = 32\ncounts_per_rev = 4096\n[tilt]\naddress = 5\n"
                        "counts_per_rev = 4096\n")
                  .find("pan's"),
              std::string::npos);
    // The same address in the other register table is fine.
    EXPECT_EQ(map_error("[pan]\naddress = 4\ncounts_per_rev = 4096\n[tilt]\naddress = 4\nfunction = \"input\"\n"
                        "counts_per_rev = 4096\n"),
              "");
}

TEST(ModbusDecodeAxes, OnlyAxesInsideTheResponse) {
    auto doc = config::Document::parse_string(
        "[pan]\naddress = 10\ncounts_per_rev = 65536\n[tilt]\naddress = 11\nsigned = true\ncounts_per_rev = 36000\n"
        "[roll]\naddress = 12\nbits = 32\nsigned = true\ncounts_per_rev = 36000\n"
        "[height]\naddress = 10\nfunction = \"input\"\ncounts_per_metre = 1000\n",
        "map.toml");
    config::Table t = doc->root();
    const RegisterMap map = register_map_from(t, 0);
    const std::vector<std::uint16_t> regs = {0x4000, 0xF448, 0xFFFF};  // 10, 11, 12: roll is cut off
    AxisValues v;
    EXPECT_EQ(decode_axes(map, Function::holding, 10, regs, v), 2u);
    EXPECT_DOUBLE_EQ(v.get(Axis::pan), 90.0);
    EXPECT_DOUBLE_EQ(v.get(Axis::tilt), -30.0);
    EXPECT_FALSE(v.has(Axis::roll));
    EXPECT_FALSE(v.has(Axis::height));  // an input register: not in a holding response
    // The same words as registers 11..13: pan lies before the start; tilt is 16384 hundredths;
    // roll is 0xF448FFFF = -196542465 counts = -5459 turns - 18465 counts: -184.65 -> 175.35.
    AxisValues w;
    EXPECT_EQ(decode_axes(map, Function::holding, 11, regs, w), 2u);
    EXPECT_FALSE(w.has(Axis::pan));
    EXPECT_DOUBLE_EQ(w.get(Axis::tilt), 163.84);
    EXPECT_NEAR(w.get(Axis::roll), 175.35, 1e-9);
    AxisValues in;
    EXPECT_EQ(decode_axes(map, Function::input, 10, regs, in), 1u);
    EXPECT_DOUBLE_EQ(in.get(Axis::height), 16.384);
}

// ------------------------------------------------------------------------------------------------

TEST(ModbusCrc, PublishedExamples) {
    EXPECT_EQ(crc16(bytes({0x11, 0x03, 0x00, 0x6B, 0x00, 0x03})), 0x8776);  // on the wire 76 87
    EXPECT_TRUE(crc_ok(bytes({0x11, 0x03, 0x00, 0x6B, 0x00, 0x03, 0x76, 0x87})));
    EXPECT_TRUE(crc_ok(bytes({0x11, 0x03, 0x06, 0xAE, 0x41, 0x56, 0x52, 0x43, 0x40, 0x49, 0xAD})));
    EXPECT_TRUE(crc_ok(bytes({0x01, 0x83, 0x02, 0xC0, 0xF1})));
    EXPECT_FALSE(crc_ok(bytes({0x01, 0x83, 0x02, 0xC0, 0xF0})));
    EXPECT_FALSE(crc_ok(bytes({0x01, 0x83, 0x02})));
    EXPECT_EQ(rtu_read_request(1, Function::holding, 0, 1), bytes({0x01, 0x03, 0x00, 0x00, 0x00, 0x01, 0x84, 0x0A}));
    EXPECT_EQ(rtu_read_request(1, Function::holding, 0, 2), bytes({0x01, 0x03, 0x00, 0x00, 0x00, 0x02, 0xC4, 0x0B}));
    EXPECT_EQ(rtu_read_request(1, Function::input, 16, 2), bytes({0x01, 0x04, 0x00, 0x10, 0x00, 0x02, 0x70, 0x0E}));
}

TEST(ModbusRtuScan, RequestResponseException) {
    const auto req = bytes({0x11, 0x03, 0x00, 0x6B, 0x00, 0x03, 0x76, 0x87});
    ScanResult r = scan_rtu(req, Direction::both, nullptr, false);
    ASSERT_EQ(r.status, ScanStatus::frame);
    EXPECT_EQ(r.frame.kind, FrameKind::request);
    EXPECT_EQ(r.frame.slave, 0x11);
    EXPECT_EQ(r.frame.function, 3);
    EXPECT_EQ(r.frame.address, 107);
    EXPECT_EQ(r.frame.count, 3);
    EXPECT_EQ(r.frame.length, 8u);

    const auto rsp = bytes({0x11, 0x03, 0x06, 0xAE, 0x41, 0x56, 0x52, 0x43, 0x40, 0x49, 0xAD});
    const PendingRequest pending{0x11, 3, 107, 3};
    for (const PendingRequest* p : {&pending, static_cast<const PendingRequest*>(nullptr)}) {
        r = scan_rtu(rsp, Direction::both, p, false);
        ASSERT_EQ(r.status, ScanStatus::frame);
        EXPECT_EQ(r.frame.kind, FrameKind::response);
        EXPECT_EQ(r.frame.length, 11u);
        EXPECT_EQ(r.frame.registers(), (std::vector<std::uint16_t>{0xAE41, 0x5652, 0x4340}));
    }
    const auto regs = response_registers(scan_rtu(rsp, Direction::both, &pending, false).frame, pending);
    ASSERT_TRUE(regs.has_value());
    EXPECT_EQ(regs->size(), 3u);
    EXPECT_FALSE(response_registers(r.frame, PendingRequest{0x11, 3, 107, 2}).has_value());  // count differs
    EXPECT_FALSE(response_registers(r.frame, PendingRequest{0x12, 3, 107, 3}).has_value());  // slave differs

    r = scan_rtu(bytes({0x01, 0x83, 0x02, 0xC0, 0xF1}), Direction::both, nullptr, false);
    ASSERT_EQ(r.status, ScanStatus::frame);
    EXPECT_EQ(r.frame.kind, FrameKind::exception);
    EXPECT_EQ(r.frame.function, 3);
    EXPECT_EQ(r.frame.exception_code, 2);
    EXPECT_EQ(exception_name(2), "illegal data address");

    // A server reads requests only: a response is no frame for it.
    EXPECT_EQ(scan_rtu(rsp, Direction::requests, nullptr, false).status, ScanStatus::no_frame);
}

TEST(ModbusRtuScan, WritesOfSeveralRegisters) {
    const auto req = bytes({0x01, 0x10, 0x00, 0x01, 0x00, 0x02, 0x04, 0x00, 0x0A, 0x01, 0x02, 0x92, 0x30});
    ScanResult r = scan_rtu(req, Direction::both, nullptr, false);
    ASSERT_EQ(r.status, ScanStatus::frame);
    EXPECT_EQ(r.frame.kind, FrameKind::request);
    EXPECT_EQ(r.frame.address, 1);
    EXPECT_EQ(r.frame.count, 2);
    EXPECT_EQ(r.frame.data.size(), 4u);
    EXPECT_EQ(r.frame.length, 13u);
    // The response (8 bytes) also reads as the start of a request of 1 + 22 + 2 bytes (its byte 6,
    // 0x10, would be the request's byte count): without context the scanner waits for those.
    const auto rsp = bytes({0x01, 0x10, 0x00, 0x01, 0x00, 0x02, 0x10, 0x08});
    EXPECT_EQ(scan_rtu(rsp, Direction::both, nullptr, false).status, ScanStatus::need_more);
    r = scan_rtu(rsp, Direction::both, nullptr, true);
    ASSERT_EQ(r.status, ScanStatus::frame);
    EXPECT_EQ(r.frame.kind, FrameKind::response);
    EXPECT_EQ(r.frame.length, 8u);
    // After the request, its response is tried first.
    const PendingRequest pending{1, 16, 1, 2};
    r = scan_rtu(rsp, Direction::both, &pending, false);
    ASSERT_EQ(r.status, ScanStatus::frame);
    EXPECT_EQ(r.frame.kind, FrameKind::response);
    EXPECT_EQ(r.frame.address, 1);
    EXPECT_EQ(r.frame.count, 2);
}

TEST(ModbusRtuScan, PartialCorruptAndImpossibleStarts) {
    const auto rsp = bytes({0x11, 0x03, 0x06, 0xAE, 0x41, 0x56, 0x52, 0x43, 0x40, 0x49, 0xAD});
    const PendingRequest pending{0x11, 3, 107, 3};
    // Cut short: wait for more, unless nothing more will come.
    const auto part = std::span<const std::uint8_t>(rsp).first(9);
    ScanResult r = scan_rtu(part, Direction::both, &pending, false);
    EXPECT_EQ(r.status, ScanStatus::need_more);
    EXPECT_EQ(r.candidate, 11u);
    EXPECT_EQ(scan_rtu(part, Direction::both, &pending, true).status, ScanStatus::no_frame);
    EXPECT_EQ(scan_rtu(std::span<const std::uint8_t>(rsp).first(1), Direction::both, nullptr, false).status,
              ScanStatus::need_more);
    // A wrong CRC: no frame; the longest framing that failed is reported.
    auto bad = rsp;
    bad.back() ^= 0x01;
    r = scan_rtu(bad, Direction::both, &pending, true);
    EXPECT_EQ(r.status, ScanStatus::no_frame);
    EXPECT_EQ(r.candidate, 11u);
    // Reserved slave addresses, unknown function codes, an odd register byte count.
    EXPECT_EQ(scan_rtu(bytes({0xF8, 0x03, 0x00, 0x00}), Direction::both, nullptr, false).status, ScanStatus::no_frame);
    EXPECT_EQ(scan_rtu(bytes({0x01, 0x2B, 0x00, 0x00}), Direction::both, nullptr, false).status, ScanStatus::no_frame);
    auto odd = bytes({0x01, 0x03, 0x03, 0x00, 0x00, 0x00});
    append_crc(odd);
    EXPECT_EQ(scan_rtu(odd, Direction::responses, nullptr, true).status, ScanStatus::no_frame);
    // Broadcast (0) is a request address, never a response's.
    auto broadcast = bytes({0x00, 0x06, 0x00, 0x01, 0x00, 0x03});
    append_crc(broadcast);
    EXPECT_EQ(scan_rtu(broadcast, Direction::requests, nullptr, false).status, ScanStatus::frame);
    EXPECT_EQ(scan_rtu(broadcast, Direction::responses, nullptr, false).status, ScanStatus::no_frame);
}

TEST(ModbusTcpAdu, RequestResponseAndRejects) {
    const auto req = bytes({0x00, 0x01, 0x00, 0x00, 0x00, 0x06, 0x01, 0x03, 0x00, 0x00, 0x00, 0x02});
    TcpResult r = parse_tcp_adu(req, Direction::both);
    ASSERT_EQ(r.reject, TcpReject::none);
    EXPECT_EQ(r.header.transaction, 1);
    EXPECT_EQ(r.header.unit, 1);
    EXPECT_EQ(r.frame.kind, FrameKind::request);
    EXPECT_EQ(r.frame.count, 2);
    const auto rsp = bytes({0x00, 0x01, 0x00, 0x00, 0x00, 0x07, 0x01, 0x03, 0x04, 0x40, 0x00, 0xF4, 0x48});
    r = parse_tcp_adu(rsp, Direction::both);
    ASSERT_EQ(r.reject, TcpReject::none);
    EXPECT_EQ(r.frame.kind, FrameKind::response);
    EXPECT_EQ(r.frame.registers(), (std::vector<std::uint16_t>{0x4000, 0xF448}));
    const auto exc = bytes({0x00, 0x02, 0x00, 0x00, 0x00, 0x03, 0x01, 0x83, 0x02});
    r = parse_tcp_adu(exc, Direction::both);
    ASSERT_EQ(r.reject, TcpReject::none);
    EXPECT_EQ(r.frame.kind, FrameKind::exception);
    EXPECT_EQ(r.frame.exception_code, 2);

    EXPECT_EQ(parse_tcp_adu(bytes({0x00, 0x01, 0x00, 0x00, 0x00, 0x02, 0x01}), Direction::both).reject,
              TcpReject::too_short);
    EXPECT_EQ(parse_tcp_adu(bytes({0x00, 0x01, 0x00, 0x00, 0x00, 0x06, 0x01, 0x03, 0x00, 0x00, 0x00, 0x02, 0x00}),
                            Direction::both)
                  .reject,
              TcpReject::wrong_length);
    EXPECT_EQ(
        parse_tcp_adu(bytes({0x00, 0x01, 0x00, 0x01, 0x00, 0x06, 0x01, 0x03, 0x00, 0x00, 0x00, 0x02}), Direction::both)
            .reject,
        TcpReject::bad_protocol);
    // A register response with an odd byte count is no PDU.
    EXPECT_EQ(parse_tcp_adu(bytes({0x00, 0x01, 0x00, 0x00, 0x00, 0x06, 0x01, 0x03, 0x03, 0x00, 0x00, 0x00}),
                            Direction::responses)
                  .reject,
              TcpReject::bad_pdu);
    EXPECT_EQ(tcp_reject_reason(TcpReject::bad_protocol), "bad protocol id");
}

}  // namespace
}  // namespace vset::drivers::modbus

namespace vset::drivers::modbus {
namespace {

// A write-multiple request whose byte count would make a frame past the 256-byte RTU limit is
// not a frame, even with a matching CRC (a fuzzer finding: 9 + 250 = 259 bytes).
TEST(ModbusScan, AWriteMultipleLongerThanTheRtuLimitIsNotAFrame) {
    for (std::uint8_t bc : {std::uint8_t{250}, std::uint8_t{247}}) {
        std::vector<std::uint8_t> frame = {1, 16, 0, 0, 0, static_cast<std::uint8_t>(bc / 2), bc};
        frame.resize(7 + bc, 0x03);
        append_crc(frame);
        const ScanResult r = scan_rtu(frame, Direction::requests, nullptr, true);
        EXPECT_NE(r.status, ScanStatus::frame) << int(bc);
    }
    // The largest legal one (123 registers, 246 bytes: 255 bytes on the wire) still is.
    std::vector<std::uint8_t> frame = {1, 16, 0, 0, 0, 123, 246};
    frame.resize(7 + 246, 0x03);
    append_crc(frame);
    const ScanResult r = scan_rtu(frame, Direction::requests, nullptr, true);
    ASSERT_EQ(r.status, ScanStatus::frame);
    EXPECT_EQ(r.frame.length, 255u);
}

}  // namespace
}  // namespace vset::drivers::modbus
