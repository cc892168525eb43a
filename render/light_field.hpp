// Linear-track light field background: N images taken from positions along a straight horizontal
// track (fixed height), each with its own orientation and horizontal field of view.
//
// A view ray of the tracked camera is treated as a line of the light field (the "light slab"
// approximation with the track as one slab plane and the directions as the other): the track
// parameter s is where the ray's horizontal projection crosses the track line (in front of or
// behind the camera: radiance is constant along the line in free space), and the images at s are
// looked up in the ray's direction (each image a set of directional samples at its position),
// bilinearly. Interpolation across the track: the nearest image, or the two images bracketing s
// with linear weights. s is clamped to the track's ends (counted per field: `last_stats()`); a ray
// whose horizontal projection is parallel to the track (or vertical) takes the camera's own place
// on the track (counted too). Directions outside an image's view sample its edge.
//
// With a focal plane (set_focal_depth) an image looks at where the ray meets the plane instead
// of along the ray: exact for scenery at that depth from anywhere.
//
// Cost: the exact (s, direction) is computed on a grid every `map_step` output pixels and
// interpolated linearly in between (exact at the nodes; map_step 1 is exact everywhere). The
// grid holds image 0's raster coordinates when every image is posed like it and there is no focal
// plane (the fast path); otherwise the point or direction in image 0's camera axes, projected into
// each image it samples per pixel.
//
// Index file (TOML; image paths relative to the index):
//   [light_field]
//   transfer = "srgb"          # how the 8-bit images are encoded: "srgb" | "bt709"
//   [[image]]                  # two or more, in track order
//   file = "lf_000.png"        # all the same size
//   position = [x, y, z]       # metres, world; all on one horizontal line, strictly ordered
//   pan = 0.0                  # degrees (tracking/camera.hpp conventions)
//   tilt = 0.0
//   roll = 0.0
//   hfov = 90.0                # degrees, across the image width, square pixels
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <glm/mat3x3.hpp>
#include <glm/vec3.hpp>
#include <opencv2/core.hpp>
#include <opencv2/core/hal/intrin.hpp>

#include "render/background.hpp"
#include "render/panorama.hpp"

namespace vset::render {

enum class LightFieldInterpolation : std::uint8_t { nearest, linear };

struct LightFieldImage {
    cv::Mat linear_rgb;  // CV_16UC3 (65535 = 1.0) or CV_32FC3 (clamped to [0, 1]), R, G, B
    tracking::Pose pose;
    double hfov = 1.0;  // radians
};

// Where the field's rays met the track, counted on the lookup grid's nodes.
struct LightFieldStats {
    int nodes = 0;
    int clamped = 0;   // beyond either end of the track
    int parallel = 0;  // parallel to the track or vertical: the camera's own place was used
};

class LightField final : public Background {
public:
    bool takes_lens_distortion() const override { return true; }
    // Two or more images, in track order (see the header comment for what is checked); throws
    // std::invalid_argument naming the image.
    LightField(const std::vector<LightFieldImage>& images, LightFieldInterpolation interpolation, int map_step = 8,
               double focal_depth_m = 0.0);
    // Reads an index file; every problem (a missing or unreadable image, a bad pose, a size
    // mismatch) is a config::ConfigError located in the index.
    static LightField from_index(const std::string& path, LightFieldInterpolation interpolation, int map_step = 8,
                                 double focal_depth_m = 0.0);

    std::string_view name() const override { return "light_field"; }
    void prepare(const tracking::CameraState& camera, const VideoFormat& format, int parity) override;
    void render_row(int row, float* r, float* g, float* b, float* scratch) const override;
    std::size_t scratch_floats(int width) const override { return 4 * static_cast<std::size_t>(width); }
    int map_step() const override { return map_step_; }
    void set_map_step(int step) override;  // 1..64

    // The same as render_background_planar, with the light field's own scratch.
    void render_planar(const tracking::CameraState& camera, const VideoFormat& format, int parity, cv::Mat& out);

    // The focal plane: vertical, parallel to the track at this distance (metres) on the side the
    // first image looks to; 0 (the default) puts it at infinity. An image at position q then
    // samples the direction from q to where the ray meets the plane instead of the ray's own
    // direction: scenery at that depth is reproduced from anywhere (no vertical error off the
    // track, no ghosting between images), nearer and farther scenery less well.
    double focal_depth() const { return focal_depth_m_; }
    void set_focal_depth(double metres);  // 0, or 0.1 .. 1000
    LightFieldInterpolation interpolation() const { return interpolation_; }
    void set_interpolation(LightFieldInterpolation i) { interpolation_ = i; }
    const LightFieldStats& last_stats() const { return stats_; }
    // Since construction: fields prepared, and those with rays clamped at the ends or parallel.
    struct FieldCounts {
        std::int64_t fields = 0;
        std::int64_t clamped = 0;
        std::int64_t parallel = 0;
    };
    const FieldCounts& field_counts() const { return counts_; }
    // "light field: 3 of 1200 fields reached past the track's ends (last 12.5 % of rays), ...".
    std::string status() const override;
    int images() const { return static_cast<int>(slots_.size()); }
    int image_width() const { return width_; }
    int image_height() const { return height_; }
    // Bytes of image data held.
    std::size_t bytes() const;

    // The exact fractional image index (0 .. images - 1) for a world ray, and whether it was
    // clamped or parallel to the track.
    double image_index_of(const glm::dvec3& origin, const glm::dvec3& direction, bool* clamped = nullptr,
                          bool* parallel = nullptr) const;

private:
    struct Slot {
        cv::Mat texture;                        // CV_16UC4, one replicated column and row of padding
        const std::uint16_t* texels = nullptr;  // texture's data and row step, for the per-pixel loop
        std::size_t step = 0;
        double s = 0.0;             // track parameter of the image's position, metres
        bool same_as_first = true;  // same orientation and lens as image 0
        // Image 0's camera axes -> this image's homogeneous pixels (K R^T R_0), and this image's
        // position relative to image 0 through the same (K R^T (q - q_0)).
        glm::mat3 from_first{1.f};
        glm::vec3 offset{0.f};
    };
    // Bilinear sample of image `i` where it sees the point (w = 1) or direction (w = 0) `c` of
    // image 0's camera axes (relative to image 0's position).
    cv::v_float32x4 sample(int i, float cx, float cy, float cz) const;
    // The grid holds image 0's raster coordinates (every image posed like it, no focal plane)
    // rather than points or directions in its camera axes.
    bool raster_grid() const { return all_same_ && focal_depth_m_ == 0.0; }

    std::vector<Slot> slots_;
    bool all_same_ = true;  // every image posed like the first: no per-pixel mapping
    int width_ = 0;
    int height_ = 0;
    LightFieldInterpolation interpolation_;
    int map_step_ = 8;
    glm::dvec3 track_origin_{0.0};  // image 0's position
    glm::dvec3 track_dir_{1.0, 0.0, 0.0};
    tracking::Intrinsics first_k_;
    glm::dmat3 first_to_camera_{1.0};  // world -> image 0's camera axes
    glm::dvec3 front_{0.0, 1.0, 0.0};  // horizontal, across the track toward what image 0 looks at
    double focal_depth_m_ = 0.0;
    float point_weight_ = 0.f;  // 1 with a focal plane: the grid holds points, else directions

    // The field's lookup grid: per node the fractional image index and the first image's
    // coordinates.
    std::vector<float> grid_f_;
    std::vector<float> grid_x_;
    std::vector<float> grid_y_;
    std::vector<float> grid_z_;  // only without the raster grid
    int grid_cols_ = 0;
    int grid_rows_ = 0;
    int grid_step_ = 1;
    int field_width_ = 0;
    std::vector<int> row_clamped_;  // per grid row, so the rows count in parallel
    std::vector<int> row_parallel_;
    LightFieldStats stats_;
    FieldCounts counts_;
    std::vector<float> band_scratch_;
};

LightFieldInterpolation light_field_interpolation_from(const std::string& name);

// Writes an index for images already written next to it (file names relative to the index).
struct LightFieldIndexEntry {
    std::string file;
    tracking::Pose pose;
    double hfov = 1.0;
};
void write_light_field_index(const std::string& path, const std::vector<LightFieldIndexEntry>& entries,
                             Transfer transfer);

}  // namespace vset::render
