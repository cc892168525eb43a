// What the compositor needs of a background (the panorama, the light field, ...): a per-field
// prepare and a thread-safe per-row render into planar linear R, G, B rows.
#pragma once

#include <algorithm>
#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include <glm/mat3x3.hpp>
#include <opencv2/core.hpp>

#include "core/video_format.hpp"
#include "render/field_lens.hpp"
#include "render/lens_grid.hpp"
#include "tracking/camera.hpp"

namespace vset::render {

struct QualityLevel;  // render/governor.hpp

class Background {
public:
    virtual ~Background() = default;
    virtual std::string_view name() const = 0;
    // Once per field, before any row and never concurrently with render_row().
    virtual void prepare(const tracking::CameraState& camera, const VideoFormat& format, int parity) = 0;
    // One field row into planar linear R, G, B rows of the prepared field's width; called from
    // several threads at once for different rows. `scratch` holds scratch_floats(width) floats.
    virtual void render_row(int row, float* r, float* g, float* b, float* scratch) const = 0;
    virtual std::size_t scratch_floats(int width) const = 0;
    // The lookup grid spacing in output pixels (1: exact), the field budget's knob.
    virtual int map_step() const = 0;
    virtual void set_map_step(int step) = 0;
    // Columns per texture sample along a row (1: every column), the field budget's other knob;
    // backgrounds without it take only 1 (std::invalid_argument otherwise).
    virtual int column_step() const { return 1; }
    virtual void set_column_step(int step);
    // What the status line should say about the fields rendered so far; empty: nothing.
    virtual std::string status() const { return {}; }
    // Whether depth_row() knows the set's depth; a background that does not (a panorama, a light
    // field: pictures without geometry) is infinitely far away everywhere.
    virtual bool has_depth() const { return false; }
    // The prepared field's depth along one row: for each pixel the distance (metres) from the
    // eye to the surface it shows, measured along the optical axis (camera-space depth, as a
    // z-buffer holds it); +infinity where it shows nothing (the sky, a picture at infinity).
    // `width` is the prepared field's. Thread-safe like render_row(); the default fills +infinity.
    virtual void depth_row(int row, int width, float* depth) const;
    // The field budget's level for knobs of its own beyond map_step (the ray-traced set's
    // samples); between fields. Default: none.
    virtual void set_quality(const QualityLevel&) {}

    // Whether the background casts its lookup grid's rays through the live lens's distortion
    // (render/lens_grid.hpp), so a scene asking for lens_distortion needs no remap pass over its
    // render. Those that do (the panorama, the light field, the still image) take their node rays
    // from grid_node() in prepare(); the others (the glTF set traces every pixel, its render cache
    // reprojects through the pinhole) leave it to render/lens_distortion.hpp's pass.
    virtual bool takes_lens_distortion() const { return false; }
    // Before the first field; std::logic_error when !takes_lens_distortion().
    void set_lens_distortion(const LensDistortionSettings& settings);
    const GridDistortion* lens_distortion() const { return distortion_ ? &*distortion_ : nullptr; }

protected:
    // In prepare(), before the grid's nodes are read: the distortion at this field's nodes.
    void prepare_grid_nodes(const FieldLens& l, double hfov, int step, int cols, int rows) {
        if (distortion_) {
            distortion_->prepare(l, hfov, step, cols, rows);
        }
    }
    // Node (row i, column j)'s view ray (x, 1, z) on camera axes, through the distortion when set.
    glm::dvec2 grid_node(const FieldLens& l, int step, int i, int j) const {
        return distortion_ && !distortion_->identity() ? distortion_->node(i, j) : pinhole_node(l, step, i, j);
    }
    // The distortion's status line, for status().
    std::string lens_status() const { return distortion_ ? distortion_->status() : std::string(); }

private:
    std::optional<GridDistortion> distortion_;
};

// prepare() then every row in parallel bands into `out` (CV_32FC1, field_height rows of
// 3 * width floats: all R of the row, then all G, then all B). `scratch` grows on first use only.
// With `depth`, also the field's depth (Background::depth_row) into it: CV_32FC1, field_height
// rows of width floats, allocated only when its size changes.
void render_background_planar(Background& background, const tracking::CameraState& camera, const VideoFormat& format,
                              int parity, cv::Mat& out, std::vector<float>& scratch, cv::Mat* depth = nullptr);

// The lookup grids (nodes every `step` output pixels, exact there, interpolated between): the two
// node rows around field row `row` of a grid of `rows` node rows, and the weight of the lower one.
struct GridRows {
    int top = 0;
    int bottom = 0;
    float weight = 0.f;
};
inline GridRows grid_rows_around(int row, int step, int rows) {
    if (rows < 2) {
        return {0, 0, 0.f};
    }
    const int top = std::min(row / step, rows - 2);
    return {top, top + 1, static_cast<float>(row - top * step) / static_cast<float>(step)};
}

// The values of one lookup grid (`cols` nodes a row, a node every `step` output pixels) at every
// pixel of a field row: linear between the two node rows `around`, then between the nodes of the
// row (past the last node the last cell's value is held). `out` holds `width` floats.
inline void grid_row_values(const float* grid, int cols, const GridRows& around, int step, int width, float* out) {
    const float* top = grid + static_cast<std::size_t>(around.top) * static_cast<std::size_t>(cols);
    const float* bot = grid + static_cast<std::size_t>(around.bottom) * static_cast<std::size_t>(cols);
    const float fy = around.weight;
    const auto node = [&](int j) { return top[j] + fy * (bot[j] - top[j]); };
    const float inv_step = 1.f / static_cast<float>(step);
    for (int j = 0, col = 0; col < width; ++j) {
        const float v0 = node(j);
        const float dv = (node(std::min(j + 1, cols - 1)) - v0) * inv_step;
        const int end = std::min(width, col + step);
        for (int k = 0; col < end; ++col, ++k) {
            out[col] = v0 + static_cast<float>(k) * dv;
        }
    }
}

// The pinhole as a matrix on camera axes (x right, y forward, z up) to homogeneous frame pixels
// (u = cx + fx x / y, v = cy - fy z / y, pixel centres at +0.5); glm is column-major.
inline glm::dmat3 pixel_matrix(const tracking::Intrinsics& k) {
    return glm::dmat3(glm::dvec3(k.fx, 0.0, 0.0), glm::dvec3(k.cx, k.cy, 1.0), glm::dvec3(0.0, -k.fy, 0.0));
}

// A linear RGB image (CV_16UC3, or CV_32FC3 saturated to [0, 1]) as the backgrounds' texture
// (render/texture16.hpp): CV_16UC4 with one replicated column and row of padding right and below,
// for the bilinear lookup at the edges. std::invalid_argument naming `what` for another type.
cv::Mat padded_rgba16(const cv::Mat& linear_rgb, const char* what);

}  // namespace vset::render
