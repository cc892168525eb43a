// Video formats: raster, exact rates, scan and field order, colorimetry.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "core/time.hpp"

namespace vset {

enum class Scan : std::uint8_t { progressive, interlaced };
// Which field of an interlaced frame is captured (and shown) first.
enum class FieldOrder : std::uint8_t { none, top_first, bottom_first };
enum class Matrix : std::uint8_t { bt709, bt601 };

struct VideoFormat {
    std::string name;  // "1080i59.94"
    int width = 0;     // frame raster
    int height = 0;
    Rational frame_rate;  // frames per second
    Scan scan = Scan::progressive;
    FieldOrder field_order = FieldOrder::none;
    Matrix matrix = Matrix::bt709;
    Rational pixel_aspect = Rational{1, 1};  // width / height of one pixel

    bool interlaced() const { return scan == Scan::interlaced; }
    int fields_per_frame() const { return interlaced() ? 2 : 1; }
    // Fields (for progressive formats: frames) per second; the field loop ticks at this rate.
    Rational field_rate() const { return interlaced() ? frame_rate * 2 : frame_rate; }
    // Lines of one field; for 486i, both fields have 243 lines.
    int field_height() const { return interlaced() ? height / 2 : height; }
    // Frame line of line `row` of a field of the given parity (0 = top field, 1 = bottom field).
    static int frame_row(int row, int parity, bool interlaced) { return interlaced ? 2 * row + parity : row; }
    // Parity (0 top, 1 bottom) of the field with absolute index n. Field n with n even is the
    // first field of its frame; for bottom-first formats that first field is the bottom one.
    int parity_of_field(std::int64_t n) const {
        if (!interlaced())
            return 0;
        const int first = field_order == FieldOrder::bottom_first ? 1 : 0;
        return (n % 2 == 0) ? first : 1 - first;
    }
};

// The built-in table: 1080i59.94, 1080i50, 1080p59.94, 1080p50, 1080p25, 1080p23.98, 720p59.94,
// 720p50, 486i59.94 (720x486, bottom field first, BT.601), 576i50, 2160p59.94, 2160p50.
const std::vector<VideoFormat>& known_formats();
std::optional<VideoFormat> find_format(const std::string& name);
// "1080i59.94, 1080i50, ..." for error messages.
std::string known_format_names();

}  // namespace vset
