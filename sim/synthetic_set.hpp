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
#include "render/shadow_modes.hpp"
#include "render/still_image.hpp"
#include "tracking/camera.hpp"

namespace vset::config {
class Table;
}

namespace vset::sim {

// What a shadow capture adds to the set: the test object standing in it, lit by one directional
// light whose shadow of the object darkens what it falls on by `strength` (the set's own lighting
// is in its textures; nothing else casts a shadow).
struct TestObjectLight {
    render::TestCylinder cylinder;
    glm::dvec3 light_direction{0.0, 0.0, -1.0};  // from the light, z < 0
    double strength = 0.5;                       // the share of the light at a surface it gives
    glm::vec3 colour{0.55f, 0.55f, 0.5f};        // the cylinder's
};

class SyntheticSet {
public:
    // Linear RGB seen along the ray (direction need not be unit); the origin must be inside the room.
    glm::vec3 radiance(const glm::dvec3& origin, const glm::dvec3& direction) const;
    // The same with the test object and its light (`object` null: as above).
    glm::vec3 radiance(const glm::dvec3& origin, const glm::dvec3& direction, const TestObjectLight* object) const;
    // The view of `camera` for one field, row-planar as render::Background renders it
    // (CV_32FC1, field_height rows of 3 * width floats: R, then G, then B).
    void render_planar(const tracking::CameraState& camera, const VideoFormat& format, int parity, cv::Mat& out) const;
    void render_planar(const tracking::CameraState& camera, const VideoFormat& format, int parity, cv::Mat& out,
                       const TestObjectLight* object) const;
    // A pinhole image (square pixels, `hfov` across `width`), CV_32FC3 linear R, G, B.
    cv::Mat render_image(const tracking::Pose& pose, double hfov, int width, int height,
                         const TestObjectLight* object = nullptr) const;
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

// How the single still image and its shadow modes are captured from the synthetic set: the still
// (no test object), then one image per light with the test cylinder standing at the talent's place.
struct StillCapture {
    glm::dvec3 position{0.0, 0.0, 1.6};
    double pan_deg = 0.0;
    double tilt_deg = -20.0;
    double hfov_deg = 80.0;
    int width = 480;
    int height = 270;
    render::TestCylinder cylinder;
    struct Light {
        glm::dvec3 direction;
        double strength;
    };
    // Two lights behind the object, so their shadows fall toward the camera on the open floor.
    std::vector<Light> lights = {{{0.3, -1.0, -1.2}, 0.6}, {{0.6, -0.8, -1.5}, 0.35}};

    tracking::Pose pose() const;
};

// Reads a [sim.still] table: position ([x, y, z] inside the room), pan, tilt, hfov (degrees),
// width, height 1..4096, cylinder = [x, y] (its base), cylinder_radius_m, cylinder_height_m, and
// [[sim.still.light]] direction = [x, y, z] (z < 0), strength 0..1 (replacing the default lights).
// Calls finish().
StillCapture still_capture_from(config::Table& t);

struct StillCaptureImages {
    render::StillPhoto still;          // linear CV_32FC3
    std::vector<cv::Mat> with_object;  // one per light, linear CV_32FC3
};
StillCaptureImages capture_still_images(const SyntheticSet& set, const StillCapture& capture);
// Writes into `dir` (created if needed) still.png and index.toml (the still background's index),
// object_NNN.png (one per light, with the test object), and the estimated modes: modes.toml and
// attenuation_NNN.png (render/shadow_modes.hpp), estimated from the 8-bit files as written.
// Returns the estimates, in light order.
std::vector<render::ShadowModeEstimate> capture_still(const SyntheticSet& set, const StillCapture& capture,
                                                      const std::string& dir);

// PSNR (dB, peak 1) of two row-planar linear renders after the BT.709 OETF (what the video
// carries); +infinity when they are equal.
double psnr_709(const cv::Mat& a, const cv::Mat& b);

}  // namespace vset::sim
