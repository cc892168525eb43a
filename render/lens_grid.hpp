// The live lens's distortion at the nodes of a lookup grid: for each node (a distorted output
// pixel) the undistorted pinhole ray it shows. The backgrounds that trace their rays on a coarse
// grid (render/background.hpp) cast each node's ray through it, so the distorted set costs
// nothing per pixel; the remap pass (render/lens_distortion.hpp) interpolates its map from it.
//
// Brown's radial model (render/lens_settings.hpp) in the frame raster's normalised coordinates,
// inverted by cv::undistortPoints at the nodes only (to 1e-9 px), in parallel bands of
// node rows. Barrel coefficients strong enough that the distorted radius stops growing before the
// corner (the fold: d r_d / d r_u = 0 at r_u = r_fold) leave the nodes past the fold's distorted
// radius without an inverse: those are held at the fold (their direction kept, r_u = r_fold) and
// counted (nodes_clamped()). A node the iteration does not bring within 1e-6 px of its distorted
// point (near the fold it converges slowly) is solved by bisection on its radius instead.
//
// Rebuilt only when the grid changes or the field of view moves more than hfov_tolerance_deg
// since that parity's last build (one cache per field parity); no allocation once a grid's size
// has been seen. Copyable (a background holding one stays a value).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <glm/vec2.hpp>

#include "render/field_lens.hpp"
#include "render/lens_settings.hpp"

namespace vset::render {

class GridDistortion {
public:
    explicit GridDistortion(const LensDistortionSettings& settings);

    // The nodes of a grid of `cols` x `rows` nodes, node (i, j) at field column j * step and field
    // row i * step of `lens` (frame row FieldLens::frame_v), for the field of view `hfov` (radians).
    void prepare(const FieldLens& lens, double hfov, int step, int cols, int rows);

    // Whether the prepared field's coefficients are zero: node() is the pinhole's then.
    bool identity() const { return cache_[current_].identity; }
    // The undistorted point of node (row i, column j) in normalised camera coordinates: x right, z
    // up, on the plane one unit ahead; the node's view ray is (x, 1, z) on camera axes.
    // The distortion is radial: the node's pinhole point scaled, the scale from the last build
    // and the point from this field's own lens (so a zoom within the tolerance stays exact but for
    // the scale's change). A scale of exactly 1 gives pinhole_node() itself.
    glm::dvec2 node(int i, int j) const {
        const Cache& c = cache_[current_];
        return c.scale[static_cast<std::size_t>(i) * static_cast<std::size_t>(c.cols) + static_cast<std::size_t>(j)] *
               pinhole_node(lens_, c.step, i, j);
    }
    // Nodes of the prepared grid past the fold (held there), and the fields prepared with any.
    std::int64_t nodes_clamped() const { return cache_[current_].clamped; }
    std::uint64_t fields_clamped() const { return fields_clamped_; }
    std::uint64_t builds() const { return builds_; }
    // Which build the prepared field's nodes come from (1, 2, ...), for callers caching on them.
    std::uint64_t build_id() const { return cache_[current_].id; }
    const LensDistortionSettings& settings() const { return settings_; }
    // What the status line says: empty unless some field had nodes past the fold.
    std::string status() const;

private:
    struct Cache {
        double hfov = -1.0;  // built for; < 0: never
        std::uint64_t id = 0;
        int step = 0;
        int cols = 0;
        int rows = 0;
        bool identity = false;
        std::int64_t clamped = 0;
        std::vector<double> scale;        // r_u / r_d per node
        std::vector<double> distorted;    // interleaved x, y: cv::undistortPoints' input (frame pixels)
        std::vector<double> undistorted;  // and its output (normalised)
    };
    void build(Cache& c, const FieldLens& lens, double hfov, int step, int cols, int rows);

    LensDistortionSettings settings_;
    FieldLens lens_;
    Cache cache_[2];
    int current_ = 0;
    std::uint64_t fields_ = 0;
    std::uint64_t fields_clamped_ = 0;
    std::uint64_t builds_ = 0;
};

// The normalised radius at which r_u (1 + k1 r_u^2 + k2 r_u^4) stops growing (the first positive
// root of 1 + 3 k1 r^2 + 5 k2 r^4); +infinity when it never does.
double fold_radius(double k1, double k2);

}  // namespace vset::render
