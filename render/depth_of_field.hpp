// Depth of field: the rendered set blurred as the live lens would blur it, from the camera's
// focus distance (tracking::CameraState::focus_m), the iris and the focal length the field of
// view implies on the camera's sensor.
//
// Thin lens: a point at depth z, with the lens of focal length f focused at s and stopped to
// f-number N, images as a disc of diameter c = f^2 |z - s| / (N z (s - f)) on the sensor; at
// infinite depth c = f^2 / (N (s - f)), so a picture without geometry (the panorama) is uniformly
// soft when the lens is focused near. f = sensor_width / (2 tan(hfov / 2)); c in pixels is
// c / sensor_width * width. The disc is drawn as the Gaussian of the same second moment (sigma =
// c / 4 pixels; vertically scaled by the pixel aspect and halved in the rows of an interlaced
// field), capped at max_blur_px.
//
// The blur is gathered from a few pre-blurred copies of the set ("levels", each blurred at the
// coarsest of 1/2 and 1/4 of the field, up to 1/resolution, that its blur allows), spread over the field's own range of
// blur and blended per pixel by its blur. Depth edges: a pixel much sharper than a level (below a quarter of its sigma,
// fading in up to half) does not contribute to that level (a weighted, normalised blur), so an in-focus object neither
// leaks its colour into the blurred set around it nor is washed over by it (it takes the sharp set). The reference
// (reference_depth_of_field) is the same weighted blur computed per pixel with that pixel's own sigma.
#pragma once

#include <array>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "core/video_format.hpp"
#include "render/lens_settings.hpp"
#include "render/pipeline.hpp"
#include "tracking/camera.hpp"

namespace vset::render {

// The circle of confusion's diameter in frame pixels (horizontal) of a point at depth `z_m`
// for a lens of field of view `hfov` focused at `focus_m`, across a raster `width` pixels wide.
// z = +inf: the CoC at infinity. z NaN or <= 0 (no depth known): 0. focus_m may be +inf; a focus
// nearer than the focal length (nothing can be in focus there) is taken as just beyond it. Not capped.
double circle_of_confusion_px(const DepthOfFieldSettings& s, double hfov, double focus_m, double z_m, int width);

// The per-pixel Gaussian sigmas of one field, and the focus the pass used.
struct BlurGeometry {
    double focus_m = 0.0;
    double sigma_scale_y = 1.0;  // sigma in field rows = sigma in columns * this
    // sigma (columns) of a pixel at depth z: |a - b / z|, capped; 0 for unknown depth and under
    // 0.05 px (in focus: the set as rendered).
    double a = 0.0;
    double b = 0.0;
    double cap = 0.0;
    float sigma(float z) const;
};
BlurGeometry blur_geometry(const DepthOfFieldSettings& s, const tracking::CameraState& camera,
                           const VideoFormat& format);

class DepthOfFieldPass : public SetPass {
public:
    DepthOfFieldPass(const DepthOfFieldSettings& settings, const VideoFormat& format);
    std::string_view name() const override;
    std::string describe() const override;
    bool wants_set_depth() const override { return true; }
    void run(cv::Mat& planar_set, cv::Mat& depth, const tracking::CameraState& camera, int parity) override;
    // Rebuilt at the level's dof_levels and dof_resolution (0: as configured) when they differ.
    std::unique_ptr<SetPass> at_quality(const QualityLevel& level) const override;

    const DepthOfFieldSettings& settings() const { return settings_; }
    // The last field's blur (sigma, columns) range and how many levels it blurred.
    float last_min_sigma() const { return min_sigma_; }
    float last_max_sigma() const { return max_sigma_; }
    int last_levels_used() const { return levels_used_; }

private:
    struct Raster {
        int factor = 1;   // blurred at 1/factor
        double sx = 0.0;  // the Gaussian there, columns and rows
        double sy = 0.0;
    };
    Raster raster_for(float level, double scale_y) const;
    void blur_uniformly(cv::Mat& planar_set, float sigma, double scale_y);

    DepthOfFieldSettings settings_;
    VideoFormat format_;
    int width_;
    int rows_;
    cv::Mat sigma_;  // per pixel, columns (field raster)
    cv::Mat accum_;  // the blurred set, planar (swapped with the compositor's)
    // One level at a time: weighted R, G, B and the weight, interleaved (CV_32FC4: one OpenCV
    // call reduces, blurs or enlarges all four) at full resolution; reduced and blurred at
    // 1/resolution.
    cv::Mat full_;
    struct Reduced {
        int factor = 0;
        cv::Mat scratch;  // CV_32FC4, as full_
        cv::Mat blurred;
        cv::Mat scratch1;  // CV_32FC1: one channel of a set without depth (blur_uniformly)
        cv::Mat blurred1;
    };
    std::array<Reduced, 2> reduced_;  // at 1/2 and 1/4, as far as resolution goes
    float min_sigma_ = 0.f;
    float max_sigma_ = 0.f;
    int levels_used_ = 0;
};

// The same blur computed per pixel with that pixel's own Gaussian (cut at 3 sigma) and edge
// weights, for the field rows r with r % row_step == 0 (others left as the input): the accuracy
// table's and the tests' reference. Slow.
cv::Mat reference_depth_of_field(const DepthOfFieldSettings& s, const VideoFormat& format,
                                 const tracking::CameraState& camera, const cv::Mat& planar_set, const cv::Mat& depth,
                                 int row_step);

}  // namespace vset::render
