// libFuzzer target for the HID report decoder: any report, through a fixed layout that uses
// every field type, must decode or be rejected without a crash, and what decodes must encode
// back to the same field bytes (where the value is exact on the grid).
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <span>

#include "drivers/hid_report.hpp"

namespace {

using namespace vset::drivers::hid;

Layout layout() {
    Layout l;
    l.report_id = 7;
    const FieldType types[] = {FieldType::int8,  FieldType::uint8,  FieldType::int16,   FieldType::uint16,
                               FieldType::int32, FieldType::uint32, FieldType::float32, FieldType::int16};
    std::size_t offset = 0;
    for (std::size_t a = 0; a < kAxes; ++a) {
        l.fields[a] = Field{offset, types[a], a == 7 ? 0.5 : 1.0, a == 7 ? -3.0 : 0.0};
        offset += field_size(types[a]);
    }
    return l;
}

void check(bool ok) {
    if (!ok) {
        std::abort();
    }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    static const Layout l = layout();
    Values v{};
    const Reject r = decode(l, std::span<const std::uint8_t>(data, size), v);
    if (r != Reject::none) {
        check(r == Reject::wrong_report_id || r == Reject::short_report || r == Reject::not_finite);
        return 0;
    }
    check(size >= l.report_size() && data[0] == 7);
    for (const auto& x : v) {
        check(x.has_value() && std::isfinite(*x));
    }
    // Integer fields are exact: re-encoding gives their bytes back.
    const auto again = encode(l, v);
    for (std::size_t i = 0; i < 1 + 1 + 1 + 2 + 2 + 4 + 4; ++i) {
        check(again[i] == data[i]);
    }
    return 0;
}
