// libFuzzer target: the slcan (Lawicel) and candump codecs (drivers/slcan.hpp) and the CANopen
// codec (drivers/cia406.hpp).
//
// slcan: any line parses without a crash; a frame is valid (id and length in range), and
// encoding it again (upper-case hex, its timestamp) gives back the line it was read from, letter
// case aside, after the garbage the parser reports skipping: the parser is lossless. A byte
// stream split into lines in one feed or in two at any point gives the same tokens, each inside
// the input. candump: a parsed line formats and parses back to the same frame and time.
// CANopen: any frame decodes without a crash, and what decodes re-encodes to the same frame.
//
// A violated invariant is __builtin_trap(), so libFuzzer reports it as a crash with the input.
#include <algorithm>
#include <cctype>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "drivers/can_frame.hpp"
#include "drivers/cia406.hpp"
#include "drivers/slcan.hpp"

namespace slcan = vset::drivers::slcan;
namespace candump = vset::drivers::candump;
namespace cia406 = vset::drivers::cia406;
using vset::drivers::CanFrame;

namespace {

void check(bool ok) {
    if (!ok) {
        __builtin_trap();
    }
}

bool same_ignoring_case(std::string_view a, std::string_view b) {
    if (a.size() != b.size()) {
        return false;
    }
    for (std::size_t i = 0; i < a.size(); ++i) {
        if (std::toupper(static_cast<unsigned char>(a[i])) != std::toupper(static_cast<unsigned char>(b[i]))) {
            return false;
        }
    }
    return true;
}

void check_line(std::string_view line) {
    const slcan::Line l = slcan::parse_line(line);
    if (l.kind == slcan::Line::Kind::reject) {
        check(l.reject != slcan::Reject::none);
        check(!slcan::reject_reason(l.reject).empty());
        return;
    }
    check(l.reject == slcan::Reject::none);
    if (l.kind != slcan::Line::Kind::frame) {
        check(l.garbage == 0);
        return;
    }
    check(l.frame.valid());
    check(l.garbage < line.size());
    if (l.frame.remote) {
        for (const std::uint8_t b : l.frame.data) {
            check(b == 0);
        }
    }
    if (l.timestamp_ms) {
        check(*l.timestamp_ms < slcan::kTimestampModulus);
    }
    std::string again = slcan::encode_frame(l.frame, l.timestamp_ms);
    check(!again.empty() && again.back() == '\r');
    again.pop_back();
    check(same_ignoring_case(again, line.substr(l.garbage)));
    const slcan::Line back = slcan::parse_line(again);
    check(back.kind == slcan::Line::Kind::frame && back.frame == l.frame && back.timestamp_ms == l.timestamp_ms &&
          back.garbage == 0);
}

struct Tok {
    slcan::SlcanSplitter::Token::Kind kind;
    std::string text;
    std::uint64_t offset;
    std::size_t length;
    bool operator==(const Tok&) const = default;
};

std::vector<Tok> split(std::span<const std::uint8_t> a, std::span<const std::uint8_t> b, std::size_t& pending) {
    slcan::SlcanSplitter s;
    std::vector<Tok> out;
    const auto take = [&](const slcan::SlcanSplitter::Token& t) {
        out.push_back({t.kind, std::string(t.text), t.offset, t.length});
    };
    s.feed(a, take);
    s.feed(b, take);
    pending = s.pending();
    return out;
}

void check_stream(const std::uint8_t* data, std::size_t size) {
    const std::span<const std::uint8_t> all(data, size);
    std::size_t pending_one = 0;
    const std::vector<Tok> one = split(all, {}, pending_one);
    const std::size_t cut = size == 0 ? 0 : data[0] % (size + 1);
    std::size_t pending_two = 0;
    const std::vector<Tok> two = split(all.first(cut), all.subspan(cut), pending_two);
    check(one == two);
    check(pending_one == pending_two);
    std::uint64_t last_end = 0;
    for (const Tok& t : one) {
        check(t.offset >= last_end);
        check(t.offset + t.length <= size);
        check(t.text.size() <= t.length);
        if (t.kind == slcan::SlcanSplitter::Token::Kind::line) {
            // The text is the input's bytes, without CR, BEL or a LF right after a CR.
            check(t.text.find('\r') == std::string::npos && t.text.find('\a') == std::string::npos);
            check(std::string_view(reinterpret_cast<const char*>(data) + t.offset, t.text.size()) == t.text);
            check_line(t.text);
        }
        last_end = t.offset + t.length;
    }
}

void check_candump(std::string_view text) {
    candump::LogLine l;
    if (candump::parse_line(text, l) != candump::Reject::none) {
        return;
    }
    check(l.frame.valid());
    check(l.microseconds >= 0 && l.microseconds < 1'000'000);
    candump::LogLine back;
    check(candump::parse_line(candump::format_line(l), back) == candump::Reject::none);
    check(back.frame == l.frame && back.seconds == l.seconds && back.microseconds == l.microseconds &&
          back.interface == l.interface);
}

void check_canopen(const std::uint8_t* data, std::size_t size) {
    if (size < 2) {
        return;
    }
    CanFrame f;
    f.id = (static_cast<std::uint32_t>(data[0]) << 8 | data[1]) & CanFrame::kMaxBaseId;
    f.length = static_cast<std::uint8_t>(std::min<std::size_t>(size - 2, 8));
    for (std::size_t i = 0; i < f.length; ++i) {
        f.data[i] = data[2 + i];
    }
    const cia406::CobId c = cia406::classify(f.id);
    check(c.node <= cia406::kMaxNode);
    check(!cia406::function_name(c.function).empty());
    for (const bool server : {false, true}) {
        const auto s = cia406::decode_sdo(f, server);
        check(s.has_value() == (f.length == 8));
        if (!s) {
            continue;
        }
        const std::uint8_t node = static_cast<std::uint8_t>(f.id & 0x7F);
        if (!server && s->kind == cia406::Sdo::Kind::download_request) {
            check(s->size >= 1 && s->size <= 4);
            const auto again =
                cia406::decode_sdo(cia406::sdo_download(node, s->index, s->subindex, s->value, s->size), false);
            check(again && again->kind == s->kind && again->value == s->value && again->index == s->index &&
                  again->subindex == s->subindex && again->size == s->size);
        }
        if (server && s->kind == cia406::Sdo::Kind::upload_response) {
            const auto again =
                cia406::decode_sdo(cia406::sdo_upload_response(node, s->index, s->subindex, s->value, s->size), true);
            check(again && again->value == s->value && again->size == s->size);
        }
        if (s->kind == cia406::Sdo::Kind::abort) {
            const auto again =
                cia406::decode_sdo(cia406::sdo_abort(node, server, s->index, s->subindex, s->abort_code), server);
            check(again && again->kind == cia406::Sdo::Kind::abort && again->abort_code == s->abort_code);
        }
    }
    const cia406::PositionMapping m{static_cast<std::uint8_t>(data[0] & 7),
                                    static_cast<std::uint8_t>(1 + (data[1] & 3))};
    if (const auto p = cia406::decode_position(f, m)) {
        check(m.offset + m.bytes <= f.length);
        const CanFrame again = cia406::position_pdo(f.id, *p, m);
        check(cia406::decode_position(again, m) == p);
    }
    if (const auto e = cia406::decode_emergency(f)) {
        check(f.length >= 3);
        check(cia406::decode_emergency(cia406::emergency(static_cast<std::uint8_t>(f.id & 0x7F), *e))->error_code ==
              e->error_code);
    }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    const std::string_view text(reinterpret_cast<const char*>(data), size);
    check_line(text);
    check_stream(data, size);
    check_candump(text);
    check_canopen(data, size);
    return 0;
}
