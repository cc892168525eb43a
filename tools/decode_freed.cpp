// vset-decode, protocol "freed": FreeD D1 datagrams (UDP) and serial streams.
#include <cstdio>
#include <span>
#include <string>
#include <vector>

#include "drivers/freed.hpp"
#include "drivers/freed_profile.hpp"
#include "drivers/freed_sample.hpp"
#include "tools/decode_common.hpp"
#include "tools/decoders.hpp"
#include "tracking/camera.hpp"
#include "tracking/lens.hpp"

namespace vset::decode {
namespace {

namespace freed = vset::drivers::freed;

// The FreeD lines.
class FreedPrinter {
public:
    explicit FreedPrinter(vset::drivers::FreedProfile profile) {
        lens_.profile = profile;
        lens_.lens = vset::drivers::default_lens_for(profile);
    }
    void message(std::uint64_t offset, const freed::D1& m) {
        bool clamped = false;
        const auto sample = vset::drivers::sample_from_d1(m, lens_, &clamped);
        std::string line =
            head(offset) + ",\"camera\":" + std::to_string(m.camera) + ",\"pan_deg\":" + fixed(m.pan_deg) +
            ",\"tilt_deg\":" + fixed(m.tilt_deg) + ",\"roll_deg\":" + fixed(m.roll_deg) + ",\"x_mm\":" + fixed(m.x_mm) +
            ",\"y_mm\":" + fixed(m.y_mm) + ",\"z_mm\":" + fixed(m.z_mm) + ",\"zoom\":" + std::to_string(m.zoom) +
            ",\"focus\":" + std::to_string(m.focus) + ",\"spare\":" + std::to_string(m.spare) +
            ",\"hfov_deg\":" + fixed(vset::tracking::rad_to_deg(sample.hfov)) +
            ",\"hfov_clamped\":" + (clamped ? "true" : "false");
        const vset::drivers::FreedLensReading r = vset::drivers::read_lens_fields(lens_.profile, m);
        if (r.focal_length_mm) {
            line += ",\"focal_length_mm\":" + fixed(*r.focal_length_mm);
        }
        if (r.focus_m) {
            line += ",\"focus_m\":" + fixed(*r.focus_m);
        }
        if (r.iris_fstop) {
            line += ",\"iris_f\":" + fixed(*r.iris_fstop);
        }
        if (r.iris_raw) {
            line += ",\"iris_raw\":" + std::to_string(*r.iris_raw);
        }
        if (r.counter) {
            line += ",\"counter\":" + std::to_string(*r.counter);
        }
        emit(line + "}");
    }
    void reject(std::uint64_t offset, freed::Reject why, std::span<const std::uint8_t> bytes) {
        emit(head(offset) + ",\"reject\":\"" + std::string(freed::reject_reason(why)) +
             "\",\"length\":" + std::to_string(bytes.size()) + ",\"bytes\":\"" + hex(bytes) + "\"}");
    }
    void skipped(std::uint64_t offset, std::uint64_t count) {
        emit("{\"skipped\":" + std::to_string(count) + ",\"offset\":" + std::to_string(offset) + "}");
    }

private:
    std::string head(std::uint64_t offset) {
        return "{\"n\":" + std::to_string(n_++) + ",\"offset\":" + std::to_string(offset);
    }

    vset::drivers::FreedCommonSettings lens_;
    std::uint64_t n_ = 0;
};

void decode_freed_datagrams(Reader& in, FreedPrinter& out) {
    for_each_datagram(in, [&out](std::uint64_t offset, std::span<const std::uint8_t> datagram) {
        const freed::DecodeResult r = freed::decode_d1(datagram);
        if (r.ok()) {
            out.message(offset, r.message);
        } else {
            out.reject(offset, r.reject, datagram);
        }
    });
}

// Drops the consumed prefix [0, pos) of buf.
void consume(std::vector<std::uint8_t>& buf, std::size_t& pos, std::uint64_t& base) {
    buf.erase(buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(pos));
    base += pos;
    pos = 0;
}

void decode_freed_stream(Reader& in, FreedPrinter& out) {
    std::vector<std::uint8_t> buf;
    std::uint64_t base = 0;
    std::size_t pos = 0;  // first byte not yet classified
    std::uint64_t run_offset = 0;
    std::uint64_t run_length = 0;
    const auto garbage = [&](std::size_t from, std::size_t to) {
        if (to > from) {
            if (run_length == 0) {
                run_offset = base + from;
            }
            run_length += to - from;
        }
    };
    const auto end_run = [&] {
        if (run_length > 0) {
            out.skipped(run_offset, run_length);
            run_length = 0;
        }
    };
    bool more = true;
    while (more) {
        more = in.more(buf);
        for (;;) {
            std::size_t at = pos;
            while (at < buf.size() && buf[at] != freed::kD1Type) {
                ++at;
            }
            garbage(pos, at);
            pos = at;
            if (buf.size() - at < freed::kD1Size) {
                break;  // no candidate yet, or not all of it: wait for more
            }
            const freed::DecodeResult r =
                freed::decode_d1(std::span<const std::uint8_t>(buf.data() + at, freed::kD1Size));
            if (r.ok()) {
                end_run();
                out.message(base + at, r.message);
                pos = at + freed::kD1Size;
            } else {
                garbage(at, at + 1);  // a stray 0xD1: look again from the next byte
                pos = at + 1;
            }
        }
        consume(buf, pos, base);
        std::fflush(stdout);
    }
    garbage(0, buf.size());  // an incomplete message at the end
    end_run();
}

int run_freed(const Options& options, Reader& in) {
    const std::string format = options.format.empty() ? "datagrams" : options.format;
    if (format != "datagrams" && format != "stream") {
        throw UsageError("unknown format \"" + format + "\" for freed (known: datagrams, stream)");
    }
    const std::string name = options.profile.empty() ? "generic" : options.profile;
    const auto profile = vset::drivers::freed_profile_from_name(name);
    if (!profile) {
        throw UsageError("unknown profile \"" + name + "\" for freed (known: " + vset::drivers::kFreedProfileNames +
                         ")");
    }
    FreedPrinter out(*profile);
    if (format == "datagrams") {
        decode_freed_datagrams(in, out);
    } else {
        decode_freed_stream(in, out);
    }
    return 0;
}

}  // namespace

const Protocol kFreedProtocol = {
    "freed", "FreeD D1 (UDP datagrams or a serial stream)",
    R"(  --profile PROFILE    the vendor's meaning of zoom, focus and spare (default: generic):
                       generic, sony, panasonic, z-cam, stype (or ncam), signed
                       (drivers/freed_profile.hpp has the table)
  --format FORMAT      how the capture is framed (default: datagrams):
                         datagrams  a sequence of records, each a 2-byte big-endian length N
                                    followed by N bytes: one datagram (for FreeD over UDP, one
                                    D1 message of 29 bytes). Nothing else: no file header.
                         stream     a raw serial byte stream (FreeD over RS-422): messages are
                                    found by scanning for 0xD1 and accepting the 29 bytes from
                                    there only if the checksum holds; otherwise the scan moves on
                                    by one byte, so garbage never hides a valid message after it.
  --help               this text

Output, one line each (offsets count bytes from the start of the input, from 0; n counts the
datagrams (datagrams format) or the messages found (stream format), from 0):
  {"n":0,"offset":2,"camera":1,"pan_deg":90.0,"tilt_deg":-30.0,"roll_deg":0.5,"x_mm":1000.0,
   "y_mm":-2500.5,"z_mm":1500.0,"zoom":524288,"focus":4096,"spare":4660,"hfov_deg":5.0,
   "hfov_clamped":true}                                            (one line in the output)
      a decoded message; offset is that of its first byte (0xD1). Angles in degrees, positions in
      millimetres, both with at most 6 decimals (trailing zeros dropped, at least one kept);
      zoom, focus and spare are the raw counts; hfov_deg is the zoom read through the profile's
      default lens (generic: 0..0x10000 -> 60..5 degrees, linear; z-cam: the focal length on a
      23.76 mm wide sensor), hfov_clamped when zoom lies outside it. Profiles other than generic
      add what they read from the vendor fields: focal_length_mm and focus_m (z-cam), iris_f
      (sony, z-cam: the F-number), iris_raw (panasonic), counter (sony, z-cam: 0..15).
  {"n":3,"offset":95,"reject":"bad checksum","length":29,"bytes":"d1 01 ..."}
      a datagram that is not a valid D1 message: "wrong length", "wrong message type" or
      "bad checksum"; bytes in hex (the first 64, then "...").
  {"skipped":7,"offset":29}
      stream format: a run of bytes between messages that is not a valid message.

)",
    run_freed};

}  // namespace vset::decode
