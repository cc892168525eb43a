// The settings of the occlusion effect: a scene file's [occlusion] table (render/occlusion.hpp has
// the pass). Apart from the pass so the scene can hold them without the pipeline.
#pragma once

#include <vector>

#include "config/reader.hpp"
#include "render/garbage_matte_settings.hpp"

namespace vset::render {

struct OcclusionSettings {
    // The talent's front is this far in front of the video polygon (about half the talent's
    // depth_m): a set surface hides the talent only where it is nearer than the polygon by more.
    double bias_m = 0.15;
    // The depth over which a set surface goes from not hiding the talent to hiding it fully,
    // beyond bias_m (0: a hard step), so a surface meeting the polygon (the floor at the feet)
    // does not cut a jagged line.
    double feather_m = 0.05;
    // The occluders' edge softness: Gaussian sigma in frame pixels (0: a hard edge through the
    // pixel centres).
    double feather_px = 1.0;
    // Flat set pieces the set's picture shows but has no depth for (a panorama's or a light
    // field's desk): where one is in front of the talent it hides it. Same format as the garbage
    // matte's screens.
    std::vector<ScreenQuad> occluders;
};

inline constexpr double kMaxOcclusionBiasM = 10.0;
inline constexpr double kMaxOcclusionFeatherM = 10.0;
inline constexpr double kMaxOcclusionFeatherPx = 32.0;

// Reads [occlusion]: bias_m 0..10 (0.15), feather_m 0..10 (0.05), feather_px 0..32 (1.0) and any
// number of [[occlusion.occluder]] quads with corners a, b, c, d (as [[garbage_matte.screen]]).
// Calls finish() on every table.
OcclusionSettings occlusion_settings_from(config::Table& t);

}  // namespace vset::render
