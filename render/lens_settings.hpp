// What the scene says about the live lens beyond what is tracked: its iris and sensor for the
// depth of field ([depth_of_field], render/depth_of_field.hpp) and its radial distortion
// ([lens_distortion], render/lens_distortion.hpp). Kept apart from the passes so the scene can
// hold them without the pipeline.
#pragma once

#include <utility>
#include <vector>

#include "config/reader.hpp"

namespace vset::render {

struct DepthOfFieldSettings {
    double f_number = 2.8;          // the iris (not tracked)
    double sensor_width_mm = 9.59;  // a 2/3" 16:9 broadcast sensor
    double focus_m = 3.0;           // when the camera's focus_m is 0 (not reported)
    double max_blur_px = 24.0;      // cap on the circle of confusion's diameter, field pixels
    int levels = 3;                 // pre-blurred copies (1..8)
    int resolution = 2;             // blurred at up to 1/resolution of the field (1, 2, 4)
};

// Reads [depth_of_field]: f_number 0.7..64, sensor_width_mm 1..100, focus_m 0.05..10000,
// max_blur_px 1..128, levels 1..8, resolution 1 | 2 | 4. Calls finish().
DepthOfFieldSettings depth_of_field_settings_from(config::Table& t);

// Brown's radial model as OpenCV has it: x_d = x_u (1 + k1 r^2 + k2 r^4), r^2 = x_u^2 + y_u^2 in
// coordinates normalised by the focal length (pixels / fx, fy) about the principal point.
struct DistortionPoint {
    double hfov_deg = 0.0;
    double k1 = 0.0;
    double k2 = 0.0;
};

struct LensDistortionSettings {
    // One point (hfov_deg unused): constant coefficients; several: a table over the field of
    // view, strictly increasing, interpolated linearly and held beyond its ends.
    std::vector<DistortionPoint> points{DistortionPoint{}};
    double max_hfov_deg = 90.0;         // constant coefficients are checked to be fold-free up to it
    int map_step = 8;                   // the remap pass's grid (a background's own grid: its map_step)
    double hfov_tolerance_deg = 0.001;  // the inversions are redone when the hfov moves more than this

    // k1, k2 at a field of view (radians).
    std::pair<double, double> coefficients(double hfov) const;
};

// Reads [lens_distortion]: either k1 and k2 (-2..2, default 0) with max_hfov_deg (1..170), or
// [[lens_distortion.point]] tables of hfov_deg (0.1..170), k1, k2; map_step 1..64,
// hfov_tolerance_deg 0..1. Every point (the constant at max_hfov_deg) must map the widest raster
// it will see (4:3, the point's field of view) without folding over (the distorted radius must
// grow with the undistorted one up to the corner), else the key is refused. Calls finish().
LensDistortionSettings lens_distortion_settings_from(config::Table& t);

// Whether r_d = r_u (1 + k1 r_u^2 + k2 r_u^4) grows monotonically from 0 until it reaches
// `max_distorted_radius` (normalised): no two undistorted radii image to one distorted radius.
bool distortion_is_fold_free(double k1, double k2, double max_distorted_radius);
// The normalised radius of a raster's corner at field of view `hfov` (radians), for a raster
// `aspect` = height / width (square pixels).
double corner_radius(double hfov, double aspect);

}  // namespace vset::render
