// vset-decode, protocols "slcan" (the Lawicel ASCII of serial CAN adapters) and "candump"
// (can-utils' `candump -L` log lines): CAN frames, and what they mean in CANopen (NMT, SYNC,
// EMCY, PDOs with the CiA 406 position, SDO, heartbeat) by the predefined connection set.
#include <cstdio>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "drivers/can_frame.hpp"
#include "drivers/cia406.hpp"
#include "drivers/slcan.hpp"
#include "tools/decode_common.hpp"
#include "tools/decoders.hpp"

namespace vset::decode {
namespace {

namespace cia406 = vset::drivers::cia406;
namespace slcan = vset::drivers::slcan;
namespace candump = vset::drivers::candump;
using vset::drivers::CanFrame;

std::string hex_id(std::uint32_t id, bool extended) {
    char b[16];
    std::snprintf(b, sizeof b, extended ? "0x%08X" : "0x%03X", static_cast<unsigned>(id));
    return b;
}

std::string hex_n(std::uint32_t v, int digits) {
    char b[16];
    std::snprintf(b, sizeof b, "0x%0*X", digits, static_cast<unsigned>(v));
    return b;
}

std::string sdo_fields(const CanFrame& f, bool from_server) {
    const std::optional<cia406::Sdo> s = cia406::decode_sdo(f, from_server);
    if (!s) {
        return ",\"sdo\":\"invalid\"";
    }
    std::string out = ",\"sdo\":\"";
    switch (s->kind) {
        case cia406::Sdo::Kind::download_request:
            out += "download\"";
            break;
        case cia406::Sdo::Kind::upload_request:
            out += "upload\"";
            break;
        case cia406::Sdo::Kind::download_response:
            out += "download_ack\"";
            break;
        case cia406::Sdo::Kind::upload_response:
            out += "upload\"";
            break;
        case cia406::Sdo::Kind::abort:
            out += "abort\"";
            break;
        case cia406::Sdo::Kind::segmented:
            out += "segmented\"";
            break;
        case cia406::Sdo::Kind::unknown:
            out += "unknown\"";
            return out;
    }
    out += ",\"index\":\"" + hex_n(s->index, 4) + "\",\"subindex\":" + std::to_string(s->subindex);
    if (s->kind == cia406::Sdo::Kind::download_request || s->kind == cia406::Sdo::Kind::upload_response) {
        out += ",\"size\":" + std::to_string(s->size) + ",\"value\":" + std::to_string(s->value);
    } else if (s->kind == cia406::Sdo::Kind::abort) {
        out += ",\"abort_code\":\"" + hex_n(s->abort_code, 8) + "\"";
    }
    return out;
}

// The frame's fields and its CANopen meaning, each field starting with a comma.
std::string frame_fields(const CanFrame& f) {
    std::string s = ",\"id\":\"" + hex_id(f.id, f.extended) + "\",\"ext\":" + (f.extended ? "true" : "false") +
                    ",\"rtr\":" + (f.remote ? "true" : "false") + ",\"dlc\":" + std::to_string(f.length) +
                    ",\"data\":\"" + hex(f.payload()) + "\"";
    if (f.extended) {
        return s;  // CANopen uses 11-bit ids
    }
    const cia406::CobId c = cia406::classify(f.id);
    s += ",\"canopen\":\"" + std::string(cia406::function_name(c.function)) + "\"";
    if (c.pdo != 0) {
        s += ",\"pdo\":" + std::to_string(c.pdo);
    }
    if (c.node != 0) {
        s += ",\"node\":" + std::to_string(c.node);
    }
    if (f.remote) {
        return s;
    }
    switch (c.function) {
        case cia406::Function::nmt:
            if (f.length == 2) {
                const std::string_view name = cia406::nmt_command_name(f.data[0]);
                s += ",\"command\":\"" + (name.empty() ? hex_n(f.data[0], 2) : std::string(name)) +
                     "\",\"target\":" + std::to_string(f.data[1]);
            } else {
                s += ",\"error\":\"wrong length\"";
            }
            break;
        case cia406::Function::emcy:
            if (const auto e = cia406::decode_emergency(f)) {
                s += ",\"error_code\":\"" + hex_n(e->error_code, 4) + "\",\"error_register\":\"" +
                     hex_n(e->error_register, 2) + "\"";
            } else {
                s += ",\"error\":\"wrong length\"";
            }
            break;
        case cia406::Function::tpdo:
            // CiA 406 convention: TPDO1 carries the position, little-endian, in bytes 0..3.
            if (const auto p = cia406::decode_position(f, cia406::PositionMapping{}); p && c.pdo == 1) {
                s += ",\"position\":" + std::to_string(*p);
            }
            break;
        case cia406::Function::sdo_request:
            s += sdo_fields(f, false);
            break;
        case cia406::Function::sdo_response:
            s += sdo_fields(f, true);
            break;
        case cia406::Function::heartbeat:
            if (f.length == 1) {
                const std::string_view name = cia406::nmt_state_name(f.data[0]);
                s += ",\"state\":\"" + (name.empty() ? hex_n(f.data[0], 2) : std::string(name)) + "\"";
            } else {
                s += ",\"error\":\"wrong length\"";
            }
            break;
        default:
            break;
    }
    return s;
}

class SlcanPrinter {
public:
    void token(const slcan::SlcanSplitter::Token& t) {
        using TK = slcan::SlcanSplitter::Token::Kind;
        if (t.kind == TK::bel) {
            emit(head(t.offset) + ",\"reply\":\"error\"}");
            return;
        }
        const std::span<const std::uint8_t> raw(reinterpret_cast<const std::uint8_t*>(t.text.data()), t.text.size());
        if (t.kind == TK::overlong) {
            emit(head(t.offset) + ",\"reject\":\"" + std::string(slcan::reject_reason(slcan::Reject::malformed)) +
                 "\",\"length\":" + std::to_string(t.length) + ",\"bytes\":\"" + hex(raw) + "\"}");
            return;
        }
        const slcan::Line l = slcan::parse_line(t.text);
        std::uint64_t at = t.offset;
        if (l.garbage != 0) {
            emit("{\"skipped\":" + std::to_string(l.garbage) + ",\"offset\":" + std::to_string(at) + "}");
            at += l.garbage;
        }
        using K = slcan::Line::Kind;
        std::string s = head(at);
        switch (l.kind) {
            case K::frame:
                s += ",\"frame\":\"" +
                     std::string(l.frame.remote ? (l.frame.extended ? "R" : "r") : (l.frame.extended ? "T" : "t")) +
                     "\"" + frame_fields(l.frame);
                if (l.timestamp_ms) {
                    s += ",\"timestamp_ms\":" + std::to_string(*l.timestamp_ms);
                }
                break;
            case K::ok:
                s += ",\"reply\":\"ok\"";
                break;
            case K::transmit_ok:
                s += ",\"reply\":\"transmit ok\"";
                break;
            case K::status:
                s += ",\"reply\":\"status\",\"flags\":\"" + hex_n(static_cast<std::uint32_t>(l.value), 2) + "\"";
                break;
            case K::version:
                s += ",\"reply\":\"version\",\"text\":" + quoted(l.text);
                break;
            case K::serial_number:
                s += ",\"reply\":\"serial number\",\"text\":" + quoted(l.text);
                break;
            case K::bitrate:
                s += ",\"command\":\"bitrate\",\"bitrate\":" +
                     std::to_string(slcan::kBitrates[static_cast<std::size_t>(l.value)]);
                break;
            case K::open:
                s += ",\"command\":\"open\"";
                break;
            case K::listen_only:
                s += ",\"command\":\"listen only\"";
                break;
            case K::close:
                s += ",\"command\":\"close\"";
                break;
            case K::timestamps:
                s += std::string(",\"command\":\"timestamps\",\"on\":") + (l.value == 1 ? "true" : "false");
                break;
            case K::status_request:
                s += ",\"command\":\"status\"";
                break;
            case K::version_request:
                s += ",\"command\":\"version\"";
                break;
            case K::serial_request:
                s += ",\"command\":\"serial number\"";
                break;
            case K::reject:
                s += ",\"reject\":\"" + std::string(slcan::reject_reason(l.reject)) +
                     "\",\"length\":" + std::to_string(t.text.size()) + ",\"bytes\":\"" + hex(raw) + "\"";
                break;
        }
        emit(s + "}");
    }
    void tail(std::uint64_t offset, std::size_t length) {
        if (length != 0) {
            emit("{\"skipped\":" + std::to_string(length) + ",\"offset\":" + std::to_string(offset) + "}");
        }
    }

private:
    std::string head(std::uint64_t offset) {
        return "{\"n\":" + std::to_string(n_++) + ",\"offset\":" + std::to_string(offset);
    }
    std::uint64_t n_ = 0;
};

void decode_slcan_stream(Reader& in) {
    SlcanPrinter out;
    slcan::SlcanSplitter splitter;
    std::vector<std::uint8_t> buf;
    bool more = true;
    while (more) {
        more = in.more(buf);
        splitter.feed(buf, [&out](const slcan::SlcanSplitter::Token& t) { out.token(t); });
        buf.clear();
        std::fflush(stdout);
    }
    out.tail(splitter.pending_offset(), splitter.pending());
}

void decode_candump(Reader& in) {
    std::vector<std::uint8_t> buf;
    std::string line;
    std::uint64_t n = 0;
    std::uint64_t line_no = 0;
    const auto one = [&](const std::string& text) {
        ++line_no;
        if (text.empty() || text == "\r") {
            return;
        }
        candump::LogLine l;
        const candump::Reject r = candump::parse_line(text, l);
        std::string s = "{\"n\":" + std::to_string(n++) + ",\"line\":" + std::to_string(line_no);
        if (r != candump::Reject::none) {
            emit(s + ",\"reject\":\"" + std::string(candump::reject_reason(r)) + "\",\"text\":" + quoted(text) + "}");
            return;
        }
        char stamp[48];
        std::snprintf(stamp, sizeof stamp, "%lld.%06lld", static_cast<long long>(l.seconds),
                      static_cast<long long>(l.microseconds));
        emit(s + ",\"time_s\":" + stamp + ",\"interface\":" + quoted(l.interface) + frame_fields(l.frame) + "}");
    };
    bool more = true;
    while (more) {
        more = in.more(buf);
        for (const std::uint8_t b : buf) {
            if (b == '\n') {
                one(line);
                line.clear();
            } else {
                line.push_back(static_cast<char>(b));
            }
        }
        buf.clear();
        std::fflush(stdout);
    }
    if (!line.empty()) {
        one(line);  // a last line without its newline
    }
}

int run_slcan(const Options& options, Reader& in) {
    const std::string format = options.format.empty() ? "stream" : options.format;
    if (format == "stream") {
        decode_slcan_stream(in);
    } else if (format == "candump") {
        decode_candump(in);
    } else {
        throw UsageError("unknown format \"" + format + "\" for slcan (known: stream, candump)");
    }
    return 0;
}

int run_candump(const Options& options, Reader& in) {
    const std::string format = options.format.empty() ? "log" : options.format;
    if (format != "log") {
        throw UsageError("unknown format \"" + format + "\" for candump (known: log)");
    }
    decode_candump(in);
    return 0;
}

#define VSET_CAN_FRAME_HELP                                                                                         \
    "  frame fields: \"id\" (\"0x185\"; 8 digits when \"ext\"), \"ext\", \"rtr\", \"dlc\", \"data\" (hex bytes),\n" \
    "      then for 11-bit ids \"canopen\": the function by the predefined connection set (nmt, sync,\n"            \
    "      emcy, time, tpdo, rpdo, sdo_request, sdo_response, heartbeat, other), \"pdo\" 1..4, \"node\"\n"          \
    "      1..127, and per function: nmt \"command\" (start, stop, enter pre-operational, reset node,\n"            \
    "      reset communication) and \"target\" (0: all nodes); emcy \"error_code\", \"error_register\";\n"          \
    "      TPDO1 \"position\" (bytes 0..3 little-endian, CiA 406; absent when shorter); sdo \"sdo\"\n"              \
    "      (download, upload, download_ack, abort, segmented, unknown, invalid = not 8 bytes) with\n"               \
    "      \"index\", \"subindex\", \"size\" and \"value\" (expedited) or \"abort_code\"; heartbeat \"state\"\n"    \
    "      (boot-up, stopped, operational, pre-operational); \"error\":\"wrong length\" when the\n"                 \
    "      function's length does not fit.\n"

}  // namespace

const Protocol kSlcanProtocol = {
    "slcan", "CAN frames from an slcan (Lawicel ASCII) serial capture, with their CANopen meaning",
    "  --format FORMAT      stream (default): the raw bytes of an slcan serial line, either direction\n"
    "                       (commands, replies and frames; CR ends a line, BEL is an error reply);\n"
    "                       candump: `candump -L` log lines, as --protocol candump\n"
    "  --help               this text\n"
    "\n"
    "Output, one line each (offsets count bytes from the start of the input, from 0; n counts the\n"
    "lines and BELs found):\n"
    "  {\"n\":0,\"offset\":0,\"frame\":\"t\",\"id\":\"0x185\",\"ext\":false,\"rtr\":false,\"dlc\":4,\n"
    "   \"data\":\"45 23 01 00\",\"canopen\":\"tpdo\",\"pdo\":1,\"node\":5,\"position\":74565,\n"
    "   \"timestamp_ms\":4660}                                              (one line in the output)\n"
    "      a frame line (t, T, r, R); timestamp_ms when the adapter added one (Z1).\n" VSET_CAN_FRAME_HELP
    "  {\"n\":1,\"offset\":18,\"reply\":\"ok\"}   a CR alone; also \"error\" (BEL), \"transmit ok\" (z, Z),\n"
    "      \"status\" with \"flags\", \"version\" / \"serial number\" with \"text\"\n"
    "  {\"n\":2,\"offset\":19,\"command\":\"bitrate\",\"bitrate\":500000}   a host command: bitrate (S0..S8),\n"
    "      open, listen only, close, timestamps (with \"on\"), status, version, serial number\n"
    "  {\"n\":3,\"offset\":22,\"reject\":\"bad hex\",\"length\":13,\"bytes\":\"74 31 ...\"}   a line that is not\n"
    "      slcan: \"malformed slcan line\", \"bad hex\", \"wrong length\", \"bad id\", \"bad timestamp\"\n"
    "  {\"skipped\":3,\"offset\":36}   garbage in front of a frame on the same line, or an unfinished\n"
    "      line at the end of the input\n"
    "\n",
    run_slcan};

const Protocol kCandumpProtocol = {
    "candump", "CAN frames from can-utils `candump -L` log lines, with their CANopen meaning",
    "  --format FORMAT      log (default): lines like `(1436509052.249713) can0 185#45230100` as\n"
    "                       candump -L writes them (and canplayer reads them); an optional direction\n"
    "                       field (\" R\" / \" T\", from asc2log) is ignored\n"
    "  --help               this text\n"
    "\n"
    "Output, one line each (line counts the input's lines from 1; empty lines are skipped):\n"
    "  {\"n\":0,\"line\":1,\"time_s\":1436509052.249713,\"interface\":\"can0\",\"id\":\"0x185\",...}\n"
    "      a frame, with the fields of --protocol slcan's frame lines:\n" VSET_CAN_FRAME_HELP
    "  {\"n\":1,\"line\":2,\"reject\":\"bad hex\",\"text\":\"...\"}   \"malformed candump line\", \"bad hex\",\n"
    "      \"wrong length\", \"bad id\", \"CAN FD frame\"\n"
    "\n",
    run_candump};

}  // namespace vset::decode
