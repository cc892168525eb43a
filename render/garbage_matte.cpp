#include "render/garbage_matte.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <span>
#include <stdexcept>

#include <glm/geometric.hpp>
#include <opencv2/core/hal/intrin.hpp>
#include <opencv2/imgproc.hpp>

#include "render/video_polygon.hpp"

namespace vset::render {

namespace {

constexpr double kNearClipM = 0.01;
constexpr double kMaxCoordinate = 1e7;

// Sets to 255 the pixels whose centre lies inside the convex polygon (continuous raster
// coordinates, pixel centres at + 0.5). Not cv::fillPoly: it fills the outline too, which grows
// a polygon by up to a pixel (measured against the ray-cast coverage in the tests). The clipped
// screen stays convex: a convex quad cut by a plane, mapped by a homography with every vertex in
// front of the camera.
void fill_convex(std::span<const cv::Point2d> poly, cv::Mat& matte) {
    double y_min = poly[0].y, y_max = poly[0].y;
    for (const cv::Point2d& p : poly) {
        y_min = std::min(y_min, p.y);
        y_max = std::max(y_max, p.y);
    }
    const int r0 = std::max(0, static_cast<int>(std::floor(y_min)));
    const int r1 = std::min(matte.rows - 1, static_cast<int>(std::ceil(y_max)));
    for (int r = r0; r <= r1; ++r) {
        const double yc = r + 0.5;
        double xl = std::numeric_limits<double>::infinity(), xr = -xl;
        for (std::size_t i = 0; i < poly.size(); ++i) {
            const cv::Point2d& p = poly[i];
            const cv::Point2d& q = poly[(i + 1) % poly.size()];
            if ((p.y <= yc) != (q.y <= yc)) {
                const double x = p.x + (yc - p.y) * (q.x - p.x) / (q.y - p.y);
                xl = std::min(xl, x);
                xr = std::max(xr, x);
            }
        }
        if (!(xl < xr)) {
            continue;
        }
        // Centres x + 0.5 in [xl, xr).
        const int c0 = std::max(0, static_cast<int>(std::ceil(xl - 0.5)));
        const int c1 = std::min(matte.cols, static_cast<int>(std::ceil(xr - 0.5)));
        if (c0 < c1) {
            std::memset(matte.ptr<std::uint8_t>(r) + c0, 255, static_cast<std::size_t>(c1 - c0));
        }
    }
}

}  // namespace

namespace {

// Whether the ray from `eye` along `dir` meets the convex quad (corners in order).
bool ray_meets(const glm::dvec3& eye, const glm::dvec3& dir, const ScreenQuad& q) {
    const glm::dvec3 n = glm::cross(q.corners[1] - q.corners[0], q.corners[3] - q.corners[0]);
    const double denom = glm::dot(n, dir);
    if (std::abs(denom) < 1e-12) {
        return false;
    }
    const double t = glm::dot(n, q.corners[0] - eye) / denom;
    if (!(t > 0.0)) {
        return false;
    }
    const glm::dvec3 p = eye + t * dir;
    for (std::size_t i = 0; i < 4; ++i) {
        if (glm::dot(glm::cross(q.corners[(i + 1) % 4] - q.corners[i], p - q.corners[i]), n) < 0.0) {
            return false;
        }
    }
    return true;
}

}  // namespace

cv::Mat reference_screen_coverage(const GarbageMatteSettings& settings, const VideoFormat& format,
                                  const tracking::CameraState& camera, int parity, int rays) {
    const tracking::Intrinsics k = intrinsics_of(camera, format);
    const FieldLines lines = field_lines(format, parity);
    cv::Mat out(format.field_height(), format.width, CV_32FC1);
    const float share = 1.f / static_cast<float>(rays * rays);
    cv::parallel_for_(cv::Range(0, out.rows), [&](const cv::Range& range) {
        for (int r = range.start; r < range.end; ++r) {
            for (int x = 0; x < out.cols; ++x) {
                int in = 0;
                for (int j = 0; j < rays; ++j) {
                    for (int i = 0; i < rays; ++i) {
                        const double u = x + (i + 0.5) / rays;
                        const double v = lines.a * (r + (j + 0.5) / rays) + lines.b;
                        const glm::dvec3 d = tracking::ray_direction(k, camera.pose.orientation, u, v);
                        bool any = false;
                        for (const ScreenQuad& q : settings.screens) {
                            any = any || ray_meets(camera.pose.position, d, q);
                        }
                        in += any ? 1 : 0;
                    }
                }
                out.at<float>(r, x) = static_cast<float>(in) * share;
            }
        }
    });
    return out;
}

GarbageMattePass::GarbageMattePass(const GarbageMatteSettings& settings, const VideoFormat& format)
    : settings_(settings), format_(format) {
    if (format.width <= 0 || format.field_height() <= 0) {
        throw std::invalid_argument("garbage_matte: format " + format.name + " has no raster");
    }
    if (settings.screens.empty()) {
        throw std::invalid_argument("garbage_matte: no screen given");
    }
    if (!(settings.feather_px >= 0.0 && settings.feather_px <= kMaxGarbageFeatherPx)) {
        throw std::invalid_argument("garbage_matte: feather_px must be in 0..32");
    }
    for (const ScreenQuad& q : settings.screens) {
        if (const char* problem = screen_problem(q)) {
            throw std::invalid_argument(std::string("garbage_matte: screen: ") + problem);
        }
        Plane p;
        p.origin = q.corners[0];
        p.axis_a = glm::normalize(q.corners[1] - q.corners[0]);
        const glm::dvec3 normal = glm::cross(q.corners[1] - q.corners[0], q.corners[3] - q.corners[0]);
        p.axis_b = glm::normalize(glm::cross(normal, p.axis_a));
        for (std::size_t i = 0; i < 4; ++i) {
            const glm::dvec3 d = q.corners[i] - p.origin;
            p.corners[i] = {glm::dot(d, p.axis_a), glm::dot(d, p.axis_b)};
        }
        planes_.push_back(p);
    }
    matte_.create(format.field_height(), format.width, CV_8UC1);
    matte_.setTo(255);
    row_open_.assign(static_cast<std::size_t>(format.field_height()), 1);
}

std::string GarbageMattePass::describe() const {
    char buf[96];
    std::snprintf(buf, sizeof buf, "%zu screen quad(s), feather %.1f px", planes_.size(), settings_.feather_px);
    return buf;
}

void GarbageMattePass::begin_field(const tracking::CameraState& camera, int parity, const PreviousField&) {
    ++stats_.fields;
    if (!camera_usable(camera)) {
        // No pinhole, no screen to place: keep what the keyer keyed rather than cut it all.
        ++stats_.unusable_camera;
        matte_.setTo(255);
        std::fill(row_open_.begin(), row_open_.end(), std::uint8_t{1});
        return;
    }
    const tracking::Intrinsics k = intrinsics_of(camera, format_);
    const FieldLines lines = field_lines(format_, parity);
    matte_.setTo(0);
    for (const Plane& plane : planes_) {
        const cv::Matx33d to_frame = plane_to_frame(k, camera.pose, plane.origin, plane.axis_a, plane.axis_b);
        std::array<cv::Vec2d, 8> clipped;
        const int n = clip_in_front(to_frame, plane.corners, kNearClipM, clipped);
        if (n < 3) {
            continue;
        }
        std::array<cv::Point2d, 8> pts;
        for (int i = 0; i < n; ++i) {
            const cv::Vec2d& c = clipped[static_cast<std::size_t>(i)];
            const cv::Vec3d f = to_frame * cv::Vec3d(c[0], c[1], 1.0);
            // Continuous frame coordinates (pixel centres at + 0.5) -> the field raster's.
            pts[static_cast<std::size_t>(i)] = {
                std::clamp(f[0] / f[2], -kMaxCoordinate, kMaxCoordinate),
                std::clamp((f[1] / f[2] - lines.b) / lines.a, -kMaxCoordinate, kMaxCoordinate)};
        }
        fill_convex(std::span<const cv::Point2d>(pts.data(), static_cast<std::size_t>(n)), matte_);
    }
    if (settings_.feather_px > 0.0) {
        // Frame pixels across, field rows down (a field row is lines.a frame rows).
        cv::GaussianBlur(matte_, matte_, cv::Size(0, 0), settings_.feather_px, settings_.feather_px / lines.a,
                         cv::BORDER_REPLICATE);
    }
    bool all = true;
    for (int r = 0; r < matte_.rows; ++r) {
        // Stops at the first pixel off the screen: a row with studio in it costs a few bytes.
        const std::uint8_t* m = matte_.ptr<std::uint8_t>(r);
        const bool open = std::all_of(m, m + matte_.cols, [](std::uint8_t v) { return v == 255; });
        row_open_[static_cast<std::size_t>(r)] = open ? 1 : 0;
        all = all && open;
    }
    stats_.all_screen += all ? 1 : 0;
}

void GarbageMattePass::run(const KeyedRow& row) const {
    if (row.row < 0 || row.row >= matte_.rows || row_open_[static_cast<std::size_t>(row.row)] != 0) {
        return;
    }
    const std::uint8_t* m = matte_.ptr<std::uint8_t>(row.row);
    const int w = std::min(row.width, matte_.cols);
    // No screen, no shadow on it either.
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
