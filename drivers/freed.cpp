#include "drivers/freed.hpp"

#include <cmath>

namespace vset::drivers::freed {

namespace {

constexpr double kAngleUnitsPerDegree = 32768.0;
constexpr double kPositionUnitsPerMm = 64.0;
constexpr std::int32_t kS24Min = -0x800000;
constexpr std::int32_t kS24Max = 0x7FFFFF;
constexpr std::uint32_t kU24Max = 0xFFFFFF;

std::uint32_t read_u24(std::span<const std::uint8_t> b, std::size_t at) {
    return static_cast<std::uint32_t>(b[at]) << 16 | static_cast<std::uint32_t>(b[at + 1]) << 8 |
           static_cast<std::uint32_t>(b[at + 2]);
}

std::int32_t read_s24(std::span<const std::uint8_t> b, std::size_t at) {
    auto v = static_cast<std::int32_t>(read_u24(b, at));
    // 0x1000000, not 0xFFFFFF: the latter leaves every negative value one LSB too high.
    if (v & 0x800000) {
        v -= 0x1000000;
    }
    return v;
}

void write_u24(std::array<std::uint8_t, kD1Size>& b, std::size_t at, std::uint32_t v) {
    b[at] = static_cast<std::uint8_t>(v >> 16);
    b[at + 1] = static_cast<std::uint8_t>(v >> 8);
    b[at + 2] = static_cast<std::uint8_t>(v);
}

// Rounds to the nearest wire unit and saturates; NaN becomes 0 so a bad input cannot produce an
// arbitrary wire value.
std::int32_t to_s24(double units) {
    if (std::isnan(units)) {
        return 0;
    }
    if (units <= static_cast<double>(kS24Min)) {
        return kS24Min;
    }
    if (units >= static_cast<double>(kS24Max)) {
        return kS24Max;
    }
    return static_cast<std::int32_t>(std::lround(units));
}

void write_s24(std::array<std::uint8_t, kD1Size>& b, std::size_t at, double units) {
    // Two's complement in 24 bits is the low 24 bits of the 32-bit value.
    write_u24(b, at, static_cast<std::uint32_t>(to_s24(units)) & kU24Max);
}

}  // namespace

std::string_view reject_reason(Reject r) {
    switch (r) {
        case Reject::none:
            return "none";
        case Reject::wrong_length:
            return "wrong length";
        case Reject::wrong_type:
            return "wrong message type";
        case Reject::bad_checksum:
            return "bad checksum";
    }
    return "unknown";
}

std::uint8_t checksum(std::span<const std::uint8_t> bytes_without_checksum) {
    unsigned sum = 0;
    for (const std::uint8_t b : bytes_without_checksum) {
        sum += b;
    }
    return static_cast<std::uint8_t>(0x40u - sum);
}

DecodeResult decode_d1(std::span<const std::uint8_t> bytes) {
    DecodeResult r;
    if (bytes.size() != kD1Size) {
        r.reject = Reject::wrong_length;
        return r;
    }
    // The checksum covers the type byte too, so it is checked first: a corrupted message always
    // reports "bad checksum", and "wrong message type" means an intact message of another type.
    if (checksum(bytes.first(kD1Size - 1)) != bytes[kD1Size - 1]) {
        r.reject = Reject::bad_checksum;
        return r;
    }
    if (bytes[0] != kD1Type) {
        r.reject = Reject::wrong_type;
        return r;
    }
    D1& m = r.message;
    m.camera = bytes[1];
    m.pan_deg = read_s24(bytes, 2) / kAngleUnitsPerDegree;
    m.tilt_deg = read_s24(bytes, 5) / kAngleUnitsPerDegree;
    m.roll_deg = read_s24(bytes, 8) / kAngleUnitsPerDegree;
    m.x_mm = read_s24(bytes, 11) / kPositionUnitsPerMm;
    m.y_mm = read_s24(bytes, 14) / kPositionUnitsPerMm;
    m.z_mm = read_s24(bytes, 17) / kPositionUnitsPerMm;
    m.zoom = read_u24(bytes, 20);
    m.focus = read_u24(bytes, 23);
    m.spare = static_cast<std::uint16_t>(bytes[26] << 8 | bytes[27]);
    return r;
}

std::array<std::uint8_t, kD1Size> encode_d1(const D1& m) {
    std::array<std::uint8_t, kD1Size> b{};
    b[0] = kD1Type;
    b[1] = m.camera;
    write_s24(b, 2, m.pan_deg * kAngleUnitsPerDegree);
    write_s24(b, 5, m.tilt_deg * kAngleUnitsPerDegree);
    write_s24(b, 8, m.roll_deg * kAngleUnitsPerDegree);
    write_s24(b, 11, m.x_mm * kPositionUnitsPerMm);
    write_s24(b, 14, m.y_mm * kPositionUnitsPerMm);
    write_s24(b, 17, m.z_mm * kPositionUnitsPerMm);
    write_u24(b, 20, m.zoom > kU24Max ? kU24Max : m.zoom);
    write_u24(b, 23, m.focus > kU24Max ? kU24Max : m.focus);
    b[26] = static_cast<std::uint8_t>(m.spare >> 8);
    b[27] = static_cast<std::uint8_t>(m.spare);
    b[28] = checksum(std::span<const std::uint8_t>(b).first(kD1Size - 1));
    return b;
}

}  // namespace vset::drivers::freed
