// A virtual garbage matte from the studio's geometry: the camera may shoot past the green
// screen's edges (over the top of the wall, past the end of the cyclorama), and what it sees there
// is the studio, not the talent; the keyer would keep it. The scene gives the screen as flat
// quadrilaterals in the world; per field each is projected through the tracked camera (one
// homography, clipped to what is in front of the camera) and filled into a matte at the field
// raster (the pixels whose centre it covers), then feathered; the live element is multiplied by it before any other
// pass, so outside the screen the set shows and nothing casts a shadow or a reflection.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "core/video_format.hpp"
#include "render/garbage_matte_settings.hpp"
#include "render/pipeline.hpp"
#include "render/quad_raster.hpp"
#include "tracking/camera.hpp"

namespace vset::render {

struct GarbageMatteStats {
    std::uint64_t fields = 0;
    std::uint64_t unusable_camera = 0;  // no pinhole from the camera: the key was left alone
    std::uint64_t all_screen = 0;       // the whole picture on the screen: nothing to cut
};

// The reference the pass is judged by, written on its own: per field pixel the share of
// rays x rays view rays (a regular grid over the pixel) that meet a screen quad, by ray-plane
// intersection. CV_32FC1 at the field raster. Slow: for tests and the accuracy table.
cv::Mat reference_screen_coverage(const GarbageMatteSettings& settings, const VideoFormat& format,
                                  const tracking::CameraState& camera, int parity, int rays);

class GarbageMattePass final : public RowPass {
public:
    // Throws std::invalid_argument naming the problem for a bad setting or an empty format.
    GarbageMattePass(const GarbageMatteSettings& settings, const VideoFormat& format);

    std::string_view name() const override { return "garbage_matte"; }
    std::string describe() const override;
    void begin_field(const tracking::CameraState& camera, int parity, const PreviousField& previous) override;
    void run(const KeyedRow& row) const override;

    // The field's matte: CV_8UC1 at the field raster, 255 where the camera sees the screen.
    const cv::Mat& matte() const { return matte_; }
    std::string status() const override;
    const GarbageMatteStats& stats() const { return stats_; }

private:
    GarbageMatteSettings settings_;
    VideoFormat format_;
    std::vector<QuadPlane> planes_;
    cv::Mat matte_;
    std::vector<std::uint8_t> row_open_;  // 1: the row is all screen, run() leaves it alone
    GarbageMatteStats stats_;
};

}  // namespace vset::render
