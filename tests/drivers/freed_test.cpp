#include "drivers/freed.hpp"

#include <array>
#include <cstdint>
#include <random>
#include <vector>

#include <gtest/gtest.h>

namespace vset::drivers::freed {
namespace {

// The vector from shared/reference/protocols.md.
const std::array<std::uint8_t, kD1Size> kSpecVector = {0xD1, 0x01, 0x2D, 0x00, 0x00, 0xF1, 0x00, 0x00, 0x00, 0x40,
                                                       0x00, 0x00, 0xFA, 0x00, 0xFD, 0x8E, 0xE0, 0x01, 0x77, 0x00,
                                                       0x08, 0x00, 0x00, 0x00, 0x10, 0x00, 0x12, 0x34, 0xD5};

D1 spec_message() {
    D1 m;
    m.camera = 1;
    m.pan_deg = 90.0;
    m.tilt_deg = -30.0;
    m.roll_deg = 0.5;
    m.x_mm = 1000.0;
    m.y_mm = -2500.5;
    m.z_mm = 1500.0;
    m.zoom = 0x080000;
    m.focus = 0x001000;
    m.spare = 0x1234;
    return m;
}

// Sets a 24-bit field and fixes the checksum.
std::array<std::uint8_t, kD1Size> with_field(std::array<std::uint8_t, kD1Size> b, std::size_t at, std::uint32_t v) {
    b[at] = static_cast<std::uint8_t>(v >> 16);
    b[at + 1] = static_cast<std::uint8_t>(v >> 8);
    b[at + 2] = static_cast<std::uint8_t>(v);
    b[28] = checksum(std::span<const std::uint8_t>(b).first(28));
    return b;
}

TEST(FreedD1, SpecVectorDecodesExactly) {
    const DecodeResult r = decode_d1(kSpecVector);
    ASSERT_TRUE(r.ok()) << reject_reason(r.reject);
    EXPECT_EQ(r.message.camera, 1);
    EXPECT_EQ(r.message.pan_deg, 90.0);
    EXPECT_EQ(r.message.tilt_deg, -30.0);
    EXPECT_EQ(r.message.roll_deg, 0.5);
    EXPECT_EQ(r.message.x_mm, 1000.0);
    EXPECT_EQ(r.message.y_mm, -2500.5);
    EXPECT_EQ(r.message.z_mm, 1500.0);
    EXPECT_EQ(r.message.zoom, 0x080000u);
    EXPECT_EQ(r.message.focus, 0x001000u);
    EXPECT_EQ(r.message.spare, 0x1234);
}

TEST(FreedD1, SpecVectorEncodesByteForByte) {
    EXPECT_EQ(encode_d1(spec_message()), kSpecVector);
}

TEST(FreedD1, ChecksumOfSpecVector) {
    EXPECT_EQ(checksum(std::span<const std::uint8_t>(kSpecVector).first(28)), 0xD5);
    // The whole message, checksum included, sums to 0x40 (mod 256).
    EXPECT_EQ(checksum(kSpecVector), 0x00);
}

TEST(FreedD1, RoundTripWithinQuantisation) {
    std::mt19937_64 rng(12345);
    std::uniform_real_distribution<double> pan(-180.0, 180.0);
    std::uniform_real_distribution<double> tilt(-90.0, 90.0);
    std::uniform_real_distribution<double> pos(-130000.0, 130000.0);
    std::uniform_int_distribution<std::uint32_t> u24(0, 0xFFFFFF);
    std::uniform_int_distribution<int> u8(0, 255);
    std::uniform_int_distribution<int> u16(0, 0xFFFF);
    for (int i = 0; i < 2000; ++i) {
        D1 m;
        m.camera = static_cast<std::uint8_t>(u8(rng));
        m.pan_deg = pan(rng);
        m.tilt_deg = tilt(rng);
        m.roll_deg = pan(rng);
        m.x_mm = pos(rng);
        m.y_mm = pos(rng);
        m.z_mm = pos(rng);
        m.zoom = u24(rng);
        m.focus = u24(rng);
        m.spare = static_cast<std::uint16_t>(u16(rng));
        const DecodeResult r = decode_d1(encode_d1(m));
        ASSERT_TRUE(r.ok());
        // Rounding to the nearest unit: error at most half a unit.
        const double half_angle = 0.5 / 32768.0 + 1e-12;
        const double half_pos = 0.5 / 64.0 + 1e-9;
        EXPECT_EQ(r.message.camera, m.camera);
        EXPECT_NEAR(r.message.pan_deg, m.pan_deg, half_angle);
        EXPECT_NEAR(r.message.tilt_deg, m.tilt_deg, half_angle);
        EXPECT_NEAR(r.message.roll_deg, m.roll_deg, half_angle);
        EXPECT_NEAR(r.message.x_mm, m.x_mm, half_pos);
        EXPECT_NEAR(r.message.y_mm, m.y_mm, half_pos);
        EXPECT_NEAR(r.message.z_mm, m.z_mm, half_pos);
        EXPECT_EQ(r.message.zoom, m.zoom);
        EXPECT_EQ(r.message.focus, m.focus);
        EXPECT_EQ(r.message.spare, m.spare);
        // Decoded values are on the wire grid, so a second round trip is exact.
        EXPECT_EQ(encode_d1(r.message), encode_d1(m));
    }
}

TEST(FreedD1, NegativeOneLsbIsExact) {
    // 0xFFFFFF is -1: the buggy "-= 0xFFFFFF" extension would give 0.
    const DecodeResult r = decode_d1(with_field(kSpecVector, 2, 0xFFFFFF));
    ASSERT_TRUE(r.ok());
    EXPECT_EQ(r.message.pan_deg, -1.0 / 32768.0);

    D1 m;
    m.pan_deg = -0.000030;  // nearest unit is -1 (-0.0000305 deg)
    const auto b = encode_d1(m);
    EXPECT_EQ(b[2], 0xFF);
    EXPECT_EQ(b[3], 0xFF);
    EXPECT_EQ(b[4], 0xFF);
    EXPECT_EQ(decode_d1(b).message.pan_deg, -1.0 / 32768.0);

    const DecodeResult x = decode_d1(with_field(kSpecVector, 11, 0xFFFFFF));
    EXPECT_EQ(x.message.x_mm, -1.0 / 64.0);
}

TEST(FreedD1, SignBoundaries) {
    EXPECT_EQ(decode_d1(with_field(kSpecVector, 5, 0x800000)).message.tilt_deg, -8388608.0 / 32768.0);
    EXPECT_EQ(decode_d1(with_field(kSpecVector, 5, 0x7FFFFF)).message.tilt_deg, 8388607.0 / 32768.0);
    EXPECT_EQ(decode_d1(with_field(kSpecVector, 17, 0x800000)).message.z_mm, -8388608.0 / 64.0);
    EXPECT_EQ(decode_d1(with_field(kSpecVector, 17, 0x000000)).message.z_mm, 0.0);
    // Zoom and focus are unsigned: the top bit is not a sign.
    EXPECT_EQ(decode_d1(with_field(kSpecVector, 20, 0xFFFFFF)).message.zoom, 0xFFFFFFu);
    EXPECT_EQ(decode_d1(with_field(kSpecVector, 23, 0x800000)).message.focus, 0x800000u);
}

TEST(FreedD1, ExtremesAndSaturation) {
    D1 m;
    m.pan_deg = 180.0;
    m.tilt_deg = -180.0;
    m.roll_deg = 90.0;
    DecodeResult r = decode_d1(encode_d1(m));
    EXPECT_EQ(r.message.pan_deg, 180.0);
    EXPECT_EQ(r.message.tilt_deg, -180.0);
    EXPECT_EQ(r.message.roll_deg, 90.0);

    m = D1{};
    m.pan_deg = 1000.0;  // beyond 24 bits: saturates to the largest wire value
    m.tilt_deg = -1000.0;
    m.x_mm = 1e9;
    m.y_mm = -1e9;
    m.zoom = 0x12345678;  // wider than 24 bits
    m.focus = 0xFFFFFFFF;
    r = decode_d1(encode_d1(m));
    ASSERT_TRUE(r.ok());
    EXPECT_EQ(r.message.pan_deg, 8388607.0 / 32768.0);
    EXPECT_EQ(r.message.tilt_deg, -8388608.0 / 32768.0);
    EXPECT_EQ(r.message.x_mm, 8388607.0 / 64.0);
    EXPECT_EQ(r.message.y_mm, -8388608.0 / 64.0);
    EXPECT_EQ(r.message.zoom, 0xFFFFFFu);
    EXPECT_EQ(r.message.focus, 0xFFFFFFu);
}

TEST(FreedD1, RejectsWrongLength) {
    std::vector<std::uint8_t> v(kSpecVector.begin(), kSpecVector.end());
    EXPECT_EQ(decode_d1(std::span<const std::uint8_t>(v).first(28)).reject, Reject::wrong_length);
    v.push_back(0x00);  // 30 bytes; the first 29 are still a valid message
    EXPECT_EQ(decode_d1(v).reject, Reject::wrong_length);
    EXPECT_EQ(decode_d1(std::span<const std::uint8_t>()).reject, Reject::wrong_length);
    EXPECT_EQ(reject_reason(Reject::wrong_length), "wrong length");
}

TEST(FreedD1, RejectsWrongTypeWithValidChecksum) {
    auto b = kSpecVector;
    b[0] = 0xD0;
    b[28] = checksum(std::span<const std::uint8_t>(b).first(28));
    const DecodeResult r = decode_d1(b);
    EXPECT_EQ(r.reject, Reject::wrong_type);
    EXPECT_FALSE(r.ok());
    EXPECT_EQ(reject_reason(Reject::wrong_type), "wrong message type");
}

TEST(FreedD1, RejectsBadChecksum) {
    auto b = kSpecVector;
    b[28] = 0xD4;
    EXPECT_EQ(decode_d1(b).reject, Reject::bad_checksum);
    EXPECT_EQ(reject_reason(Reject::bad_checksum), "bad checksum");
}

TEST(FreedD1, EverySingleByteCorruptionIsRejected) {
    for (std::size_t i = 0; i < kD1Size; ++i) {
        for (int delta = 1; delta < 256; ++delta) {
            auto b = kSpecVector;
            b[i] = static_cast<std::uint8_t>(b[i] + delta);
            const DecodeResult r = decode_d1(b);
            ASSERT_EQ(r.reject, Reject::bad_checksum) << "byte " << i << " + " << delta;
            // A rejected result carries no decoded values.
            EXPECT_EQ(r.message.camera, 0);
            EXPECT_EQ(r.message.pan_deg, 0.0);
            EXPECT_EQ(r.message.zoom, 0u);
        }
    }
}

}  // namespace
}  // namespace vset::drivers::freed
