#include "drivers/flock_of_birds.hpp"

#include <cmath>
#include <stdexcept>
#include <string>

namespace vset::drivers::flock {

std::size_t record_words(RecordFormat f) {
    return f == RecordFormat::position_quaternion ? 7 : 6;
}

std::size_t record_bytes(RecordFormat f, bool group_mode) {
    return 2 * record_words(f) + (group_mode ? 1 : 0);
}

std::string_view format_name(RecordFormat f) {
    return f == RecordFormat::position_quaternion ? "position-quaternion" : "position-angles";
}

std::int16_t decode_word(std::uint8_t lo, std::uint8_t hi) {
    const unsigned bits = ((static_cast<unsigned>(lo & 0x7F) << 1) | (static_cast<unsigned>(hi & 0x7F) << 8)) << 1;
    return static_cast<std::int16_t>(static_cast<std::uint16_t>(bits & 0xFFFF));
}

std::array<std::uint8_t, 2> encode_word(std::int16_t w, bool first) {
    const auto u = static_cast<std::uint16_t>(w);
    const auto lo = static_cast<std::uint8_t>(((u >> 2) & 0x7F) | (first ? kPhasingBit : 0));
    const auto hi = static_cast<std::uint8_t>((u >> 9) & 0x7F);
    return {lo, hi};
}

double full_scale_inches(PositionScale s) {
    return s == PositionScale::extended ? 144.0 : 36.0;
}

double position_inches(std::int16_t w, PositionScale s) {
    return static_cast<double>(w) * full_scale_inches(s) / 32768.0;
}

double angle_degrees(std::int16_t w) {
    return static_cast<double>(w) * 180.0 / 32768.0;
}

double quaternion_component(std::int16_t w) {
    return static_cast<double>(w) / 32768.0;
}

namespace {

// counts (a value in word units) to the nearest multiple of 4, saturated to the word's range.
std::int16_t saturated_word(double counts) {
    if (std::isnan(counts)) {
        return 0;
    }
    const double steps = std::round(counts / 4.0);
    if (steps <= -8192.0) {
        return -32768;
    }
    if (steps >= 8191.0) {
        return 32764;
    }
    return static_cast<std::int16_t>(static_cast<int>(steps) * 4);
}

}  // namespace

std::int16_t position_word(double inches, PositionScale s) {
    return saturated_word(inches * 32768.0 / full_scale_inches(s));
}

std::int16_t angle_word(double degrees) {
    if (!std::isfinite(degrees)) {
        return 0;
    }
    // One turn is 16384 steps of 4 counts; fmod first, so any finite input stays in range.
    const double steps = std::round(std::fmod(degrees, 360.0) * (32768.0 / 180.0 / 4.0));  // [-16384, 16384]
    long s = static_cast<long>(steps) % 16384;
    if (s < 0) {
        s += 16384;
    }
    if (s >= 8192) {
        s -= 16384;  // [-8192, 8191]: -180 .. 179.978 degrees
    }
    return static_cast<std::int16_t>(s * 4);
}

std::int16_t quaternion_word(double component) {
    return saturated_word(component * 32768.0);
}

Record decode_record(std::span<const std::uint8_t> bytes, RecordFormat format, bool group_mode, PositionScale scale) {
    const std::size_t want = record_bytes(format, group_mode);
    if (bytes.size() != want) {
        throw std::invalid_argument("Flock of Birds record: expected " + std::to_string(want) + " bytes, got " +
                                    std::to_string(bytes.size()));
    }
    Record r;
    r.format = format;
    const std::size_t words = record_words(format);
    for (std::size_t i = 0; i < words; ++i) {
        r.words[i] = decode_word(bytes[2 * i], bytes[2 * i + 1]);
    }
    r.x_in = position_inches(r.words[0], scale);
    r.y_in = position_inches(r.words[1], scale);
    r.z_in = position_inches(r.words[2], scale);
    if (format == RecordFormat::position_angles) {
        r.azimuth_deg = angle_degrees(r.words[3]);
        r.elevation_deg = angle_degrees(r.words[4]);
        r.roll_deg = angle_degrees(r.words[5]);
    } else {
        r.qw = quaternion_component(r.words[3]);
        r.qx = quaternion_component(r.words[4]);
        r.qy = quaternion_component(r.words[5]);
        r.qz = quaternion_component(r.words[6]);
    }
    if (group_mode) {
        r.has_address = true;
        r.address = bytes[2 * words];
    }
    return r;
}

std::vector<std::uint8_t> encode_record(std::span<const std::int16_t> words, bool group_mode, std::uint8_t address) {
    std::vector<std::uint8_t> out;
    out.reserve(2 * words.size() + 1);
    for (std::size_t i = 0; i < words.size(); ++i) {
        const auto b = encode_word(words[i], i == 0);
        out.push_back(b[0]);
        out.push_back(b[1]);
    }
    if (group_mode) {
        out.push_back(static_cast<std::uint8_t>(address & 0x7F));
    }
    return out;
}

namespace command {

std::uint8_t format(RecordFormat f) {
    return f == RecordFormat::position_quaternion ? kPositionQuaternion : kPositionAngles;
}

std::uint8_t to_bird(std::uint8_t address) {
    if (address < 1 || address > kMaxPrefixAddress) {
        throw std::invalid_argument("Flock of Birds: bird address " + std::to_string(address) +
                                    " cannot be addressed with 0xF0 + address (1..14)");
    }
    return static_cast<std::uint8_t>(kToBird + address);
}

std::array<std::uint8_t, 3> group_mode(bool on) {
    return {kChangeValue, kGroupModeParameter, static_cast<std::uint8_t>(on ? 1 : 0)};
}

}  // namespace command

RecordScanner::RecordScanner(std::size_t record_bytes) : size_(record_bytes) {
    if (record_bytes < 2 || record_bytes > kMaxRecordBytes) {
        throw std::invalid_argument("Flock of Birds scanner: record size " + std::to_string(record_bytes) +
                                    " out of range");
    }
}

std::size_t RecordScanner::reset() {
    const std::size_t n = have_;
    have_ = 0;
    return n;
}

}  // namespace vset::drivers::flock
