// Small raster formats and look-at cameras (sim::look_at) the render tests share, under the name
// the ray-tracing tests use (the polygon effects' tests use test:: of polygon_test_util.hpp).
#pragma once

#include "core/image.hpp"
#include "polygon_test_util.hpp"

namespace vset::render::testing {

using sim::look_at;
using test::test_format;

// An opaque mid-grey live field (Y' 100, no chroma) of `f`: nothing keys out, the set shows only
// where a pass takes the talent away.
inline VideoField grey_live_field(const VideoFormat& f, int parity) {
    VideoField live;
    live.parity = parity;
    live.interlaced = true;
    live.image.create(f.width, f.field_height());
    live.image.y.setTo(100);
    live.image.cb.setTo(128);
    live.image.cr.setTo(128);
    return live;
}

}  // namespace vset::render::testing
