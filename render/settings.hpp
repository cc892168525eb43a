// Render settings: the daemon config's [render] table.
#pragma once

#include <memory>
#include <string>

#include "config/reader.hpp"
#include "render/governor.hpp"
#include "render/keyer.hpp"
#include "render/keyers.hpp"
#include "render/panorama.hpp"
#include "render/scene.hpp"

namespace vset::render {

struct RenderSettings {
    Scene scene;  // from the scene file, or the built-in set with [render.background]
    KeyerSettings keyer;
    BudgetSettings budget;  // [render.budget]: the field budget's governor
    // The clean-plate keyer's plate (keyer.clean_plate, loaded by the daemon for its format); the
    // compositor keys with it when keyer.type is clean_plate. Shared: it is read-only.
    std::shared_ptr<const CleanPlate> clean_plate;
};

RenderSettings default_render_settings();
// Reads the [render] table: `scene` (a scene file, relative to `config_dir`; see
// render/scene.hpp) or the sub-table [render.background] (a scene of that background and no
// effects; see background_settings_from), not both; [render.keyer] (see keyer_settings_from) and
// [render.budget] (see budget_settings_from). The keyer's clean_plate is resolved against
// `config_dir` but not loaded (that needs the video format: render/clean_plate_file.hpp).
// Calls finish() on every table it reads, including `render`. The scene file is read here, so a
// missing or broken one fails the config check.
RenderSettings render_settings_from(config::Table& render, const std::string& config_dir = "");

// Builds the configured background (loads its image files; a broken light-field index is a
// config::ConfigError located in the index).
std::unique_ptr<Background> make_background(const BackgroundSettings& settings);
// The configured panorama (settings.type must be "panorama").
Panorama make_panorama(const BackgroundSettings& settings);
// Loads and builds the ray-traced set of a type = "gltf" background; throws std::runtime_error
// naming the file and the glTF object on a broken file.
std::unique_ptr<GltfSet> make_polygon_set(const BackgroundSettings& settings);

}  // namespace vset::render
