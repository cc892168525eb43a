#include "drivers/slcan.hpp"

#include <cstdio>

namespace vset::drivers::slcan {
namespace {

int hex_value(char c) {
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'A' && c <= 'F') {
        return c - 'A' + 10;
    }
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    return -1;
}

// Parses `text` as hex; false when a character is not a hex digit.
bool parse_hex(std::string_view text, std::uint32_t& out) {
    std::uint32_t v = 0;
    for (const char c : text) {
        const int d = hex_value(c);
        if (d < 0) {
            return false;
        }
        v = v << 4 | static_cast<std::uint32_t>(d);
    }
    out = v;
    return true;
}

constexpr char kHexDigits[] = "0123456789ABCDEF";

void put_hex(std::string& s, std::uint32_t v, int digits) {
    for (int i = digits - 1; i >= 0; --i) {
        s.push_back(kHexDigits[(v >> (4 * i)) & 0xF]);
    }
}

Line rejected(Reject r) {
    Line l;
    l.kind = Line::Kind::reject;
    l.reject = r;
    return l;
}

bool is_frame_start(char c) {
    return c == 't' || c == 'T' || c == 'r' || c == 'R';
}

// A t/T/r/R line as a whole.
Line parse_frame(std::string_view s) {
    const char kind = s[0];
    const bool extended = kind == 'T' || kind == 'R';
    const bool remote = kind == 'r' || kind == 'R';
    const std::size_t id_digits = extended ? 8 : 3;
    if (s.size() < 1 + id_digits + 1) {
        return rejected(Reject::malformed);  // cut short before its length digit
    }
    Line l;
    l.kind = Line::Kind::frame;
    CanFrame& f = l.frame;
    f.extended = extended;
    f.remote = remote;
    std::uint32_t id = 0;
    if (!parse_hex(s.substr(1, id_digits), id)) {
        return rejected(Reject::bad_hex);
    }
    const int dlc = hex_value(s[1 + id_digits]);
    if (dlc < 0) {
        return rejected(Reject::bad_hex);
    }
    if (dlc > CanFrame::kMaxLength) {
        return rejected(Reject::wrong_length);
    }
    f.id = id;
    f.length = static_cast<std::uint8_t>(dlc);
    const std::size_t data_start = 2 + id_digits;
    const std::size_t data_digits = remote ? 0 : 2 * static_cast<std::size_t>(dlc);
    const std::size_t rest = s.size() - data_start;
    if (rest != data_digits && rest != data_digits + 4) {
        return rejected(Reject::wrong_length);
    }
    for (std::size_t i = 0; i < data_digits / 2; ++i) {
        std::uint32_t b = 0;
        if (!parse_hex(s.substr(data_start + 2 * i, 2), b)) {
            return rejected(Reject::bad_hex);
        }
        f.data[i] = static_cast<std::uint8_t>(b);
    }
    if (rest == data_digits + 4) {
        std::uint32_t ts = 0;
        if (!parse_hex(s.substr(data_start + data_digits, 4), ts)) {
            return rejected(Reject::bad_hex);
        }
        if (ts >= kTimestampModulus) {
            return rejected(Reject::bad_timestamp);
        }
        l.timestamp_ms = ts;
    }
    if (id > (extended ? CanFrame::kMaxExtendedId : CanFrame::kMaxBaseId)) {
        return rejected(Reject::bad_id);
    }
    return l;
}

bool printable(std::string_view s) {
    for (const char c : s) {
        if (c < 0x20 || c > 0x7E) {
            return false;
        }
    }
    return true;
}

Line parse_whole(std::string_view s) {
    Line l;
    if (s.empty()) {
        l.kind = Line::Kind::ok;
        return l;
    }
    if (is_frame_start(s[0])) {
        return parse_frame(s);
    }
    const char c = s[0];
    const std::string_view rest = s.substr(1);
    const auto simple = [&](Line::Kind k) {
        if (!rest.empty()) {
            return rejected(Reject::malformed);
        }
        l.kind = k;
        return l;
    };
    switch (c) {
        case 'z':
            return simple(Line::Kind::transmit_ok);
        case 'Z':
            if (rest.empty()) {
                l.kind = Line::Kind::transmit_ok;
                return l;
            }
            if (rest == "0" || rest == "1") {
                l.kind = Line::Kind::timestamps;
                l.value = rest[0] - '0';
                return l;
            }
            return rejected(Reject::malformed);
        case 'O':
            return simple(Line::Kind::open);
        case 'L':
            return simple(Line::Kind::listen_only);
        case 'C':
            return simple(Line::Kind::close);
        case 'S':
            if (rest.size() == 1 && rest[0] >= '0' && rest[0] <= '8') {
                l.kind = Line::Kind::bitrate;
                l.value = rest[0] - '0';
                return l;
            }
            return rejected(Reject::malformed);
        case 'F': {
            if (rest.empty()) {
                l.kind = Line::Kind::status_request;
                return l;
            }
            std::uint32_t v = 0;
            if (rest.size() != 2) {
                return rejected(Reject::malformed);
            }
            if (!parse_hex(rest, v)) {
                return rejected(Reject::bad_hex);
            }
            l.kind = Line::Kind::status;
            l.value = static_cast<int>(v);
            return l;
        }
        case 'V':
        case 'v':
            if (rest.empty() && c == 'V') {
                l.kind = Line::Kind::version_request;
                return l;
            }
            if (rest.size() != 4 || !printable(rest)) {
                return rejected(Reject::malformed);
            }
            l.kind = Line::Kind::version;
            l.text = std::string(rest);
            return l;
        case 'N':
            if (rest.empty()) {
                l.kind = Line::Kind::serial_request;
                return l;
            }
            if (rest.size() != 4 || !printable(rest)) {
                return rejected(Reject::malformed);
            }
            l.kind = Line::Kind::serial_number;
            l.text = std::string(rest);
            return l;
        default:
            return rejected(Reject::malformed);
    }
}

}  // namespace

int bitrate_code(int bits_per_second) {
    for (std::size_t i = 0; i < kBitrates.size(); ++i) {
        if (kBitrates[i] == bits_per_second) {
            return static_cast<int>(i);
        }
    }
    return -1;
}

std::string bitrate_command(int code) {
    std::string s = "S";
    s.push_back(static_cast<char>('0' + code));
    s.push_back('\r');
    return s;
}

std::string encode_frame(const CanFrame& f, std::optional<std::uint32_t> timestamp_ms) {
    std::string s;
    s.reserve(kMaxLineLength + 1);
    s.push_back(f.remote ? (f.extended ? 'R' : 'r') : (f.extended ? 'T' : 't'));
    put_hex(s, f.id, f.extended ? 8 : 3);
    s.push_back(kHexDigits[f.length & 0xF]);
    if (!f.remote) {
        for (std::size_t i = 0; i < f.length && i < CanFrame::kMaxLength; ++i) {
            put_hex(s, f.data[i], 2);
        }
    }
    if (timestamp_ms) {
        put_hex(s, *timestamp_ms % kTimestampModulus, 4);
    }
    s.push_back('\r');
    return s;
}

std::string_view reject_reason(Reject r) {
    switch (r) {
        case Reject::none:
            return "none";
        case Reject::malformed:
            return "malformed slcan line";
        case Reject::bad_hex:
            return "bad hex";
        case Reject::wrong_length:
            return "wrong length";
        case Reject::bad_id:
            return "bad id";
        case Reject::bad_timestamp:
            return "bad timestamp";
    }
    return "unknown";
}

Line parse_line(std::string_view line) {
    Line whole = parse_whole(line);
    if (whole.kind != Line::Kind::reject) {
        return whole;
    }
    // Garbage without a CR in front of a frame: the frame starts at one of the later t/T/r/R.
    for (std::size_t i = 1; i < line.size(); ++i) {
        if (!is_frame_start(line[i])) {
            continue;
        }
        Line tail = parse_frame(line.substr(i));
        if (tail.kind == Line::Kind::frame) {
            tail.garbage = i;
            return tail;
        }
    }
    return whole;
}

std::int64_t TimestampUnwrapper::unwrap(std::uint32_t ms) {
    ms %= kTimestampModulus;
    if (!have_) {
        have_ = true;
        total_ = ms;
    } else {
        total_ += (ms + kTimestampModulus - last_) % kTimestampModulus;
    }
    last_ = ms;
    return total_;
}

}  // namespace vset::drivers::slcan

namespace vset::drivers::candump {

std::string_view reject_reason(Reject r) {
    switch (r) {
        case Reject::none:
            return "none";
        case Reject::malformed:
            return "malformed candump line";
        case Reject::bad_hex:
            return "bad hex";
        case Reject::wrong_length:
            return "wrong length";
        case Reject::bad_id:
            return "bad id";
        case Reject::fd_frame:
            return "CAN FD frame";
    }
    return "unknown";
}

namespace {

bool all_digits(std::string_view s) {
    if (s.empty()) {
        return false;
    }
    for (const char c : s) {
        if (c < '0' || c > '9') {
            return false;
        }
    }
    return true;
}

int hexv(char c) {
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'A' && c <= 'F') {
        return c - 'A' + 10;
    }
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    return -1;
}

}  // namespace

Reject parse_line(std::string_view s, LogLine& out) {
    while (!s.empty() && (s.back() == '\r' || s.back() == ' ' || s.back() == '\t')) {
        s.remove_suffix(1);
    }
    // (seconds.microseconds)
    if (s.size() < 3 || s[0] != '(') {
        return Reject::malformed;
    }
    const std::size_t close = s.find(')');
    if (close == std::string_view::npos) {
        return Reject::malformed;
    }
    const std::string_view stamp = s.substr(1, close - 1);
    const std::size_t dot = stamp.find('.');
    if (dot == std::string_view::npos || !all_digits(stamp.substr(0, dot)) || !all_digits(stamp.substr(dot + 1)) ||
        dot > 12 || stamp.size() - dot - 1 > 9) {
        return Reject::malformed;
    }
    LogLine l;
    l.seconds = std::stoll(std::string(stamp.substr(0, dot)));
    const std::string_view frac = stamp.substr(dot + 1);
    std::int64_t us = std::stoll(std::string(frac));
    // candump writes 6 digits; scale other widths to microseconds.
    for (std::size_t i = frac.size(); i < 6; ++i) {
        us *= 10;
    }
    for (std::size_t i = 6; i < frac.size(); ++i) {
        us /= 10;
    }
    l.microseconds = us;
    std::string_view rest = s.substr(close + 1);
    if (rest.empty() || rest[0] != ' ') {
        return Reject::malformed;
    }
    while (!rest.empty() && rest[0] == ' ') {
        rest.remove_prefix(1);
    }
    const std::size_t space = rest.find(' ');
    if (space == std::string_view::npos || space == 0) {
        return Reject::malformed;
    }
    l.interface = std::string(rest.substr(0, space));
    std::string_view frame = rest.substr(space + 1);
    while (!frame.empty() && frame[0] == ' ') {
        frame.remove_prefix(1);
    }
    // asc2log and newer candump versions add a direction field: " R" (received) or " T".
    if (const std::size_t sp = frame.find(' '); sp != std::string_view::npos) {
        std::string_view extra = frame.substr(sp + 1);
        while (!extra.empty() && extra[0] == ' ') {
            extra.remove_prefix(1);
        }
        if (extra != "R" && extra != "T") {
            return Reject::malformed;
        }
        frame = frame.substr(0, sp);
    }
    const std::size_t hash = frame.find('#');
    if (hash == std::string_view::npos) {
        return Reject::malformed;
    }
    const std::string_view id_text = frame.substr(0, hash);
    if (id_text.size() != 3 && id_text.size() != 8) {
        return Reject::malformed;
    }
    std::uint32_t id = 0;
    for (const char c : id_text) {
        const int d = hexv(c);
        if (d < 0) {
            return Reject::bad_hex;
        }
        id = id << 4 | static_cast<std::uint32_t>(d);
    }
    CanFrame& f = l.frame;
    f.extended = id_text.size() == 8;
    if (id > (f.extended ? CanFrame::kMaxExtendedId : CanFrame::kMaxBaseId)) {
        return Reject::bad_id;
    }
    f.id = id;
    std::string_view data = frame.substr(hash + 1);
    if (!data.empty() && data[0] == '#') {
        return Reject::fd_frame;
    }
    if (!data.empty() && (data[0] == 'R' || data[0] == 'r')) {
        f.remote = true;
        data.remove_prefix(1);
        if (data.empty()) {
            f.length = 0;
        } else if (data.size() == 1 && data[0] >= '0' && data[0] <= '8') {
            f.length = static_cast<std::uint8_t>(data[0] - '0');
        } else {
            return data.size() == 1 && hexv(data[0]) >= 0 ? Reject::wrong_length : Reject::malformed;
        }
        out = std::move(l);
        return Reject::none;
    }
    // Data bytes, two hex digits each; can-utils also accepts '.' separators between bytes.
    std::size_t n = 0;
    std::size_t i = 0;
    while (i < data.size()) {
        if (data[i] == '.') {
            ++i;
            continue;
        }
        if (i + 1 >= data.size()) {
            return hexv(data[i]) < 0 ? Reject::bad_hex : Reject::wrong_length;  // an odd digit
        }
        const int hi = hexv(data[i]);
        const int lo = hexv(data[i + 1]);
        if (hi < 0 || lo < 0) {
            return Reject::bad_hex;
        }
        if (n >= CanFrame::kMaxLength) {
            return Reject::wrong_length;
        }
        f.data[n++] = static_cast<std::uint8_t>(hi << 4 | lo);
        i += 2;
    }
    f.length = static_cast<std::uint8_t>(n);
    out = std::move(l);
    return Reject::none;
}

std::string format_line(const LogLine& l) {
    char stamp[64];
    std::snprintf(stamp, sizeof stamp, "(%lld.%06lld) ", static_cast<long long>(l.seconds),
                  static_cast<long long>(l.microseconds));
    std::string s = stamp;
    s += l.interface;
    s.push_back(' ');
    const CanFrame& f = l.frame;
    char id[16];
    std::snprintf(id, sizeof id, f.extended ? "%08X#" : "%03X#", static_cast<unsigned>(f.id));
    s += id;
    if (f.remote) {
        s.push_back('R');
        if (f.length != 0) {  // can-utils writes a non-zero requested length after the R
            s.push_back(static_cast<char>('0' + f.length));
        }
        return s;
    }
    for (std::size_t i = 0; i < f.length; ++i) {
        char b[4];
        std::snprintf(b, sizeof b, "%02X", f.data[i]);
        s += b;
    }
    return s;
}

}  // namespace vset::drivers::candump
