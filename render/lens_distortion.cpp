#include "render/lens_distortion.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

#include "render/background.hpp"
#include "render/scene.hpp"

namespace vset::render {

LensDistortionPass::LensDistortionPass(const LensDistortionSettings& settings, const VideoFormat& format)
    : settings_(settings), format_(format), width_(format.width), rows_(format.field_height()) {
    if (width_ <= 0 || rows_ <= 0) {
        throw std::invalid_argument("lens_distortion: empty video format");
    }
    const int step = std::max(1, settings_.map_step);
    settings_.map_step = step;
    // Nodes every step pixels, the last at or past the last pixel (grid_rows_around interpolates).
    nodes_x_ = (width_ - 1 + step - 1) / step + 1;
    nodes_y_ = (rows_ - 1 + step - 1) / step + 1;
    nodes_x_ = std::max(nodes_x_, 2);
    nodes_y_ = std::max(nodes_y_, 2);
    nodes_in_.create(1, nodes_x_ * nodes_y_, CV_64FC2);
    nodes_out_.create(1, nodes_x_ * nodes_y_, CV_64FC2);
    for (int p = 0; p < (format.interlaced() ? 2 : 1); ++p) {
        maps_[p].x.create(rows_, width_, CV_32FC1);
        maps_[p].y.create(rows_, width_, CV_32FC1);
    }
    scratch_.create(rows_, 3 * width_, CV_32FC1);
}

std::string_view LensDistortionPass::name() const {
    return effect_name(Effect::lens_distortion);
}

std::string LensDistortionPass::describe() const {
    char buf[200];
    if (settings_.points.size() == 1) {
        std::snprintf(buf, sizeof buf, "k1 %g, k2 %g at every field of view; map grid %d px", settings_.points[0].k1,
                      settings_.points[0].k2, settings_.map_step);
    } else {
        std::snprintf(buf, sizeof buf, "k1, k2 from %zu points over %.1f..%.1f deg; map grid %d px",
                      settings_.points.size(), settings_.points.front().hfov_deg, settings_.points.back().hfov_deg,
                      settings_.map_step);
    }
    return buf;
}

void LensDistortionPass::build(Map& map, double hfov, int parity) {
    ++maps_built_;
    map.hfov = hfov;
    const auto [k1, k2] = settings_.coefficients(hfov);
    map.identity = k1 == 0.0 && k2 == 0.0;
    map.outside = 0;
    if (map.identity) {
        return;
    }
    tracking::CameraState cam;
    cam.hfov = hfov;
    const FieldLens lens = field_lens(cam, format_, parity, "lens_distortion");
    const double aspect = static_cast<double>(format_.height) / (width_ * format_.pixel_aspect.value());
    map.folded = !distortion_is_fold_free(k1, k2, corner_radius(hfov, aspect));
    if (map.folded) {
        return;
    }
    const int step = settings_.map_step;
    auto* in = nodes_in_.ptr<cv::Vec2d>();
    for (int j = 0; j < nodes_y_; ++j) {
        for (int i = 0; i < nodes_x_; ++i) {
            in[j * nodes_x_ + i] = cv::Vec2d(i * step + 0.5, lens.frame_v(j * step));
        }
    }
    const cv::Matx33d k(lens.k.fx, 0.0, lens.k.cx, 0.0, lens.k.fy, lens.k.cy, 0.0, 0.0, 1.0);
    const cv::Vec4d d(k1, k2, 0.0, 0.0);
    cv::undistortPoints(nodes_in_, nodes_out_, k, d, cv::noArray(), k,
                        cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 100, 1e-12));
    // Back to field raster coordinates (pixel centres at integers) for cv::remap.
    auto* out = nodes_out_.ptr<cv::Vec2d>();
    for (int n = 0; n < nodes_x_ * nodes_y_; ++n) {
        const double v = out[n][1];
        out[n] = cv::Vec2d(out[n][0] - 0.5, lens.interlaced ? (v - lens.parity - 0.5) / 2.0 : v - 0.5);
    }
    std::int64_t outside = 0;
    for (int r = 0; r < rows_; ++r) {
        const GridRows g = grid_rows_around(r, step, nodes_y_);
        const cv::Vec2d* top = out + g.top * nodes_x_;
        const cv::Vec2d* bottom = out + g.bottom * nodes_x_;
        float* mx = map.x.ptr<float>(r);
        float* my = map.y.ptr<float>(r);
        for (int x = 0; x < width_; ++x) {
            const GridRows c = grid_rows_around(x, step, nodes_x_);
            const cv::Vec2d a = top[c.top] + (top[c.bottom] - top[c.top]) * c.weight;
            const cv::Vec2d b = bottom[c.top] + (bottom[c.bottom] - bottom[c.top]) * c.weight;
            const cv::Vec2d p = a + (b - a) * g.weight;
            mx[x] = static_cast<float>(p[0]);
            my[x] = static_cast<float>(p[1]);
            outside += p[0] < -0.5 || p[0] > width_ - 0.5 || p[1] < -0.5 || p[1] > rows_ - 0.5;
        }
    }
    map.outside = outside;
}

void LensDistortionPass::run(cv::Mat& planar_set, cv::Mat& depth, const tracking::CameraState& camera, int parity) {
    const int p = format_.interlaced() && parity != 0 ? 1 : 0;
    if (planar_set.rows != rows_ || planar_set.cols != 3 * width_ || planar_set.type() != CV_32FC1 ||
        !(camera.hfov > 0.0 && camera.hfov < 3.14159)) {
        return;
    }
    Map& map = maps_[p];
    if (map.hfov < 0.0 || std::abs(camera.hfov - map.hfov) > tracking::deg_to_rad(settings_.hfov_tolerance_deg)) {
        build(map, camera.hfov, p);
    }
    pixels_outside_ = map.outside;
    if (map.identity) {
        return;
    }
    if (map.folded) {
        ++fields_folded_;
        return;
    }
    for (int c = 0; c < 3; ++c) {
        const cv::Rect roi(c * width_, 0, width_, rows_);
        cv::Mat dst = scratch_(roi);
        cv::remap(planar_set(roi), dst, map.x, map.y, cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    }
    cv::swap(planar_set, scratch_);
    if (depth.rows == rows_ && depth.cols == width_ && depth.type() == CV_32FC1) {
        depth_scratch_.create(rows_, width_, CV_32FC1);  // once: the first field with depth
        cv::remap(depth, depth_scratch_, map.x, map.y, cv::INTER_NEAREST, cv::BORDER_REPLICATE);
        cv::swap(depth, depth_scratch_);
    }
}

}  // namespace vset::render
