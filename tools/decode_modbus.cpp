// vset-decode, protocol "modbus": Modbus RTU byte streams (both directions interleaved, frames
// found by their CRC-16) and Modbus TCP ADUs as datagram records; with --config, the registers
// of read responses are decoded through a register map into axes in physical units.
#include <cstdio>
#include <map>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "config/reader.hpp"
#include "drivers/freed_sample.hpp"
#include "drivers/modbus_map.hpp"
#include "drivers/modbus_source.hpp"
#include "tools/decode_common.hpp"
#include "tools/decoders.hpp"
#include "tracking/camera.hpp"
#include "tracking/lens.hpp"

namespace vset::decode {
namespace {

namespace mb = vset::drivers::modbus;

// The register map of --config: the first [[source]] of type modbus-tcp or modbus-rtu, else the
// first [[sim.modbus]], else axis tables ([pan], [tilt], ...) and an optional [lens] at the root.
struct MapConfig {
    mb::RegisterMap map;
    vset::tracking::LensTable lens;
};

MapConfig load_map(const std::string& path) {
    MapConfig c;
    try {
        auto doc = vset::config::Document::parse_file(path);
        vset::config::Table root = doc->root();
        if (root.has("source")) {
            for (vset::config::Table& t : root.tables("source")) {
                const std::string type = t.string("type", "");
                if (type == "modbus-tcp" || type == "modbus-rtu") {
                    const vset::drivers::ModbusSettings s = type == "modbus-tcp"
                                                                ? vset::drivers::modbus_tcp_settings_from(t)
                                                                : vset::drivers::modbus_rtu_settings_from(t);
                    c.map = s.map;
                    c.lens = s.lens;
                    return c;
                }
            }
        }
        if (root.has("sim")) {
            if (auto sim = root.table("sim"); sim && sim->has("modbus")) {
                vset::config::Table t = sim->tables("modbus").at(0);
                // The same register map keys; the device's own keys are ignored here.
                c.map = mb::register_map_from(t, 0);
                if (auto lens = t.table("lens")) {
                    c.lens = vset::tracking::lens_table_from(*lens);
                } else if (c.map.has(mb::Axis::zoom)) {
                    c.lens = vset::drivers::default_freed_lens();
                }
                return c;
            }
        }
        c.map = mb::register_map_from(root, 0);
        if (auto lens = root.table("lens")) {
            c.lens = vset::tracking::lens_table_from(*lens);
            lens->finish();
        } else if (c.map.has(mb::Axis::zoom)) {
            c.lens = vset::drivers::default_freed_lens();
        }
        root.finish();
    } catch (const vset::config::ConfigError& e) {
        throw InputError(std::string("--config: ") + e.what());
    }
    return c;
}

std::string kind_name(mb::FrameKind k) {
    switch (k) {
        case mb::FrameKind::request:
            return "request";
        case mb::FrameKind::response:
            return "response";
        case mb::FrameKind::exception:
            return "exception";
    }
    return "?";
}

class ModbusPrinter {
public:
    explicit ModbusPrinter(std::optional<MapConfig> map) : map_(std::move(map)) {}

    // One frame; `request` is the request it answers, when known. `extra` goes after "offset"
    // (the TCP transaction id).
    void frame(std::uint64_t offset, const mb::Frame& f, const mb::PendingRequest* request, const std::string& extra) {
        std::string s = "{\"n\":" + std::to_string(n_++) + ",\"offset\":" + std::to_string(offset) + extra +
                        ",\"slave\":" + std::to_string(f.slave) + ",\"function\":" + std::to_string(f.function) +
                        ",\"kind\":\"" + kind_name(f.kind) + "\"";
        const bool register_read = f.function == mb::fc::kReadHolding || f.function == mb::fc::kReadInput;
        const bool bit_read = f.function == mb::fc::kReadCoils || f.function == mb::fc::kReadDiscreteInputs;
        const bool single_write = f.function == mb::fc::kWriteCoil || f.function == mb::fc::kWriteRegister;
        switch (f.kind) {
            case mb::FrameKind::exception:
                s += ",\"code\":" + std::to_string(f.exception_code) +
                     ",\"exception\":" + quoted(std::string(mb::exception_name(f.exception_code)));
                break;
            case mb::FrameKind::request:
                s += ",\"address\":" + std::to_string(f.address) + (single_write ? ",\"value\":" : ",\"count\":") +
                     std::to_string(f.count);
                if (f.function == mb::fc::kWriteRegisters || f.function == mb::fc::kWriteCoils) {
                    s += ",\"data\":\"" + hex(f.data) + "\"";
                }
                break;
            case mb::FrameKind::response:
                if (register_read || bit_read) {
                    const bool matches = request != nullptr && (bit_read || mb::response_registers(f, *request));
                    s += ",\"address\":" + (matches ? std::to_string(request->address) : std::string("null"));
                    if (register_read) {
                        const std::vector<std::uint16_t> regs = f.registers();
                        s += ",\"registers\":[";
                        for (std::size_t i = 0; i < regs.size(); ++i) {
                            s += (i == 0 ? "" : ",") + std::to_string(regs[i]);
                        }
                        s += "]";
                        if (matches && map_) {
                            s += axes(f.function, request->address, regs);
                        }
                    } else {
                        s += ",\"data\":\"" + hex(f.data) + "\"";
                    }
                } else {
                    s += ",\"address\":" + std::to_string(f.address) + (single_write ? ",\"value\":" : ",\"count\":") +
                         std::to_string(f.count);
                }
                break;
        }
        emit(s + "}");
    }
    void reject(std::uint64_t offset, const std::string& why, std::span<const std::uint8_t> bytes, std::size_t length,
                bool numbered) {
        std::string s = "{";
        if (numbered) {
            s += "\"n\":" + std::to_string(n_++) + ",";
        }
        emit(s + "\"offset\":" + std::to_string(offset) + ",\"reject\":\"" + why +
             "\",\"length\":" + std::to_string(length) + ",\"bytes\":\"" + hex(bytes) + "\"}");
    }
    void skipped(std::uint64_t offset, std::uint64_t count) {
        emit("{\"skipped\":" + std::to_string(count) + ",\"offset\":" + std::to_string(offset) + "}");
    }

private:
    std::string axes(std::uint8_t function, std::uint16_t start, const std::vector<std::uint16_t>& regs) const {
        mb::AxisValues v;
        const auto fn = function == mb::fc::kReadHolding ? mb::Function::holding : mb::Function::input;
        if (mb::decode_axes(map_->map, fn, start, regs, v) == 0) {
            return "";
        }
        std::string s = ",\"axes\":{";
        bool first = true;
        for (const mb::Axis a : mb::kAllAxes) {
            if (!v.has(a)) {
                continue;
            }
            const std::string unit(mb::axis_unit(a));
            s += (first ? "\"" : ",\"") + std::string(mb::axis_name(a)) + (unit.empty() ? "" : "_" + unit) +
                 "\":" + fixed(v.get(a));
            first = false;
            if (a == mb::Axis::zoom && !map_->lens.empty()) {
                bool clamped = false;
                const double hfov = vset::tracking::rad_to_deg(map_->lens.hfov_for_zoom(v.get(a), &clamped));
                s += ",\"hfov_deg\":" + fixed(hfov) + ",\"hfov_clamped\":" + (clamped ? "true" : "false");
            }
        }
        return s + "}";
    }

    std::optional<MapConfig> map_;
    std::uint64_t n_ = 0;
};

// A plausible start of a frame, for naming a rejected run: a slave address and a function code
// this decoder knows (or its exception).
bool looks_like_frame(std::span<const std::uint8_t> b) {
    if (b.size() < 2) {
        return false;
    }
    const std::uint8_t f = b[1] & 0x7F;
    const bool known = (f >= 1 && f <= 6) || f == 15 || f == 16;
    if (!known) {
        return false;
    }
    if (b[0] == 0) {  // broadcast: writes only
        return (b[1] & 0x80) == 0 && f >= 5;
    }
    return b[0] <= 247;
}

void decode_rtu(Reader& in, ModbusPrinter& out) {
    std::vector<std::uint8_t> buf;
    std::uint64_t base = 0;
    std::size_t pos = 0;
    std::optional<mb::PendingRequest> pending;
    // The run of bytes that no frame claimed: where it starts, how long, its first bytes, and
    // what the exchange expected when it started.
    constexpr std::size_t kKeep = 300;
    std::uint64_t run_offset = 0;
    std::uint64_t run_length = 0;
    std::vector<std::uint8_t> run_bytes;
    std::optional<mb::PendingRequest> run_pending;
    const auto end_run = [&] {
        if (run_length == 0) {
            return;
        }
        // One frame that failed its CRC, one cut short, or just bytes.
        bool named = false;
        if (looks_like_frame(run_bytes) && run_length == run_bytes.size()) {
            const mb::PendingRequest* p = run_pending ? &*run_pending : nullptr;
            // A framing exactly as long as the run that failed its CRC; else one longer than it.
            const mb::ScanResult whole = mb::scan_rtu(run_bytes, mb::Direction::both, p, true);
            const mb::ScanResult part = mb::scan_rtu(run_bytes, mb::Direction::both, p, false);
            if (whole.status == mb::ScanStatus::no_frame && whole.candidate == run_length) {
                out.reject(run_offset, "bad crc", run_bytes, run_length, false);
                named = true;
            } else if (part.status == mb::ScanStatus::need_more &&
                       (part.candidate == 0 || part.candidate > run_length)) {
                out.reject(run_offset, "truncated", run_bytes, run_length, false);
                named = true;
            }
        }
        if (!named) {
            out.skipped(run_offset, run_length);
        }
        run_length = 0;
        run_bytes.clear();
    };
    bool more = true;
    while (more) {
        more = in.more(buf);
        while (pos < buf.size()) {
            const auto rest = std::span<const std::uint8_t>(buf).subspan(pos);
            const mb::ScanResult r = mb::scan_rtu(rest, mb::Direction::both, pending ? &*pending : nullptr, !more);
            if (r.status == mb::ScanStatus::need_more) {
                break;
            }
            if (r.status == mb::ScanStatus::no_frame) {
                if (run_length == 0) {
                    run_offset = base + pos;
                    run_pending = pending;
                }
                ++run_length;
                if (run_bytes.size() < kKeep) {
                    run_bytes.push_back(buf[pos]);
                }
                ++pos;
                continue;
            }
            end_run();
            mb::Frame f = r.frame;
            const bool single_write = f.function == mb::fc::kWriteCoil || f.function == mb::fc::kWriteRegister;
            if (f.kind == mb::FrameKind::request && single_write && pending && pending->slave == f.slave &&
                pending->function == f.function && pending->address == f.address && pending->count == f.count) {
                f.kind = mb::FrameKind::response;  // a write's echo
            }
            if (f.kind == mb::FrameKind::request) {
                out.frame(base + pos, f, nullptr, "");
                pending = mb::PendingRequest{f.slave, f.function, f.address, f.count};
            } else {
                const bool answers = pending && pending->slave == f.slave && pending->function == f.function;
                out.frame(base + pos, f, answers ? &*pending : nullptr, "");
                pending.reset();
            }
            pos += f.length;
        }
        buf.erase(buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(pos));
        base += pos;
        pos = 0;
        std::fflush(stdout);
    }
    end_run();
}

void decode_tcp(Reader& in, ModbusPrinter& out) {
    std::map<std::uint16_t, mb::PendingRequest> pending;  // by transaction id
    for_each_datagram(in, [&](std::uint64_t offset, std::span<const std::uint8_t> adu) {
        const mb::TcpResult r = mb::parse_tcp_adu(adu, mb::Direction::both);
        if (r.reject != mb::TcpReject::none) {
            out.reject(offset, std::string(mb::tcp_reject_reason(r.reject)), adu, adu.size(), true);
            return;
        }
        const std::string extra = ",\"transaction\":" + std::to_string(r.header.transaction);
        if (r.frame.kind == mb::FrameKind::request) {
            out.frame(offset, r.frame, nullptr, extra);
            pending[r.header.transaction] = {r.frame.slave, r.frame.function, r.frame.address, r.frame.count};
            return;
        }
        const auto it = pending.find(r.header.transaction);
        const bool answers =
            it != pending.end() && it->second.slave == r.frame.slave && it->second.function == r.frame.function;
        out.frame(offset, r.frame, answers ? &it->second : nullptr, extra);
        if (it != pending.end()) {
            pending.erase(it);
        }
    });
}

int run_modbus(const Options& options, Reader& in) {
    const std::string format = options.format.empty() ? "rtu" : options.format;
    if (format != "rtu" && format != "tcp-datagrams") {
        throw UsageError("unknown format \"" + format + "\" for modbus (known: rtu, tcp-datagrams)");
    }
    if (!options.profile.empty()) {
        throw UsageError("modbus has no profiles (give the register map with --config)");
    }
    std::optional<MapConfig> map;
    if (!options.config.empty()) {
        map = load_map(options.config);
    }
    ModbusPrinter out(std::move(map));
    if (format == "rtu") {
        decode_rtu(in, out);
    } else {
        decode_tcp(in, out);
    }
    return 0;
}

}  // namespace

const Protocol kModbusProtocol = {"modbus", "Modbus RTU byte streams and Modbus TCP ADUs (encoder heads)",
                                  R"(  --format FORMAT      how the capture is framed (default: rtu):
                         rtu            a raw RTU byte stream, requests and responses interleaved as
                                        on the bus. A frame is found where a slave address (0..247)
                                        and a function code (1..6, 15, 16, or an exception) start
                                        bytes whose CRC-16 holds for the length that function gives
                                        (a read request 8 bytes, its response 5 + byte count, an
                                        exception 5, ...); after a request, its response is tried
                                        first. Otherwise the scan moves on by one byte.
                         tcp-datagrams  datagram records (2-byte big-endian length, then the bytes),
                                        each one Modbus TCP ADU: the 7-byte MBAP header
                                        (transaction, protocol 0, length, unit) and the PDU.
  --config FILE        a register map (drivers/modbus_map.hpp): the first [[source]] of type
                       modbus-tcp or modbus-rtu in FILE (a vsetd.toml will do), else its first
                       [[sim.modbus]], else axis tables [pan], [tilt], ... and [lens] at its root.
                       Read responses are then also decoded into axes.

Output, one line each (offsets count bytes from the start of the input, from 0; n counts frames):
  {"n":0,"offset":0,"slave":1,"function":3,"kind":"request","address":0,"count":6}
      a request (single writes: "value" instead of "count"; multiple writes add "data" in hex).
  {"n":1,"offset":8,"slave":1,"function":3,"kind":"response","address":0,
   "registers":[4,0,62536,32768,50,0],"axes":{"pan_deg":90.0,"tilt_deg":-30.0,"roll_deg":0.5,
   "zoom":32768.0,"hfov_deg":32.5,"hfov_clamped":false}}        (one line in the output)
      a read response: the registers as unsigned 16-bit numbers; "address" is that of the request
      it answers (slave, function and count agree; null when there is none); "axes" (with
      --config) every mapped axis whose registers lie in the response: angles in degrees
      (pan_deg, tilt_deg, roll_deg), positions in metres (height_m, x_m, y_m), zoom and focus in
      counts, hfov_deg from the lens table; at most 6 decimals.
  {"n":2,"offset":25,"slave":1,"function":3,"kind":"exception","code":2,
   "exception":"illegal data address"}
  tcp-datagrams lines also carry "transaction" after "offset"; a response is matched to the
  request with the same transaction id.
  {"offset":33,"reject":"bad crc","length":9,"bytes":"01 03 04 ..."}
      rtu: bytes between frames that have the length of the frame they start but not its CRC;
  {"offset":42,"reject":"truncated","length":4,"bytes":"01 03 04 40"}
      rtu: bytes that start a frame but end (at the next frame, or at the end of the input) before
      that frame's length;
  {"skipped":7,"offset":50}
      rtu: any other run of bytes between frames.
  {"n":5,"offset":80,"reject":"wrong length","length":13,"bytes":"..."}
      tcp-datagrams: a record that is no ADU: "too short", "wrong length" (the MBAP length field
      disagrees), "bad protocol id", "bad pdu".

)",
                                  run_modbus};

}  // namespace vset::decode
