// libFuzzer target: the Flock of Birds codec and stream scanner (drivers/flock_of_birds.hpp).
//
// Scanning: the input's first byte picks the record size (12..15) and the chunk size; the rest is
// fed whole and in chunks. Every byte lands in exactly one event or the pending partial record,
// events are contiguous and in order, a record has exactly one phasing bit (its first byte), a
// skipped byte has none, a phasing error is a record start cut short by a phasing bit, and the
// chunking changes nothing but how skipped runs are split.
// Decoding: every record decodes (in each format whose size it has) to the words of an
// independent reading of the spec formula, the scaled values lie in their ranges, and re-encoding
// the words gives back the bytes. Encoding: arbitrary doubles (NaN, infinities included) become
// the nearest word, saturated or wrapped as documented.
//
// A violated invariant is __builtin_trap(), so libFuzzer reports it as a crash with the input.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <span>
#include <vector>

#include "drivers/flock_of_birds.hpp"

namespace flock = vset::drivers::flock;

namespace {

void check(bool ok) {
    if (!ok) {
        __builtin_trap();
    }
}

// w = int16(((lo & 0x7F) << 1 | hi << 8) << 1), hi's bit 7 never on the wire (ignored).
std::int16_t spec_word(std::uint8_t lo, std::uint8_t hi) {
    const std::uint32_t v =
        ((static_cast<std::uint32_t>(lo & 0x7F) << 1 | static_cast<std::uint32_t>(hi & 0x7F) << 8) << 1) & 0xFFFF;
    return static_cast<std::int16_t>(v >= 0x8000 ? static_cast<std::int32_t>(v) - 0x10000
                                                 : static_cast<std::int32_t>(v));
}

struct Seen {
    flock::RecordScanner::Event::Kind kind;
    std::uint64_t offset;
    std::vector<std::uint8_t> bytes;
};

void check_record(std::span<const std::uint8_t> r) {
    for (const auto format : {flock::RecordFormat::position_angles, flock::RecordFormat::position_quaternion}) {
        for (const bool group : {false, true}) {
            if (flock::record_bytes(format, group) != r.size()) {
                continue;
            }
            const std::size_t words = flock::record_words(format);
            for (const auto scale : {flock::PositionScale::standard, flock::PositionScale::extended}) {
                const flock::Record d = flock::decode_record(r, format, group, scale);
                for (std::size_t i = 0; i < words; ++i) {
                    check(d.words[i] == spec_word(r[2 * i], r[2 * i + 1]));
                    check(d.words[i] % 4 == 0);
                }
                const double full = scale == flock::PositionScale::extended ? 144.0 : 36.0;
                for (const double p : {d.x_in, d.y_in, d.z_in}) {
                    check(p >= -full && p < full);
                }
                check(d.x_in == d.words[0] * full / 32768.0);
                if (format == flock::RecordFormat::position_angles) {
                    for (const double a : {d.azimuth_deg, d.elevation_deg, d.roll_deg}) {
                        check(a >= -180.0 && a < 180.0);
                    }
                    check(d.roll_deg == d.words[5] * 180.0 / 32768.0);
                } else {
                    for (const double q : {d.qw, d.qx, d.qy, d.qz}) {
                        check(q >= -1.0 && q < 1.0);
                    }
                    check(d.qz == d.words[6] / 32768.0);
                }
                check(d.has_address == group);
                if (group) {
                    check(d.address == r[r.size() - 1]);
                }
                const auto again =
                    flock::encode_record(std::span<const std::int16_t>(d.words.data(), words), group, d.address);
                check(again.size() == r.size());
                check(std::memcmp(again.data(), r.data(), r.size()) == 0);
            }
        }
    }
}

std::vector<Seen> scan(std::size_t size, std::span<const std::uint8_t> in, std::size_t chunk, flock::RecordScanner& s) {
    std::vector<Seen> out;
    std::uint64_t next = 0;
    const auto sink = [&](const flock::RecordScanner::Event& e) {
        check(e.offset == next);
        check(!e.bytes.empty());
        next += e.bytes.size();
        using Kind = flock::RecordScanner::Event::Kind;
        switch (e.kind) {
            case Kind::record:
                check(e.bytes.size() == size);
                [[fallthrough]];
            case Kind::phasing_error:
                check(e.kind == Kind::record || e.bytes.size() < size);
                check((e.bytes[0] & flock::kPhasingBit) != 0);
                for (std::size_t i = 1; i < e.bytes.size(); ++i) {
                    check((e.bytes[i] & flock::kPhasingBit) == 0);
                }
                break;
            case Kind::skipped:
                for (const std::uint8_t b : e.bytes) {
                    check((b & flock::kPhasingBit) == 0);
                }
                break;
        }
        out.push_back({e.kind, e.offset, std::vector<std::uint8_t>(e.bytes.begin(), e.bytes.end())});
    };
    for (std::size_t i = 0; i < in.size(); i += chunk) {
        s.feed(in.subspan(i, std::min(chunk, in.size() - i)), sink);
    }
    check(next + s.pending() == in.size());
    check(s.offset() == in.size());
    check(s.pending() < size);
    if (s.pending() > 0) {
        check(s.pending_offset() == next);
        check((s.pending_bytes()[0] & flock::kPhasingBit) != 0);
    }
    return out;
}

void check_scanner(const std::uint8_t* data, std::size_t size) {
    if (size < 1) {
        return;
    }
    const std::size_t record = 12 + (data[0] & 3);
    const std::size_t chunk = 1 + (data[0] >> 2);
    const std::span<const std::uint8_t> in(data + 1, size - 1);
    flock::RecordScanner whole(record);
    flock::RecordScanner pieces(record);
    const auto a = scan(record, in, in.empty() ? 1 : in.size(), whole);
    const auto b = scan(record, in, chunk, pieces);
    check(whole.pending() == pieces.pending());
    // The same records and phasing errors, and as many skipped bytes.
    std::size_t ia = 0;
    std::size_t ib = 0;
    std::size_t skipped_a = 0;
    std::size_t skipped_b = 0;
    using Kind = flock::RecordScanner::Event::Kind;
    for (;;) {
        while (ia < a.size() && a[ia].kind == Kind::skipped) {
            skipped_a += a[ia++].bytes.size();
        }
        while (ib < b.size() && b[ib].kind == Kind::skipped) {
            skipped_b += b[ib++].bytes.size();
        }
        if (ia == a.size() || ib == b.size()) {
            check(ia == a.size() && ib == b.size());
            break;
        }
        check(a[ia].kind == b[ib].kind && a[ia].offset == b[ib].offset && a[ia].bytes == b[ib].bytes);
        if (a[ia].kind == Kind::record) {
            check_record(a[ia].bytes);
        }
        ++ia;
        ++ib;
    }
    check(skipped_a == skipped_b);
}

// Nearest word for a value (in word counts), saturated: what position_word and quaternion_word
// must give.
double expected_saturated(double counts) {
    if (std::isnan(counts)) {
        return 0.0;
    }
    const double w = std::round(counts / 4.0) * 4.0;
    return w < -32768.0 ? -32768.0 : w > 32764.0 ? 32764.0 : w;
}

void check_encoders(const std::uint8_t* data, std::size_t size) {
    if (size < sizeof(double)) {
        return;
    }
    double v = 0.0;
    std::memcpy(&v, data, sizeof v);
    for (const auto scale : {flock::PositionScale::standard, flock::PositionScale::extended}) {
        const double full = flock::full_scale_inches(scale);
        const std::int16_t w = flock::position_word(v, scale);
        check(w % 4 == 0);
        check(static_cast<double>(w) == expected_saturated(v * 32768.0 / full));
    }
    const std::int16_t q = flock::quaternion_word(v);
    check(q % 4 == 0);
    check(static_cast<double>(q) == expected_saturated(v * 32768.0));
    const std::int16_t a = flock::angle_word(v);
    check(a % 4 == 0);
    if (!std::isfinite(v)) {
        check(a == 0);
    } else {
        // The same direction within half a step (and the rounding of the wrap).
        const double back = flock::angle_degrees(a);
        double diff = std::fmod(back - std::fmod(v, 360.0), 360.0);
        if (diff > 180.0) {
            diff -= 360.0;
        } else if (diff < -180.0) {
            diff += 360.0;
        }
        check(std::abs(diff) <= 2.0 * 180.0 / 32768.0 + 1e-9);
    }
    // Words round trip through their bytes (the two lowest bits are not sent).
    const auto raw = static_cast<std::int16_t>(static_cast<std::uint16_t>(data[0] | data[1] << 8));
    const bool first = (data[2] & 1) != 0;
    const auto b = flock::encode_word(raw, first);
    check(((b[0] & flock::kPhasingBit) != 0) == first);
    check((b[1] & flock::kPhasingBit) == 0);
    check(flock::decode_word(b[0], b[1]) == static_cast<std::int16_t>(raw & ~3));
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    check_scanner(data, size);
    check_encoders(data, size);
    return 0;
}
