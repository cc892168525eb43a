#include "drivers/modbus_map.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

#include "config/reader.hpp"

namespace vset::drivers::modbus {

std::string_view axis_name(Axis a) {
    switch (a) {
        case Axis::pan:
            return "pan";
        case Axis::tilt:
            return "tilt";
        case Axis::roll:
            return "roll";
        case Axis::height:
            return "height";
        case Axis::x:
            return "x";
        case Axis::y:
            return "y";
        case Axis::zoom:
            return "zoom";
        case Axis::focus:
            return "focus";
    }
    return "?";
}

AxisKind axis_kind(Axis a) {
    switch (a) {
        case Axis::pan:
        case Axis::tilt:
        case Axis::roll:
            return AxisKind::angle;
        case Axis::height:
        case Axis::x:
        case Axis::y:
            return AxisKind::linear;
        case Axis::zoom:
        case Axis::focus:
            return AxisKind::raw;
    }
    return AxisKind::raw;
}

std::string_view axis_unit(Axis a) {
    switch (axis_kind(a)) {
        case AxisKind::angle:
            return "deg";
        case AxisKind::linear:
            return "m";
        case AxisKind::raw:
            return "";
    }
    return "";
}

std::int64_t AxisMap::min_count() const {
    if (!is_signed) {
        return 0;
    }
    return bits == 16 ? -32768 : -2147483648LL;
}

std::int64_t AxisMap::max_count() const {
    if (bits == 16) {
        return is_signed ? 32767 : 65535;
    }
    return is_signed ? 2147483647LL : 4294967295LL;
}

const AxisMap* RegisterMap::find(Axis a) const {
    for (const AxisMap& m : axes) {
        if (m.axis == a) {
            return &m;
        }
    }
    return nullptr;
}

std::vector<Block> plan_blocks(const std::vector<AxisMap>& axes, int max_gap) {
    std::vector<Block> blocks;
    for (const Function f : {Function::holding, Function::input}) {
        std::vector<const AxisMap*> mine;
        for (const AxisMap& m : axes) {
            if (m.function == f) {
                mine.push_back(&m);
            }
        }
        std::sort(mine.begin(), mine.end(), [](const AxisMap* a, const AxisMap* b) { return a->address < b->address; });
        bool open = false;
        int begin = 0;
        int end = 0;  // one past the block's last register
        for (const AxisMap* m : mine) {
            const int a = m->address;
            const int e = a + m->words();
            if (open && a <= end + max_gap && std::max(end, e) - begin <= kMaxReadRegisters) {
                end = std::max(end, e);
                continue;
            }
            if (open) {
                blocks.push_back({f, static_cast<std::uint16_t>(begin), static_cast<std::uint16_t>(end - begin)});
            }
            open = true;
            begin = a;
            end = e;
        }
        if (open) {
            blocks.push_back({f, static_cast<std::uint16_t>(begin), static_cast<std::uint16_t>(end - begin)});
        }
    }
    return blocks;
}

namespace {

constexpr double kMaxScale = 1e12;

AxisMap axis_from(config::Table& t, Axis axis) {
    AxisMap m;
    m.axis = axis;
    const AxisKind kind = axis_kind(axis);
    m.address = static_cast<std::uint16_t>(t.require_integer("address", 0, 65535));
    m.function = t.choice("function", "holding", {"holding", "input"}) == "input" ? Function::input : Function::holding;
    m.bits = static_cast<int>(t.integer("bits", 16, 16, 32));
    if (m.bits != 16 && m.bits != 32) {
        t.fail("bits", "expected 16 (one register) or 32 (two registers), got " + std::to_string(m.bits));
    }
    if (t.has("word_order")) {
        if (m.bits != 32) {
            t.fail("word_order", "applies to 32-bit values only (set bits = 32, or remove it)");
        }
        m.word_order = t.choice("word_order", "high-first", {"high-first", "low-first"}) == "low-first"
                           ? WordOrder::low_first
                           : WordOrder::high_first;
    }
    if (m.bits == 32 && m.address == 65535) {
        t.fail("address", "a 32-bit value needs two registers, but 65535 is the last address");
    }
    m.is_signed = t.boolean("signed", false);
    const auto misplaced = [&t, axis](std::string_view key, const char* which) {
        if (t.has(key)) {
            t.fail(key, std::string("does not apply to ") + std::string(axis_name(axis)) + " (" + which + ")");
        }
    };
    switch (kind) {
        case AxisKind::angle:
            misplaced("counts_per_metre", "an angle: give counts_per_rev");
            misplaced("offset_m", "an angle: give offset_deg");
            misplaced("offset_counts", "an angle: give offset_deg");
            m.counts_per_unit = t.require_number("counts_per_rev", 1.0, kMaxScale);
            m.wrap = t.boolean("wrap", true);
            m.offset = t.number("offset_deg", 0.0, -360.0, 360.0);
            break;
        case AxisKind::linear:
            misplaced("counts_per_rev", "a position: give counts_per_metre");
            misplaced("offset_deg", "a position: give offset_m");
            misplaced("offset_counts", "a position: give offset_m");
            misplaced("wrap", "a position");
            m.counts_per_unit = t.require_number("counts_per_metre", 1.0, kMaxScale);
            m.wrap = false;
            m.offset = t.number("offset_m", 0.0, -1000.0, 1000.0);
            break;
        case AxisKind::raw:
            misplaced("counts_per_rev", "raw lens counts: the lens table turns them into a field of view");
            misplaced("counts_per_metre", "raw lens counts");
            misplaced("offset_deg", "raw lens counts: give offset_counts");
            misplaced("offset_m", "raw lens counts: give offset_counts");
            misplaced("wrap", "raw lens counts");
            m.counts_per_unit = 1.0;
            m.wrap = false;
            m.offset = t.number("offset_counts", 0.0, -4294967296.0, 4294967296.0);
            break;
    }
    m.direction = static_cast<int>(t.integer("direction", 1, -1, 1));
    if (m.direction == 0) {
        t.fail("direction", "expected 1, or -1 for an encoder that counts the other way, got 0");
    }
    return m;
}

}  // namespace

RegisterMap register_map_from(config::Table& t, int max_gap) {
    RegisterMap map;
    for (const Axis a : kAllAxes) {
        auto sub = t.table(axis_name(a));
        if (!sub) {
            continue;
        }
        AxisMap m = axis_from(*sub, a);
        for (const AxisMap& other : map.axes) {
            const int a0 = m.address;
            const int a1 = a0 + m.words();
            const int b0 = other.address;
            const int b1 = b0 + other.words();
            if (other.function == m.function && a0 < b1 && b0 < a1) {
                sub->fail("address", "register " + std::to_string(a0) + (m.words() == 2 ? "+1" : "") + " is already " +
                                         std::string(axis_name(other.axis)) + "'s");
            }
        }
        sub->finish();
        map.axes.push_back(m);
    }
    if (map.axes.empty()) {
        t.fail("pan",
               "expected a register map: at least one axis table (pan, tilt, roll, height, x, y, zoom, focus), "
               "e.g. [source.pan] with address and counts_per_rev");
    }
    map.blocks = plan_blocks(map.axes, max_gap);
    return map;
}

std::int64_t counts_from_words(const AxisMap& m, std::span<const std::uint16_t> words) {
    if (m.bits == 16) {
        const std::uint16_t w = words[0];
        return m.is_signed ? static_cast<std::int64_t>(static_cast<std::int16_t>(w)) : static_cast<std::int64_t>(w);
    }
    const std::uint32_t hi = m.word_order == WordOrder::high_first ? words[0] : words[1];
    const std::uint32_t lo = m.word_order == WordOrder::high_first ? words[1] : words[0];
    const std::uint32_t u = hi << 16 | lo;
    return m.is_signed ? static_cast<std::int64_t>(static_cast<std::int32_t>(u)) : static_cast<std::int64_t>(u);
}

namespace {

// Into (-180, 180].
double wrap_half_turn(double deg) {
    deg = std::fmod(deg, 360.0);
    if (deg > 180.0) {
        deg -= 360.0;
    } else if (deg <= -180.0) {
        deg += 360.0;
    }
    return deg;
}

}  // namespace

double value_from_counts(const AxisMap& m, std::int64_t counts) {
    // |counts| < 2^33: exact in a double, and so is counts * 360.
    const double c = static_cast<double>(m.direction) * static_cast<double>(counts);
    switch (axis_kind(m.axis)) {
        case AxisKind::angle:
            if (m.wrap) {
                // fmod is exact: the count within one revolution, then scaled.
                return wrap_half_turn(std::fmod(c, m.counts_per_unit) * 360.0 / m.counts_per_unit + m.offset);
            }
            return c * 360.0 / m.counts_per_unit + m.offset;
        case AxisKind::linear:
            return c / m.counts_per_unit + m.offset;
        case AxisKind::raw:
            return c + m.offset;
    }
    return 0.0;
}

std::int64_t counts_from_value(const AxisMap& m, double value, bool* saturated) {
    bool sat = false;
    double c = 0.0;
    switch (axis_kind(m.axis)) {
        case AxisKind::angle:
            c = static_cast<double>(m.direction) * (value - m.offset) * m.counts_per_unit / 360.0;
            if (m.wrap && std::isfinite(c)) {
                c = std::fmod(c, m.counts_per_unit);
                if (m.is_signed) {
                    if (c > m.counts_per_unit / 2) {
                        c -= m.counts_per_unit;
                    } else if (c <= -m.counts_per_unit / 2) {
                        c += m.counts_per_unit;
                    }
                } else if (c < 0.0) {
                    c += m.counts_per_unit;
                }
            }
            break;
        case AxisKind::linear:
            c = static_cast<double>(m.direction) * (value - m.offset) * m.counts_per_unit;
            break;
        case AxisKind::raw:
            c = static_cast<double>(m.direction) * (value - m.offset);
            break;
    }
    std::int64_t n = 0;
    const auto lo = static_cast<double>(m.min_count());
    const auto hi = static_cast<double>(m.max_count());
    if (std::isnan(c)) {
        sat = true;
    } else {
        double r = std::round(c);
        if (m.wrap && !m.is_signed && r >= m.counts_per_unit) {
            r = std::round(r - m.counts_per_unit);  // rounded up to a whole revolution
        }
        if (r < lo) {
            r = lo;
            sat = true;
        } else if (r > hi) {
            r = hi;
            sat = true;
        }
        n = static_cast<std::int64_t>(r);
    }
    if (saturated != nullptr) {
        *saturated = sat;
    }
    return n;
}

void words_from_counts(const AxisMap& m, std::int64_t counts, std::span<std::uint16_t> out) {
    const auto u = static_cast<std::uint32_t>(static_cast<std::uint64_t>(counts) & 0xFFFFFFFFu);
    if (m.bits == 16) {
        out[0] = static_cast<std::uint16_t>(u & 0xFFFF);
        return;
    }
    const auto hi = static_cast<std::uint16_t>(u >> 16);
    const auto lo = static_cast<std::uint16_t>(u & 0xFFFF);
    out[0] = m.word_order == WordOrder::high_first ? hi : lo;
    out[1] = m.word_order == WordOrder::high_first ? lo : hi;
}

std::size_t decode_axes(const RegisterMap& map, Function function, std::uint16_t start,
                        std::span<const std::uint16_t> registers, AxisValues& out) {
    std::size_t n = 0;
    for (const AxisMap& m : map.axes) {
        if (m.function != function || m.address < start) {
            continue;
        }
        const std::size_t at = m.address - start;
        if (at + static_cast<std::size_t>(m.words()) > registers.size()) {
            continue;
        }
        out.set(m.axis, value_from_counts(m, counts_from_words(m, registers.subspan(at, m.words()))));
        ++n;
    }
    return n;
}

// ---------------------------------------------------------------------------------------------

std::uint16_t crc16(std::span<const std::uint8_t> bytes) {
    std::uint16_t crc = 0xFFFF;
    for (const std::uint8_t b : bytes) {
        crc ^= b;
        for (int i = 0; i < 8; ++i) {
            crc =
                (crc & 1) != 0 ? static_cast<std::uint16_t>((crc >> 1) ^ 0xA001) : static_cast<std::uint16_t>(crc >> 1);
        }
    }
    return crc;
}

bool crc_ok(std::span<const std::uint8_t> frame) {
    if (frame.size() < 4) {
        return false;
    }
    const std::uint16_t c = crc16(frame.first(frame.size() - 2));
    return frame[frame.size() - 2] == (c & 0xFF) && frame[frame.size() - 1] == (c >> 8);
}

void append_crc(std::vector<std::uint8_t>& frame) {
    const std::uint16_t c = crc16(frame);
    frame.push_back(static_cast<std::uint8_t>(c & 0xFF));
    frame.push_back(static_cast<std::uint8_t>(c >> 8));
}

std::string_view exception_name(std::uint8_t code) {
    switch (code) {
        case 1:
            return "illegal function";
        case 2:
            return "illegal data address";
        case 3:
            return "illegal data value";
        case 4:
            return "server device failure";
        case 5:
            return "acknowledge";
        case 6:
            return "server device busy";
        case 7:
            return "negative acknowledge";
        case 8:
            return "memory parity error";
        case 10:
            return "gateway path unavailable";
        case 11:
            return "gateway target device failed to respond";
        default:
            return "";
    }
}

std::vector<std::uint16_t> Frame::registers() const {
    std::vector<std::uint16_t> r(data.size() / 2);
    for (std::size_t i = 0; i < r.size(); ++i) {
        r[i] = static_cast<std::uint16_t>(data[2 * i] << 8 | data[2 * i + 1]);
    }
    return r;
}

namespace {

std::uint16_t be16(const std::uint8_t* p) {
    return static_cast<std::uint16_t>(p[0] << 8 | p[1]);
}

bool is_read(std::uint8_t f) {
    return f >= fc::kReadCoils && f <= fc::kReadInput;
}

bool is_register_read(std::uint8_t f) {
    return f == fc::kReadHolding || f == fc::kReadInput;
}

bool understood(std::uint8_t f) {
    return (f >= fc::kReadCoils && f <= fc::kWriteRegister) || f == fc::kWriteCoils || f == fc::kWriteRegisters;
}

// A read response's byte count is plausible: registers come in pairs.
bool byte_count_ok(std::uint8_t function, std::size_t bc) {
    if (bc == 0 || bc > 250) {
        return false;
    }
    return !is_register_read(function) || bc % 2 == 0;
}

// One way to read the bytes at hand as a PDU of a known kind. `pdu` holds what is available
// from the function code on; length 0: not known yet (the byte that gives it has not arrived).
struct Framing {
    FrameKind kind;
    std::size_t pdu_length;  // function code .. end of data
};

// The framings a PDU starting with `pdu` (at least the function code) may have, in the order to
// try them. Returns how many (0..2).
// `broadcast`: RTU slave address 0, which only requests use.
std::size_t framings(std::span<const std::uint8_t> pdu, Direction direction, bool prefer_response, bool broadcast,
                     std::array<Framing, 2>& out) {
    const std::uint8_t f = pdu[0];
    std::size_t n = 0;
    const bool want_req = direction != Direction::responses;
    const bool want_rsp = direction != Direction::requests && !broadcast;
    if ((f & fc::kExceptionBit) != 0) {
        if (want_rsp && (f & 0x7F) != 0) {
            out[n++] = {FrameKind::exception, 2};
        }
        return n;
    }
    if (!understood(f)) {
        return 0;
    }
    Framing req{FrameKind::request, 0};
    Framing rsp{FrameKind::response, 0};
    bool has_req = want_req;
    bool has_rsp = want_rsp;
    if (is_read(f)) {
        req.pdu_length = 5;
        if (pdu.size() >= 2) {
            if (byte_count_ok(f, pdu[1])) {
                rsp.pdu_length = 2 + static_cast<std::size_t>(pdu[1]);
            } else {
                has_rsp = false;
            }
        }
    } else if (f == fc::kWriteCoil || f == fc::kWriteRegister) {
        // The response echoes the request: one framing, called a request.
        req.pdu_length = 5;
        has_rsp = has_rsp && !has_req;
        rsp.pdu_length = 5;
    } else {  // multiple writes
        rsp.pdu_length = 5;
        if (pdu.size() >= 6) {
            // At most 1968 coils or 123 registers (246 bytes, registers in pairs): a longer
            // count would make a frame past the 256-byte RTU limit (found by the fuzzer).
            const std::size_t bc = pdu[5];
            if (bc == 0 || bc > 246 || (f == fc::kWriteRegisters && bc % 2 != 0)) {
                has_req = false;
            } else {
                req.pdu_length = 6 + bc;
            }
        }
    }
    if (prefer_response && has_rsp) {
        out[n++] = rsp;
        has_rsp = false;
    }
    if (has_req) {
        out[n++] = req;
    }
    if (has_rsp) {
        out[n++] = rsp;
    }
    return n;
}

// Fills a frame's fields from a complete PDU of a known framing.
Frame frame_from(std::uint8_t slave, std::span<const std::uint8_t> pdu, FrameKind kind) {
    Frame fr;
    fr.kind = kind;
    fr.slave = slave;
    fr.function = static_cast<std::uint8_t>(pdu[0] & 0x7F);
    switch (kind) {
        case FrameKind::exception:
            fr.exception_code = pdu[1];
            break;
        case FrameKind::request:
            fr.address = be16(&pdu[1]);
            fr.count = be16(&pdu[3]);
            if (fr.function == fc::kWriteCoils || fr.function == fc::kWriteRegisters) {
                fr.data = pdu.subspan(6);
            }
            break;
        case FrameKind::response:
            if (is_read(fr.function)) {
                fr.data = pdu.subspan(2);
            } else {
                fr.address = be16(&pdu[1]);
                fr.count = be16(&pdu[3]);
            }
            break;
    }
    return fr;
}

bool slave_ok(std::uint8_t slave, Direction direction) {
    // 0 is the broadcast address (requests only), 248..255 are reserved.
    if (slave > 247) {
        return false;
    }
    return slave != 0 || direction != Direction::responses;
}

}  // namespace

ScanResult scan_rtu(std::span<const std::uint8_t> bytes, Direction direction, const PendingRequest* pending,
                    bool at_end) {
    ScanResult r;
    if (bytes.empty()) {
        r.status = at_end ? ScanStatus::no_frame : ScanStatus::need_more;
        return r;
    }
    if (!slave_ok(bytes[0], direction)) {
        return r;
    }
    if (bytes.size() < 2) {
        r.status = at_end ? ScanStatus::no_frame : ScanStatus::need_more;
        return r;
    }
    const bool prefer_response = pending != nullptr && pending->slave == bytes[0] &&
                                 (pending->function == bytes[1] || pending->function == (bytes[1] & 0x7F));
    std::array<Framing, 2> options{};
    const std::size_t n = framings(bytes.subspan(1), direction, prefer_response, bytes[0] == 0, options);
    std::size_t longest_failed = 0;
    for (std::size_t i = 0; i < n; ++i) {
        const Framing& o = options[i];
        const std::size_t total = o.pdu_length == 0 ? 0 : 1 + o.pdu_length + 2;
        if (total == 0 || total > bytes.size()) {
            if (!at_end) {
                r.status = ScanStatus::need_more;
                r.candidate = total;
                return r;
            }
            continue;
        }
        const auto frame = bytes.first(total);
        if (!crc_ok(frame)) {
            longest_failed = std::max(longest_failed, total);
            continue;
        }
        r.status = ScanStatus::frame;
        r.frame = frame_from(bytes[0], frame.subspan(1, o.pdu_length), o.kind);
        r.frame.length = total;
        return r;
    }
    r.status = ScanStatus::no_frame;
    r.candidate = longest_failed;
    return r;
}

std::optional<std::vector<std::uint16_t>> response_registers(const Frame& frame, const PendingRequest& request) {
    if (frame.kind != FrameKind::response || !is_register_read(frame.function) || frame.slave != request.slave ||
        frame.function != request.function || frame.data.size() != 2u * request.count) {
        return std::nullopt;
    }
    return frame.registers();
}

std::vector<std::uint8_t> rtu_read_request(std::uint8_t slave, Function function, std::uint16_t address,
                                           std::uint16_t count) {
    std::vector<std::uint8_t> f = {slave,
                                   static_cast<std::uint8_t>(function),
                                   static_cast<std::uint8_t>(address >> 8),
                                   static_cast<std::uint8_t>(address & 0xFF),
                                   static_cast<std::uint8_t>(count >> 8),
                                   static_cast<std::uint8_t>(count & 0xFF)};
    append_crc(f);
    return f;
}

std::string_view tcp_reject_reason(TcpReject r) {
    switch (r) {
        case TcpReject::none:
            return "";
        case TcpReject::too_short:
            return "too short";
        case TcpReject::wrong_length:
            return "wrong length";
        case TcpReject::bad_protocol:
            return "bad protocol id";
        case TcpReject::bad_pdu:
            return "bad pdu";
    }
    return "";
}

TcpResult parse_tcp_adu(std::span<const std::uint8_t> adu, Direction direction) {
    TcpResult r;
    if (adu.size() < 8) {
        r.reject = TcpReject::too_short;
        return r;
    }
    r.header.transaction = be16(&adu[0]);
    r.header.protocol = be16(&adu[2]);
    r.header.length = be16(&adu[4]);
    r.header.unit = adu[6];
    if (r.header.protocol != 0) {
        r.reject = TcpReject::bad_protocol;
        return r;
    }
    if (r.header.length != adu.size() - 6) {
        r.reject = TcpReject::wrong_length;
        return r;
    }
    const auto pdu = adu.subspan(7);
    std::array<Framing, 2> options{};
    const std::size_t n = framings(pdu, direction, false, false, options);  // TCP unit 0 is an address
    for (std::size_t i = 0; i < n; ++i) {
        if (options[i].pdu_length == pdu.size()) {
            r.frame = frame_from(r.header.unit, pdu, options[i].kind);
            r.frame.length = adu.size();
            return r;
        }
    }
    r.reject = TcpReject::bad_pdu;
    return r;
}

}  // namespace vset::drivers::modbus
