#include "render/scene.hpp"

#include <algorithm>
#include <filesystem>

namespace vset::render {

BackgroundSettings background_settings_from(config::Table& bg) {
    BackgroundSettings b;
    b.type = bg.choice("type", b.type, {"panorama", "light_field", "gltf", "still"});
    if (b.ray_traced()) {
        for (const char* key : {"image", "transfer", "width", "map_step", "column_step"}) {
            if (bg.has(key)) {
                bg.fail(key, "is a panorama key; a type = \"gltf\" background does not use it");
            }
        }
        b.file = bg.require_string("file");
        b.gltf.light_samples = static_cast<int>(bg.integer("light_samples", b.gltf.light_samples, 1, 1024));
        b.gltf.indirect_samples = static_cast<int>(bg.integer("indirect_samples", b.gltf.indirect_samples, 0, 256));
        b.gltf.mirror = bg.boolean("mirror", b.gltf.mirror);
        b.gltf.exposure = bg.number("exposure", b.gltf.exposure, 0.001, 1000.0);
        const std::string tone =
            bg.choice("tone_map", std::string(tone_map_name(b.gltf.tone)), {"aces", "reinhard", "clamp"});
        b.gltf.tone = tone == "reinhard" ? ToneMap::reinhard : tone == "clamp" ? ToneMap::clamp : ToneMap::aces;
        const auto rgb = [&](const char* key, const glm::vec3& fallback) {
            const auto v = bg.triple(key, {fallback.r, fallback.g, fallback.b}, 0.0, 1000.0);
            return glm::vec3(glm::dvec3(v[0], v[1], v[2]));
        };
        b.gltf.ambient = rgb("ambient", b.gltf.ambient);
        b.gltf.sky = rgb("sky", b.gltf.sky);
        b.cache_budget = static_cast<int>(bg.integer("cache_budget", b.cache_budget, 0, 16777216));
        bg.finish();
        return b;
    }
    b.map_step = static_cast<int>(bg.integer("map_step", b.map_step, 1, 64));
    if (b.type == "light_field") {
        b.light_field = bg.require_string("light_field");
        if (b.light_field.empty()) {
            bg.fail("light_field", "must name the light field's index file");
        }
        b.interpolation = light_field_interpolation_from(bg.choice("interpolation", "linear", {"linear", "nearest"}));
        b.focal_depth_m = bg.number("focal_depth_m", b.focal_depth_m, 0.0, 1000.0);
        if (b.focal_depth_m > 0.0 && b.focal_depth_m < 0.1) {
            bg.fail("focal_depth_m", "must be 0 (at infinity) or at least 0.1 m");
        }
        bg.finish();  // the panorama's keys are unknown here
        return b;
    }
    if (b.type == "still") {
        b.still = bg.require_string("still");
        if (b.still.empty()) {
            bg.fail("still", "must name the still image's index file");
        }
        b.depth_m = bg.number("depth_m", b.depth_m, 0.0, 1000.0);
        if (b.depth_m > 0.0 && b.depth_m < 0.1) {
            bg.fail("depth_m", "must be 0 (at infinity) or at least 0.1 m");
        }
        b.border = bg.colour("border", b.border);
        bg.finish();  // the panorama's keys are unknown here
        return b;
    }
    for (const char* key : {"file", "light_samples", "indirect_samples", "mirror", "exposure", "tone_map", "ambient",
                            "sky", "cache_budget"}) {
        if (bg.has(key)) {
            bg.fail(key, "is a key of type = \"gltf\"; set the type or remove it");
        }
    }
    b.image = bg.string("image", b.image);
    b.transfer = bg.choice("transfer", "srgb", {"srgb", "bt709"}) == "bt709" ? Transfer::bt709 : Transfer::srgb;
    b.width = static_cast<int>(bg.integer("width", b.width, 1024, 16384));
    if (b.width % 2 != 0) {
        bg.fail("width", "must be even (the panorama is width x width/2)");
    }
    b.column_step = static_cast<int>(bg.integer("column_step", b.column_step, 1, 2));
    bg.finish();
    return b;
}

std::string_view effect_name(Effect e) {
    switch (e) {
        case Effect::garbage_matte:
            return "garbage_matte";
        case Effect::occlusion:
            return "occlusion";
        case Effect::shadow:
            return "shadow";
        case Effect::reflection:
            return "reflection";
        case Effect::colour_match:
            return "colour_match";
        case Effect::depth_of_field:
            return "depth_of_field";
        case Effect::lens_distortion:
            return "lens_distortion";
    }
    return "unknown";
}

const std::vector<Effect>& all_effects() {
    // Before them all the lens's own effects, on the rendered set before anything is keyed over it:
    // the blur in the pinhole raster whose depth it reads, then the distortion.
    // The garbage matte first: it decides what of the live element is the talent, which the
    // others cast, mirror and match. Then the thesis's order: shadows on the set, then the live
    // element. Occlusion next: what the set hides is not cast, mirrored or matched
    // (render/occlusion.hpp says why). The reflection after the shadow: the shadow takes the scene's light off the
    // floor, the mirrored talent is its own light (render/reflection.hpp). The lens's own effects
    // (depth of field, distortion) are set passes, run on the rendered set before any of these.
    static const std::vector<Effect> effects = {Effect::depth_of_field, Effect::lens_distortion, Effect::garbage_matte,
                                                Effect::occlusion,      Effect::shadow,          Effect::reflection,
                                                Effect::colour_match};
    return effects;
}

bool Scene::wants(Effect e) const {
    return std::find(effects.begin(), effects.end(), e) != effects.end();
}

std::string resolve_path(const std::string& path, const std::string& base_dir) {
    if (path.empty() || base_dir.empty() || std::filesystem::path(path).is_absolute()) {
        return path;
    }
    return (std::filesystem::path(base_dir) / path).lexically_normal().string();
}

void resolve_background_paths(BackgroundSettings& b, const std::string& base_dir) {
    b.image = resolve_path(b.image, base_dir);
    b.light_field = resolve_path(b.light_field, base_dir);
    b.file = resolve_path(b.file, base_dir);
    b.still = resolve_path(b.still, base_dir);
}

Scene scene_from(config::Table& root, const std::string& base_dir, const std::string& default_name) {
    Scene s;
    s.name = default_name;
    if (auto scene = root.table("scene")) {
        s.name = scene->string("name", s.name);
        if (s.name.empty()) {
            scene->fail("name", "must not be empty");
        }
        std::vector<bool> asked(all_effects().size(), false);
        for (const std::string& name : scene->strings("effects", 16)) {
            const auto& all = all_effects();
            const auto it = std::find_if(all.begin(), all.end(), [&](Effect e) { return effect_name(e) == name; });
            if (it == all.end()) {
                std::string known;
                for (Effect e : all) {
                    known += (known.empty() ? "" : ", ") + std::string(effect_name(e));
                }
                scene->fail("effects", "unknown effect \"" + name + "\" (known: " + known + ")");
            }
            const auto index = static_cast<std::size_t>(it - all.begin());
            if (asked[index]) {
                scene->fail("effects", "\"" + name + "\" is listed twice");
            }
            asked[index] = true;
        }
        // Pipeline order, whatever the order of the list.
        for (std::size_t i = 0; i < asked.size(); ++i) {
            if (asked[i]) {
                s.effects.push_back(all_effects()[i]);
            }
        }
        scene->finish();
    }
    if (auto bg = root.table("background")) {
        s.background = background_settings_from(*bg);
        resolve_background_paths(s.background, base_dir);
    }
    if (auto colour = root.table("colour")) {
        // Linear RGB; a tone-mapped set white may exceed 1.
        const auto rgb = [&](const char* key) {
            const auto v = colour->triple(key, {0.0, 0.0, 0.0}, 0.0, 16.0);
            if (!colour->has(key)) {
                colour->fail(key, "is required: linear RGB [r, g, b] of the reference");
            }
            return Rgb{static_cast<float>(v[0]), static_cast<float>(v[1]), static_cast<float>(v[2])};
        };
        ColourReferences refs{rgb("live_black"), rgb("live_white"), rgb("set_black"), rgb("set_white")};
        if (const ReferenceCheck check = check_references(refs); !check.ok()) {
            colour->fail(check.reference, check.message(refs));
        }
        if (colour->has("white_point")) {
            ColourProbe probe;
            const auto p = colour->triple("white_point", {0.0, 0.0, 0.0}, -1000.0, 1000.0);
            probe.point = {p[0], p[1], p[2]};
            probe.radius_m = colour->number("probe_radius_m", probe.radius_m, 0.005, 10.0);
            probe.adapt = colour->boolean("adapt", probe.adapt);
            s.colour_probe = probe;
        } else {
            for (const char* key : {"probe_radius_m", "adapt"}) {
                if (colour->has(key)) {
                    colour->fail(key, "is a key of the white probe: add white_point = [x, y, z] or remove it");
                }
            }
        }
        colour->finish();
        s.colour = refs;
    }
    if (auto talent = root.table("talent")) {
        s.talent = talent_settings_from(*talent);
    }
    if (auto shadow = root.table("shadow")) {
        s.shadow = shadow_settings_from(*shadow);
        if (!s.shadow->modes.empty()) {
            s.shadow->modes = resolve_path(s.shadow->modes, base_dir);
            if (!std::filesystem::is_regular_file(s.shadow->modes)) {
                shadow->fail("modes", "no shadow modes file '" + s.shadow->modes + "'");
            }
            // Its own problems are located in it.
            for (const ShadowModeLight& m : read_shadow_modes(s.shadow->modes)) {
                ShadowSettings one = *s.shadow;
                one.light_direction = m.light_direction;
                one.strength = m.strength;
                s.shadow_modes.push_back(one);
            }
            s.shadow = s.shadow_modes.front();
        }
    }
    if (auto reflection = root.table("reflection")) {
        s.reflection = reflection_settings_from(*reflection);
    }
    if (auto garbage = root.table("garbage_matte")) {
        s.garbage_matte = garbage_matte_settings_from(*garbage);
    }
    if (auto occlusion = root.table("occlusion")) {
        s.occlusion = occlusion_settings_from(*occlusion);
    }
    if (s.wants(Effect::occlusion) && !s.background.ray_traced() && s.occlusion.occluders.empty()) {
        root.fail("occlusion",
                  "the scene asks for occlusion but its set has no depth (not type = \"gltf\"): it needs "
                  "[[occlusion.occluder]] quads");
    }
    if (auto dof = root.table("depth_of_field")) {
        s.depth_of_field = depth_of_field_settings_from(*dof);
    }
    if (auto lens = root.table("lens_distortion")) {
        s.lens_distortion = lens_distortion_settings_from(*lens);
    }
    if (s.wants(Effect::lens_distortion) && !s.lens_distortion) {
        root.fail("lens_distortion",
                  "the scene asks for lens_distortion: it needs a [lens_distortion] table with k1, k2 or points");
    }
    if (s.wants(Effect::garbage_matte) && !s.garbage_matte) {
        root.fail("garbage_matte",
                  "the scene asks for garbage_matte: it needs a [garbage_matte] table with the screen's quads");
    }
    if (s.wants(Effect::shadow) && !s.shadow) {
        root.fail("shadow", "the scene asks for shadow: it needs a [shadow] table with the light");
    }
    if (s.wants(Effect::colour_match) && !s.colour) {
        root.fail("colour", "the scene asks for colour_match: it needs a [colour] table with the references");
    }
    root.finish();
    return s;
}

Scene load_scene(const std::string& path) {
    const auto doc = config::Document::parse_file(path);
    config::Table root = doc->root();
    const std::filesystem::path p(path);
    Scene s = scene_from(root, p.parent_path().string(), p.stem().string());
    s.file = path;
    return s;
}

}  // namespace vset::render
