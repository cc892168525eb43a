// vset-decode, protocol "flock": Ascension Flock of Birds serial streams.
#include <cmath>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "drivers/flock_of_birds.hpp"
#include "drivers/flock_source.hpp"
#include "tools/decode_common.hpp"
#include "tools/decoders.hpp"

namespace vset::decode {
namespace {

namespace flock = vset::drivers::flock;

struct FlockProfile {
    flock::RecordFormat format = flock::RecordFormat::position_angles;
    bool group = false;
    flock::PositionScale scale = flock::PositionScale::standard;
};

// "<record>[-group][-extended]", record "position-angles" or "position-quaternion".
FlockProfile parse_profile(const std::string& text) {
    const std::string known =
        " (known: position-angles, position-quaternion, each optionally followed by -group and/or -extended, "
        "in that order, e.g. position-angles-group-extended)";
    FlockProfile p;
    std::string_view rest = text.empty() ? std::string_view("position-angles") : std::string_view(text);
    const auto strip = [&rest](std::string_view suffix) {
        if (rest.ends_with(suffix)) {
            rest.remove_suffix(suffix.size());
            return true;
        }
        return false;
    };
    if (strip("-extended")) {
        p.scale = flock::PositionScale::extended;
    }
    p.group = strip("-group");
    if (rest == "position-angles") {
        p.format = flock::RecordFormat::position_angles;
    } else if (rest == "position-quaternion") {
        p.format = flock::RecordFormat::position_quaternion;
    } else {
        throw UsageError("unknown profile \"" + text + "\" for flock" + known);
    }
    return p;
}

class FlockPrinter {
public:
    explicit FlockPrinter(const FlockProfile& p) : profile_(p) {}

    void record(std::uint64_t offset, std::span<const std::uint8_t> bytes) {
        end_run();
        const flock::Record r = flock::decode_record(bytes, profile_.format, profile_.group, profile_.scale);
        std::string head = "{\"n\":" + std::to_string(n_++) + ",\"offset\":" + std::to_string(offset);
        if (profile_.group) {
            head += ",\"address\":" + std::to_string(r.address);
            if (r.address < 1 || r.address > 30) {
                emit(head + ",\"reject\":\"bad address\",\"bytes\":\"" + hex(bytes) + "\"}");
                return;
            }
        }
        std::string line =
            head + ",\"x_in\":" + fixed(r.x_in) + ",\"y_in\":" + fixed(r.y_in) + ",\"z_in\":" + fixed(r.z_in);
        if (r.format == flock::RecordFormat::position_angles) {
            line += ",\"azimuth_deg\":" + fixed(r.azimuth_deg) + ",\"elevation_deg\":" + fixed(r.elevation_deg) +
                    ",\"roll_deg\":" + fixed(r.roll_deg);
        } else {
            const double norm = std::sqrt(r.qw * r.qw + r.qx * r.qx + r.qy * r.qy + r.qz * r.qz);
            if (std::abs(norm - 1.0) > 0.01) {
                emit(head + ",\"reject\":\"bad quaternion\",\"norm\":" + fixed(norm) + ",\"bytes\":\"" + hex(bytes) +
                     "\"}");
                return;
            }
            line += ",\"qw\":" + fixed(r.qw) + ",\"qx\":" + fixed(r.qx) + ",\"qy\":" + fixed(r.qy) +
                    ",\"qz\":" + fixed(r.qz);
        }
        const glm::dvec3 p = vset::drivers::position_from_flock(r.x_in, r.y_in, r.z_in);
        line += ",\"x_m\":" + fixed(p.x) + ",\"y_m\":" + fixed(p.y) + ",\"z_m\":" + fixed(p.z) + "}";
        emit(line);
    }
    void reject(std::uint64_t offset, const char* why, std::span<const std::uint8_t> bytes) {
        end_run();
        emit("{\"offset\":" + std::to_string(offset) + ",\"reject\":\"" + why +
             "\",\"length\":" + std::to_string(bytes.size()) + ",\"bytes\":\"" + hex(bytes) + "\"}");
    }
    // Runs split across reads are joined: one line per run of skipped bytes.
    void skipped(std::uint64_t offset, std::size_t count) {
        if (run_length_ > 0 && offset == run_offset_ + run_length_) {
            run_length_ += count;
            return;
        }
        end_run();
        run_offset_ = offset;
        run_length_ = count;
    }
    void end_run() {
        if (run_length_ > 0) {
            emit("{\"skipped\":" + std::to_string(run_length_) + ",\"offset\":" + std::to_string(run_offset_) + "}");
            run_length_ = 0;
        }
    }

private:
    FlockProfile profile_;
    std::uint64_t n_ = 0;
    std::uint64_t run_offset_ = 0;
    std::uint64_t run_length_ = 0;
};

int run_flock(const Options& options, Reader& in) {
    const std::string format = options.format.empty() ? "stream" : options.format;
    if (format != "stream") {
        throw UsageError("unknown format \"" + format + "\" for flock (known: stream)");
    }
    const FlockProfile profile = parse_profile(options.profile);
    FlockPrinter out(profile);
    flock::RecordScanner scanner(flock::record_bytes(profile.format, profile.group));
    std::vector<std::uint8_t> tail;
    (void)for_each_chunk(
        in,
        [&](std::span<const std::uint8_t> bytes, std::uint64_t) {
            scanner.feed(bytes, [&](const flock::RecordScanner::Event& e) {
                switch (e.kind) {
                    case flock::RecordScanner::Event::Kind::record:
                        out.record(e.offset, e.bytes);
                        break;
                    case flock::RecordScanner::Event::Kind::phasing_error:
                        out.reject(e.offset, "phasing error", e.bytes);
                        break;
                    case flock::RecordScanner::Event::Kind::skipped:
                        out.skipped(e.offset, e.bytes.size());
                        break;
                }
            });
            return bytes.size();  // the scanner keeps a partial record itself
        },
        tail);
    if (scanner.pending() > 0) {
        out.reject(scanner.pending_offset(), "truncated", scanner.pending_bytes());
    }
    out.end_run();
    return 0;
}

}  // namespace

const Protocol kFlockProtocol = {"flock", "Ascension Flock of Birds (a serial stream)",
                                 R"(  --format FORMAT      how the capture is framed (default: stream):
                         stream     the raw bytes of the RS-232 line. Records are framed by the
                                    phasing bit: bytes are skipped until one has its MSB set,
                                    which starts a record of the profile's size; a byte with the
                                    MSB set inside a record cuts it short (a phasing error) and
                                    starts the next one.
  --profile PROFILE    the record layout and position scale (default: position-angles):
                         RECORD[-group][-extended], RECORD one of
                           position-angles      6 words, 12 bytes (x, y, z, azimuth, elevation, roll)
                           position-quaternion  7 words, 14 bytes (x, y, z, qw, qx, qy, qz)
                         -group     group mode: each record is followed by the bird's address byte
                         -extended  the extended-range transmitter: 144 inch full scale (else 36)
                         e.g. position-quaternion-group, position-angles-extended,
                         position-angles-group-extended
  --help               this text

Output, one line each (offsets count bytes from the start of the input, from 0; n counts the
complete records found, from 0). Numbers have at most 6 decimals (trailing zeros dropped, at
least one kept):
  {"n":0,"offset":3,"x_in":9.004395,"y_in":-18.0,"z_in":0.004395,"azimuth_deg":90.0,
   "elevation_deg":-90.0,"roll_deg":-0.021973,"x_m":-0.4572,"y_m":0.228712,"z_m":-0.000112}
                                                                   (one line in the output)
      a position-angles record: the Flock's own frame (x forward, y right, z down) in inches,
      angles in degrees; x_m, y_m, z_m are the same position in vset's axes (x right, y forward,
      z up) in metres. position-quaternion records carry "qw","qx","qy","qz" instead of the
      angles; in group mode "address" follows "offset".
  {"n":4,"offset":60,"address":0,"reject":"bad address","bytes":"80 20 ..."}
      group mode: a complete record whose address byte is not a bus address (1..30).
  {"n":5,"offset":75,"reject":"bad quaternion","norm":0.866025,"bytes":"80 00 ..."}
      a complete position-quaternion record whose |q| is more than 0.01 from 1.
  {"offset":12,"reject":"phasing error","length":7,"bytes":"80 20 00 00 00 60 00"}
      a record cut short by the next byte with the phasing bit (a truncated record or a stray
      high bit); those bytes are discarded and the scan goes on at that byte.
  {"skipped":5,"offset":7}
      a run of bytes without the phasing bit outside any record (garbage, a record that lost
      its phasing bit).
  {"offset":90,"reject":"truncated","length":4,"bytes":"80 20 00 00"}
      a record cut off by the end of the input.

)",
                                 run_flock};

}  // namespace vset::decode
