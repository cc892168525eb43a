// The slate: what an input or a sink shows when it has no picture of its own. 75 % colour bars
// (ITU-R BT.801 100/0/75/0: white, yellow, cyan, green, magenta, red, blue, black, as R'G'B'
// 0.75 / 0), encoded with the format's matrix to limited-range 4:2:2 codes.
#pragma once

#include "core/image.hpp"
#include "core/video_format.hpp"

namespace vset {

// Fills `out` (allocated to width x height if needed; width even) with eight vertical bars, bar i
// over pixel pairs [pairs * i / 8, pairs * (i + 1) / 8): equal where width / 2 divides by 8, and
// every chroma sample inside one bar, so the codes are exact. Very narrow pictures lose bars.
void colour_bars_75(Matrix matrix, int width, int height, Image422& out);

// One field of the slate at the format's raster (width x field_height).
void slate_field(const VideoFormat& format, Image422& out);

}  // namespace vset
