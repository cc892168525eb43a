// Lens distortion: the rendered set (a pinhole picture) distorted as the live lens distorts the
// camera's picture, so the set's lines bend with the studio's.
//
// Brown's radial model as OpenCV has it (render/lens_settings.hpp), in the frame raster's
// normalised coordinates: each output pixel shows the undistorted point whose distorted image it
// is. The inversion is cv::undistortPoints (iterated to 1e-12) at the nodes of a grid every
// map_step output pixels, bilinear between them (the accuracy table gives the map's error per
// step); the map is rebuilt only when the field of view moves more than hfov_tolerance_deg (a
// zoom lens's distortion changes with zoom: the coefficients are interpolated over a table of
// fields of view), one map per field parity (field row r of parity p is frame row 2r + p).
// The set is resampled bilinearly (cv::remap), its depth by nearest neighbour.
//
// Barrel distortion (k1 < 0) shows, near the corners, points outside the pinhole render: those
// pixels repeat the render's edge (cv::BORDER_REPLICATE) and are counted (pixels_outside()).
// Coefficients that fold the picture over at this field's field of view (refused at config time
// for the table's own fields of view) leave the set undistorted and are counted.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>

#include <opencv2/core.hpp>

#include "core/video_format.hpp"
#include "render/lens_settings.hpp"
#include "render/pipeline.hpp"
#include "tracking/camera.hpp"

namespace vset::render {

class LensDistortionPass : public SetPass {
public:
    LensDistortionPass(const LensDistortionSettings& settings, const VideoFormat& format);
    std::string_view name() const override;
    std::string describe() const override;
    void run(cv::Mat& planar_set, cv::Mat& depth, const tracking::CameraState& camera, int parity) override;

    // The map of the last field: for each output pixel the source point, field columns and rows
    // (CV_32FC1 each).
    const cv::Mat& map_x(int parity) const { return maps_[parity != 0 ? 1 : 0].x; }
    const cv::Mat& map_y(int parity) const { return maps_[parity != 0 ? 1 : 0].y; }
    // Output pixels of the last field's map whose source lies outside the pinhole render.
    std::int64_t pixels_outside() const { return pixels_outside_; }
    std::uint64_t maps_built() const { return maps_built_; }
    std::uint64_t fields_folded() const { return fields_folded_; }

private:
    struct Map {
        cv::Mat x;
        cv::Mat y;
        double hfov = -1.0;  // built for; < 0: not yet
        bool identity = false;
        bool folded = false;
        std::int64_t outside = 0;
    };
    void build(Map& map, double hfov, int parity);

    LensDistortionSettings settings_;
    VideoFormat format_;
    int width_;
    int rows_;
    int nodes_x_;
    int nodes_y_;
    Map maps_[2];
    cv::Mat nodes_in_;   // CV_64FC2, 1 x nodes: distorted frame coordinates
    cv::Mat nodes_out_;  // their undistorted points
    cv::Mat scratch_;    // the remapped set (swapped with the compositor's)
    cv::Mat depth_scratch_;
    std::int64_t pixels_outside_ = 0;
    std::uint64_t maps_built_ = 0;
    std::uint64_t fields_folded_ = 0;
};

}  // namespace vset::render
