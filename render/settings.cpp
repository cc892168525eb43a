#include "render/settings.hpp"

namespace vset::render {

RenderSettings default_render_settings() {
    return RenderSettings{};
}

RenderSettings render_settings_from(config::Table& render) {
    RenderSettings s;
    if (auto bg = render.table("background")) {
        BackgroundSettings& b = s.background;
        b.type = bg->choice("type", b.type, {"panorama"});
        b.image = bg->string("image", b.image);
        b.transfer = bg->choice("transfer", "srgb", {"srgb", "bt709"}) == "bt709" ? Transfer::bt709 : Transfer::srgb;
        b.width = static_cast<int>(bg->integer("width", b.width, 1024, 16384));
        if (b.width % 2 != 0) {
            bg->fail("width", "must be even (the panorama is width x width/2)");
        }
        b.map_step = static_cast<int>(bg->integer("map_step", b.map_step, 1, 64));
        bg->finish();
    }
    if (auto keyer = render.table("keyer")) {
        s.keyer = keyer_settings_from(*keyer);
    }
    render.finish();
    return s;
}

Panorama make_background(const BackgroundSettings& settings) {
    if (settings.image.empty()) {
        return make_builtin_panorama(settings.width, settings.map_step);
    }
    return Panorama::from_file(settings.image, settings.transfer, settings.map_step);
}

}  // namespace vset::render
