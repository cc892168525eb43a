#include "render/shadow_settings.hpp"

#include <cmath>
#include <string>
#include <vector>

#include <glm/geometric.hpp>

#include "tracking/camera.hpp"

namespace vset::render {

const char* light_direction_problem(const glm::dvec3& d) {
    if (!std::isfinite(d.x) || !std::isfinite(d.y) || !std::isfinite(d.z)) {
        return "must be finite";
    }
    const double len = glm::length(d);
    if (!(len > 1e-9)) {
        return "must not be zero";
    }
    if (!(d.z < 0.0)) {
        return "must point downwards (z < 0): a light at or above the horizon casts no shadow on the floor";
    }
    if (-d.z / len < std::sin(tracking::deg_to_rad(kMinLightElevationDeg))) {
        return "must be at least 1 degree below horizontal (the shadow would be over 57 times the talent's height)";
    }
    return nullptr;
}

ShadowSettings shadow_settings_from(config::Table& t) {
    ShadowSettings s;
    if (t.has("modes")) {
        s.modes = t.require_string("modes");
        if (s.modes.empty()) {
            t.fail("modes", "must name the captured shadow modes file");
        }
        for (const char* key : {"light_direction", "strength"}) {
            if (t.has(key)) {
                t.fail(key, "comes from the modes file: give either modes or light_direction and strength");
            }
        }
    } else {
        const std::vector<double> d = t.numbers("light_direction", 3, 3, -1e6, 1e6);
        s.light_direction = {d[0], d[1], d[2]};
        if (const char* problem = light_direction_problem(s.light_direction)) {
            t.fail("light_direction", problem);
        }
        s.strength = t.number("strength", s.strength, 0.0, 1.0);
    }
    s.softness = t.number("softness", s.softness, 0.0, 10.0);
    s.max_sigma_m = t.number("max_sigma_m", s.max_sigma_m, 0.0, 10.0);
    s.resolution = static_cast<int>(t.integer("resolution", s.resolution, 1, 8));
    if (s.resolution != 1 && s.resolution != 2 && s.resolution != 4 && s.resolution != 8) {
        t.fail("resolution", "expected 1, 2, 4 or 8 (the divisor of each axis), got " + std::to_string(s.resolution));
    }
    s.levels = static_cast<int>(t.integer("levels", s.levels, 1, kMaxShadowLevels));
    t.finish();
    return s;
}

TalentSettings talent_settings_from(config::Table& t) {
    TalentSettings s;
    if (t.has("position")) {
        const std::vector<double> p = t.numbers("position", 2, 2, -1e4, 1e4);
        s.position = {p[0], p[1]};
    }
    s.width_m = t.number("width_m", s.width_m, kMinTalentSizeM, kMaxTalentSizeM);
    s.height_m = t.number("height_m", s.height_m, kMinTalentSizeM, kMaxTalentSizeM);
    s.depth_m = t.number("depth_m", s.depth_m, kMinTalentSizeM, kMaxTalentSizeM);
    t.finish();
    return s;
}

}  // namespace vset::render
