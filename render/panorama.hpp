// Panorama background (QuickTimeVR style): an equirectangular environment seen from one point.
//
// Texture layout: longitude is the pan azimuth, 0 at +Y (forward) in the middle column, growing
// to the right (toward +X) up to +180 at the right edge; latitude is elevation, +90 at the top
// row. Texel (i, j) has its centre at lon = ((i + 0.5) / W - 0.5) * 360 deg,
// lat = (0.5 - (j + 0.5) / H) * 180 deg. Values are linear light.
//
// Rendering: the exact (lon, lat) lookup is computed only on a coarse grid every `map_step`
// output pixels and interpolated bilinearly in between (per cell, with the longitude unwrapped
// across the +-180 seam), then the texture is sampled bilinearly. Camera position is ignored.
#pragma once

#include <string>
#include <vector>

#include <glm/vec2.hpp>
#include <glm/vec3.hpp>
#include <opencv2/core.hpp>

#include "core/video_format.hpp"
#include "render/background.hpp"
#include "tracking/camera.hpp"

namespace vset::render {

enum class Transfer : std::uint8_t { srgb, bt709 };

struct LookupError {
    double max_px = 0.0;
    double rms_px = 0.0;
};

class Panorama final : public Background {
public:
    std::string_view name() const override { return "panorama"; }
    bool takes_lens_distortion() const override { return true; }
    std::string status() const override { return lens_status(); }
    // `linear_rgb`: an equirectangular image, CV_16UC3 (65535 = 1.0) or CV_32FC3 (1.0 = white,
    // clamped to [0, 1]), channels in R, G, B order; width >= 8, height >= 4.
    explicit Panorama(const cv::Mat& linear_rgb, int map_step = 8);
    // Loads an 8-bit image file (any format OpenCV reads, 2:1 aspect) encoded with the given
    // transfer function and converts it to linear light. Throws std::runtime_error on failure.
    static Panorama from_file(const std::string& path, Transfer transfer, int map_step = 8);

    // Fills `out` (CV_32FC3, linear R, G, B; format.width x format.field_height()) with the
    // view of `camera` for field `parity` (ignored for progressive formats). No allocation once
    // `out` and the internal grid have their size.
    void render(const tracking::CameraState& camera, const VideoFormat& format, int parity, cv::Mat& out);
    // The same picture row-planar, the compositor's layout: CV_32FC1, field_height rows of
    // 3 * width floats (all R of the row, then all G, then all B).
    void render_planar(const tracking::CameraState& camera, const VideoFormat& format, int parity, cv::Mat& out);

    // The two halves of a render, for callers that interleave background rows with their own
    // work: prepare() computes the lookup grid for one field (parallel), then render_row() (const,
    // thread-safe) samples one field row into planar R, G, B rows; `scratch` holds scratch_floats().
    void prepare(const tracking::CameraState& camera, const VideoFormat& format, int parity) override;
    void render_row(int row, float* r, float* g, float* b, float* scratch) const override;
    // The row's lookup node line, the coordinates and, with column_step 2, the sampled columns' colour.
    std::size_t scratch_floats(int width) const override {
        const auto w = static_cast<std::size_t>(width);
        return 4 * (w + 1) + 2 * w + 3 * (w / 2 + 2);
    }

    int map_step() const override { return map_step_; }
    void set_map_step(int step) override;  // 1..64; 1 computes every pixel exactly
    // 1: every column sampled; 2: every other one, the columns between the mean of their
    // neighbours (about half the texture fetches; exact where the texture is magnified).
    int column_step() const override { return column_step_; }
    void set_column_step(int step) override;  // 1 or 2
    int width() const { return width_; }
    int height() const { return height_; }
    // The texture (CV_16UC4, R, G, B, unused; 65535 = 1.0), without its wrap padding.
    cv::Mat texture() const { return texture_(cv::Rect(0, 0, width_, height_)); }

    // Texture coordinates of a world direction, in the convention above with texel centres at
    // integers (x in [-0.5, W - 0.5), y clamped to [0, H - 1]).
    glm::dvec2 texel_of(const glm::dvec3& world_direction) const;
    // Bilinear texture sample at texel coordinates (wrapping in x), linear RGB.
    glm::dvec3 sample(double x, double y) const;

private:
    friend LookupError measure_lookup_error(Panorama&, const tracking::CameraState&, const VideoFormat&, int, int,
                                            const cv::Mat*, const cv::Mat*);
    void build_grid(const tracking::CameraState& camera, const VideoFormat& format, int parity, int step);
    // Interpolated texture coordinates of the pixels of field row `row` (x wrapped to [0, W),
    // y in [0, H - 1]) from the current grid.
    void lookup_row(int row, float* xs, float* ys) const;
    // Field row `row`'s node line (node_floats(): each grid column's blended texture coordinates
    // and its cell's slopes toward the next), then the coordinates of `count` columns first,
    // first + stride, ... (< the field's width) from it.
    void node_line(int row, float* nodes) const;
    std::size_t node_floats() const;
    void columns_from_nodes(const float* nodes, int first, int stride, int count, float* xs, float* ys) const;
    // Those columns' texture samples into planar r, g, b; `coords` holds 2 * count floats.
    void sample_columns(const float* nodes, int first, int stride, int count, float* coords, float* r, float* g,
                        float* b) const;

    cv::Mat texture_;  // CV_16UC4, height_ + 1 rows, width_ + 2 columns (wrap and clamp padding)
    int width_ = 0;
    int height_ = 0;
    int map_step_ = 8;
    int column_step_ = 1;
    // Coarse lookup grid, reused from field to field.
    std::vector<float> grid_x_;
    std::vector<float> grid_y_;
    int grid_cols_ = 0;
    int grid_rows_ = 0;
    int grid_step_ = 1;    // spacing of the current grid
    int field_width_ = 0;  // raster width of the current grid
    int field_rows_ = 0;
    // Per-band scratch rows (coordinates and planar colour), so bands run in parallel without
    // allocating.
    std::vector<float> band_scratch_;
};

// A linear RGB image as CV_16UC3 (65535 = 1.0): CV_16UC3 as it is, CV_32FC3 saturated to [0, 1];
// std::invalid_argument naming `what` for any other type.
cv::Mat linear_rgb16_of(const cv::Mat& linear_rgb, const char* what);
// Reads an 8-bit colour image file (any format OpenCV reads) as BGR; std::runtime_error naming
// `who` when it is missing or unreadable.
cv::Mat read_image_bgr8(const std::string& path, const char* who);
// An 8-bit BGR image encoded with `transfer` as linear light, CV_16UC3 R, G, B (65535 = 1.0).
cv::Mat linear_rgb16_from_bgr8(const cv::Mat& bgr, Transfer transfer);

// How far the interpolated lookup of `map_step` is from the exact one, in output pixels: for
// every pixel, the distance between its centre and the projection of the direction it actually
// samples (what map_step = 1 samples exactly). With `exact_x`, `exact_y` (CV_32FC1 field rasters,
// LensDistortionPass::map_x/map_y of map_step 1 for a panorama given the same distortion): the
// distance, in the pinhole raster (frame pixels), between the pinhole point each pixel must show
// and the projection of the direction it samples.
LookupError measure_lookup_error(Panorama& panorama, const tracking::CameraState& camera, const VideoFormat& format,
                                 int parity, int map_step, const cv::Mat* exact_x = nullptr,
                                 const cv::Mat* exact_y = nullptr);

// The built-in studio: coloured wall panels above a horizon strip, a gridded floor, a dim
// ceiling, soft gradients, and the calibration markers. `width` >= 1024 (height = width / 2).
Panorama make_builtin_panorama(int width, int map_step = 8);

// Calibration markers of the built-in set: world unit directions of small bright white Gaussian
// blobs (peak 1.0 linear), each centred on a near-black square patch.
std::vector<glm::dvec3> builtin_markers();
// Marker geometry, in radians: the blob's Gaussian sigma for a panorama of this width (0.1 deg,
// at least one texel so it stays well sampled), the patch half-size (tangent-plane square) and
// the patch's linear level.
double builtin_marker_sigma(int width);
constexpr double kMarkerPatchHalfAngle = 0.017453292519943295769;  // 1 degree
constexpr float kMarkerPatchLevel = 0.002f;

// Unit world direction of (longitude, latitude) in radians, in the panorama's convention.
glm::dvec3 direction_of(double lon, double lat);

}  // namespace vset::render
