// Per-field compositor: panorama background for the field's camera and parity, linear key of
// the live field, premultiplied "over" in linear light, encode back to 4:2:2.
#pragma once

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "core/image.hpp"
#include "core/row_codec.hpp"
#include "core/video_format.hpp"
#include "render/keyer.hpp"
#include "render/panorama.hpp"
#include "render/settings.hpp"
#include "tracking/camera.hpp"

namespace vset::render {

struct StageTimes {
    std::int64_t background_ns = 0;     // panorama render
    std::int64_t key_composite_ns = 0;  // decode, key, over, encode
};

class FieldCompositor {
public:
    // Builds (or loads) the background; throws on a bad image or setting.
    FieldCompositor(const RenderSettings& settings, const VideoFormat& format);
    // Same, with an already built background (tests, tools, shared panoramas).
    FieldCompositor(const RenderSettings& settings, const VideoFormat& format, Panorama background);

    // `live.image` must be format.width x format.field_height(). Writes `out` (same index,
    // parity, interlacing and capture instant as `live`; image allocated only on first use or a
    // size change) and `matte` (CV_8UC1 field raster, 255 = opaque talent). Out-of-range parity
    // values are treated as 1; progressive formats always render parity 0.
    void process(const VideoField& live, const tracking::CameraState& camera, VideoField& out, cv::Mat& matte);
    StageTimes last_times() const { return times_; }

    // Last rendered background, row-planar (see Panorama::render_planar).
    const cv::Mat& background() const { return background_; }
    Panorama& panorama() { return panorama_; }
    const LinearKeyer& keyer() const { return keyer_; }
    const VideoFormat& format() const { return format_; }

private:
    VideoFormat format_;
    Panorama panorama_;
    LinearKeyer keyer_;
    RowCodec codec_;
    cv::Mat background_;
    std::vector<float> scratch_;  // per band: live R, G, B and out R, G, B rows, encode scratch
    std::size_t band_floats_ = 0;
    StageTimes times_;
};

}  // namespace vset::render
