// vset-decode: prints captured device bytes as one JSON line per message, in physical units, so a
// capture can be read by eye and replayed by the regression tests (tests/decode), gpsd style.
//
// Output lines are written by hand, not through a JSON library, so that every number has a fixed,
// documented format and the output is byte-for-byte reproducible (see kUsage).
#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <span>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "drivers/freed.hpp"
#include "drivers/freed_udp.hpp"
#include "tracking/camera.hpp"
#include "tracking/lens.hpp"

namespace {

namespace freed = vset::drivers::freed;

constexpr int kExitOk = 0;
constexpr int kExitInput = 1;
constexpr int kExitUsage = 2;

constexpr const char* kKnownProtocols = "freed";
constexpr const char* kKnownFormats = "datagrams, stream";

constexpr std::string_view kUsage =
    R"(usage: vset-decode --protocol PROTOCOL [--input FILE|-] [--format datagrams|stream]

Reads captured device bytes and prints one JSON line per message.

  --protocol PROTOCOL  the device protocol; known: freed (FreeD D1)
  --input FILE         the capture; "-" (the default) reads standard input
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
      zoom, focus and spare are the raw counts; hfov_deg is the zoom read through the default
      FreeD lens (0..0x10000 -> 60..5 degrees, linear), hfov_clamped when zoom lies outside it.
  {"n":3,"offset":95,"reject":"bad checksum","length":29,"bytes":"d1 01 ..."}
      a datagram that is not a valid D1 message: "wrong length", "wrong message type" or
      "bad checksum"; bytes in hex (the first 64, then "...").
  {"skipped":7,"offset":29}
      stream format: a run of bytes between messages that is not a valid message.

Exit status: 0 success, 1 unreadable input (missing file, read error, a datagram record cut
short), 2 usage error.
)";

[[noreturn]] void usage_error(const std::string& what) {
    std::fprintf(stderr, "vset-decode: %s\n(try vset-decode --help)\n", what.c_str());
    std::exit(kExitUsage);
}

struct InputError : std::runtime_error {
    using std::runtime_error::runtime_error;
};

// Fixed-point with at most `decimals` decimals, trailing zeros dropped but one kept: "90.0",
// "-2500.5", "0.000031". Deterministic: printf rounding of the exact binary value.
std::string fixed(double v, int decimals = 6) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
    std::string s(buf);
    if (const auto dot = s.find('.'); dot != std::string::npos) {
        auto end = s.find_last_not_of('0');
        if (end == dot) {
            ++end;
        }
        s.erase(end + 1);
    }
    if (s == "-0.0") {
        s = "0.0";
    }
    return s;
}

std::string hex(std::span<const std::uint8_t> bytes, std::size_t max = 64) {
    std::string s;
    char buf[4];
    for (std::size_t i = 0; i < bytes.size() && i < max; ++i) {
        std::snprintf(buf, sizeof buf, i == 0 ? "%02x" : " %02x", bytes[i]);
        s += buf;
    }
    if (bytes.size() > max) {
        s += " ...";
    }
    return s;
}

void emit(const std::string& line) {
    std::fwrite(line.data(), 1, line.size(), stdout);
    std::fputc('\n', stdout);
}

// The FreeD lines.
class FreedPrinter {
public:
    void message(std::uint64_t offset, const freed::D1& m) {
        bool clamped = false;
        const double hfov = vset::tracking::rad_to_deg(lens_.hfov_for_zoom(m.zoom, &clamped));
        emit(head(offset) + ",\"camera\":" + std::to_string(m.camera) + ",\"pan_deg\":" + fixed(m.pan_deg) +
             ",\"tilt_deg\":" + fixed(m.tilt_deg) + ",\"roll_deg\":" + fixed(m.roll_deg) +
             ",\"x_mm\":" + fixed(m.x_mm) + ",\"y_mm\":" + fixed(m.y_mm) + ",\"z_mm\":" + fixed(m.z_mm) +
             ",\"zoom\":" + std::to_string(m.zoom) + ",\"focus\":" + std::to_string(m.focus) +
             ",\"spare\":" + std::to_string(m.spare) + ",\"hfov_deg\":" + fixed(hfov) +
             ",\"hfov_clamped\":" + (clamped ? "true" : "false") + "}");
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

    vset::tracking::LensTable lens_ = vset::drivers::default_freed_lens();
    std::uint64_t n_ = 0;
};

// Reads the input as it arrives (a live serial pipe prints as it goes), keeping the unconsumed
// tail in `buf`; `base` is the input offset of buf[0].
class Reader {
public:
    explicit Reader(const std::string& path) : path_(path) {
        if (path == "-") {
            fd_ = STDIN_FILENO;
            path_ = "standard input";
        } else {
            fd_ = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
            if (fd_ < 0) {
                throw InputError("cannot open " + path + ": " + std::strerror(errno));
            }
            owned_ = true;
        }
    }
    ~Reader() {
        if (owned_) {
            ::close(fd_);
        }
    }
    Reader(const Reader&) = delete;
    Reader& operator=(const Reader&) = delete;

    // Appends what is available; false at end of input.
    bool more(std::vector<std::uint8_t>& buf) {
        std::uint8_t chunk[65536];
        for (;;) {
            const ssize_t got = ::read(fd_, chunk, sizeof chunk);
            if (got > 0) {
                buf.insert(buf.end(), chunk, chunk + got);
                return true;
            }
            if (got == 0) {
                return false;
            }
            if (errno != EINTR) {
                throw InputError("cannot read " + path_ + ": " + std::strerror(errno));
            }
        }
    }
    const std::string& path() const { return path_; }

private:
    std::string path_;
    int fd_ = -1;
    bool owned_ = false;
};

// Drops the consumed prefix [0, pos) of buf.
void consume(std::vector<std::uint8_t>& buf, std::size_t& pos, std::uint64_t& base) {
    buf.erase(buf.begin(), buf.begin() + static_cast<std::ptrdiff_t>(pos));
    base += pos;
    pos = 0;
}

void decode_freed_datagrams(Reader& in, FreedPrinter& out) {
    std::vector<std::uint8_t> buf;
    std::uint64_t base = 0;
    std::size_t pos = 0;
    bool more = true;
    while (more) {
        more = in.more(buf);
        while (buf.size() - pos >= 2) {
            const std::size_t length = static_cast<std::size_t>(buf[pos]) << 8 | buf[pos + 1];
            if (buf.size() - pos - 2 < length) {
                break;
            }
            const std::span<const std::uint8_t> datagram(buf.data() + pos + 2, length);
            const freed::DecodeResult r = freed::decode_d1(datagram);
            if (r.ok()) {
                out.message(base + pos + 2, r.message);
            } else {
                out.reject(base + pos + 2, r.reject, datagram);
            }
            pos += 2 + length;
        }
        consume(buf, pos, base);
        std::fflush(stdout);
    }
    if (!buf.empty()) {
        std::string what = "the record at offset " + std::to_string(base) + " is cut short";
        if (buf.size() >= 2) {
            what += " (length " + std::to_string(static_cast<unsigned>(buf[0]) << 8 | buf[1]) + ", " +
                    std::to_string(buf.size() - 2) + " bytes left)";
        }
        throw InputError(in.path() + ": " + what);
    }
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

}  // namespace

int main(int argc, char** argv) {
    std::string protocol;
    std::string input = "-";
    std::string format = "datagrams";
    for (int i = 1; i < argc; ++i) {
        std::string arg = argv[i];
        if (arg == "--help" || arg == "-h") {
            std::fwrite(kUsage.data(), 1, kUsage.size(), stdout);
            return kExitOk;
        }
        std::string value;
        bool has_value = false;
        if (const auto eq = arg.find('='); arg.starts_with("--") && eq != std::string::npos) {
            value = arg.substr(eq + 1);
            arg.erase(eq);
            has_value = true;
        }
        if (arg != "--protocol" && arg != "--input" && arg != "--format") {
            usage_error(arg.starts_with("-") ? "unknown option " + arg : "unexpected argument \"" + arg + "\"");
        }
        if (!has_value) {
            if (i + 1 >= argc) {
                usage_error(arg + " needs a value");
            }
            value = argv[++i];
        }
        (arg == "--protocol" ? protocol : arg == "--input" ? input : format) = value;
    }
    if (protocol.empty()) {
        usage_error(std::string("--protocol is required (known: ") + kKnownProtocols + ")");
    }
    if (protocol != "freed") {
        usage_error("unknown protocol \"" + protocol + "\" (known: " + kKnownProtocols + ")");
    }
    if (format != "datagrams" && format != "stream") {
        usage_error("unknown format \"" + format + "\" (known: " + kKnownFormats + ")");
    }
    if (input.empty()) {
        usage_error("--input needs a file name, or - for standard input");
    }

    try {
        Reader in(input);
        FreedPrinter out;
        if (format == "datagrams") {
            decode_freed_datagrams(in, out);
        } else {
            decode_freed_stream(in, out);
        }
    } catch (const InputError& e) {
        std::fflush(stdout);
        std::fprintf(stderr, "vset-decode: %s\n", e.what());
        return kExitInput;
    }
    if (std::fflush(stdout) != 0 || std::ferror(stdout)) {
        std::fprintf(stderr, "vset-decode: cannot write the output\n");
        return kExitInput;
    }
    return kExitOk;
}
