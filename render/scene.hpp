// A scene: the virtual set, the effects it asks for and what they need. Read from a scene file
// named in the daemon config (`[render] scene = "sets/newsroom.toml"`).
//
// The daemon builds its per-field pipeline from the scene: an effect the scene does not list is
// never constructed, so a plain set pays for nothing but the background and the key.
//
// A scene file:
//   [scene]
//   name = "newsroom"                 # for logs; default: the file name without extension
//   effects = ["colour_match"]        # default none; each at most once
//   [background]                      # the keys of the daemon config's [render.background]
//   image = "newsroom.png"            # relative paths are relative to the scene file
//   # or type = "light_field", light_field = "track/index.toml", interpolation = "linear",
//   # focal_depth_m = 4.0
//   # or type = "gltf", file = "set.gltf": a ray-traced set
//   # or type = "still", still = "still/index.toml", depth_m = 4.0, border = [0, 0, 0]: one photo
//   [colour]                          # colour_match: the black and white references, linear RGB
//   live_black = [0.03, 0.025, 0.04]  # ... see config/scenes/example.toml
//   white_point = [0, 3.4, 1.2]       # optional: the white reference measured every field
//                                     # (render/colour_match_pass.hpp), probe_radius_m, adapt
//   [talent]                          # the video polygon: where the talent stands
//   [shadow]                          # shadow: the light, or modes = "modes.toml" (captured)
//   [reflection]                      # reflection: opacity, fade, floor extent, blur, resolution
//   [garbage_matte]                   # garbage_matte: feather_px and the screen's quads
//   [[garbage_matte.screen]]          # a = [x, y, z], b, c, d: one flat piece of the green screen
//   [depth_of_field]                  # depth_of_field: f_number (the iris), sensor_width_mm, focus_m
//                                     # (when the lens reports none), max_blur_px, levels, resolution
//   [lens_distortion]                 # lens_distortion: k1, k2 (OpenCV's radial model), or a table
//   [[lens_distortion.point]]         # hfov_deg, k1, k2: the coefficients at one zoom
//   [occlusion]                       # occlusion: bias_m, feather_m, feather_px (the set's depth, if any)
//   [[occlusion.occluder]]            # a, b, c, d: a flat set piece the picture has no depth for
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "config/reader.hpp"
#include "render/colour_match.hpp"
#include "render/garbage_matte_settings.hpp"
#include "render/gltf_set.hpp"
#include "render/lens_settings.hpp"
#include "render/light_field.hpp"
#include "render/occlusion_settings.hpp"
#include "render/panorama.hpp"
#include "render/reflection_settings.hpp"
#include "render/shadow_modes.hpp"
#include "render/shadow_settings.hpp"

namespace vset::render {

struct BackgroundSettings {
    std::string type = "panorama";       // "panorama" | "light_field" | "gltf" (ray-traced) | "still"
    std::string image;                   // panorama: equirectangular image file; empty: the built-in studio
    Transfer transfer = Transfer::srgb;  // how `image` is encoded (8-bit sRGB or BT.709)
    int width = 4096;                    // built-in panorama width (height = width / 2)
    int map_step = 8;                    // lookup grid spacing in output pixels (1: exact)
    int column_step = 1;                 // panorama: 2 samples every other column (Panorama::set_column_step)
    // light_field: the index file (render/light_field.hpp) and the interpolation across the track.
    std::string light_field;
    LightFieldInterpolation interpolation = LightFieldInterpolation::linear;
    double focal_depth_m = 0.0;  // the focal plane's distance from the track; 0: at infinity
    // type = "still": the index file (render/still_image.hpp), the depth plane's distance from the
    // capture camera (0: at infinity) and the colour shown where the photo does not reach.
    std::string still;
    double depth_m = 0.0;
    Rgb border{0.f, 0.f, 0.f};
    // type = "gltf": the set's file (.gltf or .glb) and how it is lit and tone mapped.
    std::string file;
    GltfRenderSettings gltf;
    int cache_budget = 0;  // > 0: the render cache, tracing this many pixels per field (render_cache.hpp)

    bool ray_traced() const { return type == "gltf"; }
};

// Reads a background table: type = "panorama" | "light_field" | "gltf" | "still", map_step 1..64
// (not for gltf); for a panorama image = "", transfer = "srgb" | "bt709", width 1024..16384
// (even), column_step 1 | 2 (default 1); for a light field light_field = "index.toml" (required), interpolation =
// "linear" | "nearest" and focal_depth_m (0 or 0.1..1000); for a still image still = "index.toml" (required), depth_m
// (0 or 0.1..1000, default 0: at infinity) and border (linear RGB 0..1, default black); for gltf (render/gltf_set.hpp)
// file (required), light_samples 1..1024 (default 16, per area light and pixel), indirect_samples 0..256 (default 0: no
// one-bounce diffuse interreflection), mirror (default true), exposure (0.001..1000,
// default 1), tone_map = "aces" | "reinhard" | "clamp", ambient and sky (linear RGB, default
// black), cache_budget (0..16777216 pixels per field, default 0: every pixel traced every field).
// The keys of another type are refused. Calls finish().
BackgroundSettings background_settings_from(config::Table& bg);

enum class Effect : std::uint8_t {
    // The live lens's own effects, set passes on the rendered set before the key: the set blurred
    // by the lens's focus and iris, then distorted as the lens distorts the picture.
    depth_of_field,
    lens_distortion,
    garbage_matte,  // what the camera sees past the green screen's edges is cut from the live element
    occlusion,      // the set hides the talent where it is nearer than the video polygon, per pixel
    shadow,         // the talent's silhouette cast on the floor by the scene's light (negative light)
    reflection,     // the talent mirrored in the floor in front of it, at partial opacity
    colour_match,   // the live element's black and white points from the scene's references
};

// The name used in scene files and logs.
std::string_view effect_name(Effect e);
// Every effect, in the order the pipeline runs them.
const std::vector<Effect>& all_effects();

struct Scene {
    std::string name = "default";  // the built-in set when no scene file is configured
    std::string file;              // the scene file; empty for the built-in set
    std::vector<Effect> effects;   // what the scene asks for, each once, in pipeline order
    BackgroundSettings background;
    // [colour]: what the camera sees of the black and white references and what the set gives
    // there (colour_match needs it).
    std::optional<ColourReferences> colour;
    // [colour] white_point: the white reference measured every field (the realism report).
    std::optional<ColourProbe> colour_probe;
    // [talent]: where the talent stands, the video polygon (shadow needs it; defaults otherwise).
    TalentSettings talent;
    // [shadow]: the light and how its shadow looks (shadow needs it). With [shadow] modes, the
    // first captured mode's light.
    std::optional<ShadowSettings> shadow;
    // [shadow] modes = "modes.toml": every captured mode (render/shadow_modes.hpp) as its own
    // light with its strength, the other keys of [shadow] shared; empty without modes.
    std::vector<ShadowSettings> shadow_modes;
    // [reflection]: how the floor mirrors the talent (reflection; every key has a default).
    ReflectionSettings reflection;
    // [garbage_matte]: where the green screen is (garbage_matte needs it).
    std::optional<GarbageMatteSettings> garbage_matte;
    // [occlusion]: the depth test's bias and feathers, the occluder quads (occlusion; every key
    // has a default, but a set without depth needs occluders).
    OcclusionSettings occlusion;
    // [depth_of_field] (every key has a default) and [lens_distortion] (lens_distortion needs it).
    DepthOfFieldSettings depth_of_field;
    std::optional<LensDistortionSettings> lens_distortion;

    bool wants(Effect e) const;
};

// Reads a parsed scene file's root ([scene], [background]); relative paths are resolved against
// `base_dir`; `default_name` names a scene without [scene] name. Calls finish() on every table.
Scene scene_from(config::Table& root, const std::string& base_dir, const std::string& default_name);
// Parses and reads a scene file; every problem is a config::ConfigError naming file, key and line.
Scene load_scene(const std::string& path);

// `path` against `base_dir` unless it is absolute or base_dir is empty.
std::string resolve_path(const std::string& path, const std::string& base_dir);
// Every file a background names (image, light_field, file, still) against `base_dir`.
void resolve_background_paths(BackgroundSettings& background, const std::string& base_dir);

}  // namespace vset::render
