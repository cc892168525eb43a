#include "render/occlusion_settings.hpp"

namespace vset::render {

OcclusionSettings occlusion_settings_from(config::Table& t) {
    OcclusionSettings s;
    s.bias_m = t.number("bias_m", s.bias_m, 0.0, kMaxOcclusionBiasM);
    s.feather_m = t.number("feather_m", s.feather_m, 0.0, kMaxOcclusionFeatherM);
    s.feather_px = t.number("feather_px", s.feather_px, 0.0, kMaxOcclusionFeatherPx);
    for (config::Table& quad : t.tables("occluder")) {
        s.occluders.push_back(screen_quad_from(quad, "an occluder"));
    }
    t.finish();
    return s;
}

}  // namespace vset::render
