#include "drivers/hid_report.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>

#include "config/reader.hpp"

namespace vset::drivers::hid {
namespace {

constexpr std::array<const char*, kAxes> kAxisNames = {"x", "y", "z", "pan", "tilt", "roll", "zoom", "focus"};

std::uint32_t read_le(std::span<const std::uint8_t> b, std::size_t n) {
    std::uint32_t v = 0;
    for (std::size_t i = 0; i < n; ++i) {
        v |= static_cast<std::uint32_t>(b[i]) << (8 * i);
    }
    return v;
}

void write_le(std::span<std::uint8_t> b, std::size_t n, std::uint32_t v) {
    for (std::size_t i = 0; i < n; ++i) {
        b[i] = static_cast<std::uint8_t>(v >> (8 * i));
    }
}

double raw_value(FieldType t, std::span<const std::uint8_t> b) {
    const std::uint32_t u = read_le(b, field_size(t));
    switch (t) {
        case FieldType::int8:
            return static_cast<std::int8_t>(u);
        case FieldType::uint8:
        case FieldType::uint16:
        case FieldType::uint32:
            return u;
        case FieldType::int16:
            return static_cast<std::int16_t>(u);
        case FieldType::int32:
            return static_cast<std::int32_t>(u);
        case FieldType::float32:
            return std::bit_cast<float>(u);
    }
    return 0.0;
}

std::uint32_t raw_bits(FieldType t, double raw) {
    const auto saturate = [raw](double lo, double hi) {
        return static_cast<std::int64_t>(std::llround(std::clamp(std::isfinite(raw) ? raw : 0.0, lo, hi)));
    };
    switch (t) {
        case FieldType::int8:
            return static_cast<std::uint32_t>(saturate(-128, 127));
        case FieldType::uint8:
            return static_cast<std::uint32_t>(saturate(0, 255));
        case FieldType::int16:
            return static_cast<std::uint32_t>(saturate(-32768, 32767));
        case FieldType::uint16:
            return static_cast<std::uint32_t>(saturate(0, 65535));
        case FieldType::int32:
            return static_cast<std::uint32_t>(saturate(-2147483648.0, 2147483647.0));
        case FieldType::uint32:
            return static_cast<std::uint32_t>(saturate(0, 4294967295.0));
        case FieldType::float32:
            return std::bit_cast<std::uint32_t>(static_cast<float>(raw));
    }
    return 0;
}

}  // namespace

const char* axis_name(Axis a) {
    return kAxisNames[static_cast<std::size_t>(a)];
}

std::size_t field_size(FieldType t) {
    switch (t) {
        case FieldType::int8:
        case FieldType::uint8:
            return 1;
        case FieldType::int16:
        case FieldType::uint16:
            return 2;
        case FieldType::int32:
        case FieldType::uint32:
        case FieldType::float32:
            return 4;
    }
    return 0;
}

std::size_t Layout::report_size() const {
    std::size_t end = 0;
    for (const auto& f : fields) {
        if (f) {
            end = std::max(end, f->offset + field_size(f->type));
        }
    }
    if (timestamp) {
        end = std::max(end, timestamp->offset + field_size(timestamp->type));
    }
    return end + (report_id != 0 ? 1 : 0);
}

std::string_view reject_reason(Reject r) {
    switch (r) {
        case Reject::none:
            return "none";
        case Reject::wrong_report_id:
            return "wrong report id";
        case Reject::short_report:
            return "short report";
        case Reject::not_finite:
            return "not a finite number";
    }
    return "unknown";
}

Reject decode(const Layout& layout, std::span<const std::uint8_t> report, Values& out) {
    if (layout.report_id != 0) {
        if (report.empty() || report[0] != layout.report_id) {
            return report.empty() ? Reject::short_report : Reject::wrong_report_id;
        }
    }
    if (report.size() < layout.report_size()) {
        return Reject::short_report;
    }
    const std::span<const std::uint8_t> data = report.subspan(layout.report_id != 0 ? 1 : 0);
    Values v{};
    for (std::size_t a = 0; a < kAxes; ++a) {
        if (const auto& f = layout.fields[a]) {
            const double value = raw_value(f->type, data.subspan(f->offset)) * f->scale + f->bias;
            if (!std::isfinite(value)) {
                return Reject::not_finite;
            }
            v[a] = value;
        }
    }
    out = v;
    return Reject::none;
}

namespace {

std::uint32_t counter_mask(const TimestampField& ts) {
    return ts.bits >= 32 ? 0xFFFF'FFFFu : (std::uint32_t{1} << ts.bits) - 1;
}

}  // namespace

std::optional<std::uint32_t> timestamp_counter(const Layout& layout, std::span<const std::uint8_t> report) {
    if (!layout.timestamp || report.size() < layout.report_size()) {
        return std::nullopt;
    }
    const TimestampField& ts = *layout.timestamp;
    const std::size_t base = layout.report_id != 0 ? 1 : 0;
    return read_le(report.subspan(base + ts.offset), field_size(ts.type)) & counter_mask(ts);
}

std::vector<std::uint8_t> encode(const Layout& layout, const Values& values, std::uint32_t counter) {
    std::vector<std::uint8_t> report(layout.report_size(), 0);
    const std::size_t base = layout.report_id != 0 ? 1 : 0;
    if (base != 0) {
        report[0] = layout.report_id;
    }
    for (std::size_t a = 0; a < kAxes; ++a) {
        if (const auto& f = layout.fields[a]; f && values[a]) {
            const double raw = (*values[a] - f->bias) / f->scale;
            write_le(std::span<std::uint8_t>(report).subspan(base + f->offset), field_size(f->type),
                     raw_bits(f->type, raw));
        }
    }
    if (const auto& ts = layout.timestamp) {
        write_le(std::span<std::uint8_t>(report).subspan(base + ts->offset), field_size(ts->type),
                 counter & counter_mask(*ts));
    }
    return report;
}

Layout layout_from(config::Table& t) {
    Layout layout;
    layout.report_id = static_cast<std::uint8_t>(t.integer("report_id", 0, 0, 255));
    auto fields = t.table("fields");
    if (!fields) {
        t.fail("fields",
               "expected a [fields] table giving the report layout, e.g. "
               "pan = { offset = 0, type = \"int32\", scale = 0.0001 }");
    }
    std::vector<std::pair<std::size_t, std::size_t>> used;  // [begin, end) of each field
    const auto claim = [&used](config::Table& f, std::size_t begin, std::size_t end) {
        for (const auto& [b, e] : used) {
            if (begin < e && b < end) {
                f.fail("offset", "expected a field that does not overlap another (bytes " + std::to_string(begin) +
                                     ".." + std::to_string(end - 1) + " are already used)");
            }
        }
        used.emplace_back(begin, end);
    };
    static constexpr std::array<std::pair<std::string_view, FieldType>, 7> kTypes = {{{"int8", FieldType::int8},
                                                                                      {"uint8", FieldType::uint8},
                                                                                      {"int16", FieldType::int16},
                                                                                      {"uint16", FieldType::uint16},
                                                                                      {"int32", FieldType::int32},
                                                                                      {"uint32", FieldType::uint32},
                                                                                      {"float32", FieldType::float32}}};
    const auto type_of = [](const std::string& name) {
        for (const auto& [n, ft] : kTypes) {
            if (name == n) {
                return ft;
            }
        }
        return FieldType::int16;
    };
    for (std::size_t a = 0; a < kAxes; ++a) {
        auto f = fields->table(kAxisNames[a]);
        if (!f) {
            continue;
        }
        Field field;
        field.offset = static_cast<std::size_t>(f->require_integer("offset", 0, 4000));
        field.type =
            type_of(f->require_choice("type", {"int8", "uint8", "int16", "uint16", "int32", "uint32", "float32"}));
        field.scale = f->number("scale", 1.0, -1e9, 1e9);
        if (field.scale == 0.0) {
            f->fail("scale", "expected a non-zero scale");
        }
        field.bias = f->number("bias", 0.0, -1e9, 1e9);
        claim(*f, field.offset, field.offset + field_size(field.type));
        f->finish();
        layout.fields[a] = field;
    }
    const bool any_axis = !used.empty();
    if (auto f = fields->table("timestamp")) {
        TimestampField ts;
        ts.offset = static_cast<std::size_t>(f->require_integer("offset", 0, 4000));
        ts.type = type_of(f->require_choice("type", {"uint8", "uint16", "uint32"}));
        const auto width = static_cast<std::int64_t>(8 * field_size(ts.type));
        ts.bits = static_cast<unsigned>(f->integer("bits", width, 8, width));
        ts.clock.ticks_per_second = Rational::make(f->require_integer("hz", 1, 1'000'000'000), 1);
        tracking::device_clock_limits_from(*f, ts.clock);
        claim(*f, ts.offset, ts.offset + field_size(ts.type));
        f->finish();
        layout.timestamp = ts;
    }
    fields->finish();  // an unknown axis name first: it is the likelier mistake
    if (!any_axis) {
        fields->fail("", "expected at least one of x, y, z, pan, tilt, roll, zoom, focus");
    }
    return layout;
}

}  // namespace vset::drivers::hid
