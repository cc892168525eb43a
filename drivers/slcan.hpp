// slcan: the Lawicel ASCII protocol of serial-line CAN adapters (CANUSB, CAN232, CANable and
// most USB-serial CAN dongles; shared/reference/protocols.md), and the `candump -L` text form of
// can-utils, which tools and captures use for the same frames.
//
// Every command and every frame is one line of printable ASCII ended by CR (0x0D):
//   host -> adapter   S0..S8 bit rate (10k 20k 50k 100k 125k 250k 500k 800k 1M bit/s),
//                     O open, L open listen-only, C close, Z1 / Z0 timestamps on / off,
//                     F read status flags, V version, N serial number,
//                     tIIIL<data> / TIIIIIIIIL<data> / rIIIL / RIIIIIIIIL transmit a frame
//   adapter -> host   CR alone = OK, BEL (0x07) = error (instead of CR), z / Z = transmit OK,
//                     Fxx status flags, Vxxxx version, Nxxxx serial number,
//                     received frames in the same t/T/r/R form as transmits
// Frames: `t` + 3 hex id digits (11-bit id) or `T` + 8 hex digits (29-bit id), one length digit
// 0..8, two hex digits per data byte (none for the remote frames r/R); with timestamps on (Z1),
// 4 hex digits of milliseconds follow, counting 0..0xEA5F (59999) and wrapping to 0.
// Example: TPDO1 from node 5 with position 0x00012345 is "t185445230100" CR.
//
// Parsing here is of single lines (without their CR); SlcanSplitter cuts a byte stream into
// lines and BELs. A line that does not parse is rejected with a reason; a valid frame line that
// follows garbage without a CR in between is still found (the garbage is counted).
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "drivers/can_frame.hpp"

namespace vset::drivers::slcan {

constexpr std::uint8_t kCr = 0x0D;
constexpr std::uint8_t kBel = 0x07;
constexpr std::uint32_t kTimestampModulus = 60000;  // timestamps run 0..0xEA5F (59999) ms, then wrap
// The longest valid line: "T" + 8 id digits + 1 length digit + 16 data digits + 4 timestamp digits.
constexpr std::size_t kMaxLineLength = 30;

// Bit rates of S0..S8, in bit/s.
constexpr std::array<int, 9> kBitrates = {10000, 20000, 50000, 100000, 125000, 250000, 500000, 800000, 1000000};
// The S code (0..8) of a bit rate, or -1 when the Lawicel protocol has none for it.
int bitrate_code(int bits_per_second);

// Commands, CR included.
std::string bitrate_command(int code);  // "S6\r"; code 0..8
inline constexpr std::string_view kOpen = "O\r";
inline constexpr std::string_view kListenOnly = "L\r";
inline constexpr std::string_view kClose = "C\r";
inline constexpr std::string_view kTimestampsOn = "Z1\r";
inline constexpr std::string_view kTimestampsOff = "Z0\r";
inline constexpr std::string_view kStatus = "F\r";

// Status flag bits of the F reply.
namespace status {
constexpr std::uint8_t kRxFifoFull = 0x01;
constexpr std::uint8_t kTxFifoFull = 0x02;
constexpr std::uint8_t kErrorWarning = 0x04;
constexpr std::uint8_t kDataOverrun = 0x08;
constexpr std::uint8_t kErrorPassive = 0x20;
constexpr std::uint8_t kArbitrationLost = 0x40;
constexpr std::uint8_t kBusError = 0x80;
}  // namespace status

// A frame as a line, CR included: "t1854452301 00" without the space, then the timestamp when
// given (taken modulo 60000). The frame must be valid().
std::string encode_frame(const CanFrame& frame, std::optional<std::uint32_t> timestamp_ms = {});

enum class Reject : std::uint8_t {
    none,
    malformed,      // not an slcan line: unknown first character, cut short, CAN FD, too long
    bad_hex,        // a character that should be a hex digit is not
    wrong_length,   // length digit above 8, or the line's length does not fit it
    bad_id,         // an 11-bit id above 0x7FF or a 29-bit id above 0x1FFFFFFF
    bad_timestamp,  // a timestamp above 0xEA5F
};
// "malformed slcan line", "bad hex", "wrong length", "bad id", "bad timestamp".
std::string_view reject_reason(Reject r);

struct Line {
    enum class Kind : std::uint8_t {
        frame,            // t/T/r/R: a received (or, from the host, a transmitted) frame
        ok,               // an empty line: the CR that acknowledges a command
        transmit_ok,      // "z" / "Z": the adapter sent a frame
        status,           // "Fxx": value = the status flags
        version,          // "Vxxxx" or "vxxxx": text
        serial_number,    // "Nxxxx": text
        bitrate,          // "S0".."S8": value = the code
        open,             // "O"
        listen_only,      // "L"
        close,            // "C"
        timestamps,       // "Z0" / "Z1": value = 0 / 1
        status_request,   // "F"
        version_request,  // "V"
        serial_request,   // "N"
        reject,           // see `reject`
    };
    Kind kind = Kind::reject;
    Reject reject = Reject::none;
    CanFrame frame;                             // kind frame
    std::optional<std::uint32_t> timestamp_ms;  // kind frame, with timestamps on
    int value = 0;
    std::string text;
    // Bytes of garbage before a frame line that was found behind them (the line then parses
    // from there); 0 otherwise.
    std::size_t garbage = 0;
};

// Parses one line (its CR removed). Accepts every form above from either side; the caller
// decides which kinds it expects. A line that is not valid as a whole but ends in a valid frame
// line after some garbage is that frame (with `garbage` set).
Line parse_line(std::string_view line);

// Cuts a byte stream into lines and BEL bytes, as it arrives.
class SlcanSplitter {
public:
    struct Token {
        enum class Kind : std::uint8_t { line, bel, overlong };
        Kind kind = Kind::line;
        std::string_view text;     // the line without its CR (valid during the callback only)
        std::uint64_t offset = 0;  // stream offset of the token's first byte
        std::size_t length = 0;    // bytes the token spans (its CR included)
    };

    // Splits `bytes` (appended to what is pending) into tokens. A LF right after a CR is
    // skipped (captures written with CR LF). A BEL ends a pending partial line, which is then
    // delivered as a line (it will not parse). A line longer than `max_line` without a CR is
    // delivered as `overlong` (text and length: its first max_line + 1 bytes) when the limit is
    // passed, and the rest of it up to the next CR or BEL is dropped.
    template <typename F>
    void feed(std::span<const std::uint8_t> bytes, F&& on_token) {
        for (const std::uint8_t b : bytes) {
            const std::uint64_t at = offset_++;
            if (b == '\n' && after_cr_) {
                after_cr_ = false;
                continue;
            }
            after_cr_ = false;
            if (b == kCr || b == kBel) {
                if (dropping_) {
                    dropping_ = false;
                    pending_.clear();
                    if (b == kCr) {
                        after_cr_ = true;
                        continue;
                    }
                } else if (b == kCr) {
                    after_cr_ = true;
                    emit(Token::Kind::line, at + 1, on_token);
                    continue;
                } else if (!pending_.empty()) {
                    emit(Token::Kind::line, at, on_token);
                }
                Token t;
                t.kind = Token::Kind::bel;
                t.offset = at;
                t.length = 1;
                on_token(t);
                continue;
            }
            if (dropping_) {
                continue;
            }
            if (pending_.empty()) {
                start_ = at;
            }
            pending_.push_back(static_cast<char>(b));
            if (pending_.size() > max_line_) {
                Token t;
                t.kind = Token::Kind::overlong;
                t.text = pending_;
                t.offset = start_;
                t.length = pending_.size();
                on_token(t);
                dropping_ = true;
            }
        }
    }
    // Bytes of an unfinished line (or of an overlong one being dropped).
    std::size_t pending() const { return pending_.size(); }
    std::uint64_t pending_offset() const { return start_; }
    void reset() {
        pending_.clear();
        dropping_ = false;
        after_cr_ = false;
    }
    void set_max_line(std::size_t n) { max_line_ = n; }

private:
    template <typename F>
    void emit(Token::Kind kind, std::uint64_t end, F& on_token) {
        Token t;
        t.kind = kind;
        t.text = pending_;
        t.offset = pending_.empty() ? end - 1 : start_;
        t.length = static_cast<std::size_t>(end - t.offset);
        on_token(t);
        pending_.clear();
    }

    std::string pending_;
    std::uint64_t offset_ = 0;
    std::uint64_t start_ = 0;
    std::size_t max_line_ = 2 * kMaxLineLength;  // some slack for garbage in front of a frame
    bool dropping_ = false;
    bool after_cr_ = false;
};

// Turns the wrapping 0..59999 ms adapter timestamps into a continuous count (the first one read
// is its own value; each next one is taken as the shortest forward step from the previous).
class TimestampUnwrapper {
public:
    std::int64_t unwrap(std::uint32_t ms);
    void reset() { have_ = false; }

private:
    bool have_ = false;
    std::uint32_t last_ = 0;
    std::int64_t total_ = 0;
};

}  // namespace vset::drivers::slcan

namespace vset::drivers::candump {

// One line of `candump -L` (can-utils' log format, also written by `log2asc`'s counterpart
// `asc2log` and read by `canplayer`):  (1436509052.249713) can0 185#45230100
// 3 id digits: an 11-bit id; 8 digits: a 29-bit id; "#R" (optionally followed by a length
// digit) a remote frame; "##" a CAN FD frame (rejected here).
struct LogLine {
    std::int64_t seconds = 0;
    std::int64_t microseconds = 0;
    std::string interface;
    CanFrame frame;
};

enum class Reject : std::uint8_t { none, malformed, bad_hex, wrong_length, bad_id, fd_frame };
// "malformed candump line", "bad hex", "wrong length", "bad id", "CAN FD frame".
std::string_view reject_reason(Reject r);

// Parses one line (without its newline); trailing CR or spaces, and a direction field " R" /
// " T" after the frame (asc2log writes one), are ignored.
Reject parse_line(std::string_view line, LogLine& out);
// Formats a line the way `candump -L` writes it (no newline).
std::string format_line(const LogLine& l);

}  // namespace vset::drivers::candump
