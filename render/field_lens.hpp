// The pinhole of one output field (render/background.hpp's lookup grids and the lens's
// distortion at their nodes, render/lens_grid.hpp, share it).
#pragma once

#include <glm/vec2.hpp>

#include "core/video_format.hpp"
#include "tracking/camera.hpp"

namespace vset::render {

// The pinhole of one output field: intrinsics of the frame raster, and which frame rows the
// field's rows are.
struct FieldLens {
    tracking::Intrinsics k;
    bool interlaced = false;
    int parity = 0;
    int width = 0;
    int rows = 0;

    // Frame v coordinate of the centre of field row `row` (continuous, so grid nodes past the
    // last row extrapolate consistently).
    double frame_v(double row) const { return interlaced ? 2.0 * row + parity + 0.5 : row + 0.5; }
};

// Throws std::invalid_argument (naming `who`) for an empty format or an hfov outside (0, 180) deg.
FieldLens field_lens(const tracking::CameraState& camera, const VideoFormat& format, int parity, const char* who);

// The view ray of a lookup grid's node (row i, column j; a node every `step` output pixels) through
// the pinhole: normalised camera coordinates (x right, z up) on the plane one unit ahead, the ray
// being (x, 1, z) on camera axes.
inline glm::dvec2 pinhole_node(const FieldLens& l, int step, int i, int j) {
    return {(static_cast<double>(j) * step + 0.5 - l.k.cx) / l.k.fx,
            -(l.frame_v(static_cast<double>(i) * step) - l.k.cy) / l.k.fy};
}

}  // namespace vset::render
