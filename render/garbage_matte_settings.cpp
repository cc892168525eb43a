#include "render/garbage_matte_settings.hpp"

#include <cmath>
#include <string>

#include <glm/geometric.hpp>

namespace vset::render {

namespace {

constexpr double kPlanarityM = 0.01;

}  // namespace

const char* screen_problem(const ScreenQuad& q) {
    for (const glm::dvec3& c : q.corners) {
        if (!std::isfinite(c.x) || !std::isfinite(c.y) || !std::isfinite(c.z)) {
            return "a corner is not finite";
        }
    }
    const glm::dvec3 normal = glm::cross(q.corners[1] - q.corners[0], q.corners[3] - q.corners[0]) +
                              glm::cross(q.corners[3] - q.corners[2], q.corners[1] - q.corners[2]);
    const double twice_area = glm::length(normal);
    if (!(twice_area > 1e-6)) {
        return "the corners enclose no area";
    }
    const glm::dvec3 n = normal / twice_area;
    for (const glm::dvec3& c : q.corners) {
        if (std::abs(glm::dot(c - q.corners[0], n)) > kPlanarityM) {
            return "the corners are not in one plane (within 1 cm)";
        }
    }
    // Convex with the corners in order: every turn the same way round the normal.
    for (int i = 0; i < 4; ++i) {
        const glm::dvec3& a = q.corners[static_cast<std::size_t>(i)];
        const glm::dvec3& b = q.corners[static_cast<std::size_t>((i + 1) % 4)];
        const glm::dvec3& c = q.corners[static_cast<std::size_t>((i + 2) % 4)];
        if (!(glm::dot(glm::cross(b - a, c - b), n) > 0.0)) {
            return "the corners are not in order round a convex quadrilateral";
        }
    }
    return nullptr;
}

ScreenQuad screen_quad_from(config::Table& quad, const char* what) {
    ScreenQuad q;
    const char* names[] = {"a", "b", "c", "d"};
    for (std::size_t i = 0; i < 4; ++i) {
        if (!quad.has(names[i])) {
            quad.fail(names[i], std::string(what) + " needs its four corners a, b, c, d ([x, y, z] metres, in order)");
        }
        const std::array<double, 3> c = quad.triple(names[i], {0.0, 0.0, 0.0}, -1e4, 1e4);
        q.corners[i] = {c[0], c[1], c[2]};
    }
    if (const char* problem = screen_problem(q)) {
        quad.fail("d", problem);
    }
    quad.finish();
    return q;
}

GarbageMatteSettings garbage_matte_settings_from(config::Table& t) {
    GarbageMatteSettings s;
    s.feather_px = t.number("feather_px", s.feather_px, 0.0, kMaxGarbageFeatherPx);
    for (config::Table& screen : t.tables("screen")) {
        s.screens.push_back(screen_quad_from(screen, "a screen"));
    }
    if (s.screens.empty()) {
        t.fail("screen", "the garbage matte needs at least one [[garbage_matte.screen]]");
    }
    t.finish();
    return s;
}

}  // namespace vset::render
