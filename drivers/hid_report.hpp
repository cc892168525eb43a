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
//     timestamp = { offset = 26, type = "uint16", hz = 1000 }
//                            optional: the device's own sample counter, a wrapping tick count
//                            (type uint8, uint16 or uint32; bits = 12 for a counter narrower
//                            than its field; hz: ticks per second, 1..1e9). The source widens it
//                            across wraps and maps it to host time by a running offset-and-skew
//                            fit (tracking/device_clock.hpp), whose limits max_skew_ppm = 500 and
//                            jump_ms = 20 may be given here too
// Fields may not overlap; axes not listed are reported as 0.
#pragma once

#include <array>
#include <cstdint>
#include <optional>
#include <span>
#include <string_view>
#include <vector>

#include "tracking/device_clock.hpp"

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

// A device tick counter in the report.
struct TimestampField {
    std::size_t offset = 0;
    FieldType type = FieldType::uint16;   // uint8, uint16 or uint32
    unsigned bits = 16;                   // the counter's width: 8..the field's
    tracking::DeviceClockSettings clock;  // ticks_per_second is the counter's rate
};

struct Layout {
    std::uint8_t report_id = 0;  // 0: unnumbered
    std::array<std::optional<Field>, kAxes> fields;
    std::optional<TimestampField> timestamp;
    // Bytes a report must have, the id byte included when numbered.
    std::size_t report_size() const;
};

using Values = std::array<std::optional<double>, kAxes>;

enum class Reject : std::uint8_t { none, wrong_report_id, short_report, not_finite };
std::string_view reject_reason(Reject r);  // "wrong report id", "short report", "not a finite number"

// A report as hidapi returns it (byte 0 is the id for numbered reports). Longer reports are fine:
// devices pad them.
Reject decode(const Layout& layout, std::span<const std::uint8_t> report, Values& out);
// The timestamp counter of a report that decode() accepted (its low `bits` bits); nullopt when
// the layout has none or the report is too short.
std::optional<std::uint32_t> timestamp_counter(const Layout& layout, std::span<const std::uint8_t> report);
// The report a device with this layout sends for `values` (rounded to the field's integer grid
// and saturated to its range) and, if the layout has one, the timestamp `counter` (its low
// `bits` bits); axes without a value send 0.
std::vector<std::uint8_t> encode(const Layout& layout, const Values& values, std::uint32_t counter = 0);

// Reads report_id and [fields] from `t` (the [[source]] table); finishes the fields table.
Layout layout_from(config::Table& t);

}  // namespace vset::drivers::hid
