// The settings of the shadow effect and of the video polygon it casts from: a scene file's
// [shadow] and [talent] tables (render/shadow.hpp has the pass). Apart from the pass so the scene
// can hold them without the pipeline.
#pragma once

#include <string>

#include <glm/vec2.hpp>
#include <glm/vec3.hpp>

#include "config/reader.hpp"

namespace vset::render {

// The video polygon. Shared by every effect that places the live element in the set.
struct TalentSettings {
    glm::dvec2 position{0.0, 3.5};  // centre of the polygon's base on the floor, world metres
    double width_m = 1.0;
    double height_m = 2.0;
    // Front to back: the least thickness of the shadow on the floor (see above).
    double depth_m = 0.3;
};

// One shadow mode: a directional light and how its shadow looks.
struct ShadowSettings {
    glm::dvec3 light_direction{0.0, 0.0, -1.0};  // from the light, pointing down (z < 0); any length
    double strength = 0.5;                       // share of the light the shadow removes, 0..1
    double softness = 0.05;                      // blur sigma, metres per metre of height above the floor
    double max_sigma_m = 0.5;                    // the blur sigma never exceeds this, metres
    int resolution = 4;                          // the shadow is computed at 1/resolution per axis: 1, 2, 4, 8
    int levels = 4;                              // pre-blurred levels, 1..8 (1: one uniform blur)
    // The captured shadow modes file (render/shadow_modes.hpp) light_direction and strength came
    // from; empty: as configured.
    std::string modes;
};

// Limits shared by the config reader and the constructor.
inline constexpr double kMinLightElevationDeg = 1.0;  // lower: a shadow over 57 times the talent's height
inline constexpr double kMinTalentSizeM = 0.01;
inline constexpr double kMaxTalentSizeM = 100.0;
inline constexpr int kMaxShadowLevels = 8;

// Reads a scene file's [shadow] table: light_direction = [x, y, z] (required; z < 0, at least
// 1 degree below horizontal), strength 0..1 (0.5), or instead of both modes = "modes.toml" (the
// file's name as written, for the scene to read: render/scene.hpp), softness 0..10 (0.05), max_sigma_m 0..10
// (0.5), resolution 1 | 2 | 4 | 8 (4), levels 1..8 (4). Calls finish().
ShadowSettings shadow_settings_from(config::Table& shadow);
// Reads a scene file's [talent] table: position = [x, y] ([0, 3.5]), width_m (1.0), height_m
// (2.0), depth_m (0.3), each size 0.01..100 metres. Calls finish().
TalentSettings talent_settings_from(config::Table& talent);

// What is wrong with a light direction (nullptr: nothing): not finite, zero, not downwards, too
// close to horizontal.
const char* light_direction_problem(const glm::dvec3& direction);

}  // namespace vset::render
