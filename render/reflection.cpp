#include "render/reflection.hpp"

#include <algorithm>
#include <array>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>
#include <vector>

#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>
#include <opencv2/core/hal/intrin.hpp>
#include <opencv2/imgproc.hpp>

#include "core/parallel.hpp"

namespace vset::render {

namespace {

// A camera lower than this (metres) sees the floor edge-on: no reflection.
constexpr double kMinEyeHeight = 1e-3;
// This camera nearer than this (metres, horizontally) to the polygon's plane, or behind it.
constexpr double kMinFrontDistance = 1e-3;
// Mirrored points nearer the camera plane than this (metres) are clipped from the footprint.
constexpr double kNearClip = 1e-3;
constexpr double kKernelRadiusSigmas = 4.0;
constexpr float kNegligible = 1.f / 4096.f;  // reflected opacity below a 12-bit code

void check_settings(const ReflectionSettings& s, const TalentSettings& t) {
    if (const char* problem = reflection_problem(s)) {
        throw std::invalid_argument(std::string("reflection: ") + problem);
    }
    check_talent(t, "reflection");
}

int normal_parity(const VideoFormat& format, int parity) {
    return format.interlaced() && parity != 0 ? 1 : 0;
}

enum class MirrorStatus : std::uint8_t { ok, below_floor, edge_on, degenerate };

// The two halves of the mirror chain: polygon (s, h) -> the keyed raster (d0) and the mirrored
// polygon (s, h) -> this field's raster (d1), each raster given by its pixel scale, and the
// highest polygon point whose mirror image lies on the reflective floor.
struct MirrorMaps {
    MirrorStatus status = MirrorStatus::degenerate;
    cv::Matx33d d0;
    cv::Matx33d d1;
    double h_max = 0.0;
};

MirrorMaps mirror_maps(const ReflectionSettings& settings, const TalentSettings& talent, const VideoFormat& format,
                       const tracking::CameraState& camera, int parity, double sx1, double sy1,
                       const tracking::CameraState& keyed, int keyed_parity, double sx0, double sy0) {
    MirrorMaps m;
    if (!camera_usable(camera) || !camera_usable(keyed)) {
        return m;
    }
    const glm::dvec3 eye = camera.pose.position;
    if (!(eye.z > kMinEyeHeight)) {
        m.status = MirrorStatus::below_floor;
        return m;
    }
    const VideoPolygon polygon = video_polygon(talent, keyed.pose.position);
    const double front = glm::dot(eye - polygon.base, polygon.normal);
    if (!polygon.valid || !(front > kMinFrontDistance)) {
        m.status = MirrorStatus::edge_on;
        return m;
    }
    m.h_max = talent.height_m;
    const double extent = settings.extent_m;
    if (extent > 0.0 && front > extent) {
        m.h_max = std::min(m.h_max, extent * eye.z / (front - extent));
    }
    const glm::dvec3 up(0.0, 0.0, 1.0);
    const cv::Matx33d low0 = frame_from_low(sx0, sy0, field_lines(format, keyed_parity));
    const cv::Matx33d low1 = frame_from_low(sx1, sy1, field_lines(format, parity));
    m.d0 = low0.inv() * plane_to_frame(intrinsics_of(keyed, format), keyed.pose, polygon.base, polygon.along, up);
    m.d1 = low1.inv() * plane_to_frame(intrinsics_of(camera, format), camera.pose, polygon.base, polygon.along, -up);
    if (!well_formed_homography(m.d0)) {
        m.status = MirrorStatus::edge_on;
        return m;
    }
    m.status = well_formed_homography(m.d1) && finite_matrix(m.d1.inv()) ? MirrorStatus::ok : MirrorStatus::degenerate;
    return m;
}

// The same expression on floats and on 4 lanes.
float lerp_fma(float w, float a, float b) {
    return a + w * (b - a);
}
cv::v_float32x4 lerp_fma(const cv::v_float32x4& w, const cv::v_float32x4& a, const cv::v_float32x4& b) {
    return cv::v_fma(w, b - a, a);
}

}  // namespace

std::optional<cv::Matx33d> reflection_homography(const TalentSettings& talent, const VideoFormat& format,
                                                 const tracking::CameraState& camera, int parity,
                                                 const tracking::CameraState& keyed, int keyed_parity) {
    const MirrorMaps m = mirror_maps(ReflectionSettings{}, talent, format, camera, normal_parity(format, parity), 1.0,
                                     1.0, keyed, normal_parity(format, keyed_parity), 1.0, 1.0);
    if (m.status != MirrorStatus::ok) {
        return std::nullopt;
    }
    return m.d0 * m.d1.inv();
}

// ---- The pass -----------------------------------------------------------------------------------

ReflectionPass::ReflectionPass(const ReflectionSettings& reflection, const TalentSettings& talent,
                               const VideoFormat& format)
    : settings_(reflection), talent_(talent), format_(format) {
    check_settings(reflection, talent);
    raster_ = reduced_raster(format, reflection.resolution, "reflection");
    const double lines = format.interlaced() ? 2.0 : 1.0;
    margin_cap_x_ = static_cast<int>(std::ceil(kKernelRadiusSigmas * reflection.blur_px / raster_.scale_x)) + 1;
    margin_cap_y_ =
        static_cast<int>(std::ceil(kKernelRadiusSigmas * reflection.blur_px / (lines * raster_.scale_y))) + 1;
    next_parity_ = format.field_order == FieldOrder::bottom_first ? 1 : 0;
    const int cap_w = raster_.low_w + 2 * margin_cap_x_;
    const int cap_h = raster_.low_h + 2 * margin_cap_y_;
    warped_buf_.create(cap_h, cap_w, CV_32FC4);
    blurred_buf_.create(cap_h, cap_w, CV_32FC4);
    map_ = cv::Mat::zeros(raster_.low_h, raster_.low_w, CV_32FC4);
    rows_h_ = cv::Mat::zeros(raster_.low_h, raster_.width, CV_32FC4);
    col_taps_.resize(static_cast<std::size_t>(raster_.width));
    for (int x = 0; x < raster_.width; ++x) {
        col_taps_[static_cast<std::size_t>(x)] = linear_tap((x + 0.5) / raster_.scale_x - 0.5, raster_.low_w);
    }
    row_taps_.resize(static_cast<std::size_t>(raster_.rows));
    for (int r = 0; r < raster_.rows; ++r) {
        row_taps_[static_cast<std::size_t>(r)] = linear_tap((r + 0.5) / raster_.scale_y - 0.5, raster_.low_h);
    }
}

std::string ReflectionPass::status() const {
    return pass_status(name(), stats_.fields, stats_.reflected, "reflected",
                       {{"no foreground", stats_.no_foreground},
                        {"below the floor", stats_.skipped_below_floor},
                        {"edge-on", stats_.skipped_edge_on},
                        {"degenerate", stats_.skipped_degenerate},
                        {"out of view", stats_.out_of_view}});
}

std::unique_ptr<RowPass> ReflectionPass::at_quality(const QualityLevel& level) const {
    if (level.reflection_resolution <= 0 || level.reflection_resolution == settings_.resolution) {
        return nullptr;
    }
    ReflectionSettings s = settings_;
    s.resolution = level.reflection_resolution;
    return std::make_unique<ReflectionPass>(s, talent_, format_);
}

std::string ReflectionPass::describe() const {
    char fade[48] = "no fade";
    if (settings_.fade_m > 0.0) {
        std::snprintf(fade, sizeof fade, "fading out by %.2f m above the floor", settings_.fade_m);
    }
    char extent[48] = "the whole floor";
    if (settings_.extent_m > 0.0) {
        std::snprintf(extent, sizeof extent, "the floor %.2f m in front", settings_.extent_m);
    }
    char buf[240];
    std::snprintf(buf, sizeof buf, "opacity %.2f, %s, %s, blur %.1f px, 1/%d resolution, one field late",
                  settings_.opacity, fade, extent, settings_.blur_px, settings_.resolution);
    return buf;
}

void ReflectionPass::set_foreground(const cv::Mat& foreground, int step) {
    if (foreground.empty()) {
        have_source_ = false;
        pending_ = cv::Mat();
        return;
    }
    const int cols = step > 0 ? (raster_.width + step - 1) / step : 0;
    if (foreground.type() != CV_32FC4 || foreground.rows != raster_.rows ||
        (step != 1 && step != 2 && step != 4 && step != 8) || foreground.cols != cols) {
        throw std::invalid_argument("reflection: the foreground must be CV_32FC4, " + std::to_string(raster_.rows) +
                                    " rows of ceil(" + std::to_string(raster_.width) +
                                    " / step) columns, step 1, 2, 4 or 8 (got " + std::to_string(foreground.cols) +
                                    " x " + std::to_string(foreground.rows) + ", step " + std::to_string(step) + ")");
    }
    if (step != source_step_) {
        source_ = cv::Mat::zeros(raster_.low_h, cols, CV_32FC4);  // only when the compositor's step changes
        source_step_ = step;
    }
    pending_ = foreground;  // a header: begin_field reduces the rows the mirror image needs
    have_source_ = true;
    source_camera_known_ = last_known_;
    source_camera_ = last_camera_;
    source_parity_ = last_parity_;
}

void ReflectionPass::set_foreground(const cv::Mat& foreground, int step, const tracking::CameraState& keyed_with,
                                    int parity) {
    set_foreground(foreground, step);
    source_camera_known_ = have_source_;
    source_camera_ = keyed_with;
    source_parity_ = normal_parity(format_, parity);
}

void ReflectionPass::begin_field(const tracking::CameraState& camera, int parity, const PreviousField& previous) {
    set_foreground(previous.foreground, previous.foreground_step);
    begin_field(camera, parity);
}

void ReflectionPass::begin_field(const tracking::CameraState& camera, int parity) {
    if (parity < 0) {
        parity = next_parity_;
    }
    parity = normal_parity(format_, parity);
    next_parity_ = format_.interlaced() ? 1 - parity : 0;
    ++stats_.fields;
    active_ = false;
    if (!map_area_.empty()) {
        fill_rows(map_(map_area_), 0.f);
        fill_rows(rows_h_(cv::Rect(span_begin_, map_area_.y, span_end_ - span_begin_, map_area_.height)), 0.f);
        map_area_ = {};
    }
    if (!have_source_) {
        ++stats_.no_foreground;
    } else if (settings_.opacity > 0.0) {
        const tracking::CameraState& keyed = source_camera_known_ ? source_camera_ : camera;
        const int keyed_parity = source_camera_known_ ? source_parity_ : parity;
        if (reflect(camera, parity, keyed, keyed_parity)) {
            upsample_rows();
            active_ = true;
            ++stats_.reflected;
        }
    }
    last_known_ = true;
    last_camera_ = camera;
    last_parity_ = parity;
}

bool ReflectionPass::reflect(const tracking::CameraState& camera, int parity, const tracking::CameraState& keyed,
                             int keyed_parity) {
    const MirrorMaps m = mirror_maps(settings_, talent_, format_, camera, parity, raster_.scale_x, raster_.scale_y,
                                     keyed, keyed_parity, source_step_, settings_.resolution);
    switch (m.status) {
        case MirrorStatus::ok:
            break;
        case MirrorStatus::below_floor:
            ++stats_.skipped_below_floor;
            return false;
        case MirrorStatus::edge_on:
            ++stats_.skipped_edge_on;
            return false;
        case MirrorStatus::degenerate:
            ++stats_.skipped_degenerate;
            return false;
    }
    const cv::Matx33d e1 = m.d1.inv();  // this field's low-res raster -> polygon (s, h) / depth
    const double half_w = 0.5 * talent_.width_m;
    const double h_max = m.h_max;

    // The footprint: the reflective part of the mirrored polygon, clipped to what is in front.
    const std::array<cv::Vec2d, 4> corners = {cv::Vec2d{-half_w, 0.0}, cv::Vec2d{half_w, 0.0}, cv::Vec2d{half_w, h_max},
                                              cv::Vec2d{-half_w, h_max}};
    const cv::Rect footprint = projected_bounds(m.d1, corners, kNearClip, 1);
    if (footprint.empty() || !(h_max > 0.0)) {
        ++stats_.out_of_view;
        return false;
    }
    const cv::Rect picture(0, 0, raster_.low_w, raster_.low_h);
    const cv::Rect grown(footprint.x - margin_cap_x_, footprint.y - margin_cap_y_, footprint.width + 2 * margin_cap_x_,
                         footprint.height + 2 * margin_cap_y_);
    const cv::Rect extended(-margin_cap_x_, -margin_cap_y_, raster_.low_w + 2 * margin_cap_x_,
                            raster_.low_h + 2 * margin_cap_y_);
    const cv::Rect roi = grown & extended;
    if ((roi & picture).empty()) {
        ++stats_.out_of_view;
        return false;
    }
    // The part of the source the polygon covers (and a pixel for the bilinear taps), reduced now.
    const cv::Rect window = projected_bounds(m.d0, corners, kNearClip, 2) & cv::Rect(0, 0, source_.cols, source_.rows);
    if (window.empty()) {
        ++stats_.nothing_reflected;  // the keyed camera did not see the polygon
        return false;
    }
    reduce_source(window);

    const cv::Rect buf(roi.x + margin_cap_x_, roi.y + margin_cap_y_, roi.width, roi.height);
    cv::Mat warped = warped_buf_(buf);

    // This field's roi pixel (index) -> the source window (index). Not const: warpPerspective gets
    // a header on it, not a copy.
    cv::Matx33d to_source =
        translation_matrix(-0.5 - window.x, -0.5 - window.y) * m.d0 * e1 * translation_matrix(roi.x + 0.5, roi.y + 0.5);
    if (!finite_matrix(to_source)) {
        ++stats_.skipped_degenerate;
        return false;
    }
    cv::warpPerspective(source_(window), warped, cv::Mat(3, 3, CV_64F, to_source.val), warped.size(),
                        cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_CONSTANT, cv::Scalar::all(0.0));

    // Per pixel: keep what the polygon mirrors in front of both cameras on the reflective floor,
    // times opacity and fade.
    const cv::Matx33d d0e1 = m.d0 * e1;  // third row: the keyed camera's depth sign
    const double opacity = settings_.opacity;
    const double inv_fade = settings_.fade_m > 0.0 ? 1.0 / settings_.fade_m : 0.0;
    std::atomic<bool> any{false};
    vset::parallel_for(cv::Range(0, roi.height), [&](const cv::Range& range) {
        bool local_any = false;
        for (int j = range.start; j < range.end; ++j) {
            float* w = warped.ptr<float>(j);
            const double y = roi.y + j + 0.5;
            const double x0 = roi.x + 0.5;
            // Homogeneous coordinates step linearly along the row.
            cv::Vec3d e = e1 * cv::Vec3d(x0, y, 1.0);
            const cv::Vec3d de(e1(0, 0), e1(1, 0), e1(2, 0));
            double w_source = d0e1(2, 0) * x0 + d0e1(2, 1) * y + d0e1(2, 2);
            const double dw_source = d0e1(2, 0);
            for (int i = 0; i < roi.width; ++i, e += de, w_source += dw_source) {
                // Scaled by the positive 1/depth: compared without dividing.
                const bool inside = e[2] > 0.0 && w_source > 0.0 && std::abs(e[0]) <= half_w * e[2] && e[1] >= 0.0 &&
                                    e[1] <= h_max * e[2];
                const double fade = inside ? std::max(0.0, 1.0 - inv_fade * e[1] / e[2]) : 0.0;
                const auto k = static_cast<float>(opacity * fade);
                float* p = w + 4 * i;
                p[0] *= k;
                p[1] *= k;
                p[2] *= k;
                p[3] *= k;
                local_any = local_any || p[3] >= kNegligible;
            }
        }
        if (local_any) {
            any.store(true, std::memory_order_relaxed);
        }
    });
    if (!any.load()) {
        ++stats_.nothing_reflected;
        return false;
    }
    map_area_ = roi & picture;
    const cv::Rect from(map_area_.x - roi.x, map_area_.y - roi.y, map_area_.width, map_area_.height);
    if (settings_.blur_px > 0.0) {
        const double lines = format_.interlaced() ? 2.0 : 1.0;
        cv::Mat blurred = blurred_buf_(buf);
        cv::GaussianBlur(warped, blurred, cv::Size(0, 0), settings_.blur_px / raster_.scale_x,
                         settings_.blur_px / (lines * raster_.scale_y), cv::BORDER_CONSTANT | cv::BORDER_ISOLATED);
        blurred(from).copyTo(map_(map_area_));
    } else {
        warped(from).copyTo(map_(map_area_));
    }
    return true;
}

void ReflectionPass::reduce_source(const cv::Rect& window) {
    // Source row j: the mean of field rows j * resolution ... (the last: of those left).
    const int res = settings_.resolution;
    const int n = 4 * window.width;
    vset::parallel_for(cv::Range(window.y, window.y + window.height), [&](const cv::Range& range) {
        for (int j = range.start; j < range.end; ++j) {
            float* __restrict out = source_.ptr<float>(j) + 4 * window.x;
            const int r0 = j * res;
            const int r1 = std::min(raster_.rows, r0 + res);
            const float* first = pending_.ptr<float>(r0) + 4 * window.x;
            std::copy_n(first, n, out);
            for (int r = r0 + 1; r < r1; ++r) {
                const float* __restrict in = pending_.ptr<float>(r) + 4 * window.x;
                int i = 0;
                for (; i + 4 <= n; i += 4) {
                    cv::v_store(out + i, cv::v_load(out + i) + cv::v_load(in + i));
                }
                for (; i < n; ++i) {
                    out[i] += in[i];
                }
            }
            if (r1 - r0 > 1) {
                const float inv = 1.f / static_cast<float>(r1 - r0);
                for (int i = 0; i < n; ++i) {
                    out[i] *= inv;
                }
            }
        }
    });
}

void ReflectionPass::upsample_rows() {
    // The field columns the map area reaches through the bilinear taps, 4-aligned at the start.
    span_begin_ = std::max(0, static_cast<int>(std::floor((map_area_.x - 1) * raster_.scale_x))) & ~3;
    span_end_ =
        std::min(raster_.width, static_cast<int>(std::ceil((map_area_.x + map_area_.width + 1) * raster_.scale_x)));
    vset::parallel_for(cv::Range(map_area_.y, map_area_.y + map_area_.height), [&](const cv::Range& range) {
        for (int j = range.start; j < range.end; ++j) {
            const float* m = map_.ptr<float>(j);
            float* out = rows_h_.ptr<float>(j);
            for (int x = span_begin_; x < span_end_; ++x) {
                const LinearTap& tap = col_taps_[static_cast<std::size_t>(x)];
                const cv::v_float32x4 a = cv::v_load(m + 4 * tap.i0);
                cv::v_store(out + 4 * x, lerp_fma(cv::v_setall_f32(tap.w), a, cv::v_load(m + 4 * tap.i1)));
            }
        }
    });
}

void ReflectionPass::run(const KeyedRow& row) const {
    if (!active_ || row.row < 0 || row.row >= raster_.rows || row.width != raster_.width) {
        return;
    }
    const LinearTap& tap = row_taps_[static_cast<std::size_t>(row.row)];
    const auto in_area = [&](int j) { return j >= map_area_.y && j < map_area_.y + map_area_.height; };
    if (!in_area(tap.i0) && !in_area(tap.i1)) {
        return;
    }
    const float* __restrict p0 = rows_h_.ptr<float>(tap.i0);
    const float* __restrict p1 = rows_h_.ptr<float>(tap.i1);
    float* __restrict r = row.bg_r;
    float* __restrict g = row.bg_g;
    float* __restrict b = row.bg_b;
    int x = span_begin_;
    const cv::v_float32x4 one = cv::v_setall_f32(1.f);
    const cv::v_float32x4 vw = cv::v_setall_f32(tap.w);
    for (; x + 4 <= span_end_; x += 4) {
        cv::v_float32x4 r0, g0, b0, a0, r1, g1, b1, a1;
        cv::v_load_deinterleave(p0 + 4 * x, r0, g0, b0, a0);
        cv::v_load_deinterleave(p1 + 4 * x, r1, g1, b1, a1);
        const cv::v_float32x4 keep = one - lerp_fma(vw, a0, a1);
        cv::v_store(r + x, cv::v_fma(cv::v_load(r + x), keep, lerp_fma(vw, r0, r1)));
        cv::v_store(g + x, cv::v_fma(cv::v_load(g + x), keep, lerp_fma(vw, g0, g1)));
        cv::v_store(b + x, cv::v_fma(cv::v_load(b + x), keep, lerp_fma(vw, b0, b1)));
    }
    for (; x < span_end_; ++x) {
        const float* q0 = p0 + 4 * x;
        const float* q1 = p1 + 4 * x;
        const float keep = 1.f - lerp_fma(tap.w, q0[3], q1[3]);
        r[x] = r[x] * keep + lerp_fma(tap.w, q0[0], q1[0]);
        g[x] = g[x] * keep + lerp_fma(tap.w, q0[1], q1[1]);
        b[x] = b[x] * keep + lerp_fma(tap.w, q0[2], q1[2]);
    }
}

cv::Mat pack_foreground(const cv::Mat& foreground, const cv::Mat& alpha, int step) {
    if (foreground.type() != CV_32FC3 || alpha.type() != CV_32FC1 || foreground.size() != alpha.size() || step < 1) {
        throw std::invalid_argument("reflection: pack_foreground needs CV_32FC3 and CV_32FC1 of one size, step >= 1");
    }
    const int width = foreground.cols;
    cv::Mat out(foreground.rows, (width + step - 1) / step, CV_32FC4);
    std::vector<float> planes(4 * static_cast<std::size_t>(width));
    const auto w = static_cast<std::size_t>(width);
    for (int r = 0; r < foreground.rows; ++r) {
        const float* f = foreground.ptr<float>(r);
        for (std::size_t c = 0; c < w; ++c) {
            planes[c] = f[3 * c];
            planes[w + c] = f[3 * c + 1];
            planes[2 * w + c] = f[3 * c + 2];
        }
        std::copy_n(alpha.ptr<float>(r), width, planes.data() + 3 * w);
        KeyedRow row;
        row.row = r;
        row.width = width;
        row.fg_r = planes.data();
        row.fg_g = planes.data() + w;
        row.fg_b = planes.data() + 2 * w;
        row.alpha = planes.data() + 3 * w;
        store_foreground_row(row, step, out.ptr<float>(r));
    }
    return out;
}

// ---- Reference and accuracy ---------------------------------------------------------------------

cv::Mat reference_reflection(const ReflectionSettings& reflection, const TalentSettings& talent,
                             const VideoFormat& format, const tracking::CameraState& camera, int parity,
                             const tracking::CameraState& keyed, int keyed_parity, const cv::Mat& foreground,
                             const cv::Mat& alpha) {
    check_settings(reflection, talent);
    const int width = format.width;
    const int rows = format.field_height();
    cv::Mat out = cv::Mat::zeros(rows, width, CV_32FC4);
    const glm::dvec3 eye = camera.pose.position;
    if (!camera_usable(camera) || !camera_usable(keyed) || !(eye.z > 0.0) || foreground.empty()) {
        return out;
    }
    const VideoPolygon polygon = video_polygon(talent, keyed.pose.position);
    if (!polygon.valid) {
        return out;
    }
    const tracking::Intrinsics k = intrinsics_of(camera, format);
    const tracking::Intrinsics k0 = intrinsics_of(keyed, format);
    const FieldLines lines = field_lines(format, normal_parity(format, parity));
    const FieldLines lines0 = field_lines(format, normal_parity(format, keyed_parity));
    const glm::dquat q = glm::normalize(camera.pose.orientation);
    const auto sample = [&](double fx, double fy, cv::Vec4d& v) {  // field index coordinates, zero outside
        const int x0 = static_cast<int>(std::floor(fx));
        const int y0 = static_cast<int>(std::floor(fy));
        const double wx = fx - x0;
        const double wy = fy - y0;
        v = cv::Vec4d::all(0.0);
        for (int dy = 0; dy < 2; ++dy) {
            for (int dx = 0; dx < 2; ++dx) {
                const int x = x0 + dx;
                const int y = y0 + dy;
                if (x >= 0 && y >= 0 && x < foreground.cols && y < foreground.rows) {
                    const double wgt = (dx ? wx : 1.0 - wx) * (dy ? wy : 1.0 - wy);
                    const cv::Vec3f& f = foreground.at<cv::Vec3f>(y, x);
                    v += wgt * cv::Vec4d(f[0], f[1], f[2], alpha.at<float>(y, x));
                }
            }
        }
    };
    vset::parallel_for(cv::Range(0, rows), [&](const cv::Range& range) {
        for (int r = range.start; r < range.end; ++r) {
            for (int c = 0; c < width; ++c) {
                const glm::dvec3 d = tracking::ray_direction(k, q, c + 0.5, lines.a * (r + 0.5) + lines.b);
                if (!(d.z < 0.0)) {
                    continue;  // at or above the horizon: no floor
                }
                const glm::dvec3 floor = eye + d * (-eye.z / d.z);
                const double front = glm::dot(floor - polygon.base, polygon.normal);
                if (front < 0.0 || (reflection.extent_m > 0.0 && front > reflection.extent_m)) {
                    continue;  // behind the polygon or off the reflective floor
                }
                const glm::dvec3 mirrored(d.x, d.y, -d.z);
                const double den = glm::dot(mirrored, polygon.normal);
                if (!(den < 0.0)) {
                    continue;  // the mirrored ray runs away from the polygon
                }
                const glm::dvec3 point = floor + mirrored * (-front / den);
                const double s = glm::dot(point - polygon.base, polygon.along);
                const double h = point.z;
                if (!(std::abs(s) <= 0.5 * talent.width_m && h >= 0.0 && h <= talent.height_m)) {
                    continue;
                }
                const auto p = tracking::project_point(k0, keyed.pose, point);
                if (!p) {
                    continue;
                }
                cv::Vec4d v;
                sample(p->x - 0.5, (p->y - lines0.b) / lines0.a - 0.5, v);
                const double fade = reflection.fade_m > 0.0 ? std::max(0.0, 1.0 - h / reflection.fade_m) : 1.0;
                out.at<cv::Vec4f>(r, c) = cv::Vec4f(v * (reflection.opacity * fade));
            }
        }
    });
    if (reflection.blur_px > 0.0) {
        cv::GaussianBlur(out, out, cv::Size(0, 0), reflection.blur_px,
                         reflection.blur_px / (format.interlaced() ? 2.0 : 1.0), cv::BORDER_CONSTANT);
    }
    return out;
}

ReflectionError reflection_error(const ReflectionSettings& reflection, const TalentSettings& talent,
                                 const VideoFormat& format, const tracking::CameraState& camera, int parity,
                                 const tracking::CameraState& keyed, int keyed_parity, const cv::Mat& foreground,
                                 const cv::Mat& alpha, const cv::Mat& reference) {
    ReflectionPass pass(reflection, talent, format);
    pass.set_foreground(pack_foreground(foreground, alpha, reflection.resolution), reflection.resolution, keyed,
                        keyed_parity);
    pass.begin_field(camera, parity);
    const int width = format.width;
    const auto w = static_cast<std::size_t>(width);
    std::vector<float> rgb(3 * w);
    std::vector<float> live(4 * w, 0.f);
    ReflectionError err;
    double sum = 0.0;
    constexpr float kGrey = 0.5f;
    for (int r = 0; r < format.field_height(); ++r) {
        std::fill(rgb.begin(), rgb.end(), kGrey);
        pass.run(KeyedRow{r, width, live.data(), live.data() + w, live.data() + 2 * w, live.data() + 3 * w, rgb.data(),
                          rgb.data() + w, rgb.data() + 2 * w});
        const cv::Vec4f* ref = reference.ptr<cv::Vec4f>(r);
        for (std::size_t c = 0; c < w; ++c) {
            const bool reflected_here = rgb[c] != kGrey || rgb[w + c] != kGrey || rgb[2 * w + c] != kGrey;
            if (!reflected_here && !(ref[c][3] > 0.002f)) {
                continue;
            }
            double e = 0.0;
            for (int ch = 0; ch < 3; ++ch) {
                const double want = kGrey * (1.0 - ref[c][3]) + ref[c][ch];
                e = std::max(e, std::abs(rgb[static_cast<std::size_t>(ch) * w + c] - want));
            }
            sum += e;
            err.max_abs = std::max(err.max_abs, e);
            ++err.pixels;
        }
    }
    if (err.pixels > 0) {
        err.mean_abs = sum / static_cast<double>(err.pixels);
    }
    return err;
}

}  // namespace vset::render
