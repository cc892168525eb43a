#include "render/settings.hpp"

#include "render/gltf_background.hpp"
#include "render/still_image.hpp"

#include <stdexcept>

namespace vset::render {

RenderSettings default_render_settings() {
    return RenderSettings{};
}

RenderSettings render_settings_from(config::Table& render, const std::string& config_dir) {
    RenderSettings s;
    const std::string scene_file = render.string("scene", "");
    if (!scene_file.empty()) {
        if (render.has("background")) {
            render.fail("background", "the scene file sets the background: remove [render.background] or `scene`");
        }
        s.scene = load_scene(resolve_path(scene_file, config_dir));
    } else if (auto bg = render.table("background")) {
        // Files named here are relative to the config, as those of a scene file are to it.
        s.scene.background = background_settings_from(*bg);
        resolve_background_paths(s.scene.background, config_dir);
    }
    if (auto keyer = render.table("keyer")) {
        s.keyer = keyer_settings_from(*keyer);
        s.keyer.clean_plate = resolve_path(s.keyer.clean_plate, config_dir);
    }
    if (auto budget = render.table("budget")) {
        s.budget = budget_settings_from(*budget);
    }
    render.finish();
    return s;
}

std::unique_ptr<Background> make_background(const BackgroundSettings& settings) {
    if (settings.type == "light_field") {
        return std::make_unique<LightField>(LightField::from_index(settings.light_field, settings.interpolation,
                                                                   settings.map_step, settings.focal_depth_m));
    }
    if (settings.type == "still") {
        const Rgb& c = settings.border;
        return std::make_unique<StillImage>(
            StillImage::from_index(settings.still, settings.map_step, settings.depth_m, {c.r, c.g, c.b}));
    }
    if (settings.ray_traced()) {
        return std::make_unique<GltfBackground>(make_polygon_set(settings), settings.cache_budget);
    }
    return std::make_unique<Panorama>(make_panorama(settings));
}

Panorama make_panorama(const BackgroundSettings& settings) {
    if (settings.type != "panorama") {
        throw std::invalid_argument("make_panorama: the background is a " + settings.type);
    }
    if (settings.image.empty()) {
        return make_builtin_panorama(settings.width, settings.map_step);
    }
    return Panorama::from_file(settings.image, settings.transfer, settings.map_step);
}

std::unique_ptr<GltfSet> make_polygon_set(const BackgroundSettings& settings) {
    return std::make_unique<GltfSet>(load_gltf(settings.file), settings.gltf);
}

}  // namespace vset::render
