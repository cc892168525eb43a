#include "render/background.hpp"

#include <algorithm>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>

#include <opencv2/imgproc.hpp>

#include "core/parallel.hpp"
#include "render/panorama.hpp"

namespace vset::render {

namespace {
// More bands than cores keeps the load balanced when one core is busy with something else.
constexpr int kBands = 16;
}  // namespace

void Background::depth_row(int, int width, float* depth) const {
    std::fill(depth, depth + width, std::numeric_limits<float>::infinity());
}

void render_background_planar(Background& background, const tracking::CameraState& camera, const VideoFormat& format,
                              int parity, cv::Mat& out, std::vector<float>& scratch, cv::Mat* depth) {
    background.prepare(camera, format, parity);
    const int width = format.width;
    const int rows = format.field_height();
    out.create(rows, 3 * width, CV_32FC1);
    const auto w = static_cast<std::size_t>(width);
    const std::size_t per_band = background.scratch_floats(width);
    if (scratch.size() < per_band * kBands) {
        scratch.resize(per_band * kBands);
    }
    if (depth != nullptr) {
        depth->create(rows, width, CV_32FC1);
    }
    vset::parallel_for(cv::Range(0, kBands), [&](const cv::Range& bands) {
        for (int band = bands.start; band < bands.end; ++band) {
            float* s = scratch.data() + per_band * static_cast<std::size_t>(band);
            for (int r = rows * band / kBands; r < rows * (band + 1) / kBands; ++r) {
                float* o = out.ptr<float>(r);
                background.render_row(r, o, o + w, o + 2 * w, s);
                if (depth != nullptr) {
                    background.depth_row(r, width, depth->ptr<float>(r));
                }
            }
        }
    });
}

void Background::set_column_step(int step) {
    if (step != 1) {
        throw std::invalid_argument("background \"" + std::string(name()) +
                                    "\": column_step must be 1 (only the panorama samples every other column)");
    }
}

void Background::set_lens_distortion(const LensDistortionSettings& settings) {
    if (!takes_lens_distortion()) {
        throw std::logic_error(std::string(name()) + ": the background cannot take the lens distortion");
    }
    distortion_.emplace(settings);
}

cv::Mat padded_rgba16(const cv::Mat& linear_rgb, const char* what) {
    cv::Mat rgba;
    cv::cvtColor(linear_rgb16_of(linear_rgb, what), rgba, cv::COLOR_RGB2RGBA);
    cv::Mat padded;
    cv::copyMakeBorder(rgba, padded, 0, 1, 0, 1, cv::BORDER_REPLICATE);
    return padded;
}

FieldLens field_lens(const tracking::CameraState& camera, const VideoFormat& format, int parity, const char* who) {
    if (format.width <= 0 || format.height <= 0) {
        throw std::invalid_argument(std::string(who) + ": empty video format");
    }
    if (!(camera.hfov > 0.0 && camera.hfov < std::numbers::pi)) {
        throw std::invalid_argument(std::string(who) + ": hfov must be in (0, 180) degrees");
    }
    FieldLens l;
    l.k = tracking::Intrinsics::from_hfov(camera.hfov, format.width, format.height, format.pixel_aspect.value());
    l.interlaced = format.interlaced();
    l.parity = l.interlaced ? (parity != 0 ? 1 : 0) : 0;
    l.width = format.width;
    l.rows = format.field_height();
    return l;
}

}  // namespace vset::render
