// Small raster formats and look-at cameras (sim::look_at) the render tests share.
#pragma once

#include <cmath>

#include <glm/vec3.hpp>

#include "core/video_format.hpp"
#include "sim/look_at.hpp"
#include "tracking/camera.hpp"

namespace vset::render::testing {

// A width x height raster at 25 frames/s, interlaced top field first or progressive.
inline VideoFormat test_format(int width, int height, bool interlaced) {
    VideoFormat f;
    f.name = interlaced ? "test-i" : "test-p";
    f.width = width;
    f.height = height;
    f.frame_rate = Rational{25, 1};
    f.scan = interlaced ? Scan::interlaced : Scan::progressive;
    f.field_order = interlaced ? FieldOrder::top_first : FieldOrder::none;
    return f;
}

using sim::look_at;

}  // namespace vset::render::testing
