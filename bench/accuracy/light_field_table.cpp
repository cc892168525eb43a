// Section 9 of the accuracy table: the linear-track light field background against a direct render
// of the scene it was captured from (sim/synthetic_set.hpp), by the number of images, the
// interpolation across the track and the lookup grid (`map_step`), with the time per 1080i field
// and the memory the images hold.
#include <cmath>
#include <ostream>
#include <string>
#include <vector>

#include "bench/accuracy/report.hpp"
#include "core/video_format.hpp"
#include "render/light_field.hpp"
#include "sim/synthetic_set.hpp"
#include "tracking/camera.hpp"

namespace vset::bench {

namespace {

constexpr int kTimedFields = 20;
// Captures of 2^k + 1 images along one track share their positions: every 2^j-th of the densest.
constexpr int kDensest = 129;

struct View {
    const char* name;
    tracking::CameraState camera;
};

}  // namespace

void light_field_table(std::ostream& md) {
    const VideoFormat format = *find_format("1080i59.94");
    const sim::SyntheticSet set;
    sim::LightFieldCapture capture;  // the default track: x from -2 to 2 m at y = 0, z = 1.6, 100 deg
    capture.images = kDensest;
    progress("light field: capturing " + std::to_string(kDensest) + " images");
    std::vector<render::LightFieldImage> densest = sim::capture_light_field_images(set, capture);
    for (auto& im : densest) {
        im.linear_rgb.convertTo(im.linear_rgb, CV_16UC3, 65535.0);  // what the light field holds
    }
    const std::vector<View> views = {
        {"on the track, between images", camera_at({0.3, 0.0, 1.6}, -10.0, -3.0, 50.0)},
        {"1 m behind the track", camera_at({0.3, -1.0, 1.6}, 5.0, 0.0, 50.0)},
        {"beside the track's end", camera_at({2.3, -0.6, 1.6}, -30.0, 0.0, 50.0)},
    };
    std::vector<cv::Mat> truths;
    for (const View& v : views) {
        progress(std::string("light field: direct render, ") + v.name);
        truths.emplace_back();
        set.render_planar(v.camera, format, 0, truths.back());
    }

    md << "## 9. Light field background (`[background] type = \"light_field\"`: images, `interpolation`, "
          "`map_step`, `focal_depth_m`)\n\n"
       << "The synthetic set (`sim::SyntheticSet`: a textured room with two boxes and a pillar 2 to 7 m from the "
          "track) captured along x from -2 to 2 m at y = 0, z = 1.6 m, looking along +Y, "
       << capture.width << " x " << capture.height << " images of " << fixed(capture.hfov_deg, 0)
       << " deg, held as 16-bit linear RGBA (no 8-bit round trip: `vset-sim capture-light-field` writes 8-bit "
          "sRGB PNGs). Captures of 2^k + 1 images share their positions. Error: PSNR (dB, after the BT.709 OETF, "
          "peak 1) of one 1080i59.94 field (top, 50 deg) against the direct ray-cast render of the same camera. "
          "Clamped: the share of lookup-grid nodes whose ray meets the track line beyond its ends. Time: "
          "`LightField::render_planar` of one field (prepare + every row, OpenCV's pool), median and p99 of "
       << kTimedFields
       << " after one untimed. MB: the images' data. Off the track a ray meets the track line at another height "
          "than the images' (the linear track's vertical approximation), an error more images do not remove; a "
          "focal plane (`focal_depth_m`, 0: at infinity, the plain directional lookup) removes it for scenery at "
          "its depth (the boxes stand 2 to 4 m from the track, the pillar 4.6 m, the back wall 7 m).\n\n"
       << "| camera | images | interpolation | map_step | focal depth (m) | PSNR (dB) | clamped | median (ms) | p99 "
          "(ms) | MB held | notes |\n"
       << "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---|\n";
    const auto row = [&](std::size_t view, int images, render::LightFieldInterpolation interp, int step,
                         double focal_depth) {
        std::vector<render::LightFieldImage> subset;
        const int stride = (kDensest - 1) / (images - 1);
        for (int i = 0; i < kDensest; i += stride) {
            subset.push_back(densest[static_cast<std::size_t>(i)]);
        }
        const bool linear = interp == render::LightFieldInterpolation::linear;
        progress(std::string("light field: ") + views[view].name + ", " + std::to_string(images) + " images, " +
                 (linear ? "linear" : "nearest") + ", map_step " + std::to_string(step) + ", focal depth " +
                 fixed(focal_depth, 1));
        render::LightField lf(subset, interp, step, focal_depth);
        cv::Mat out;
        lf.render_planar(views[view].camera, format, 0, out);
        const double psnr = sim::psnr_709(out, truths[view]);
        const render::LightFieldStats stats = lf.last_stats();
        const Stats t = time_calls(kTimedFields, [&] { lf.render_planar(views[view].camera, format, 0, out); });
        const bool is_default = linear && step == 8 && focal_depth == 0.0;
        md << "| " << views[view].name << " | " << images << " | " << (linear ? "linear" : "nearest") << " | " << step
           << " | " << fixed(focal_depth, 1) << " | " << fixed(psnr, 2) << " | "
           << fixed(100.0 * stats.clamped / std::max(1, stats.nodes), 1) << " % | " << ms(t.median) << " | "
           << ms(t.p99) << " | " << fixed(static_cast<double>(lf.bytes()) / 1e6, 0) << " | "
           << (is_default ? "the defaults" : "") << " |\n";
    };
    for (std::size_t v = 0; v < views.size(); ++v) {
        for (const int images : {9, 17, 33, 65, 129}) {
            for (const auto interp :
                 {render::LightFieldInterpolation::nearest, render::LightFieldInterpolation::linear}) {
                row(v, images, interp, 8, 0.0);
            }
        }
    }
    for (std::size_t v = 0; v < 2; ++v) {
        for (const int step : {1, 4, 16, 32}) {
            row(v, 33, render::LightFieldInterpolation::linear, step, 0.0);
        }
    }
    for (std::size_t v = 0; v < views.size(); ++v) {
        for (const int images : {33, 129}) {
            for (const double depth : {2.5, 4.0, 7.0}) {
                row(v, images, render::LightFieldInterpolation::linear, 8, depth);
            }
        }
    }
    row(1, 33, render::LightFieldInterpolation::linear, 1, 4.0);
    md << "\n";
}

}  // namespace vset::bench
