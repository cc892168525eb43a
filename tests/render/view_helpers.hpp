// Small raster formats and look-at cameras (sim::look_at) the render tests share, under the name
// the ray-tracing tests use (the polygon effects' tests use test:: of polygon_test_util.hpp).
#pragma once

#include "polygon_test_util.hpp"

namespace vset::render::testing {

using sim::look_at;
using test::test_format;

}  // namespace vset::render::testing
