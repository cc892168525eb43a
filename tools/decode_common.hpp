// What every vset-decode protocol shares: the input reader, the fixed number format of the output
// lines, and the datagram-record framing of UDP captures.
//
// Output lines are written by hand, not through a JSON library, so that every number has a fixed,
// documented format and the output is byte-for-byte reproducible.
#pragma once

#include <cstdint>
#include <functional>
#include <span>
#include <stdexcept>
#include <string>
#include <vector>

namespace vset::decode {

// Unreadable input: exit status 1.
struct InputError : std::runtime_error {
    using std::runtime_error::runtime_error;
};
// Bad options for a protocol (an unknown profile or format): exit status 2.
struct UsageError : std::runtime_error {
    using std::runtime_error::runtime_error;
};

struct Options {
    std::string protocol;
    std::string format;   // empty: the protocol's default
    std::string profile;  // empty: the protocol's default
    std::string config;   // a TOML file with the protocol's settings, for protocols that need them
};

// Fixed-point with at most `decimals` decimals, trailing zeros dropped but one kept: "90.0",
// "-2500.5", "0.000031". Deterministic: printf rounding of the exact binary value.
std::string fixed(double v, int decimals = 6);
// Bytes in hex, space-separated; the first `max`, then " ...".
std::string hex(std::span<const std::uint8_t> bytes, std::size_t max = 64);
// Writes one line to standard output.
void emit(const std::string& line);
// A JSON string literal with quotes and escapes.
std::string quoted(const std::string& s);

// Reads the input as it arrives (a live serial pipe prints as it goes).
class Reader {
public:
    explicit Reader(const std::string& path);  // "-": standard input
    ~Reader();
    Reader(const Reader&) = delete;
    Reader& operator=(const Reader&) = delete;
    // Appends what is available; false at end of input. Throws InputError.
    bool more(std::vector<std::uint8_t>& buf);
    const std::string& path() const { return path_; }

private:
    std::string path_;
    int fd_ = -1;
    bool owned_ = false;
};

// The "datagrams" capture format: a sequence of records, each a 2-byte big-endian length N
// followed by N bytes (one datagram). Calls `datagram(offset of its first byte, bytes)` for each,
// as the input arrives; throws InputError when the last record is cut short.
void for_each_datagram(Reader& in, const std::function<void(std::uint64_t, std::span<const std::uint8_t>)>& datagram);

// A serial byte stream read as it arrives: calls `scan(buf, base)` after each read, where `base`
// is the input offset of buf[0]; `scan` returns how many leading bytes it has consumed. At the
// end of input, returns the offset of the unconsumed tail and leaves it in `tail`.
std::uint64_t for_each_chunk(Reader& in,
                             const std::function<std::size_t(std::span<const std::uint8_t>, std::uint64_t)>& scan,
                             std::vector<std::uint8_t>& tail);

// One protocol of vset-decode.
struct Protocol {
    const char* name;                                // --protocol NAME
    const char* summary;                             // one line for the usage text
    const char* help;                                // the protocol's formats, profiles and output lines
    int (*run)(const Options& options, Reader& in);  // 0, or throws InputError / UsageError
};

}  // namespace vset::decode
