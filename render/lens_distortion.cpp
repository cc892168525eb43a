#include "render/lens_distortion.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>

#include <opencv2/imgproc.hpp>

#include "core/parallel.hpp"
#include "render/background.hpp"
#include "render/scene.hpp"

namespace vset::render {

LensDistortionPass::LensDistortionPass(const LensDistortionSettings& settings, const VideoFormat& format)
    : settings_(settings), format_(format), width_(format.width), rows_(format.field_height()), grid_(settings) {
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
    node_x_.resize(static_cast<std::size_t>(nodes_x_) * static_cast<std::size_t>(nodes_y_));
    node_y_.resize(node_x_.size());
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

void LensDistortionPass::build(Map& map, const FieldLens& lens) {
    ++maps_built_;
    map.grid_build = grid_.build_id();
    map.identity = grid_.identity();
    map.outside = 0;
    if (map.identity) {
        return;
    }
    // The nodes' pinhole points in field raster coordinates (pixel centres at integers) for cv::remap.
    const int step = settings_.map_step;
    for (int i = 0; i < nodes_y_; ++i) {
        for (int j = 0; j < nodes_x_; ++j) {
            const glm::dvec2 c = grid_.node(i, j);
            const double u = lens.k.cx + lens.k.fx * c.x;
            const double v = lens.k.cy - lens.k.fy * c.y;
            const std::size_t n = static_cast<std::size_t>(i) * static_cast<std::size_t>(nodes_x_) + j;
            node_x_[n] = static_cast<float>(u - 0.5);
            node_y_[n] = static_cast<float>(lens.interlaced ? (v - lens.parity - 0.5) / 2.0 : v - 0.5);
        }
    }
    std::atomic<std::int64_t> outside{0};
    vset::parallel_for(cv::Range(0, rows_), [&](const cv::Range& band) {
        std::int64_t here = 0;
        for (int r = band.start; r < band.end; ++r) {
            const GridRows g = grid_rows_around(r, step, nodes_y_);
            float* mx = map.x.ptr<float>(r);
            float* my = map.y.ptr<float>(r);
            grid_row_values(node_x_.data(), nodes_x_, g, step, width_, mx);
            grid_row_values(node_y_.data(), nodes_x_, g, step, width_, my);
            for (int x = 0; x < width_; ++x) {
                here += mx[x] < -0.5f || mx[x] > width_ - 0.5f || my[x] < -0.5f || my[x] > rows_ - 0.5f;
            }
        }
        outside += here;
    });
    map.outside = outside;
}

void LensDistortionPass::run(cv::Mat& planar_set, cv::Mat& depth, const tracking::CameraState& camera, int parity) {
    const int p = format_.interlaced() && parity != 0 ? 1 : 0;
    if (planar_set.rows != rows_ || planar_set.cols != 3 * width_ || planar_set.type() != CV_32FC1 ||
        !(camera.hfov > 0.0 && camera.hfov < 3.14159)) {
        return;
    }
    Map& map = maps_[p];
    const FieldLens lens = field_lens(camera, format_, p, "lens_distortion");
    grid_.prepare(lens, camera.hfov, settings_.map_step, nodes_x_, nodes_y_);
    if (map.grid_build != grid_.build_id()) {
        build(map, lens);
    }
    pixels_outside_ = map.outside;
    if (map.identity) {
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
