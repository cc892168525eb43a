// The Lawicel slcan codec and the candump log format, against lines written out by hand from
// the protocol reference, and against can-utils (log2asc / asc2log) as an independent reader and
// writer of the candump format.
#include "drivers/slcan.hpp"

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <regex>
#include <sstream>
#include <string>
#include <vector>

#include <unistd.h>

#include <gtest/gtest.h>

#include "tests/support/run_tool.hpp"

namespace vset::drivers {
namespace {

using test_support::have_tool;
using test_support::run;

using slcan::Line;

std::span<const std::uint8_t> bytes_of(std::string_view s) {
    return {reinterpret_cast<const std::uint8_t*>(s.data()), s.size()};
}

TEST(Slcan, Bitrates) {
    EXPECT_EQ(slcan::bitrate_code(10000), 0);
    EXPECT_EQ(slcan::bitrate_code(20000), 1);
    EXPECT_EQ(slcan::bitrate_code(50000), 2);
    EXPECT_EQ(slcan::bitrate_code(100000), 3);
    EXPECT_EQ(slcan::bitrate_code(125000), 4);
    EXPECT_EQ(slcan::bitrate_code(250000), 5);
    EXPECT_EQ(slcan::bitrate_code(500000), 6);
    EXPECT_EQ(slcan::bitrate_code(800000), 7);
    EXPECT_EQ(slcan::bitrate_code(1000000), 8);
    EXPECT_EQ(slcan::bitrate_code(83333), -1);
    EXPECT_EQ(slcan::bitrate_command(6), "S6\r");
    EXPECT_EQ(slcan::bitrate_command(0), "S0\r");
    EXPECT_EQ(slcan::kOpen, "O\r");
    EXPECT_EQ(slcan::kClose, "C\r");
    EXPECT_EQ(slcan::kListenOnly, "L\r");
    EXPECT_EQ(slcan::kTimestampsOn, "Z1\r");
}

TEST(Slcan, EncodesTheReferenceExample) {
    // protocols.md: TPDO1 from node 5 with position 0x00012345 is "t185445230100" + CR.
    const std::uint8_t pos[] = {0x45, 0x23, 0x01, 0x00};
    EXPECT_EQ(slcan::encode_frame(CanFrame::base(0x185, pos)), "t185445230100\r");
    EXPECT_EQ(slcan::encode_frame(CanFrame::base(0x185, pos), 0x1234), "t1854452301001234\r");
    EXPECT_EQ(slcan::encode_frame(CanFrame::base(0x185, pos), 60001), "t1854452301000001\r");  // wraps at 60000
    CanFrame ext;
    ext.id = 0x1ABCDEF0;
    ext.extended = true;
    ext.length = 2;
    ext.data[0] = 0xDE;
    ext.data[1] = 0xAD;
    EXPECT_EQ(slcan::encode_frame(ext), "T1ABCDEF02DEAD\r");
    CanFrame rtr;
    rtr.id = 0x705;
    rtr.remote = true;
    rtr.length = 1;
    EXPECT_EQ(slcan::encode_frame(rtr), "r7051\r");
    rtr.extended = true;
    EXPECT_EQ(slcan::encode_frame(rtr), "R000007051\r");
    EXPECT_EQ(slcan::encode_frame(CanFrame::base(0x080, {})), "t0800\r");
}

TEST(Slcan, ParsesFrames) {
    const Line l = slcan::parse_line("t185445230100");
    ASSERT_EQ(l.kind, Line::Kind::frame);
    EXPECT_EQ(l.frame.id, 0x185u);
    EXPECT_FALSE(l.frame.extended);
    EXPECT_FALSE(l.frame.remote);
    ASSERT_EQ(l.frame.length, 4);
    EXPECT_EQ(l.frame.data[0], 0x45);
    EXPECT_EQ(l.frame.data[1], 0x23);
    EXPECT_EQ(l.frame.data[2], 0x01);
    EXPECT_EQ(l.frame.data[3], 0x00);
    EXPECT_FALSE(l.timestamp_ms);
    EXPECT_EQ(l.garbage, 0u);

    const Line ts = slcan::parse_line("t1854452301001234");
    ASSERT_EQ(ts.kind, Line::Kind::frame);
    ASSERT_TRUE(ts.timestamp_ms);
    EXPECT_EQ(*ts.timestamp_ms, 0x1234u);
    const Line last = slcan::parse_line("t0800EA5F");  // SYNC, the last timestamp before the wrap
    ASSERT_EQ(last.kind, Line::Kind::frame);
    EXPECT_EQ(last.frame.length, 0);
    EXPECT_EQ(*last.timestamp_ms, 59999u);
    const Line lower = slcan::parse_line("t7ff8aabbccddeeff0011");  // lower-case hex is accepted
    ASSERT_EQ(lower.kind, Line::Kind::frame);
    EXPECT_EQ(lower.frame.id, 0x7FFu);
    EXPECT_EQ(lower.frame.data[7], 0x11);

    const Line ext = slcan::parse_line("T1ABCDEF02DEAD");
    ASSERT_EQ(ext.kind, Line::Kind::frame);
    EXPECT_TRUE(ext.frame.extended);
    EXPECT_EQ(ext.frame.id, 0x1ABCDEF0u);
    EXPECT_EQ(ext.frame.length, 2);
    EXPECT_EQ(ext.frame.data[1], 0xAD);

    const Line r = slcan::parse_line("r7058");
    ASSERT_EQ(r.kind, Line::Kind::frame);
    EXPECT_TRUE(r.frame.remote);
    EXPECT_EQ(r.frame.length, 8);
    EXPECT_TRUE(r.frame.payload().empty());
    const Line rt = slcan::parse_line("R1FFFFFFF00001");
    ASSERT_EQ(rt.kind, Line::Kind::frame);
    EXPECT_TRUE(rt.frame.remote && rt.frame.extended);
    EXPECT_EQ(rt.frame.id, 0x1FFFFFFFu);
    EXPECT_EQ(*rt.timestamp_ms, 1u);
}

TEST(Slcan, RejectsByReason) {
    const auto reject = [](std::string_view s) {
        const Line l = slcan::parse_line(s);
        EXPECT_EQ(l.kind, Line::Kind::reject) << s;
        return l.reject;
    };
    EXPECT_EQ(reject("t18G445230100"), slcan::Reject::bad_hex);         // id digit
    EXPECT_EQ(reject("t185X45230100"), slcan::Reject::bad_hex);         // length digit
    EXPECT_EQ(reject("t18544523010Z"), slcan::Reject::bad_hex);         // data digit
    EXPECT_EQ(reject("t18544523010012G4"), slcan::Reject::bad_hex);     // timestamp digit
    EXPECT_EQ(reject("t1859"), slcan::Reject::wrong_length);            // DLC 9
    EXPECT_EQ(reject("t185F"), slcan::Reject::wrong_length);            // a CAN FD length code
    EXPECT_EQ(reject("t1854452301"), slcan::Reject::wrong_length);      // 3 of 4 bytes
    EXPECT_EQ(reject("t18544523010"), slcan::Reject::wrong_length);     // an odd digit
    EXPECT_EQ(reject("t185445230100AB"), slcan::Reject::wrong_length);  // 2 digits too many
    EXPECT_EQ(reject("r1852AABBCC"), slcan::Reject::wrong_length);      // data in a remote frame
    EXPECT_EQ(reject("t8000"), slcan::Reject::bad_id);                  // 11 bits hold at most 0x7FF
    EXPECT_EQ(reject("T200000000"), slcan::Reject::bad_id);             // 29 bits at most 0x1FFFFFFF
    EXPECT_EQ(reject("t0800EA60"), slcan::Reject::bad_timestamp);       // 60000 does not exist
    EXPECT_EQ(reject("t18"), slcan::Reject::malformed);                 // cut before the length
    EXPECT_EQ(reject("T1234"), slcan::Reject::malformed);
    EXPECT_EQ(reject("x185"), slcan::Reject::malformed);
    EXPECT_EQ(reject("d1854"), slcan::Reject::malformed);  // CAN FD frames are not supported
    EXPECT_EQ(reject("S9"), slcan::Reject::malformed);
    EXPECT_EQ(reject("Z2"), slcan::Reject::malformed);
    EXPECT_EQ(reject("Ox"), slcan::Reject::malformed);
    EXPECT_EQ(reject("FGG"), slcan::Reject::bad_hex);
    EXPECT_EQ(reject("F123"), slcan::Reject::malformed);
    EXPECT_EQ(reject(std::string_view("t1\x01"
                                      "50",
                                      5)),
              slcan::Reject::bad_hex);
    EXPECT_EQ(slcan::reject_reason(slcan::Reject::malformed), "malformed slcan line");
    EXPECT_EQ(slcan::reject_reason(slcan::Reject::bad_hex), "bad hex");
    EXPECT_EQ(slcan::reject_reason(slcan::Reject::wrong_length), "wrong length");
}

TEST(Slcan, RepliesAndCommands) {
    EXPECT_EQ(slcan::parse_line("").kind, Line::Kind::ok);
    EXPECT_EQ(slcan::parse_line("z").kind, Line::Kind::transmit_ok);
    EXPECT_EQ(slcan::parse_line("Z").kind, Line::Kind::transmit_ok);
    const Line z1 = slcan::parse_line("Z1");
    EXPECT_EQ(z1.kind, Line::Kind::timestamps);
    EXPECT_EQ(z1.value, 1);
    EXPECT_EQ(slcan::parse_line("Z0").value, 0);
    const Line s6 = slcan::parse_line("S6");
    EXPECT_EQ(s6.kind, Line::Kind::bitrate);
    EXPECT_EQ(s6.value, 6);
    EXPECT_EQ(slcan::parse_line("O").kind, Line::Kind::open);
    EXPECT_EQ(slcan::parse_line("L").kind, Line::Kind::listen_only);
    EXPECT_EQ(slcan::parse_line("C").kind, Line::Kind::close);
    EXPECT_EQ(slcan::parse_line("F").kind, Line::Kind::status_request);
    const Line f = slcan::parse_line("FA0");
    EXPECT_EQ(f.kind, Line::Kind::status);
    EXPECT_EQ(f.value, 0xA0);
    EXPECT_EQ(slcan::parse_line("V").kind, Line::Kind::version_request);
    const Line v = slcan::parse_line("V1013");
    EXPECT_EQ(v.kind, Line::Kind::version);
    EXPECT_EQ(v.text, "1013");
    EXPECT_EQ(slcan::parse_line("NA123").text, "A123");
}

TEST(Slcan, FindsAFrameBehindGarbage) {
    // Garbage bytes without a CR run into the next line; the frame at its end is still found.
    const Line l = slcan::parse_line("\x55\xAA\x13t185445230100");
    ASSERT_EQ(l.kind, Line::Kind::frame);
    EXPECT_EQ(l.garbage, 3u);
    EXPECT_EQ(l.frame.id, 0x185u);
    // Garbage that itself contains a frame start: the first candidate fails, the real one is found.
    const Line l2 = slcan::parse_line("t#!tZZt7050");
    ASSERT_EQ(l2.kind, Line::Kind::frame);
    EXPECT_EQ(l2.garbage, 6u);
    EXPECT_EQ(l2.frame.id, 0x705u);
    // Nothing valid at the end: the whole line is rejected for what its start is.
    EXPECT_EQ(slcan::parse_line("\x55t18").kind, Line::Kind::reject);
}

struct Tok {
    slcan::SlcanSplitter::Token::Kind kind;
    std::string text;
    std::uint64_t offset;
    std::size_t length;
    bool operator==(const Tok&) const = default;
};

std::vector<Tok> split(slcan::SlcanSplitter& s, std::string_view bytes) {
    std::vector<Tok> out;
    s.feed(bytes_of(bytes), [&](const slcan::SlcanSplitter::Token& t) {
        out.push_back({t.kind, std::string(t.text), t.offset, t.length});
    });
    return out;
}

using TK = slcan::SlcanSplitter::Token::Kind;

TEST(SlcanSplitter, LinesBelsAndOffsets) {
    slcan::SlcanSplitter s;
    const auto t = split(s, "t1850\rt1851AA\r\a\r");
    ASSERT_EQ(t.size(), 4u);
    EXPECT_EQ(t[0], (Tok{TK::line, "t1850", 0, 6}));
    EXPECT_EQ(t[1], (Tok{TK::line, "t1851AA", 6, 8}));
    EXPECT_EQ(t[2], (Tok{TK::bel, "", 14, 1}));
    EXPECT_EQ(t[3], (Tok{TK::line, "", 15, 1}));  // a CR alone: OK
}

TEST(SlcanSplitter, LinesAcrossFeedsAndCrLf) {
    slcan::SlcanSplitter s;
    EXPECT_TRUE(split(s, "t1854452").empty());
    EXPECT_EQ(s.pending(), 8u);
    const auto t = split(s, "30100\r\nt0800\r");
    ASSERT_EQ(t.size(), 2u);
    EXPECT_EQ(t[0], (Tok{TK::line, "t185445230100", 0, 14}));
    EXPECT_EQ(t[1], (Tok{TK::line, "t0800", 15, 6}));  // the LF after the CR is skipped
}

TEST(SlcanSplitter, BelEndsAPartialLine) {
    slcan::SlcanSplitter s;
    const auto t = split(s, "t18\a");
    ASSERT_EQ(t.size(), 2u);
    EXPECT_EQ(t[0], (Tok{TK::line, "t18", 0, 3}));
    EXPECT_EQ(t[1], (Tok{TK::bel, "", 3, 1}));
}

TEST(SlcanSplitter, OverlongRunIsOneTokenAndResyncs) {
    slcan::SlcanSplitter s;
    const std::string junk(100, 'x');
    const auto t = split(s, junk + "\rt0800\r");
    ASSERT_EQ(t.size(), 2u);
    EXPECT_EQ(t[0].kind, TK::overlong);
    EXPECT_EQ(t[0].offset, 0u);
    EXPECT_EQ(t[1], (Tok{TK::line, "t0800", 101, 6}));
}

TEST(SlcanTimestamps, UnwrapAcrossTheWrap) {
    slcan::TimestampUnwrapper u;
    EXPECT_EQ(u.unwrap(59990), 59990);
    EXPECT_EQ(u.unwrap(59999), 59999);
    EXPECT_EQ(u.unwrap(5), 60005);  // 0xEA5F -> 0: six ms later
    EXPECT_EQ(u.unwrap(10), 60010);
    EXPECT_EQ(u.unwrap(10), 60010);
    u.reset();
    EXPECT_EQ(u.unwrap(7), 7);
}

// ---- candump -L ----

TEST(Candump, ParsesLogLines) {
    candump::LogLine l;
    ASSERT_EQ(candump::parse_line("(1436509052.249713) can0 185#45230100", l), candump::Reject::none);
    EXPECT_EQ(l.seconds, 1436509052);
    EXPECT_EQ(l.microseconds, 249713);
    EXPECT_EQ(l.interface, "can0");
    EXPECT_EQ(l.frame.id, 0x185u);
    EXPECT_EQ(l.frame.length, 4);
    EXPECT_EQ(l.frame.data[0], 0x45);

    ASSERT_EQ(candump::parse_line("(0.000001) vcan0 12345678#", l), candump::Reject::none);
    EXPECT_TRUE(l.frame.extended);
    EXPECT_EQ(l.frame.id, 0x12345678u);
    EXPECT_EQ(l.frame.length, 0);
    ASSERT_EQ(candump::parse_line("(12.5) slcan0 705#R", l), candump::Reject::none);
    EXPECT_EQ(l.microseconds, 500000);
    EXPECT_TRUE(l.frame.remote);
    EXPECT_EQ(l.frame.length, 0);
    ASSERT_EQ(candump::parse_line("(12.500000) can0 705#R1", l), candump::Reject::none);
    EXPECT_EQ(l.frame.length, 1);
    ASSERT_EQ(candump::parse_line("(1.000000) can0 080#\r", l), candump::Reject::none);
    EXPECT_EQ(l.frame.id, 0x80u);
    ASSERT_EQ(candump::parse_line("(1.000000) can0 601#2B.00.62.00.0A.00.00.00", l), candump::Reject::none);
    EXPECT_EQ(l.frame.length, 8);
    EXPECT_EQ(l.frame.data[4], 0x0A);
    ASSERT_EQ(candump::parse_line("(1.000000) can0 185#45230100 R", l), candump::Reject::none);  // asc2log
    EXPECT_EQ(l.frame.length, 4);

    EXPECT_EQ(candump::parse_line("(1.0) can0 123##1AA", l), candump::Reject::fd_frame);
    EXPECT_EQ(candump::parse_line("(1.0) can0 12#00", l), candump::Reject::malformed);
    EXPECT_EQ(candump::parse_line("(1.0) can0 800#00", l), candump::Reject::bad_id);
    EXPECT_EQ(candump::parse_line("(1.0) can0 123#0G", l), candump::Reject::bad_hex);
    EXPECT_EQ(candump::parse_line("(1.0) can0 123#010203040506070809", l), candump::Reject::wrong_length);
    EXPECT_EQ(candump::parse_line("(1.0) can0 123#012", l), candump::Reject::wrong_length);
    EXPECT_EQ(candump::parse_line("(1.0) can0 123#R9", l), candump::Reject::wrong_length);
    EXPECT_EQ(candump::parse_line("1.0 can0 123#00", l), candump::Reject::malformed);
    EXPECT_EQ(candump::parse_line("(1.0) can0", l), candump::Reject::malformed);
    EXPECT_EQ(candump::parse_line("(1.0) can0 123#00 X", l), candump::Reject::malformed);
    EXPECT_EQ(candump::parse_line("(a.b) can0 123#00", l), candump::Reject::malformed);
    EXPECT_EQ(candump::parse_line("", l), candump::Reject::malformed);
}

TEST(Candump, FormatsLikeCandump) {
    candump::LogLine l;
    l.seconds = 1436509052;
    l.microseconds = 9713;
    l.interface = "can0";
    const std::uint8_t pos[] = {0x45, 0x23, 0x01, 0x00};
    l.frame = CanFrame::base(0x185, pos);
    EXPECT_EQ(candump::format_line(l), "(1436509052.009713) can0 185#45230100");
    l.frame.extended = true;
    l.frame.id = 0xABC;
    EXPECT_EQ(candump::format_line(l), "(1436509052.009713) can0 00000ABC#45230100");
    l.frame = CanFrame{};
    l.frame.id = 0x705;
    l.frame.remote = true;
    EXPECT_EQ(candump::format_line(l), "(1436509052.009713) can0 705#R");
    l.frame.length = 3;
    EXPECT_EQ(candump::format_line(l), "(1436509052.009713) can0 705#R3");
}

std::vector<CanFrame> sample_frames() {
    std::vector<CanFrame> f;
    const std::uint8_t pos[] = {0x45, 0x23, 0x01, 0x00};
    f.push_back(CanFrame::base(0x185, pos));
    const std::uint8_t nmt[] = {0x01, 0x05};
    f.push_back(CanFrame::base(0x000, nmt));
    const std::uint8_t sdo[] = {0x2B, 0x00, 0x62, 0x00, 0x0A, 0x00, 0x00, 0x00};
    f.push_back(CanFrame::base(0x605, sdo));
    f.push_back(CanFrame::base(0x080, {}));
    CanFrame ext;
    ext.id = 0x1ABCDEF0;
    ext.extended = true;
    ext.length = 3;
    ext.data = {0xFF, 0x00, 0x7F};
    f.push_back(ext);
    CanFrame rtr;
    rtr.id = 0x705;
    rtr.remote = true;
    rtr.length = 1;
    f.push_back(rtr);
    return f;
}

// can-utils' log2asc reads our candump lines: every frame comes out with the same id, format,
// length and bytes in Vector's ASC format.
TEST(CandumpCrossCheck, Log2ascReadsOurLines) {
    if (!have_tool("log2asc")) {
        GTEST_SKIP() << "log2asc (can-utils) not installed";
    }
    const auto dir = std::filesystem::temp_directory_path() / ("vset-candump-" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir);
    const auto log = dir / "frames.log";
    const std::vector<CanFrame> frames = sample_frames();
    {
        std::ofstream o(log);
        for (std::size_t i = 0; i < frames.size(); ++i) {
            candump::LogLine l;
            l.seconds = 1000;
            l.microseconds = static_cast<std::int64_t>(i) * 10000;
            l.interface = "can0";
            l.frame = frames[i];
            o << candump::format_line(l) << "\n";
        }
    }
    bool ok = false;
    const std::string asc = run("log2asc -I " + log.string() + " can0", ok);
    std::filesystem::remove_all(dir);
    ASSERT_TRUE(ok) << asc;
    // "   0.010000 1  000             Rx   d 2 01 05" / "... 1ABCDEF0x  Rx   d 3 FF 00 7F" / "r 1"
    const std::regex row(R"(^\s*([0-9.]+)\s+1\s+([0-9A-F]+)(x?)\s+Rx\s+([dr])\s+(\d)((?:\s+[0-9A-F]{2})*)\s*$)");
    std::istringstream in(asc);
    std::string line;
    std::size_t n = 0;
    while (std::getline(in, line)) {
        std::smatch m;
        if (!std::regex_match(line, m, row)) {
            continue;  // header lines
        }
        ASSERT_LT(n, frames.size()) << line;
        const CanFrame& f = frames[n];
        EXPECT_EQ(std::stoul(m[2].str(), nullptr, 16), f.id) << line;
        EXPECT_EQ(m[3].str() == "x", f.extended) << line;
        EXPECT_EQ(m[4].str() == "r", f.remote) << line;
        EXPECT_EQ(std::stoi(m[5].str()), f.length) << line;
        std::istringstream data(m[6].str());
        std::string b;
        std::size_t k = 0;
        while (data >> b) {
            ASSERT_LT(k, 8u);
            EXPECT_EQ(std::stoul(b, nullptr, 16), f.data[k]) << line << " byte " << k;
            ++k;
        }
        EXPECT_EQ(k, f.remote ? 0u : f.length) << line;
        ++n;
    }
    EXPECT_EQ(n, frames.size()) << asc;
}

// can-utils' asc2log writes candump lines from a Vector ASC log written here by hand; we read
// them back as the frames the ASC lines say.
TEST(CandumpCrossCheck, WeReadAsc2logLines) {
    if (!have_tool("asc2log")) {
        GTEST_SKIP() << "asc2log (can-utils) not installed";
    }
    const auto dir = std::filesystem::temp_directory_path() / ("vset-asc-" + std::to_string(::getpid()));
    std::filesystem::create_directories(dir);
    const auto asc = dir / "frames.asc";
    {
        std::ofstream o(asc);
        o << "date Fri Jul 10 06:17:32 2015\n"
             "base hex  timestamps absolute\n"
             "no internal events logged\n"
             "   0.000000 1  185             Rx   d 4 45 23 01 00\n"
             "   0.010000 1  000             Rx   d 2 01 05\n"
             "   0.020000 1  1ABCDEF0x       Rx   d 3 FF 00 7F\n"
             "   0.030000 1  705             Rx   r 1\n"
             "   0.040000 1  080             Rx   d 0\n";
    }
    bool ok = false;
    const std::string out = run("asc2log -I " + asc.string() + " 2>/dev/null", ok);
    std::filesystem::remove_all(dir);
    ASSERT_TRUE(ok) << out;
    std::vector<candump::LogLine> got;
    std::istringstream in(out);
    std::string line;
    while (std::getline(in, line)) {
        candump::LogLine l;
        ASSERT_EQ(candump::parse_line(line, l), candump::Reject::none) << line;
        got.push_back(l);
    }
    ASSERT_EQ(got.size(), 5u) << out;
    EXPECT_EQ(got[0].frame.id, 0x185u);
    EXPECT_EQ(got[0].frame.length, 4);
    EXPECT_EQ(got[0].frame.data[0], 0x45);
    EXPECT_EQ(got[0].frame.data[2], 0x01);
    EXPECT_EQ(got[1].frame.id, 0x000u);
    EXPECT_EQ(got[1].frame.data[0], 0x01);
    EXPECT_EQ(got[1].frame.data[1], 0x05);
    EXPECT_TRUE(got[2].frame.extended);
    EXPECT_EQ(got[2].frame.id, 0x1ABCDEF0u);
    EXPECT_EQ(got[2].frame.data[2], 0x7F);
    EXPECT_TRUE(got[3].frame.remote);
    EXPECT_EQ(got[3].frame.id, 0x705u);
    EXPECT_EQ(got[4].frame.id, 0x080u);
    EXPECT_EQ(got[4].frame.length, 0);
    // The time stamps keep their 10 ms spacing.
    const auto us = [](const candump::LogLine& l) { return l.seconds * 1'000'000 + l.microseconds; };
    EXPECT_EQ(us(got[1]) - us(got[0]), 10000);
    EXPECT_EQ(us(got[4]) - us(got[0]), 40000);
    EXPECT_EQ(got[0].interface.empty(), false);
}

}  // namespace
}  // namespace vset::drivers
