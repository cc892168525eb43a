// Ascension Flock of Birds (RS-232): the byte codec (shared/reference/protocols.md).
//
// A record is a run of 16-bit words, each sent as two bytes (lo, hi), least-significant byte first,
// 7 data bits per byte. The first byte of a record has its MSB set (the phasing bit); every other
// byte has MSB 0. A word is
//   w = int16(((lo & 0x7F) << 1 | hi << 8) << 1)
// so it carries 14 significant bits (the two lowest bits are always 0: the wire step is 4).
// Spec vector: bytes `80 20` are w = 16384, i.e. 90.0 degrees.
//
// Records (word order as sent):
//   POSITION/ANGLES      6 words, 12 bytes: x, y, z, azimuth (about Z), elevation (Y), roll (X)
//   POSITION/QUATERNION  7 words, 14 bytes: x, y, z, q0 (w), q1 (x), q2 (y), q3 (z)
// In group mode one more byte, the bird's bus address (MSB 0), follows each record.
// Scaling: position = w * 36 / 32768 inches (standard transmitter; w * 144 / 32768 with the
// extended-range transmitter), angles = w * 180 / 32768 degrees, quaternion components = w / 32768.
// All in the Flock's transmitter frame: X forward, Y right, Z down (drivers/flock_source.hpp turns
// that into vset's conventions).
//
// Commands are single ASCII bytes: 'B' point (one record, or one per bird in group mode; it also
// ends a stream), '@' stream, 'Y' POSITION/ANGLES, ']' POSITION/QUATERNION, 'P' <parameter>
// <value> change value (parameter 35: group mode), and 0xF0 + address, a prefix that sends the
// next command to one bird on the bus (addresses 1..14).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <span>
#include <string_view>
#include <vector>

namespace vset::drivers::flock {

constexpr std::uint8_t kPhasingBit = 0x80;

enum class RecordFormat : std::uint8_t { position_angles, position_quaternion };
enum class PositionScale : std::uint8_t { standard, extended };  // 36 or 144 inches full scale

constexpr std::size_t kMaxWords = 7;
constexpr std::size_t kMaxRecordBytes = 2 * kMaxWords + 1;

std::size_t record_words(RecordFormat f);  // 6 or 7
// 12 or 14 bytes, plus the address byte in group mode.
std::size_t record_bytes(RecordFormat f, bool group_mode);
std::string_view format_name(RecordFormat f);  // "position-angles", "position-quaternion"

// The word of bytes (lo, hi); the phasing bit of `lo` (and bit 7 of `hi`) is ignored.
std::int16_t decode_word(std::uint8_t lo, std::uint8_t hi);
// The bytes of w (its two lowest bits are dropped: the wire cannot carry them); `first` sets the
// phasing bit on lo.
std::array<std::uint8_t, 2> encode_word(std::int16_t w, bool first);

double full_scale_inches(PositionScale s);  // 36 or 144
double position_inches(std::int16_t w, PositionScale s);
double angle_degrees(std::int16_t w);
double quaternion_component(std::int16_t w);

// The nearest word a value can be sent as (a multiple of 4): positions and quaternion components
// saturate at the word's ends (-32768 .. 32764), angles wrap (180 degrees is sent as -180).
// NaN sends 0.
std::int16_t position_word(double inches, PositionScale s);
std::int16_t angle_word(double degrees);
std::int16_t quaternion_word(double component);

// One decoded record, in the Flock's units and transmitter frame.
struct Record {
    RecordFormat format = RecordFormat::position_angles;
    std::array<std::int16_t, kMaxWords> words{};  // as sent; record_words(format) are used
    double x_in = 0.0, y_in = 0.0, z_in = 0.0;    // X forward, Y right, Z down
    // position-angles: degrees, azimuth about Z, elevation about Y, roll about X
    double azimuth_deg = 0.0, elevation_deg = 0.0, roll_deg = 0.0;
    // position-quaternion: w, x, y, z (unit when the device is healthy)
    double qw = 1.0, qx = 0.0, qy = 0.0, qz = 0.0;
    bool has_address = false;  // group mode
    std::uint8_t address = 0;
};

// Decodes a complete record of record_bytes(format, group_mode) bytes; the framing (phasing bits)
// is the scanner's business and is not checked here.
Record decode_record(std::span<const std::uint8_t> bytes, RecordFormat format, bool group_mode, PositionScale scale);
// The record's bytes from its words (record_words(format) of them), with the phasing bit on the
// first byte, and `address` appended when group_mode.
std::vector<std::uint8_t> encode_record(std::span<const std::int16_t> words, bool group_mode, std::uint8_t address);

// Commands.
namespace command {
constexpr std::uint8_t kPoint = 'B';
constexpr std::uint8_t kStream = '@';
constexpr std::uint8_t kPositionAngles = 'Y';
constexpr std::uint8_t kPositionQuaternion = ']';
constexpr std::uint8_t kChangeValue = 'P';
constexpr std::uint8_t kToBird = 0xF0;  // + address
constexpr std::uint8_t kGroupModeParameter = 35;
constexpr std::uint8_t kMaxPrefixAddress = 14;

std::uint8_t format(RecordFormat f);  // 'Y' or ']'
// 0xF0 + address; address 1..14 (throws std::invalid_argument otherwise).
std::uint8_t to_bird(std::uint8_t address);
std::array<std::uint8_t, 3> group_mode(bool on);  // 'P' 35 0|1
}  // namespace command

// A resynchronising scanner over the byte stream: it frames records by the phasing bit.
//   - bytes before a phasing bit are discarded (event skipped, one per run within a feed);
//   - a record starts at a byte with the phasing bit and takes the next record_bytes - 1 bytes;
//   - a byte with the phasing bit inside a record means the record was cut short (a truncated
//     record, or a stray high bit): that record's bytes are discarded (event phasing_error) and
//     the byte starts the next record, so the record it begins is never lost.
// Every byte fed ends up in exactly one record, skipped run, phasing error or pending().
class RecordScanner {
public:
    struct Event {
        enum class Kind : std::uint8_t { record, skipped, phasing_error } kind = Kind::record;
        std::uint64_t offset = 0;             // stream offset of the first byte
        std::span<const std::uint8_t> bytes;  // the record / the discarded bytes (valid during the call)
    };

    explicit RecordScanner(std::size_t record_bytes);

    // Calls on_event(const Event&) for what the bytes complete, in stream order.
    template <typename F>
    void feed(std::span<const std::uint8_t> bytes, F&& on_event);

    // Drops a partial record (a record cut off by the end of the data) and returns how many bytes
    // it had (0: none); offsets keep counting.
    std::size_t reset();
    std::size_t pending() const { return have_; }
    std::uint64_t pending_offset() const { return start_; }
    std::span<const std::uint8_t> pending_bytes() const { return {partial_.data(), have_}; }
    std::size_t record_bytes() const { return size_; }
    std::uint64_t offset() const { return offset_; }  // bytes fed so far

private:
    std::size_t size_;
    std::array<std::uint8_t, kMaxRecordBytes> partial_{};
    std::size_t have_ = 0;
    std::uint64_t start_ = 0;   // offset of partial_[0]
    std::uint64_t offset_ = 0;  // offset of the next byte fed
};

template <typename F>
void RecordScanner::feed(std::span<const std::uint8_t> bytes, F&& on_event) {
    std::size_t i = 0;
    const std::size_t n = bytes.size();
    while (i < n) {
        if (have_ == 0) {
            std::size_t j = i;
            while (j < n && (bytes[j] & kPhasingBit) == 0) {
                ++j;
            }
            if (j > i) {
                on_event(Event{Event::Kind::skipped, offset_ + i, bytes.subspan(i, j - i)});
            }
            i = j;
            if (i == n) {
                break;
            }
            start_ = offset_ + i;
            partial_[have_++] = bytes[i++];
        } else if ((bytes[i] & kPhasingBit) != 0) {
            on_event(Event{Event::Kind::phasing_error, start_, std::span<const std::uint8_t>(partial_.data(), have_)});
            have_ = 0;  // the byte is looked at again as a record start
            continue;
        } else {
            partial_[have_++] = bytes[i++];
        }
        if (have_ == size_) {
            on_event(Event{Event::Kind::record, start_, std::span<const std::uint8_t>(partial_.data(), have_)});
            have_ = 0;
        }
    }
    offset_ += n;
}

}  // namespace vset::drivers::flock
