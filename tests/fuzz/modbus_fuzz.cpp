// libFuzzer target: the Modbus RTU frame scanner, the TCP ADU parser and the register decoder
// (drivers/modbus_map.hpp).
//
// Scanner: the input is scanned as a capture is (every position, a frame or a skipped byte).
// Every frame it reports has a CRC-16 that an independent, table-driven CRC accepts, a slave
// address and a length that follow the Modbus framing rules for its kind and function, and lies
// inside the input; with the whole input at hand it never asks for more; and a frame found on a
// prefix of the input (as a live stream sees it) is the same frame on the whole input.
// TCP: the reject reason follows the documented order (length, protocol id, length field, PDU).
// Registers: counts lie in the register's range and go back to the same words; values are
// finite; wrapping angles lie in (-180, 180]; linear and raw values give back their count.
//
// A violated invariant is __builtin_trap(), so libFuzzer reports it as a crash with the input.
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>
#include <vector>

#include "drivers/modbus_map.hpp"

namespace mb = vset::drivers::modbus;

namespace {

void check(bool ok) {
    if (!ok) {
        __builtin_trap();
    }
}

// CRC-16/MODBUS by table (the bitwise loop is the one under test).
std::uint16_t table_crc(const std::uint8_t* p, std::size_t n) {
    static const std::array<std::uint16_t, 256> table = [] {
        std::array<std::uint16_t, 256> t{};
        for (unsigned i = 0; i < 256; ++i) {
            unsigned c = i;
            for (int k = 0; k < 8; ++k) {
                c = (c & 1) != 0 ? (c >> 1) ^ 0xA001 : c >> 1;
            }
            t[i] = static_cast<std::uint16_t>(c);
        }
        return t;
    }();
    unsigned crc = 0xFFFF;
    for (std::size_t i = 0; i < n; ++i) {
        crc = (crc >> 8) ^ table[(crc ^ p[i]) & 0xFF];
    }
    return static_cast<std::uint16_t>(crc);
}

// The length the framing rules give a frame of this kind that starts at p.
std::size_t rule_length(const mb::Frame& f, const std::uint8_t* p) {
    if (f.kind == mb::FrameKind::exception) {
        return 5;
    }
    const std::uint8_t fn = p[1];
    if (fn >= 1 && fn <= 4) {
        return f.kind == mb::FrameKind::request ? 8 : 5 + static_cast<std::size_t>(p[2]);
    }
    if (fn == 5 || fn == 6) {
        return 8;
    }
    return f.kind == mb::FrameKind::request ? 9 + static_cast<std::size_t>(p[6]) : 8;
}

void check_scanner(const std::uint8_t* data, std::size_t size, mb::Direction direction, bool use_pending) {
    std::size_t pos = 0;
    mb::PendingRequest pending{};
    bool have_pending = false;
    const auto whole = std::span<const std::uint8_t>(data, size);
    while (pos < size) {
        const auto rest = whole.subspan(pos);
        const mb::PendingRequest* p = use_pending && have_pending ? &pending : nullptr;
        const mb::ScanResult r = mb::scan_rtu(rest, direction, p, true);
        check(r.status != mb::ScanStatus::need_more);
        if (r.status == mb::ScanStatus::no_frame) {
            check(r.candidate <= rest.size());
            ++pos;
            continue;
        }
        const mb::Frame& f = r.frame;
        check(f.length >= 4 && f.length <= rest.size() && f.length <= 256);
        const std::uint16_t c = table_crc(rest.data(), f.length - 2);
        check(rest[f.length - 2] == (c & 0xFF) && rest[f.length - 1] == (c >> 8));
        check(f.slave == rest[0] && f.slave <= 247);
        check(f.slave != 0 || f.kind == mb::FrameKind::request);
        check(f.function == (rest[1] & 0x7F));
        check((f.kind == mb::FrameKind::exception) == ((rest[1] & 0x80) != 0));
        check(f.length == rule_length(f, rest.data()));
        if (direction == mb::Direction::requests) {
            check(f.kind == mb::FrameKind::request);
        }
        if (direction == mb::Direction::responses) {
            check(f.kind != mb::FrameKind::request);
        }
        if (f.kind == mb::FrameKind::response && (f.function == 3 || f.function == 4)) {
            check(f.data.size() == rest[2] && f.data.size() % 2 == 0 && !f.data.empty());
            check(f.data.data() == rest.data() + 3);
            const auto regs = f.registers();
            for (std::size_t i = 0; i < regs.size(); ++i) {
                check(regs[i] == (rest[3 + 2 * i] << 8 | rest[4 + 2 * i]));
            }
        }
        if (f.kind == mb::FrameKind::exception) {
            check(f.exception_code == rest[2]);
        }
        // A live stream sees prefixes: until it has seen enough it waits, and then it finds the
        // same frame; it never gives up on a frame the whole input holds.
        for (std::size_t cut = 1; cut <= rest.size(); cut += 1 + cut / 4) {
            const mb::ScanResult q = mb::scan_rtu(rest.first(cut), direction, p, false);
            check(q.status != mb::ScanStatus::no_frame);
            if (q.status == mb::ScanStatus::frame) {
                check(q.frame.length == f.length && q.frame.kind == f.kind && cut >= f.length);
                break;
            }
        }
        if (f.kind == mb::FrameKind::request) {
            pending = {f.slave, f.function, f.address, f.count};
            have_pending = true;
        } else {
            have_pending = false;
        }
        pos += f.length;
    }
}

void check_tcp(const std::uint8_t* data, std::size_t size) {
    const mb::TcpResult r = mb::parse_tcp_adu(std::span<const std::uint8_t>(data, size), mb::Direction::both);
    if (size < 8) {
        check(r.reject == mb::TcpReject::too_short);
        return;
    }
    if ((data[2] << 8 | data[3]) != 0) {
        check(r.reject == mb::TcpReject::bad_protocol);
        return;
    }
    if (static_cast<std::size_t>(data[4] << 8 | data[5]) != size - 6) {
        check(r.reject == mb::TcpReject::wrong_length);
        return;
    }
    check(r.reject == mb::TcpReject::none || r.reject == mb::TcpReject::bad_pdu);
    check(!mb::tcp_reject_reason(r.reject).empty() || r.reject == mb::TcpReject::none);
    if (r.reject == mb::TcpReject::none) {
        check(r.frame.length == size && r.frame.slave == data[6] && r.frame.function == (data[7] & 0x7F));
        check(r.header.transaction == (data[0] << 8 | data[1]));
    }
}

// An axis map and two register words from 16 bytes.
void check_registers(const std::uint8_t* data, std::size_t size) {
    if (size < 16) {
        return;
    }
    mb::AxisMap m;
    m.axis = mb::kAllAxes[data[0] % mb::kAxisCount];
    m.bits = (data[1] & 1) != 0 ? 32 : 16;
    m.word_order = (data[1] & 2) != 0 ? mb::WordOrder::low_first : mb::WordOrder::high_first;
    m.is_signed = (data[1] & 4) != 0;
    m.wrap = mb::axis_kind(m.axis) == mb::AxisKind::angle && (data[1] & 8) != 0;
    m.direction = (data[1] & 16) != 0 ? -1 : 1;
    std::uint32_t scale = 0;
    std::memcpy(&scale, data + 2, 4);
    m.counts_per_unit = mb::axis_kind(m.axis) == mb::AxisKind::raw ? 1.0 : 1.0 + static_cast<double>(scale % 100000000);
    std::int16_t offset = 0;
    std::memcpy(&offset, data + 6, 2);
    m.offset = static_cast<double>(offset) / 100.0;
    const std::uint16_t words[2] = {static_cast<std::uint16_t>(data[8] << 8 | data[9]),
                                    static_cast<std::uint16_t>(data[10] << 8 | data[11])};
    const std::int64_t counts = mb::counts_from_words(m, words);
    check(counts >= m.min_count() && counts <= m.max_count());
    std::uint16_t back[2] = {0, 0};
    mb::words_from_counts(m, counts, back);
    check(back[0] == words[0] && (m.bits == 16 || back[1] == words[1]));
    const double v = mb::value_from_counts(m, counts);
    check(std::isfinite(v));
    if (m.wrap) {
        check(v > -180.0 && v <= 180.0);
    }
    if (!m.wrap) {
        bool saturated = true;
        const std::int64_t again = mb::counts_from_value(m, v, &saturated);
        check(again == counts && !saturated);
    }
    // The simulator's encoder never leaves the register's range, whatever it is given.
    double any = 0.0;
    std::memcpy(&any, data + 8, 8);
    bool saturated = false;
    const std::int64_t c = mb::counts_from_value(m, any, &saturated);
    check(c >= m.min_count() && c <= m.max_count());
    if (std::isnan(any)) {
        check(saturated);
    }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    if (size == 0) {
        return 0;
    }
    const std::uint8_t mode = data[0];
    const auto direction = static_cast<mb::Direction>(mode % 3);
    check_scanner(data + 1, size - 1, direction, (mode & 4) != 0);
    check_tcp(data + 1, size - 1);
    check_registers(data + 1, size - 1);
    return 0;
}
