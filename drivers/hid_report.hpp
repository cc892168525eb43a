// USB HID tracker reports: the layout of a vendor's input report, described in the config,
// decoded to physical values. Pure functions, no I/O: the driver, the simulator and vset-decode
// share them.
//
// HID input reports are little-endian. Offsets count bytes from the first byte AFTER the report
// id (so one layout fits whether or not the device numbers its reports); with report_id = 0 the
// device sends unnumbered reports and offset 0 is the report's first byte.
//
// Config (in the [[source]] table, or a [[sim.hid]] table):
//   report_id = 1            0..255; 0: unnumbered reports (default 0)
//   [source.fields]          one entry per axis the device reports, any of
//                            x, y, z (metres after scaling), pan, tilt, roll (degrees after
//                            scaling), zoom, focus (raw counts after scaling), e.g.
//     pan = { offset = 0, type = "int32", scale = 0.0001 }
//                            type: int8, uint8, int16, uint16, int32, uint32, float32;
//                            value = raw * scale + bias (scale default 1, bias default 0)
// Fields may not overlap; axes not listed are reported as 0.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string_view>
#include <vector>

namespace vset::config {
class Table;
}

namespace vset::drivers::hid {

enum class Axis : std::uint8_t { x, y, z, pan, tilt, roll, zoom, focus };
constexpr std::size_t kAxes = 8;
const char* axis_name(Axis a);  // "x", ..., "focus"

enum class FieldType : std::uint8_t { int8, uint8, int16, uint16, int32, uint32, float32 };
std::size_t field_size(FieldType t);

struct Field {
    std::size_t offset = 0;  // bytes after the report id
    FieldType type = FieldType::int16;
    double scale = 1.0;
    double bias = 0.0;
};

struct Layout {
    std::uint8_t report_id = 0;  // 0: unnumbered
    std::array<std::optional<Field>, kAxes> fields;
    // Bytes a report must have, the id byte included when numbered.
    std::size_t report_size() const;
};

using Values = std::array<std::optional<double>, kAxes>;

enum class Reject : std::uint8_t { none, wrong_report_id, short_report, not_finite };
std::string_view reject_reason(Reject r);  // "wrong report id", "short report", "not a finite number"

// A report as hidapi returns it (byte 0 is the id for numbered reports). Longer reports are fine:
// devices pad them.
Reject decode(const Layout& layout, std::span<const std::uint8_t> report, Values& out);
// The report a device with this layout sends for `values` (rounded to the field's integer grid
// and saturated to its range); axes without a value send 0.
std::vector<std::uint8_t> encode(const Layout& layout, const Values& values);

// Reads report_id and [fields] from `t` (the [[source]] table); finishes the fields table.
Layout layout_from(config::Table& t);

}  // namespace vset::drivers::hid
