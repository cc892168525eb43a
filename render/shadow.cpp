#include "render/shadow.hpp"

#include <algorithm>
#include <array>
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
#include "render/video_polygon.hpp"

namespace vset::render {

namespace {

constexpr int kBands = 16;
// Floor points nearer the camera plane than this (metres) are clipped from the footprint.
constexpr double kNearClip = 1e-3;
// Darkening below this (a 12-bit code) is not applied.
constexpr float kNegligible = 1.f / 4096.f;
// Gaussians are cut at 4 sigma (what cv::GaussianBlur does for float images).
constexpr double kKernelRadiusSigmas = 4.0;

// The same expression on floats and on 4 lanes.
float min_of(float a, float b) {
    return std::min(a, b);
}
cv::v_float32x4 min_of(const cv::v_float32x4& a, const cv::v_float32x4& b) {
    return cv::v_min(a, b);
}
float floor_of(float a) {
    return std::floor(a);
}
cv::v_float32x4 floor_of(const cv::v_float32x4& a) {
    return cv::v_cvt_f32(cv::v_floor(a));
}

int align_down4(int x) {
    return x & ~3;
}

void check_settings(const ShadowSettings& s, const TalentSettings& t) {
    const auto bad = [](const std::string& what) { throw std::invalid_argument("shadow: " + what); };
    if (const char* p = light_direction_problem(s.light_direction)) {
        bad(std::string("light_direction ") + p);
    }
    if (!(s.strength >= 0.0 && s.strength <= 1.0)) {
        bad("strength must be in 0..1");
    }
    if (!(s.softness >= 0.0 && s.softness <= 10.0)) {
        bad("softness must be in 0..10");
    }
    if (!(s.max_sigma_m >= 0.0 && s.max_sigma_m <= 10.0)) {
        bad("max_sigma_m must be in 0..10");
    }
    if (s.resolution != 1 && s.resolution != 2 && s.resolution != 4 && s.resolution != 8) {
        bad("resolution must be 1, 2, 4 or 8");
    }
    if (s.levels < 1 || s.levels > kMaxShadowLevels) {
        bad("levels must be in 1..8");
    }
    check_talent(t, "shadow");
}

}  // namespace

// ---- Geometry -----------------------------------------------------------------------------------

ShadowCaster shadow_caster(const ShadowSettings& shadow, const TalentSettings& talent,
                           const glm::dvec3& camera_position) {
    ShadowCaster c;
    const VideoPolygon polygon = video_polygon(talent, camera_position);
    c.base = polygon.base;
    if (!polygon.valid) {
        return c;
    }
    const glm::dvec2 n(polygon.normal);
    c.normal = polygon.normal;
    c.along = polygon.along;
    // A point at height h moves h * (L.x, L.y) / -L.z on its way down to the floor.
    const glm::dvec3& l = shadow.light_direction;
    const glm::dvec2 shift = glm::dvec2(l.x, l.y) / -l.z;
    c.shift_along = glm::dot(shift, glm::dvec2(c.along));
    c.shift_normal = glm::dot(shift, n);
    const double band = c.shift_normal * talent.height_m;  // the flat polygon's shadow, front to back
    if (std::abs(band) < talent.depth_m) {
        // Too thin (a line for a light in the polygon's plane): depth_m, centred on the thin band.
        // The orientation flips only when the light crosses the plane exactly.
        const double sign = c.shift_normal < 0.0 ? -1.0 : 1.0;
        c.shift_normal = sign * talent.depth_m / talent.height_m;
        c.offset = 0.5 * (band - sign * talent.depth_m);
        c.widened = true;
    }
    c.valid = true;
    return c;
}

// ---- The pass -----------------------------------------------------------------------------------

ShadowPass::ShadowPass(const ShadowSettings& shadow, const TalentSettings& talent, const VideoFormat& format)
    : shadow_(shadow), talent_(talent), format_(format) {
    check_settings(shadow, talent);
    raster_ = reduced_raster(format, shadow.resolution, "shadow");
    margin_cap_x_ = raster_.low_w / 4 + 4;
    margin_cap_y_ = raster_.low_h / 4 + 4;
    next_parity_ = format.field_order == FieldOrder::bottom_first ? 1 : 0;

    // Halvings down to the low-res raster (each a fast 2x2 area average; ceil keeps the sizes
    // those of one resize by the whole factor).
    for (int w = raster_.width, h = raster_.rows, f = 1; f < shadow.resolution; f *= 2) {
        w = (w + 1) / 2;
        h = (h + 1) / 2;
        halvings_.emplace_back(h, w, CV_8UC1);
    }
    matte_low_ = halvings_.empty() ? cv::Mat(raster_.low_h, raster_.low_w, CV_8UC1) : halvings_.back();
    const int cap_w = raster_.low_w + 2 * margin_cap_x_;
    const int cap_h = raster_.low_h + 2 * margin_cap_y_;
    warped_buf_.create(cap_h, cap_w, CV_8UC1);
    for (cv::Mat* m : {&hard_buf_, &pos_buf_, &acc_buf_, &level_buf_, &coarse_a_buf_, &coarse_b_buf_}) {
        m->create(cap_h, cap_w, CV_32FC1);
    }
    map_ = cv::Mat::zeros(raster_.low_h, raster_.low_w, CV_32FC1);
    rows_h_ = cv::Mat::zeros(raster_.low_h, raster_.width, CV_32FC1);
    low_span_.assign(static_cast<std::size_t>(raster_.low_h), Span{});
    ready_span_.assign(static_cast<std::size_t>(raster_.low_h), Span{});
    level_sigmas_.reserve(kMaxShadowLevels);

    // Bilinear taps of the upsampling (low-res pixel centres at (i + 0.5) * scale).
    col_x0_.resize(static_cast<std::size_t>(raster_.width));
    col_x1_.resize(static_cast<std::size_t>(raster_.width));
    col_wx_.resize(static_cast<std::size_t>(raster_.width));
    reach_begin_.assign(static_cast<std::size_t>(raster_.low_w), raster_.width);
    reach_end_.assign(static_cast<std::size_t>(raster_.low_w), 0);
    for (int x = 0; x < raster_.width; ++x) {
        const auto ux = static_cast<std::size_t>(x);
        const LinearTap tap = linear_tap((x + 0.5) / raster_.scale_x - 0.5, raster_.low_w);
        col_x0_[ux] = tap.i0;
        col_x1_[ux] = tap.i1;
        col_wx_[ux] = tap.w;
        for (int i : {col_x0_[ux], col_x1_[ux]}) {
            const auto ui = static_cast<std::size_t>(i);
            reach_begin_[ui] = std::min(reach_begin_[ui], x);
            reach_end_[ui] = std::max(reach_end_[ui], x + 1);
        }
    }
    row_taps_.resize(static_cast<std::size_t>(raster_.rows));
    for (int r = 0; r < raster_.rows; ++r) {
        const LinearTap tap = linear_tap((r + 0.5) / raster_.scale_y - 0.5, raster_.low_h);
        row_taps_[static_cast<std::size_t>(r)] = RowTap{tap.i0, tap.i1, tap.w};
    }
}

std::string ShadowPass::status() const {
    return pass_status(name(), stats_.fields, stats_.shadowed, "shadowed",
                       {{"no matte", stats_.no_matte},
                        {"edge-on", stats_.skipped_edge_on},
                        {"degenerate", stats_.skipped_degenerate},
                        {"out of view", stats_.out_of_view}});
}

std::unique_ptr<RowPass> ShadowPass::at_quality(const QualityLevel& level) const {
    if (level.shadow_resolution == shadow_.resolution && level.shadow_levels == shadow_.levels) {
        return nullptr;
    }
    ShadowSettings s = shadow_;
    s.resolution = level.shadow_resolution;
    s.levels = level.shadow_levels;
    auto next = std::make_unique<ShadowPass>(s, talent_, format_);
    // The next matte was keyed with this pass's last camera: the rebuilt pass must know it, or
    // its first field would unproject that matte with the new field's camera.
    next->last_known_ = last_known_;
    next->last_camera_ = last_camera_;
    next->last_parity_ = last_parity_;
    next->next_parity_ = next_parity_;
    return next;
}

ShadowModesPass::ShadowModesPass(const std::vector<ShadowSettings>& modes, const TalentSettings& talent,
                                 const VideoFormat& format)
    : talent_(talent), format_(format) {
    if (modes.size() < 2) {
        throw std::invalid_argument("shadow modes: two or more modes (one is a plain ShadowPass)");
    }
    for (std::size_t i = 0; i < modes.size(); ++i) {
        try {
            modes_.push_back(std::make_unique<ShadowPass>(modes[i], talent, format));
        } catch (const std::invalid_argument& e) {
            throw std::invalid_argument("shadow mode " + std::to_string(i) + ": " + e.what());
        }
    }
}

std::string ShadowModesPass::describe() const {
    std::string text = std::to_string(modes_.size()) + " captured modes";
    for (std::size_t i = 0; i < modes_.size(); ++i) {
        text += (i == 0 ? ": " : "; ") + modes_[i]->describe();
    }
    return text;
}

std::string ShadowModesPass::status() const {
    return modes_.front()->status();
}

std::unique_ptr<RowPass> ShadowModesPass::at_quality(const QualityLevel& level) const {
    const ShadowSettings& first = modes_.front()->settings();
    if (level.shadow_resolution == first.resolution && level.shadow_levels == first.levels) {
        return nullptr;
    }
    std::vector<ShadowSettings> modes;
    for (const auto& m : modes_) {
        ShadowSettings s = m->settings();
        s.resolution = level.shadow_resolution;
        s.levels = level.shadow_levels;
        modes.push_back(s);
    }
    return std::make_unique<ShadowModesPass>(modes, talent_, format_);
}

void ShadowModesPass::begin_field(const tracking::CameraState& camera, int parity, const PreviousField& previous) {
    for (const auto& m : modes_) {
        m->begin_field(camera, parity, previous);
    }
}

void ShadowModesPass::run(const KeyedRow& row) const {
    for (const auto& m : modes_) {
        m->run(row);
    }
}

std::string ShadowPass::describe() const {
    const glm::dvec3 l = glm::normalize(shadow_.light_direction);
    char buf[200];
    std::snprintf(buf, sizeof buf,
                  "light %.1f deg above the floor, strength %.2f, softness %.3f m/m (at most %.2f m), 1/%d "
                  "resolution, %d levels, one field late",
                  tracking::rad_to_deg(std::asin(-l.z)), shadow_.strength, shadow_.softness, shadow_.max_sigma_m,
                  shadow_.resolution, shadow_.levels);
    return buf;
}

void ShadowPass::set_matte(const cv::Mat& matte_u8) {
    if (matte_u8.empty()) {
        have_matte_ = false;
        return;
    }
    if (matte_u8.type() != CV_8UC1 || matte_u8.cols != raster_.width || matte_u8.rows != raster_.rows) {
        throw std::invalid_argument("shadow: the matte must be CV_8UC1, " + std::to_string(raster_.width) + " x " +
                                    std::to_string(raster_.rows) + " (got " + std::to_string(matte_u8.cols) + " x " +
                                    std::to_string(matte_u8.rows) + ")");
    }
    if (halvings_.empty()) {
        matte_u8.copyTo(matte_low_);
    }
    const cv::Mat* from = &matte_u8;
    for (cv::Mat& half : halvings_) {
        cv::resize(*from, half, half.size(), 0.0, 0.0, cv::INTER_AREA);
        from = &half;
    }
    have_matte_ = true;
    matte_camera_known_ = last_known_;
    matte_camera_ = last_camera_;
    matte_parity_ = last_parity_;
}

void ShadowPass::set_matte(const cv::Mat& matte_u8, const tracking::CameraState& keyed_with, int parity) {
    set_matte(matte_u8);
    matte_camera_known_ = have_matte_;
    matte_camera_ = keyed_with;
    matte_parity_ = format_.interlaced() && parity != 0 ? 1 : 0;
}

void ShadowPass::begin_field(const tracking::CameraState& camera, int parity, const PreviousField& previous) {
    begin_field(camera, parity, previous.matte);
}

void ShadowPass::begin_field(const tracking::CameraState& camera, int parity, const cv::Mat& previous_matte) {
    set_matte(previous_matte);
    begin_field(camera, parity);
}

void ShadowPass::begin_field(const tracking::CameraState& camera, int parity) {
    if (parity < 0) {
        parity = next_parity_;
    }
    parity = format_.interlaced() && parity != 0 ? 1 : 0;
    next_parity_ = format_.interlaced() ? 1 - parity : 0;
    ++stats_.fields;
    active_ = false;
    // Clear what the previous field left.
    if (!map_area_.empty()) {
        fill_rows(map_(map_area_), 0.f);
        map_area_ = {};
    }
    std::fill(low_span_.begin(), low_span_.end(), Span{});
    std::fill(ready_span_.begin(), ready_span_.end(), Span{});

    if (!have_matte_) {
        ++stats_.no_matte;
    } else if (shadow_.strength > 0.0) {
        const tracking::CameraState& keyed = matte_camera_known_ ? matte_camera_ : camera;
        const int keyed_parity = matte_camera_known_ ? matte_parity_ : parity;
        if (cast(camera, parity, keyed, keyed_parity)) {
            combine();
            upsample_rows();
            active_ = std::any_of(low_span_.begin(), low_span_.end(), [](const Span& s) { return s.end > s.begin; });
            if (active_) {
                ++stats_.shadowed;
            }
        }
    }
    last_known_ = true;
    last_camera_ = camera;
    last_parity_ = parity;
}

bool ShadowPass::cast(const tracking::CameraState& camera, int parity, const tracking::CameraState& keyed,
                      int keyed_parity) {
    if (!camera_usable(camera) || !camera_usable(keyed)) {
        ++stats_.skipped_degenerate;
        return false;
    }
    // The polygon faces the camera that keyed the matte.
    const ShadowCaster caster = shadow_caster(shadow_, talent_, keyed.pose.position);
    if (!caster.valid) {
        ++stats_.skipped_edge_on;
        return false;
    }
    if (caster.widened) {
        ++stats_.widened;
    }
    const glm::dvec3 up(0.0, 0.0, 1.0);
    // Polygon (s, h) -> the matte's low-res raster.
    const tracking::Intrinsics k0 = intrinsics_of(keyed, format_);
    const cv::Matx33d low0 = frame_from_low(raster_.scale_x, raster_.scale_y, field_lines(format_, keyed_parity));
    const cv::Matx33d d0 = low0.inv() * plane_to_frame(k0, keyed.pose, caster.base, caster.along, up);
    // Polygon (s, h) -> its shadow on the floor -> this field's low-res raster.
    const tracking::Intrinsics k1 = intrinsics_of(camera, format_);
    const FieldLines lines1 = field_lines(format_, parity);
    const cv::Matx33d low1 = frame_from_low(raster_.scale_x, raster_.scale_y, lines1);
    const glm::dvec3 shift = caster.shift_along * caster.along + caster.shift_normal * caster.normal;
    const cv::Matx33d d1 =
        low1.inv() * plane_to_frame(k1, camera.pose, caster.base + caster.offset * caster.normal, caster.along, shift);
    if (!well_formed_homography(d0)) {
        ++stats_.skipped_edge_on;
        return false;
    }
    if (!well_formed_homography(d1)) {
        ++stats_.skipped_degenerate;
        return false;
    }
    const cv::Matx33d e1 = d1.inv();  // this field's low-res raster -> polygon (s, h) / depth
    if (!finite_matrix(e1)) {
        ++stats_.skipped_degenerate;
        return false;
    }

    // Floor scale: low-res pixels per image-plane unit across and down, and the constant part of
    // the floor area per low-res pixel (|shift_normal| |det e1| / w^3, w the third coordinate).
    const double kx = k1.fx / raster_.scale_x;
    const double ky = k1.fy / (lines1.a * raster_.scale_y);
    sigma_y_per_x_ = static_cast<float>(ky / kx);
    const double area_const = std::abs(caster.shift_normal * cv::determinant(e1));
    const double sigma_const = std::sqrt(kx / ky);
    const double half_w = 0.5 * talent_.width_m;
    const double height = talent_.height_m;
    const double softness = shadow_.softness;
    const double max_sigma_m = shadow_.max_sigma_m;
    const auto sigma_x_at = [&](const cv::Vec3d& e) {
        if (!(e[2] > 0.0) || !(area_const > 0.0)) {
            return 0.0;
        }
        const double h = std::clamp(e[1] / e[2], 0.0, height);
        const double sigma_m = std::min(max_sigma_m, softness * h);
        return sigma_m * sigma_const * std::sqrt(e[2] * e[2] * e[2] / area_const);
    };

    // The footprint (the polygon's shadow) clipped to the part in front of this camera.
    const std::array<cv::Vec2d, 4> corners = {cv::Vec2d{-half_w, 0.0}, cv::Vec2d{half_w, 0.0},
                                              cv::Vec2d{half_w, height}, cv::Vec2d{-half_w, height}};
    std::array<cv::Vec2d, 8> clipped;
    const int n_clipped = clip_in_front(d1, corners, kNearClip, clipped);
    if (n_clipped == 0) {
        ++stats_.out_of_view;
        return false;
    }
    double min_x = 1e300, max_x = -1e300, min_y = 1e300, max_y = -1e300, sigma_bound = 0.0;
    for (int i = 0; i < n_clipped; ++i) {
        const cv::Vec2d& p = clipped[static_cast<std::size_t>(i)];
        const cv::Vec3d q = d1 * cv::Vec3d(p[0], p[1], 1.0);
        const double x = q[0] / q[2];
        const double y = q[1] / q[2];
        min_x = std::min(min_x, x);
        max_x = std::max(max_x, x);
        min_y = std::min(min_y, y);
        max_y = std::max(max_y, y);
        sigma_bound = std::max(sigma_bound, sigma_x_at(e1 * cv::Vec3d(x, y, 1.0)));
    }
    const auto to_int = [](double v) { return static_cast<int>(std::clamp(v, -1e7, 1e7)); };
    const int margin_x = to_int(std::ceil(kKernelRadiusSigmas * sigma_bound)) + 1;
    const int margin_y = to_int(std::ceil(kKernelRadiusSigmas * sigma_bound * sigma_y_per_x_)) + 1;
    const cv::Rect footprint(cv::Point(to_int(std::floor(min_x)) - 1, to_int(std::floor(min_y)) - 1),
                             cv::Point(to_int(std::ceil(max_x)) + 1, to_int(std::ceil(max_y)) + 1));
    const cv::Rect picture(0, 0, raster_.low_w, raster_.low_h);
    const cv::Rect grown(footprint.x - margin_x, footprint.y - margin_y, footprint.width + 2 * margin_x,
                         footprint.height + 2 * margin_y);
    if ((grown & picture).empty()) {
        ++stats_.out_of_view;
        return false;
    }
    const cv::Rect extended(-margin_cap_x_, -margin_cap_y_, raster_.low_w + 2 * margin_cap_x_,
                            raster_.low_h + 2 * margin_cap_y_);
    roi_ = grown & extended;
    const cv::Rect buf(roi_.x + margin_cap_x_, roi_.y + margin_cap_y_, roi_.width, roi_.height);
    cv::Mat warped = warped_buf_(buf);
    hard_ = hard_buf_(buf);
    pos_ = pos_buf_(buf);
    acc_ = acc_buf_(buf);

    // The matte, warped: this field's roi pixel (index) -> the matte's low-res raster (index).
    // Not const: warpPerspective gets a header on it, not a copy.
    cv::Matx33d to_matte = translation_matrix(-0.5, -0.5) * d0 * e1 * translation_matrix(roi_.x + 0.5, roi_.y + 0.5);
    if (!finite_matrix(to_matte)) {
        ++stats_.skipped_degenerate;
        return false;
    }
    cv::warpPerspective(matte_low_, warped, cv::Mat(3, 3, CV_64F, to_matte.val), warped.size(),
                        cv::INTER_LINEAR | cv::WARP_INVERSE_MAP, cv::BORDER_CONSTANT, cv::Scalar(0));

    // Per pixel: keep what the polygon casts in front of both cameras, and the wanted sigma.
    std::array<double, kBands> band_max{};
    std::array<double, kBands> band_weight{};
    std::array<double, kBands> band_weighted_sigma{};
    const cv::Matx33d d0e1 = d0 * e1;  // third row: the matte camera's depth sign
    vset::parallel_for(cv::Range(0, kBands), [&](const cv::Range& bands) {
        for (int band = bands.start; band < bands.end; ++band) {
            double local_max = 0.0, weight = 0.0, weighted = 0.0;
            for (int j = roi_.height * band / kBands; j < roi_.height * (band + 1) / kBands; ++j) {
                const std::uint8_t* w = warped.ptr<std::uint8_t>(j);
                float* hard = hard_.ptr<float>(j);
                float* sig = pos_.ptr<float>(j);
                const double y = roi_.y + j + 0.5;
                const bool row_in_picture = y > 0.0 && y < raster_.low_h;
                // Homogeneous coordinates step linearly along the row.
                const double x0 = roi_.x + 0.5;
                cv::Vec3d e = e1 * cv::Vec3d(x0, y, 1.0);
                const cv::Vec3d de(e1(0, 0), e1(1, 0), e1(2, 0));
                double w_matte = d0e1(2, 0) * x0 + d0e1(2, 1) * y + d0e1(2, 2);
                const double dw_matte = d0e1(2, 0);
                const int picture_begin = std::max(0, -roi_.x);
                const int picture_end = std::min(roi_.width, raster_.low_w - roi_.x);
                for (int i = 0; i < roi_.width; ++i, e += de, w_matte += dw_matte) {
                    // Scaled by the positive 1/depth: compared without dividing.
                    const bool inside = e[2] > 0.0 && w_matte > 0.0 && std::abs(e[0]) <= half_w * e[2] && e[1] >= 0.0 &&
                                        e[1] <= height * e[2];
                    const float value = inside ? w[i] * (1.f / 255.f) : 0.f;
                    const double sigma = sigma_x_at(e);
                    hard[i] = value;
                    sig[i] = static_cast<float>(sigma);
                    if (row_in_picture && i >= picture_begin && i < picture_end) {
                        local_max = std::max(local_max, sigma);
                    }
                    weight += value;
                    weighted += value * sigma;
                }
            }
            band_max[static_cast<std::size_t>(band)] = local_max;
            band_weight[static_cast<std::size_t>(band)] = weight;
            band_weighted_sigma[static_cast<std::size_t>(band)] = weighted;
        }
    });
    double weight = 0.0, weighted = 0.0, max_sigma = 0.0;
    for (std::size_t b = 0; b < kBands; ++b) {
        weight += band_weight[b];
        weighted += band_weighted_sigma[b];
        max_sigma = std::max(max_sigma, band_max[b]);
    }
    if (!(weight > 0.0)) {
        ++stats_.nothing_cast;
        return false;
    }
    max_sigma_x_ = static_cast<float>(std::min(max_sigma, sigma_bound));
    representative_sigma_ = static_cast<float>(std::min(weighted / weight, static_cast<double>(max_sigma_x_)));
    strength_ = static_cast<float>(shadow_.strength);
    return true;
}

void ShadowPass::blur_level(float sigma_x, cv::Mat& dst) {
    const float sigma_y = sigma_x * sigma_y_per_x_;
    constexpr int border = cv::BORDER_CONSTANT | cv::BORDER_ISOLATED;
    if (!(sigma_x > 0.05f)) {
        hard_.copyTo(dst);
        return;
    }
    // Large sigmas on an area-downsampled copy (the box and the bilinear way back add a quarter of
    // a coarse pixel's square to the variance): the kernel stays a few taps long.
    const int fx = std::max(1, static_cast<int>(sigma_x / 2.f));
    const int fy = std::max(1, static_cast<int>(sigma_y / 2.f));
    if (fx == 1 && fy == 1) {
        cv::GaussianBlur(hard_, dst, cv::Size(0, 0), sigma_x, std::max(sigma_y, 0.05f), border);
        return;
    }
    const cv::Size coarse((hard_.cols + fx - 1) / fx, (hard_.rows + fy - 1) / fy);
    cv::Mat a = coarse_a_buf_(cv::Rect(0, 0, coarse.width, coarse.height));
    cv::Mat b = coarse_b_buf_(cv::Rect(0, 0, coarse.width, coarse.height));
    cv::resize(hard_, a, coarse, 0.0, 0.0, cv::INTER_AREA);
    const auto coarse_sigma = [](float sigma, int f) {
        if (f == 1) {
            return std::max(sigma, 0.05f);
        }
        const float s = sigma / static_cast<float>(f);
        return std::sqrt(std::max(s * s - 0.25f, 0.0625f));
    };
    cv::GaussianBlur(a, b, cv::Size(0, 0), coarse_sigma(sigma_x, fx), coarse_sigma(sigma_y, fy), border);
    cv::resize(b, dst, dst.size(), 0.0, 0.0, cv::INTER_LINEAR);
}

void ShadowPass::combine() {
    const int levels = max_sigma_x_ > 0.05f ? shadow_.levels : 1;
    level_sigmas_.clear();
    if (levels == 1) {
        level_sigmas_.push_back(max_sigma_x_ > 0.05f ? representative_sigma_ : 0.f);
    } else {
        for (int k = 0; k < levels; ++k) {
            level_sigmas_.push_back(max_sigma_x_ * static_cast<float>(k) / static_cast<float>(levels - 1));
        }
    }
    // The wanted sigma -> a fractional level position p = k + t between levels k and k + 1, with
    // t = (sigma^2 - s_k^2) / (s_{k+1}^2 - s_k^2): the blend has exactly the wanted variance. With
    // s_k = k * step that is t = (u^2 - k^2) / (2k + 1), u = sigma / step.
    const float step = levels > 1 ? max_sigma_x_ / static_cast<float>(levels - 1) : 1.f;
    const float last = static_cast<float>(levels - 1);
    if (levels == 1) {
        fill_rows(pos_, 0.f);
    } else {
        const auto position = [=](auto sigma, auto inv_step, auto top, auto below_top, auto one, auto two) {
            const auto u = min_of(sigma * inv_step, top);
            const auto k = min_of(floor_of(u), below_top);
            return k + min_of(one, (u * u - k * k) / (two * k + one));
        };
        vset::parallel_for(cv::Range(0, pos_.rows), [&](const cv::Range& range) {
            const cv::v_float32x4 inv = cv::v_setall_f32(1.f / step), top = cv::v_setall_f32(last),
                                  below = cv::v_setall_f32(last - 1.f), one = cv::v_setall_f32(1.f),
                                  two = cv::v_setall_f32(2.f);
            for (int j = range.start; j < range.end; ++j) {
                float* p = pos_.ptr<float>(j);
                int i = 0;
                for (; i + 4 <= pos_.cols; i += 4) {
                    cv::v_store(p + i, position(cv::v_load(p + i), inv, top, below, one, two));
                }
                for (; i < pos_.cols; ++i) {
                    p[i] = position(p[i], 1.f / step, last, last - 1.f, 1.f, 2.f);
                }
            }
        });
    }
    cv::Mat level = level_buf_(cv::Rect(roi_.x + margin_cap_x_, roi_.y + margin_cap_y_, roi_.width, roi_.height));
    for (int k = 0; k < levels; ++k) {
        const float sigma = level_sigmas_[static_cast<std::size_t>(k)];
        const bool sharp = !(sigma > 0.05f);
        if (!sharp) {
            blur_level(sigma, level);
        }
        const cv::Mat& src = sharp ? hard_ : level;
        const auto fk = static_cast<float>(k);
        // acc += max(0, 1 - |p - k|) * level (the hat of level k).
        vset::parallel_for(cv::Range(0, acc_.rows), [&](const cv::Range& range) {
            const cv::v_float32x4 vk = cv::v_setall_f32(fk), one = cv::v_setall_f32(1.f), zero = cv::v_setzero_f32();
            for (int j = range.start; j < range.end; ++j) {
                const float* p = pos_.ptr<float>(j);
                const float* l = src.ptr<float>(j);
                float* a = acc_.ptr<float>(j);
                int i = 0;
                for (; i + 4 <= acc_.cols; i += 4) {
                    const cv::v_float32x4 w = cv::v_max(zero, one - cv::v_abs(cv::v_load(p + i) - vk));
                    const cv::v_float32x4 before = k == 0 ? zero : cv::v_load(a + i);
                    cv::v_store(a + i, cv::v_fma(w, cv::v_load(l + i), before));
                }
                for (; i < acc_.cols; ++i) {
                    const float w = std::max(0.f, 1.f - std::abs(p[i] - fk));
                    a[i] = (k == 0 ? 0.f : a[i]) + w * l[i];
                }
            }
        });
    }
    // Into the picture's low-res map, times the strength.
    map_area_ = roi_ & cv::Rect(0, 0, raster_.low_w, raster_.low_h);
    const cv::Mat from = acc_(cv::Rect(map_area_.x - roi_.x, map_area_.y - roi_.y, map_area_.width, map_area_.height));
    from.convertTo(map_(map_area_), CV_32F, strength_);
}

void ShadowPass::upsample_rows() {
    // Per low-res row: the field columns its shadow reaches. The Gaussians' far tails (less than a
    // 12-bit code of darkening) are dropped, so rows and columns they alone would reach cost nothing.
    for (int j = map_area_.y; j < map_area_.y + map_area_.height; ++j) {
        float* m = map_.ptr<float>(j);
        int first = map_area_.x + map_area_.width;
        int end = map_area_.x;
        for (int i = map_area_.x; i < map_area_.x + map_area_.width; ++i) {
            if (m[i] >= kNegligible) {
                first = std::min(first, i);
                end = i + 1;
            } else {
                m[i] = 0.f;
            }
        }
        if (end > first) {
            Span& s = low_span_[static_cast<std::size_t>(j)];
            s.begin = align_down4(reach_begin_[static_cast<std::size_t>(first)]);
            s.end = std::min(raster_.width, (reach_end_[static_cast<std::size_t>(end - 1)] + 3) & ~3);
        }
    }
    // Each row upsampled where it or a neighbour has shadow: a field row blends two neighbours.
    const int j_begin = std::max(0, map_area_.y - 1);
    const int j_end = std::min(raster_.low_h, map_area_.y + map_area_.height + 1);
    for (int j = j_begin; j < j_end; ++j) {
        Span ready{raster_.width, 0};
        for (int n = std::max(0, j - 1); n <= std::min(raster_.low_h - 1, j + 1); ++n) {
            const Span& s = low_span_[static_cast<std::size_t>(n)];
            if (s.end > s.begin) {
                ready.begin = std::min(ready.begin, s.begin);
                ready.end = std::max(ready.end, s.end);
            }
        }
        if (ready.end > ready.begin) {
            ready_span_[static_cast<std::size_t>(j)] = ready;
        }
    }
    vset::parallel_for(cv::Range(j_begin, std::max(j_begin, j_end)), [&](const cv::Range& range) {
        for (int j = range.start; j < range.end; ++j) {
            const Span& ready = ready_span_[static_cast<std::size_t>(j)];
            const float* m = map_.ptr<float>(j);
            float* out = rows_h_.ptr<float>(j);
            for (int x = ready.begin; x < ready.end; ++x) {
                const auto ux = static_cast<std::size_t>(x);
                const float a = m[col_x0_[ux]];
                out[x] = a + col_wx_[ux] * (m[col_x1_[ux]] - a);
            }
        }
    });
}

void ShadowPass::run(const KeyedRow& row) const {
    if (!active_ || row.row < 0 || row.row >= raster_.rows || row.width != raster_.width) {
        return;
    }
    const RowTap& tap = row_taps_[static_cast<std::size_t>(row.row)];
    const Span& s0 = low_span_[static_cast<std::size_t>(tap.j0)];
    const Span& s1 = low_span_[static_cast<std::size_t>(tap.j1)];
    const int begin =
        std::min(s0.end > s0.begin ? s0.begin : raster_.width, s1.end > s1.begin ? s1.begin : raster_.width);
    const int end = std::max(s0.end > s0.begin ? s0.end : 0, s1.end > s1.begin ? s1.end : 0);
    if (end <= begin) {
        return;
    }
    const float* __restrict a0 = rows_h_.ptr<float>(tap.j0);
    const float* __restrict a1 = rows_h_.ptr<float>(tap.j1);
    float* __restrict r = row.bg_r;
    float* __restrict g = row.bg_g;
    float* __restrict b = row.bg_b;
    const float wy = tap.wy;
    int x = begin;
    const cv::v_float32x4 one = cv::v_setall_f32(1.f);
    const cv::v_float32x4 vwy = cv::v_setall_f32(wy);
    for (; x + 4 <= end; x += 4) {
        const cv::v_float32x4 lo = cv::v_load(a0 + x);
        const cv::v_float32x4 keep = one - cv::v_fma(vwy, cv::v_load(a1 + x) - lo, lo);
        cv::v_store(r + x, cv::v_load(r + x) * keep);
        cv::v_store(g + x, cv::v_load(g + x) * keep);
        cv::v_store(b + x, cv::v_load(b + x) * keep);
    }
    for (; x < end; ++x) {
        const float keep = 1.f - (a0[x] + wy * (a1[x] - a0[x]));
        r[x] *= keep;
        g[x] *= keep;
        b[x] *= keep;
    }
}

// ---- Reference and accuracy ---------------------------------------------------------------------

cv::Mat reference_shadow(const ShadowSettings& shadow, const TalentSettings& talent, const VideoFormat& format,
                         const tracking::CameraState& camera, int parity, const cv::Mat& matte_u8) {
    check_settings(shadow, talent);
    const int width = format.width;
    const int rows = format.field_height();
    cv::Mat out = cv::Mat::zeros(rows, width, CV_32FC1);
    const ShadowCaster caster = shadow_caster(shadow, talent, camera.pose.position);
    if (!caster.valid || !camera_usable(camera) || matte_u8.empty()) {
        return out;
    }
    const tracking::Intrinsics k = intrinsics_of(camera, format);
    const FieldLines lines = field_lines(format, format.interlaced() && parity != 0 ? 1 : 0);
    const glm::dquat q = glm::normalize(camera.pose.orientation);
    const glm::dvec3 eye = camera.pose.position;
    const auto floor_point = [&](double u, double v, glm::dvec3& f) {
        const glm::dvec3 d = tracking::ray_direction(k, q, u, v);
        if (!(d.z < 0.0) || !(eye.z > 0.0)) {
            return false;
        }
        f = eye + d * (-eye.z / d.z);
        return true;
    };
    const auto matte_at = [&](double fx, double fy) {  // field index coordinates, zero outside
        const int x0 = static_cast<int>(std::floor(fx));
        const int y0 = static_cast<int>(std::floor(fy));
        const double wx = fx - x0;
        const double wy = fy - y0;
        double v = 0.0;
        for (int dy = 0; dy < 2; ++dy) {
            for (int dx = 0; dx < 2; ++dx) {
                const int x = x0 + dx;
                const int y = y0 + dy;
                if (x >= 0 && y >= 0 && x < matte_u8.cols && y < matte_u8.rows) {
                    v += (dx ? wx : 1.0 - wx) * (dy ? wy : 1.0 - wy) * matte_u8.at<std::uint8_t>(y, x) / 255.0;
                }
            }
        }
        return v;
    };
    // Hard shadow and sigmas on the picture plus a margin (the blur reaches in from outside).
    const auto sample = [&](int c, int r, double& hard, double& sx, double& sy) {
        hard = sx = sy = 0.0;
        const double u = c + 0.5;
        const double v = lines.a * (r + 0.5) + lines.b;
        glm::dvec3 f;
        if (!floor_point(u, v, f)) {
            return;
        }
        const glm::dvec3 rel = f - caster.base - caster.offset * caster.normal;
        const double h = glm::dot(rel, caster.normal) / caster.shift_normal;
        const double s = glm::dot(rel, caster.along) - h * caster.shift_along;
        if (std::abs(s) <= 0.5 * talent.width_m && h >= 0.0 && h <= talent.height_m) {
            const glm::dvec3 on_polygon = caster.base + s * caster.along + glm::dvec3(0.0, 0.0, h);
            if (const auto p = tracking::project_point(k, camera.pose, on_polygon)) {
                hard = matte_at(p->x - 0.5, (p->y - lines.b) / lines.a - 0.5);
            }
        }
        glm::dvec3 fl, fr, fu, fd;
        if (!floor_point(u - 0.5, v, fl) || !floor_point(u + 0.5, v, fr) || !floor_point(u, v - 0.5, fu) ||
            !floor_point(u, v + 0.5, fd)) {
            return;
        }
        const double area = std::abs(glm::cross(fr - fl, fd - fu).z);  // floor m^2 per frame pixel^2
        const double sigma_m = std::min(shadow.max_sigma_m, shadow.softness * std::clamp(h, 0.0, talent.height_m));
        const double sigma_tan = sigma_m / std::sqrt(area * k.fx * k.fy);
        sx = sigma_tan * k.fx;
        sy = sigma_tan * k.fy / lines.a;
    };
    double max_sx = 0.0, max_sy = 0.0;
    for (int r = 0; r < rows; r += 4) {
        for (int c = 0; c < width; c += 4) {
            double hard, sx, sy;
            sample(c, r, hard, sx, sy);
            max_sx = std::max(max_sx, sx);
            max_sy = std::max(max_sy, sy);
        }
    }
    const int mx = std::min(512, static_cast<int>(std::ceil(kKernelRadiusSigmas * max_sx * 1.5)) + 2);
    const int my = std::min(512, static_cast<int>(std::ceil(kKernelRadiusSigmas * max_sy * 1.5)) + 2);
    cv::Mat hard(rows + 2 * my, width + 2 * mx, CV_64FC1);
    cv::Mat sig_x(rows, width, CV_64FC1);
    cv::Mat sig_y(rows, width, CV_64FC1);
    vset::parallel_for(cv::Range(-my, rows + my), [&](const cv::Range& range) {
        for (int r = range.start; r < range.end; ++r) {
            for (int c = -mx; c < width + mx; ++c) {
                double h, sx, sy;
                sample(c, r, h, sx, sy);
                hard.at<double>(r + my, c + mx) = h;
                if (r >= 0 && r < rows && c >= 0 && c < width) {
                    sig_x.at<double>(r, c) = sx;
                    sig_y.at<double>(r, c) = sy;
                }
            }
        }
    });
    vset::parallel_for(cv::Range(0, rows), [&](const cv::Range& range) {
        std::vector<double> gx(static_cast<std::size_t>(2 * mx + 1));
        for (int r = range.start; r < range.end; ++r) {
            for (int c = 0; c < width; ++c) {
                const double sx = sig_x.at<double>(r, c);
                const double sy = sig_y.at<double>(r, c);
                if (!(sx > 0.05)) {
                    out.at<float>(r, c) = static_cast<float>(hard.at<double>(r + my, c + mx));
                    continue;
                }
                const int rx = std::min(mx, static_cast<int>(std::ceil(kKernelRadiusSigmas * sx)));
                const int ry = std::min(my, static_cast<int>(std::ceil(kKernelRadiusSigmas * sy)));
                double norm_x = 0.0;
                for (int dx = -rx; dx <= rx; ++dx) {
                    gx[static_cast<std::size_t>(dx + rx)] = std::exp(-0.5 * dx * dx / (sx * sx));
                    norm_x += gx[static_cast<std::size_t>(dx + rx)];
                }
                double sum = 0.0, norm = 0.0;
                for (int dy = -ry; dy <= ry; ++dy) {
                    const double gy = std::exp(-0.5 * dy * dy / (sy * sy));
                    const double* hr = hard.ptr<double>(r + my + dy) + c + mx;
                    double line = 0.0;
                    for (int dx = -rx; dx <= rx; ++dx) {
                        line += gx[static_cast<std::size_t>(dx + rx)] * hr[dx];
                    }
                    sum += gy * line;
                    norm += gy * norm_x;
                }
                out.at<float>(r, c) = static_cast<float>(sum / norm);
            }
        }
    });
    return out;
}

ShadowError shadow_error(const ShadowSettings& shadow, const TalentSettings& talent, const VideoFormat& format,
                         const tracking::CameraState& camera, int parity, const cv::Mat& matte_u8,
                         const cv::Mat& reference) {
    ShadowSettings full = shadow;
    full.strength = 1.0;
    ShadowPass pass(full, talent, format);
    pass.set_matte(matte_u8, camera, parity);
    pass.begin_field(camera, parity);
    const int width = format.width;
    std::vector<float> rgb(3 * static_cast<std::size_t>(width));
    std::vector<float> dummy(4 * static_cast<std::size_t>(width), 0.f);
    ShadowError err;
    double sum = 0.0, sum_sq = 0.0;
    for (int r = 0; r < format.field_height(); ++r) {
        std::fill(rgb.begin(), rgb.end(), 1.f);
        const auto w = static_cast<std::size_t>(width);
        const KeyedRow row{
            r,          width,          dummy.data(),      dummy.data() + w, dummy.data() + 2 * w, dummy.data() + 3 * w,
            rgb.data(), rgb.data() + w, rgb.data() + 2 * w};
        pass.run(row);
        const float* ref = reference.ptr<float>(r);
        for (int c = 0; c < width; ++c) {
            const double got = 1.0 - rgb[static_cast<std::size_t>(c)];
            const double want = ref[c];
            if (got <= 0.002 && want <= 0.002) {
                continue;
            }
            const double e = std::abs(got - want);
            sum += e;
            sum_sq += e * e;
            err.max_abs = std::max(err.max_abs, e);
            ++err.pixels;
        }
    }
    if (err.pixels > 0) {
        err.mean_abs = sum / static_cast<double>(err.pixels);
        err.rms = std::sqrt(sum_sq / static_cast<double>(err.pixels));
    }
    return err;
}

}  // namespace vset::render
