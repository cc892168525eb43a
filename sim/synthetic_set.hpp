// A synthetic 3-D set with depth: an analytic room (floor, four walls, ceiling) with boxes and a
// pillar standing at finite distances, every surface with a procedural texture fine enough that
// parallax shows. Ray cast per pixel, so it is both what a light field is captured from and the
// ground truth a light-field render is compared with.
//
// World as in tracking/camera.hpp (metres, Z up). The room spans x in [-5, 5], y in [-3, 7],
// z in [0, 3.5]; the default capture track runs along X at y = 0, z = 1.6 from x = -2 to 2,
// looking along +Y.
#pragma once

#include <string>
#include <vector>

#include <glm/vec3.hpp>
#include <opencv2/core.hpp>

#include "core/video_format.hpp"
#include "render/light_field.hpp"
#include "tracking/camera.hpp"

namespace vset::config {
class Table;
}

namespace vset::sim {

class SyntheticSet {
public:
    // Linear RGB seen along the ray (direction need not be unit); the origin must be inside the room.
    glm::vec3 radiance(const glm::dvec3& origin, const glm::dvec3& direction) const;
    // The view of `camera` for one field, row-planar as render::Background renders it
    // (CV_32FC1, field_height rows of 3 * width floats: R, then G, then B).
    void render_planar(const tracking::CameraState& camera, const VideoFormat& format, int parity, cv::Mat& out) const;
    // A pinhole image (square pixels, `hfov` across `width`), CV_32FC3 linear R, G, B.
    cv::Mat render_image(const tracking::Pose& pose, double hfov, int width, int height) const;
};

// How a light field is captured from the synthetic set: `images` positions evenly from `start`
// to `end` (a horizontal track), all with the same orientation and lens.
struct LightFieldCapture {
    glm::dvec3 start{-2.0, 0.0, 1.6};
    glm::dvec3 end{2.0, 0.0, 1.6};
    double pan_deg = 0.0;
    double tilt_deg = 0.0;
    double hfov_deg = 100.0;
    int width = 480;
    int height = 270;
    int images = 16;
};

// Reads a [sim.light_field] table: start, end ([x, y, z] metres, same z), pan, tilt, hfov
// (degrees), width 16..4096, height 16..4096, images 2..1024. Calls finish().
LightFieldCapture light_field_capture_from(config::Table& t);

// The capture's images in memory, linear (no 8-bit round trip).
std::vector<render::LightFieldImage> capture_light_field_images(const SyntheticSet& set,
                                                                const LightFieldCapture& capture);
// Writes lf_000.png ... (8-bit sRGB, OpenCV imwrite) and index.toml into `dir` (created if
// needed); returns the index's path.
std::string capture_light_field(const SyntheticSet& set, const LightFieldCapture& capture, const std::string& dir);

// PSNR (dB, peak 1) of two row-planar linear renders after the BT.709 OETF (what the video
// carries); +infinity when they are equal.
double psnr_709(const cv::Mat& a, const cv::Mat& b);

}  // namespace vset::sim
