// Single still image background (thesis chapter 5, Figure 5.22: "a virtual environment can be
// constructed from a single still image"): one photograph and the camera it was taken with; the
// tracked camera's view is the photograph reprojected.
//
// A view ray of the tracked camera meets a plane facing the capture camera at `depth_m` along
// its optical axis (capture camera axes y' = depth_m) and that point is looked up in the photo
// bilinearly; depth_m = 0 puts the plane at infinity: the ray's direction alone is looked up (a
// pure rotation and zoom, exact for any scenery when the camera stays at the capture position).
// Either way the map from output pixel to photo pixel is one homography per field, so the lookup
// grid (every `map_step` output pixels, render/background.hpp) holds homogeneous photo coordinates
// and the division is per pixel: the result is exact at every map_step (up to float rounding),
// map_step only sets how many nodes the field computes.
//
// A ray that does not reach the plane in front of the tracked camera (parallel to it, or the
// plane behind), a direction behind the capture camera (depth_m = 0), or a point outside the
// photo shows the border colour. Nodes showing the border are counted per field (last_stats(),
// status()).
//
// Index file (TOML; the image path relative to the index), as the light field's
// (render/light_field.hpp):
//   [still]
//   file = "still.png"         # any 8-bit image OpenCV reads, 1 x 1 pixels or more
//   transfer = "srgb"          # "srgb" | "bt709"
//   position = [x, y, z]       # metres, world (tracking/camera.hpp)
//   pan = 0.0                  # degrees
//   tilt = 0.0
//   roll = 0.0
//   hfov = 90.0                # degrees, across the image width, square pixels
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <glm/mat3x3.hpp>
#include <glm/vec2.hpp>
#include <glm/vec3.hpp>
#include <opencv2/core.hpp>

#include "render/background.hpp"
#include "render/panorama.hpp"
#include "tracking/camera.hpp"

namespace vset::render {

struct StillPhoto {
    cv::Mat linear_rgb;   // CV_16UC3 (65535 = 1.0) or CV_32FC3 (clamped to [0, 1]), R, G, B
    tracking::Pose pose;  // the capture camera
    double hfov = 1.0;    // radians, across the width
};

// The photo with its capture camera, as read from an index file.
struct StillIndex {
    StillPhoto photo;
    std::string file;  // the image, resolved against the index's folder
    Transfer transfer = Transfer::srgb;
};

// The last field's lookup-grid nodes on the field's pixels, and those showing the border.
struct StillStats {
    int nodes = 0;
    int border = 0;
};

class StillImage final : public Background {
public:
    bool takes_lens_distortion() const override { return true; }
    // Throws std::invalid_argument for an empty photo, a non-finite pose, an hfov outside
    // (0, 179) degrees, a depth outside 0 or 0.1 .. 1000 m, a map_step outside 1..64.
    explicit StillImage(const StillPhoto& photo, int map_step = 8, double depth_m = 0.0,
                        const glm::vec3& border = {0.f, 0.f, 0.f});
    // Reads an index file; every problem is a config::ConfigError located in the index.
    static StillIndex read_index(const std::string& path);
    static StillImage from_index(const std::string& path, int map_step = 8, double depth_m = 0.0,
                                 const glm::vec3& border = {0.f, 0.f, 0.f});

    std::string_view name() const override { return "still"; }
    void prepare(const tracking::CameraState& camera, const VideoFormat& format, int parity) override;
    void render_row(int row, float* r, float* g, float* b, float* scratch) const override;
    std::size_t scratch_floats(int width) const override { return 3 * static_cast<std::size_t>(width); }
    int map_step() const override { return map_step_; }
    void set_map_step(int step) override;  // 1..64
    // "still image: 3 of 1200 fields showed the border (last field 12.5 % of the picture)".
    std::string status() const override;

    // The same as render_background_planar, with the still's own scratch.
    void render_planar(const tracking::CameraState& camera, const VideoFormat& format, int parity, cv::Mat& out);

    double depth() const { return depth_m_; }
    void set_depth(double metres);  // 0 (infinity), or 0.1 .. 1000
    const glm::vec3& border() const { return border_; }
    const StillStats& last_stats() const { return stats_; }
    std::int64_t fields() const { return fields_; }
    std::int64_t fields_with_border() const { return fields_with_border_; }
    int image_width() const { return width_; }
    int image_height() const { return height_; }
    const tracking::Pose& capture_pose() const { return pose_; }
    double capture_hfov() const { return hfov_; }

    // Where the world ray from `origin` along `direction` is looked up in the photo (texel
    // centres at integers), or nothing when it shows the border. The exact map the grid samples.
    std::optional<glm::dvec2> texel_of(const glm::dvec3& origin, const glm::dvec3& direction) const;

private:
    // World ray -> homogeneous photo pixel (pixel centres at +0.5) for a camera at `eye`; the
    // ray shows the photo where the third coordinate is > 0.
    glm::dmat3 ray_map(const glm::dvec3& eye) const;

    cv::Mat texture_;  // CV_16UC4 with one padding column and row
    const std::uint16_t* texels_ = nullptr;
    std::size_t step_ = 0;
    int width_ = 0;
    int height_ = 0;
    tracking::Pose pose_;
    double hfov_ = 1.0;
    glm::dmat3 to_pixels_{1.0};  // world direction -> homogeneous photo pixels (K R^T)
    double depth_m_ = 0.0;
    glm::vec3 border_{0.f};
    int map_step_ = 8;

    // The field's lookup grid: homogeneous photo coordinates per node.
    std::vector<float> grid_x_;
    std::vector<float> grid_y_;
    std::vector<float> grid_w_;
    int grid_cols_ = 0;
    int grid_rows_ = 0;
    int grid_step_ = 1;
    int field_width_ = 0;
    std::vector<int> row_border_;  // per grid row, so the rows count in parallel
    std::vector<int> row_nodes_;
    StillStats stats_;
    std::int64_t fields_ = 0;
    std::int64_t fields_with_border_ = 0;
    std::vector<float> band_scratch_;
};

// Writes an index for an image already written next to it (`file` relative to the index).
void write_still_index(const std::string& path, const std::string& file, const tracking::Pose& pose, double hfov,
                       Transfer transfer);

}  // namespace vset::render
