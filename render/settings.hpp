// Render settings: [render.background] and [render.keyer].
#pragma once

#include <string>

#include "config/reader.hpp"
#include "render/keyer.hpp"
#include "render/panorama.hpp"

namespace vset::render {

struct BackgroundSettings {
    std::string type = "panorama";       // the only background so far
    std::string image;                   // equirectangular image file; empty: the built-in studio
    Transfer transfer = Transfer::srgb;  // how `image` is encoded (8-bit sRGB or BT.709)
    int width = 4096;                    // built-in panorama width (height = width / 2)
    int map_step = 8;                    // lookup grid spacing in output pixels (1: exact)
};

struct RenderSettings {
    BackgroundSettings background;
    KeyerSettings keyer;
};

RenderSettings default_render_settings();
// Reads the [render] table: its sub-tables [render.background] (type = "panorama", image = "",
// transfer = "srgb" | "bt709", width 1024..16384 (even), map_step 1..64) and [render.keyer]
// (see keyer_settings_from). Calls finish() on every table it reads, including `render`.
RenderSettings render_settings_from(config::Table& render);

// Builds the configured background.
Panorama make_background(const BackgroundSettings& settings);

}  // namespace vset::render
