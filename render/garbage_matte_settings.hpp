// The settings of the garbage matte: a scene file's [garbage_matte] table (render/garbage_matte.hpp
// has the pass). Apart from the pass so the scene can hold them without the pipeline.
#pragma once

#include <array>
#include <vector>

#include <glm/vec3.hpp>

#include "config/reader.hpp"

namespace vset::render {

// One flat piece of the green screen (a wall, the floor, a cove approximated by flat strips): a
// convex quadrilateral, its corners in order around it, world metres.
struct ScreenQuad {
    std::array<glm::dvec3, 4> corners{};
};

struct GarbageMatteSettings {
    // Where the screen is. What the camera sees outside all of them (the studio's walls, lights,
    // the edge of the cyclorama) is not the talent: the set replaces it.
    std::vector<ScreenQuad> screens;
    // The matte's edge softness: Gaussian sigma in frame pixels (0: a hard edge through the pixel
    // centres), so the edge does not alias and a tracking error of a pixel does not show as a line.
    double feather_px = 1.5;
};

inline constexpr double kMaxGarbageFeatherPx = 32.0;

// Reads [garbage_matte]: feather_px 0..32 (1.5) and one [[garbage_matte.screen]] per quad with
// corners a, b, c, d (each [x, y, z], required): planar within 1 cm, convex, not degenerate.
// At least one screen. Calls finish() on every table.
GarbageMatteSettings garbage_matte_settings_from(config::Table& t);

// Reads one quad table: corners a, b, c, d (each [x, y, z] metres, required, in order round it),
// checked by screen_problem(); `what` names the quad in the error ("a screen"). Calls finish().
ScreenQuad screen_quad_from(config::Table& quad, const char* what);

// What is wrong with `quad` (nullptr: nothing): not planar, not convex, degenerate, not finite.
const char* screen_problem(const ScreenQuad& quad);

}  // namespace vset::render
