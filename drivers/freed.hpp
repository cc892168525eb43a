// FreeD (Vinten/Radamec "free-d") message D1: the codec. Facts: shared/reference/protocols.md.
//
// Pure functions, no I/O: the UDP driver, the simulator and the decoding tool all use them.
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <string_view>

namespace vset::drivers::freed {

constexpr std::size_t kD1Size = 29;
constexpr std::uint8_t kD1Type = 0xD1;
constexpr std::uint8_t kAnyCamera = 0xFF;

// A D1 message in physical units (angles in degrees, positions in millimetres), zoom, focus
// and spare as raw counts (their meaning is vendor-specific and belongs to the lens model).
struct D1 {
    std::uint8_t camera = 0;
    double pan_deg = 0.0;   // +-180, positive turns right
    double tilt_deg = 0.0;  // +-90, positive up
    double roll_deg = 0.0;  // positive clockwise seen from behind
    double x_mm = 0.0;      // 1/64 mm units on the wire
    double y_mm = 0.0;
    double z_mm = 0.0;        // height, positive up
    std::uint32_t zoom = 0;   // unsigned 24-bit
    std::uint32_t focus = 0;  // unsigned 24-bit
    std::uint16_t spare = 0;
};

enum class Reject : std::uint8_t { none, wrong_length, wrong_type, bad_checksum };
std::string_view reject_reason(Reject r);  // "wrong length", "wrong message type", "bad checksum"

struct DecodeResult {
    Reject reject = Reject::none;
    D1 message;
    bool ok() const { return reject == Reject::none; }
};

// Decodes one datagram (exactly one D1 message).
DecodeResult decode_d1(std::span<const std::uint8_t> bytes);
// Encodes with the checksum; angles and positions are rounded to the nearest wire unit and
// saturated to the 24-bit range.
std::array<std::uint8_t, kD1Size> encode_d1(const D1& m);
// (0x40 - sum(bytes)) mod 256 over the message without its checksum byte.
std::uint8_t checksum(std::span<const std::uint8_t> bytes_without_checksum);

}  // namespace vset::drivers::freed
