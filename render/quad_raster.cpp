#include "render/quad_raster.hpp"

#include <glm/geometric.hpp>
#include <opencv2/core/hal/intrin.hpp>

namespace vset::render {

namespace {

constexpr double kMaxCoordinate = 1e7;

}  // namespace

QuadPlane quad_plane(const ScreenQuad& q) {
    QuadPlane p;
    p.origin = q.corners[0];
    p.axis_a = glm::normalize(q.corners[1] - q.corners[0]);
    const glm::dvec3 normal = glm::cross(q.corners[1] - q.corners[0], q.corners[3] - q.corners[0]);
    p.axis_b = glm::normalize(glm::cross(normal, p.axis_a));
    for (std::size_t i = 0; i < 4; ++i) {
        const glm::dvec3 d = q.corners[i] - p.origin;
        p.corners[i] = {glm::dot(d, p.axis_a), glm::dot(d, p.axis_b)};
    }
    return p;
}

int quad_in_field(const cv::Matx33d& to_frame, const QuadPlane& plane, const FieldLines& lines, double near_clip,
                  std::array<cv::Point2d, 8>& out) {
    std::array<cv::Vec2d, 8> clipped;
    const int n = clip_in_front(to_frame, plane.corners, near_clip, clipped);
    for (int i = 0; i < n; ++i) {
        const cv::Vec2d& c = clipped[static_cast<std::size_t>(i)];
        const cv::Vec3d f = to_frame * cv::Vec3d(c[0], c[1], 1.0);
        // Continuous frame coordinates (pixel centres at + 0.5) -> the field raster's.
        out[static_cast<std::size_t>(i)] = {
            std::clamp(f[0] / f[2], -kMaxCoordinate, kMaxCoordinate),
            std::clamp((f[1] / f[2] - lines.b) / lines.a, -kMaxCoordinate, kMaxCoordinate)};
    }
    return n;
}

double ray_meets_quad(const glm::dvec3& eye, const glm::dvec3& dir, const ScreenQuad& q) {
    const glm::dvec3 n = glm::cross(q.corners[1] - q.corners[0], q.corners[3] - q.corners[0]);
    const double denom = glm::dot(n, dir);
    if (std::abs(denom) < 1e-12) {
        return 0.0;
    }
    const double t = glm::dot(n, q.corners[0] - eye) / denom;
    if (!(t > 0.0)) {
        return 0.0;
    }
    const glm::dvec3 p = eye + t * dir;
    for (std::size_t i = 0; i < 4; ++i) {
        if (glm::dot(glm::cross(q.corners[(i + 1) % 4] - q.corners[i], p - q.corners[i]), n) < 0.0) {
            return 0.0;
        }
    }
    return t;
}

void scale_by_matte(const KeyedRow& row, const std::uint8_t* m, int w) {
    float* planes[5] = {row.fg_r, row.fg_g, row.fg_b, row.alpha, row.shadow};
    const int count = row.shadow != nullptr ? 5 : 4;
    constexpr float kScale = 1.f / 255.f;
    int x = 0;
    const cv::v_float32x4 scale = cv::v_setall_f32(kScale);
    for (; x + 16 <= w; x += 16) {
        // 16 matte bytes -> four vectors of four factors.
        cv::v_uint16x8 lo, hi;
        cv::v_expand(cv::v_load(m + x), lo, hi);
        cv::v_uint32x4 q[4];
        cv::v_expand(lo, q[0], q[1]);
        cv::v_expand(hi, q[2], q[3]);
        for (int k = 0; k < 4; ++k) {
            const cv::v_float32x4 f = cv::v_cvt_f32(cv::v_reinterpret_as_s32(q[k])) * scale;
            for (int p = 0; p < count; ++p) {
                float* v = planes[p] + x + 4 * k;
                cv::v_store(v, cv::v_load(v) * f);
            }
        }
    }
    for (; x < w; ++x) {
        const float f = static_cast<float>(m[x]) * kScale;
        for (int p = 0; p < count; ++p) {
            planes[p][x] *= f;
        }
    }
}

}  // namespace vset::render
