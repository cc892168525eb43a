#include "render/reflection_settings.hpp"

#include <string>

namespace vset::render {

ReflectionSettings reflection_settings_from(config::Table& t) {
    ReflectionSettings s;
    s.opacity = t.number("opacity", s.opacity, 0.0, 1.0);
    s.fade_m = t.number("fade_m", s.fade_m, 0.0, 100.0);
    s.extent_m = t.number("extent_m", s.extent_m, 0.0, 100.0);
    s.blur_px = t.number("blur_px", s.blur_px, 0.0, kMaxReflectionBlurPx);
    s.resolution = static_cast<int>(t.integer("resolution", s.resolution, 1, 8));
    if (s.resolution != 1 && s.resolution != 2 && s.resolution != 4 && s.resolution != 8) {
        t.fail("resolution", "expected 1, 2, 4 or 8 (the divisor of each axis), got " + std::to_string(s.resolution));
    }
    t.finish();
    return s;
}

const char* reflection_problem(const ReflectionSettings& s) {
    if (!(s.opacity >= 0.0 && s.opacity <= 1.0)) {
        return "opacity must be in 0..1";
    }
    if (!(s.fade_m >= 0.0 && s.fade_m <= 100.0)) {
        return "fade_m must be in 0..100 metres";
    }
    if (!(s.extent_m >= 0.0 && s.extent_m <= 100.0)) {
        return "extent_m must be in 0..100 metres";
    }
    if (!(s.blur_px >= 0.0 && s.blur_px <= kMaxReflectionBlurPx)) {
        return "blur_px must be in 0..32 frame pixels";
    }
    if (s.resolution != 1 && s.resolution != 2 && s.resolution != 4 && s.resolution != 8) {
        return "resolution must be 1, 2, 4 or 8";
    }
    return nullptr;
}

}  // namespace vset::render
