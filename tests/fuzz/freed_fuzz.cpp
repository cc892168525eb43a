// libFuzzer target: the FreeD D1 codec (drivers/freed.hpp).
//
// Decoding: every input is classified exactly as the spec says (length, then checksum, then type),
// a decoded message matches an independent reading of the bytes (shared/reference/protocols.md),
// its values lie in the 24-bit ranges, and re-encoding it reproduces the input bytes: the codec is
// lossless for valid messages (count / 32768 and count / 64 are exact in a double, and so is the
// multiplication back, so lround and the saturation bounds return the original count).
// Encoding: a D1 built from arbitrary doubles (NaN, infinities, huge values included) encodes to a
// message that decodes, with every field rounded to the nearest wire unit or saturated.
//
// A violated invariant is __builtin_trap(), so libFuzzer reports it as a crash with the input.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>

#include "drivers/freed.hpp"

namespace freed = vset::drivers::freed;

namespace {

void check(bool ok) {
    if (!ok) {
        __builtin_trap();
    }
}

std::int32_t spec_s24(const std::uint8_t* b) {
    std::int32_t v = b[0] << 16 | b[1] << 8 | b[2];
    if (v & 0x800000) {
        v -= 0x1000000;
    }
    return v;
}

std::uint32_t spec_u24(const std::uint8_t* b) {
    return static_cast<std::uint32_t>(b[0]) << 16 | static_cast<std::uint32_t>(b[1]) << 8 | b[2];
}

// The count the encoder must write for `units`: NaN 0, else rounded and saturated to s24.
double expected_count(double units) {
    if (std::isnan(units)) {
        return 0.0;
    }
    if (units <= -8388608.0) {
        return -8388608.0;
    }
    if (units >= 8388607.0) {
        return 8388607.0;
    }
    return std::round(units);  // half away from zero, as lround
}

void check_decode(const std::uint8_t* data, std::size_t size) {
    const auto r = freed::decode_d1(std::span<const std::uint8_t>(data, size));

    // Classification, in the documented order.
    freed::Reject want = freed::Reject::none;
    if (size != freed::kD1Size) {
        want = freed::Reject::wrong_length;
    } else {
        unsigned sum = 0;
        for (std::size_t i = 0; i < freed::kD1Size; ++i) {
            sum += data[i];
        }
        // A valid message satisfies (0x40 - sum(bytes 0..28)) mod 256 == 0.
        if (((0x40u - sum) & 0xFFu) != 0) {
            want = freed::Reject::bad_checksum;
        } else if (data[0] != 0xD1) {
            want = freed::Reject::wrong_type;
        }
    }
    check(r.reject == want);
    check(r.ok() == (want == freed::Reject::none));
    check(!freed::reject_reason(r.reject).empty());
    if (!r.ok()) {
        return;
    }

    const freed::D1& m = r.message;
    // Independent decode, straight from the spec.
    check(m.camera == data[1]);
    check(m.pan_deg * 32768.0 == spec_s24(data + 2));
    check(m.tilt_deg * 32768.0 == spec_s24(data + 5));
    check(m.roll_deg * 32768.0 == spec_s24(data + 8));
    check(m.x_mm * 64.0 == spec_s24(data + 11));
    check(m.y_mm * 64.0 == spec_s24(data + 14));
    check(m.z_mm * 64.0 == spec_s24(data + 17));
    check(m.zoom == spec_u24(data + 20));
    check(m.focus == spec_u24(data + 23));
    check(m.spare == (data[26] << 8 | data[27]));

    // Ranges implied by 24 bits: angles in [-256, 256) degrees, positions in [-131072, 131072) mm.
    for (const double a : {m.pan_deg, m.tilt_deg, m.roll_deg}) {
        check(std::isfinite(a) && a >= -256.0 && a < 256.0);
    }
    for (const double p : {m.x_mm, m.y_mm, m.z_mm}) {
        check(std::isfinite(p) && p >= -131072.0 && p < 131072.0);
    }
    check(m.zoom <= 0xFFFFFFu && m.focus <= 0xFFFFFFu);

    // Lossless: re-encoding gives back the very bytes, checksum included.
    const auto again = freed::encode_d1(m);
    check(std::memcmp(again.data(), data, freed::kD1Size) == 0);
    check(freed::checksum(std::span<const std::uint8_t>(data, freed::kD1Size - 1)) == data[freed::kD1Size - 1]);
}

// Interprets the input as a D1 of raw doubles and checks what the encoder makes of it.
void check_encode(const std::uint8_t* data, std::size_t size) {
    constexpr std::size_t kNeed = 1 + 6 * sizeof(double) + 4 + 4 + 2;
    if (size < kNeed) {
        return;
    }
    freed::D1 m;
    std::size_t at = 0;
    m.camera = data[at++];
    double* const doubles[] = {&m.pan_deg, &m.tilt_deg, &m.roll_deg, &m.x_mm, &m.y_mm, &m.z_mm};
    for (double* d : doubles) {
        std::memcpy(d, data + at, sizeof(double));
        at += sizeof(double);
    }
    std::memcpy(&m.zoom, data + at, 4);
    at += 4;
    std::memcpy(&m.focus, data + at, 4);
    at += 4;
    std::memcpy(&m.spare, data + at, 2);

    const auto bytes = freed::encode_d1(m);
    const auto r = freed::decode_d1(bytes);
    check(r.ok());
    const freed::D1& d = r.message;
    check(d.camera == m.camera);
    check(d.pan_deg * 32768.0 == expected_count(m.pan_deg * 32768.0));
    check(d.tilt_deg * 32768.0 == expected_count(m.tilt_deg * 32768.0));
    check(d.roll_deg * 32768.0 == expected_count(m.roll_deg * 32768.0));
    check(d.x_mm * 64.0 == expected_count(m.x_mm * 64.0));
    check(d.y_mm * 64.0 == expected_count(m.y_mm * 64.0));
    check(d.z_mm * 64.0 == expected_count(m.z_mm * 64.0));
    check(d.zoom == (m.zoom > 0xFFFFFFu ? 0xFFFFFFu : m.zoom));
    check(d.focus == (m.focus > 0xFFFFFFu ? 0xFFFFFFu : m.focus));
    check(d.spare == m.spare);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    check_decode(data, size);
    check_encode(data, size);
    return 0;
}
