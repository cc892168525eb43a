// Shadow modes captured from a live environment (thesis chapter 5, "Shadows are captured from live
// environments by placing a test object"): a vertical cylinder stands where the talent will; the
// scene is photographed with and without it, once per light, and each shadow mode is quantified
// by comparing the two.
//
// Per mode, in the still's image: the attenuation map, with / without (luminance ratio, clamped to
// [0, 1]; 1 where the test object itself is seen or the still is black); the shadow: the pixels
// darkened by more than `threshold`; its strength: their mean darkening (1 - attenuation); its
// direction on the floor (z = 0): from the cylinder's base to the darkening-weighted centroid of
// those pixels' floor points; its length: to the farthest of them along that direction, less the
// cylinder's radius (the shadow of the top rim's far side). The equivalent directional light
// points along the direction at elevation atan(height / length).
//
// The geometry is the floor plane: shadow falling on raised scenery (a desk, a box) darkens the
// attenuation map there as it should (the image-space wrap-around), but it unprojects to the wrong
// floor point and biases the direction and length. A shadow cut by the photo's edge is flagged
// (`clipped`) and its length is a lower bound.
//
// Modes file (TOML, written by write_shadow_modes, read by read_shadow_modes and a scene's
// [shadow] modes = "modes.toml"):
//   [[mode]]
//   light_direction = [x, y, z]   # the equivalent light, from the light, z < 0
//   strength = 0.6                # 0..1
//   attenuation = "mode_000.png"  # optional: the attenuation map (16-bit grey PNG), for reference
//
// The composite (render/shadow.hpp, ShadowModesPass) casts the talent's matte with each mode's
// light and strength; the attenuation maps are not used to shape it (they are the test object's
// shadow, not the talent's): a shadow that reaches raised scenery in the photo darkens those
// pixels where the floor-cast shadow lands, in image space.
#pragma once

#include <limits>
#include <string>
#include <vector>

#include <glm/vec2.hpp>
#include <glm/vec3.hpp>
#include <opencv2/core.hpp>

#include "render/still_image.hpp"
#include "tracking/camera.hpp"

namespace vset::render {

// The test object: a vertical cylinder standing on the floor.
struct TestCylinder {
    glm::dvec2 base{0.0, 3.5};  // centre of its foot, world metres (the talent's default place)
    double radius_m = 0.15;
    double height_m = 1.8;
};

// The ray parameter where origin + t direction first enters the cylinder (side or top), t > 0;
// +infinity when it misses.
double cylinder_hit(const TestCylinder& cylinder, const glm::dvec3& origin, const glm::dvec3& direction);

struct ShadowModeEstimate {
    bool visible = false;
    std::string problem;  // why no shadow was found ("" when visible)
    cv::Mat attenuation;  // CV_32FC1 of the still's size, [0, 1]
    int shadowed_pixels = 0;
    bool clipped = false;                        // the shadow reaches the photo's edge
    double strength = 0.0;                       // mean darkening over the shadowed pixels, 0..1
    glm::dvec2 centroid{0.0};                    // on the floor, world metres
    glm::dvec2 direction{0.0};                   // unit, horizontal, from the base to the centroid
    double length_m = 0.0;                       // from the base to the shadow's far end
    double elevation = 0.0;                      // radians above the floor
    glm::dvec3 light_direction{0.0, 0.0, -1.0};  // unit, from the light (z < 0)
};

// Compares the still (without the test object) with one image of it standing in the light of one
// mode. Both linear RGB (CV_16UC3 or CV_32FC3) of one size, taken with `camera` (the still's
// capture camera: pose and hfov). Throws std::invalid_argument for images of different sizes or
// types, an empty image or a bad cylinder. Never NaN: no shadow is `visible = false` with a reason.
ShadowModeEstimate estimate_shadow_mode(const cv::Mat& still, const cv::Mat& with_object, const tracking::Pose& camera,
                                        double hfov, const TestCylinder& cylinder, double threshold = 0.08,
                                        int min_pixels = 20);

// The whole estimate from files: the still's index (render/still_image.hpp: the photo and its
// capture camera) and one image per mode taken with the same camera with the test object standing
// in that mode's light (8-bit, in the index's transfer). Writes `modes_path` and beside it
// attenuation_NNN.png; returns the estimates in image order. A missing or unreadable image, or
// one of another size, is a std::runtime_error naming it; a bad index a config::ConfigError.
std::vector<ShadowModeEstimate> estimate_shadow_modes(const std::string& index_path,
                                                      const std::vector<std::string>& images,
                                                      const TestCylinder& cylinder, const std::string& modes_path,
                                                      double threshold = 0.08);

// One mode as the shadow effect uses it.
struct ShadowModeLight {
    glm::dvec3 light_direction{0.0, 0.0, -1.0};
    double strength = 0.5;
    std::string attenuation;  // the attenuation map's file (resolved), or empty
};

// Writes the visible estimates' lights (and, when `attenuation_files` names one per estimate, the
// maps as 16-bit grey PNGs beside the file); the invisible ones as comments saying why.
void write_shadow_modes(const std::string& path, const std::vector<ShadowModeEstimate>& estimates,
                        const std::vector<std::string>& attenuation_files = {});
// Reads a modes file: one or more [[mode]]; every problem is a config::ConfigError naming the file
// and key.
std::vector<ShadowModeLight> read_shadow_modes(const std::string& path);

}  // namespace vset::render
