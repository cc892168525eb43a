// Lens distortion as a pass: the rendered set (a pinhole picture) distorted as the live lens
// distorts the camera's picture, so the set's lines bend with the studio's. The fallback for
// backgrounds that cannot cast their lookup grid through the distortion themselves
// (Background::takes_lens_distortion: the glTF set); the scene builds this pass or hands the
// distortion to the background, never both (render/pipeline.hpp build_set_passes).
//
// Brown's radial model as OpenCV has it (render/lens_settings.hpp), in the frame raster's
// normalised coordinates: each output pixel shows the undistorted point whose distorted image it
// is, inverted at the nodes of a grid every map_step output pixels (render/lens_grid.hpp: rebuilt
// only when the field of view moves more than hfov_tolerance_deg, one per field parity; nodes past
// the lens's fold held there and counted) and bilinear between them (the accuracy table gives the
// map's error per step). The set is resampled bilinearly (cv::remap), its depth by nearest neighbour.
//
// Barrel distortion (k1 < 0) shows, near the corners, points outside the pinhole render: those
// pixels repeat the render's edge (cv::BORDER_REPLICATE) and are counted (pixels_outside()).
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "core/video_format.hpp"
#include "render/background.hpp"
#include "render/lens_grid.hpp"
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
    // The inversion at the map's nodes: what it held at the lens's fold.
    const GridDistortion& grid() const { return grid_; }
    std::string status() const { return grid_.status(); }

private:
    struct Map {
        cv::Mat x;
        cv::Mat y;
        std::uint64_t grid_build = 0;  // GridDistortion::build_id() it was built from; 0: never
        bool identity = false;
        std::int64_t outside = 0;
    };
    void build(Map& map, const FieldLens& lens);

    LensDistortionSettings settings_;
    VideoFormat format_;
    int width_;
    int rows_;
    int nodes_x_;
    int nodes_y_;
    GridDistortion grid_;  // the inversion at the map's nodes
    Map maps_[2];
    std::vector<float> node_x_;  // the nodes' source points, field raster
    std::vector<float> node_y_;
    cv::Mat scratch_;  // the remapped set (swapped with the compositor's)
    cv::Mat depth_scratch_;
    std::int64_t pixels_outside_ = 0;
    std::uint64_t maps_built_ = 0;
};

}  // namespace vset::render
