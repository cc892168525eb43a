#include "render/occlusion.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <span>
#include <stdexcept>

#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>
#include <opencv2/core/hal/intrin.hpp>
#include <opencv2/imgproc.hpp>

#include "core/parallel.hpp"
#include "render/video_polygon.hpp"

namespace vset::render {

namespace {

constexpr double kNearClipM = 0.01;

// 1 / depth along field pixel coordinates of a plane whose plane-to-frame map is `to_frame`:
// to_frame maps (a, b, 1) to depth * (u, v, 1), so the third row of its inverse maps (u, v, 1) to
// 1 / depth; field (x, y) is frame (x, lines.a y + lines.b). False for a degenerate map.
struct InverseDepth {
    double x = 0.0, y = 0.0, c = 0.0;
    double at(double px, double py) const { return x * px + y * py + c; }
};
bool inverse_depth_of(const cv::Matx33d& to_frame, const FieldLines& lines, InverseDepth& out) {
    if (!well_formed_homography(to_frame)) {
        return false;
    }
    const cv::Matx33d inv = to_frame.inv();
    out = {inv(2, 0), inv(2, 1) * lines.a, inv(2, 1) * lines.b + inv(2, 2)};
    return std::isfinite(out.x) && std::isfinite(out.y) && std::isfinite(out.c);
}

}  // namespace

cv::Mat reference_visibility(const OcclusionSettings& settings, const std::vector<ScreenQuad>& quads,
                             const TalentSettings& talent, const VideoFormat& format,
                             const tracking::CameraState& camera, int parity, int rays) {
    cv::Mat out(format.field_height(), format.width, CV_32FC1, cv::Scalar(1.f));
    const VideoPolygon polygon = video_polygon(talent, camera.pose.position);
    if (!camera_usable(camera) || !polygon.valid) {
        return out;
    }
    const tracking::Intrinsics k = intrinsics_of(camera, format);
    const FieldLines lines = field_lines(format, parity);
    const glm::dvec3 eye = camera.pose.position;
    const glm::dvec3 forward = glm::normalize(camera.pose.orientation) * glm::dvec3(0.0, 1.0, 0.0);
    const float share = 1.f / static_cast<float>(rays * rays);
    vset::parallel_for(cv::Range(0, out.rows), [&](const cv::Range& range) {
        for (int r = range.start; r < range.end; ++r) {
            for (int x = 0; x < out.cols; ++x) {
                float sum = 0.f;
                for (int j = 0; j < rays; ++j) {
                    for (int i = 0; i < rays; ++i) {
                        const double u = x + (i + 0.5) / rays;
                        const double v = lines.a * (r + (j + 0.5) / rays) + lines.b;
                        const glm::dvec3 d = tracking::ray_direction(k, camera.pose.orientation, u, v);
                        const double across = glm::dot(polygon.normal, d);
                        const double t_plane =
                            across < 0.0 ? glm::dot(polygon.normal, polygon.base - eye) / across : -1.0;
                        if (!(t_plane > 0.0)) {
                            sum += 1.f;
                            continue;
                        }
                        double t_near = std::numeric_limits<double>::infinity();
                        for (const ScreenQuad& q : quads) {
                            const double t = ray_meets_quad(eye, d, q);
                            if (t > 0.0) {
                                t_near = std::min(t_near, t);
                            }
                        }
                        // Distances along the unit ray -> depths along the optical axis.
                        const double along = glm::dot(d, forward);
                        sum += occlusion_visibility(
                            static_cast<float>(t_near * along), static_cast<float>(t_plane * along),
                            static_cast<float>(settings.bias_m), static_cast<float>(settings.feather_m));
                    }
                }
                out.at<float>(r, x) = sum * share;
            }
        }
    });
    return out;
}

OcclusionPass::OcclusionPass(const OcclusionSettings& settings, const TalentSettings& talent, const VideoFormat& format,
                             bool set_has_depth)
    : settings_(settings), talent_(talent), format_(format), set_has_depth_(set_has_depth) {
    if (format.width <= 0 || format.field_height() <= 0) {
        throw std::invalid_argument("occlusion: format " + format.name + " has no raster");
    }
    check_talent(talent, "occlusion");
    if (!(settings.bias_m >= 0.0 && settings.bias_m <= kMaxOcclusionBiasM)) {
        throw std::invalid_argument("occlusion: bias_m must be in 0..10");
    }
    if (!(settings.feather_m >= 0.0 && settings.feather_m <= kMaxOcclusionFeatherM)) {
        throw std::invalid_argument("occlusion: feather_m must be in 0..10");
    }
    if (!(settings.feather_px >= 0.0 && settings.feather_px <= kMaxOcclusionFeatherPx)) {
        throw std::invalid_argument("occlusion: feather_px must be in 0..32");
    }
    if (!set_has_depth && settings.occluders.empty()) {
        throw std::invalid_argument(
            "occlusion: nothing to occlude with: the set has no depth and no [[occlusion.occluder]] is given");
    }
    for (const ScreenQuad& q : settings.occluders) {
        if (const char* problem = screen_problem(q)) {
            throw std::invalid_argument(std::string("occlusion: occluder: ") + problem);
        }
        occluders_.push_back(quad_plane(q));
    }
    matte_.create(format.field_height(), format.width, CV_8UC1);
    matte_.setTo(255);
    row_open_.assign(static_cast<std::size_t>(format.field_height()), 1);
}

std::string OcclusionPass::describe() const {
    char buf[160];
    std::snprintf(buf, sizeof buf, "%s%zu occluder quad(s), bias %.2f m, feather %.2f m / %.1f px",
                  set_has_depth_ ? "the set's depth and " : "", occluders_.size(), settings_.bias_m,
                  settings_.feather_m, settings_.feather_px);
    return buf;
}

void OcclusionPass::clear_matte() {
    if (dirty_.empty()) {
        return;
    }
    fill_rows(matte_(dirty_), std::uint8_t{255});
    std::fill(row_open_.begin() + dirty_.y, row_open_.begin() + dirty_.y + dirty_.height, std::uint8_t{1});
    dirty_ = {};
}

void OcclusionPass::begin_field(const tracking::CameraState& camera, int parity, const PreviousField&) {
    ++stats_.fields;
    active_ = false;
    clear_matte();
    if (!camera_usable(camera)) {
        ++stats_.unusable_camera;
        return;
    }
    const VideoPolygon polygon = video_polygon(talent_, camera.pose.position);
    const tracking::Intrinsics k = intrinsics_of(camera, format_);
    const FieldLines lines = field_lines(format_, parity);
    InverseDepth talent;
    if (!polygon.valid ||
        !inverse_depth_of(plane_to_frame(k, camera.pose, polygon.base, polygon.along, glm::dvec3(0.0, 0.0, 1.0)), lines,
                          talent)) {
        ++stats_.edge_on;
        return;
    }
    inv_x_ = talent.x;
    inv_y_ = talent.y;
    inv_0_ = talent.c;
    active_ = true;

    const auto bias = static_cast<float>(settings_.bias_m);
    const auto feather = static_cast<float>(settings_.feather_m);
    cv::Rect touched;
    for (const QuadPlane& plane : occluders_) {
        const cv::Matx33d to_frame = plane_to_frame(k, camera.pose, plane.origin, plane.axis_a, plane.axis_b);
        InverseDepth quad;
        std::array<cv::Point2d, 8> pts;
        const int n = quad_in_field(to_frame, plane, lines, kNearClipM, pts);
        if (n < 3 || !inverse_depth_of(to_frame, lines, quad)) {
            continue;
        }
        for_each_convex_span(std::span<const cv::Point2d>(pts.data(), static_cast<std::size_t>(n)), matte_.rows,
                             matte_.cols, [&](int r, int c0, int c1) {
                                 std::uint8_t* m = matte_.ptr<std::uint8_t>(r);
                                 // Both inverse depths are affine along the row: float steps from
                                 // the span's first pixel centre.
                                 const double y = r + 0.5;
                                 const double t0 = talent.at(c0 + 0.5, y), q0 = quad.at(c0 + 0.5, y);
                                 int lo = c1, hi = c0;
                                 for (int c = c0; c < c1; ++c) {
                                     const auto i = static_cast<double>(c - c0);
                                     const auto inv_talent = static_cast<float>(t0 + talent.x * i);
                                     if (!(inv_talent > 0.f)) {
                                         continue;  // the talent's plane is not in front along this ray
                                     }
                                     const auto inv_quad = static_cast<float>(q0 + quad.x * i);
                                     const float v =
                                         occlusion_visibility(1.f / inv_quad, 1.f / inv_talent, bias, feather);
                                     const auto level = static_cast<std::uint8_t>(255.f * v + 0.5f);
                                     if (level < m[c]) {
                                         m[c] = level;
                                         lo = std::min(lo, c);
                                         hi = c + 1;
                                     }
                                 }
                                 if (lo < hi) {
                                     touched |= cv::Rect(lo, r, hi - lo, 1);
                                 }
                             });
    }
    if (touched.empty()) {
        return;
    }
    // The feather's reach: OpenCV's 8-bit Gaussian kernel has a radius of about 3 sigma; beyond
    // the grown rectangle the matte stays 255 and is not blurred.
    const double sigma_y = settings_.feather_px / lines.a;  // a field row is lines.a frame rows
    const int mx = static_cast<int>(std::ceil(4.0 * settings_.feather_px)) + 2;
    const int my = static_cast<int>(std::ceil(4.0 * sigma_y)) + 2;
    dirty_ = cv::Rect(touched.x - mx, touched.y - my, touched.width + 2 * mx, touched.height + 2 * my) &
             cv::Rect(0, 0, matte_.cols, matte_.rows);
    if (settings_.feather_px > 0.0) {
        cv::Mat roi = matte_(dirty_);
        cv::GaussianBlur(roi, roi, cv::Size(0, 0), settings_.feather_px, sigma_y, cv::BORDER_REPLICATE);
    }
    for (int r = dirty_.y; r < dirty_.y + dirty_.height; ++r) {
        const std::uint8_t* m = matte_.ptr<std::uint8_t>(r) + dirty_.x;
        row_open_[static_cast<std::size_t>(r)] =
            std::all_of(m, m + dirty_.width, [](std::uint8_t v) { return v == 255; }) ? 1 : 0;
    }
}

void OcclusionPass::run(const KeyedRow& row) const {
    if (!active_ || row.row < 0 || row.row >= matte_.rows) {
        return;
    }
    const int w = std::min(row.width, matte_.cols);
    if (row_open_[static_cast<std::size_t>(row.row)] == 0) {
        scale_by_matte(row, matte_.ptr<std::uint8_t>(row.row), w);
    }
    if (row.set_depth == nullptr) {
        return;
    }
    const auto bias = static_cast<float>(settings_.bias_m);
    const auto feather = static_cast<float>(settings_.feather_m);
    // 1 / depth is affine along the row: its value at the first pixel centre and its step.
    const auto inv0 = static_cast<float>(inverse_depth(0.5, row.row + 0.5));
    const auto step = static_cast<float>(inv_x_);
    const float* depth = row.set_depth;
    float* planes[5] = {row.fg_r, row.fg_g, row.fg_b, row.alpha, row.shadow};
    const int count = row.shadow != nullptr ? 5 : 4;
    int x = 0;
    // Four pixels at a time, the same operations as occlusion_visibility (bit for bit).
    const cv::v_float32x4 zero = cv::v_setzero_f32(), one = cv::v_setall_f32(1.f), vbias = cv::v_setall_f32(bias),
                          vfeather = cv::v_setall_f32(feather), lanes(0.f, 1.f, 2.f, 3.f),
                          vstep = cv::v_setall_f32(step);
    for (; x + 4 <= w; x += 4) {
        const cv::v_float32x4 inv = cv::v_setall_f32(inv0) + vstep * (cv::v_setall_f32(static_cast<float>(x)) + lanes);
        const cv::v_float32x4 d = cv::v_load(depth + x);
        // Most of a set is behind the talent: the test without the division first (NaN: false).
        const cv::v_float32x4 hidden = (inv > zero) & (d > zero) & ((d + vbias) * inv < one);
        if (cv::v_signmask(hidden) == 0) {
            continue;
        }
        const cv::v_float32x4 gap = (one / inv - vbias) - d;
        const cv::v_float32x4 ramp = feather > 0.f ? cv::v_max(zero, one - gap / vfeather) : zero;
        const cv::v_float32x4 v = cv::v_select(hidden & (gap > zero), ramp, one);
        for (int p = 0; p < count; ++p) {
            cv::v_store(planes[p] + x, cv::v_load(planes[p] + x) * v);
        }
    }
    for (; x < w; ++x) {
        const float inv = inv0 + step * static_cast<float>(x);
        if (!(inv > 0.f) || !(depth[x] > 0.f) || !((depth[x] + bias) * inv < 1.f)) {
            continue;
        }
        const float v = occlusion_visibility(depth[x], 1.f / inv, bias, feather);
        for (int p = 0; p < count; ++p) {
            planes[p][x] *= v;
        }
    }
}

std::string OcclusionPass::status() const {
    return pass_status(name(), stats_.fields, stats_.fields - stats_.unusable_camera - stats_.edge_on, "depth-tested",
                       {{"edge-on", stats_.edge_on}, {"unusable camera", stats_.unusable_camera}});
}

}  // namespace vset::render
