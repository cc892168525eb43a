// Section 11 of the accuracy table: the single still image background against a direct render of
// the scene it was photographed from (sim/synthetic_set.hpp), by how far the camera moves from the
// capture position, the depth plane (`depth_m`, 0: at infinity) and the lookup grid (`map_step`),
// with the time per 1080i field.
#include <ostream>
#include <string>
#include <vector>

#include "bench/accuracy/report.hpp"
#include "core/video_format.hpp"
#include "render/still_image.hpp"
#include "sim/synthetic_set.hpp"
#include "tracking/camera.hpp"

namespace vset::bench {

namespace {

constexpr int kTimedFields = 20;

struct View {
    const char* name;
    double moved_m;
    double turned_deg;
    tracking::CameraState camera;
};

}  // namespace

void still_table(std::ostream& md) {
    const VideoFormat format = *find_format("1080i59.94");
    const sim::SyntheticSet set;
    sim::StillCapture capture;  // at (0, 0, 1.6)
    capture.tilt_deg = -5.0;
    capture.hfov_deg = 90.0;
    capture.width = 1920;
    capture.height = 1080;
    progress("still: capturing the photo");
    render::StillPhoto photo;
    photo.pose = capture.pose();
    photo.hfov = tracking::deg_to_rad(capture.hfov_deg);
    photo.linear_rgb = set.render_image(photo.pose, photo.hfov, capture.width, capture.height);
    photo.linear_rgb.convertTo(photo.linear_rgb, CV_16UC3, 65535.0);  // what the still holds
    const glm::dvec3 at = capture.position;
    const std::vector<View> views = {
        {"at the capture point, turned", 0.0, 13.0, camera_at(at, 12.0, -10.0, 50.0)},
        {"0.1 m aside", 0.1, 0.0, camera_at(at + glm::dvec3(0.1, 0.0, 0.0), 0.0, -5.0, 50.0)},
        {"0.3 m aside", 0.3, 0.0, camera_at(at + glm::dvec3(0.3, 0.0, 0.0), 0.0, -5.0, 50.0)},
        {"1 m aside, turned back", 1.0, 10.0, camera_at(at + glm::dvec3(1.0, 0.0, 0.0), -10.0, -5.0, 50.0)},
        {"1 m forward", 1.0, 0.0, camera_at(at + glm::dvec3(0.0, 1.0, 0.0), 0.0, -5.0, 50.0)},
        {"0.3 m up", 0.3, 0.0, camera_at(at + glm::dvec3(0.0, 0.0, 0.3), 0.0, -5.0, 50.0)},
        {"at the capture point, turned past the photo's edge", 0.0, 40.0, camera_at(at, 40.0, -5.0, 50.0)},
    };
    std::vector<cv::Mat> truths;
    for (const View& v : views) {
        progress(std::string("still: direct render, ") + v.name);
        truths.emplace_back();
        set.render_planar(v.camera, format, 0, truths.back());
    }

    md << "## 11. Single still image background (`[background] type = \"still\"`: `depth_m`, `map_step`)\n\n"
       << "One photograph of the synthetic set (as section 9: boxes 2 to 4 m away, the pillar 4.6 m, the back "
          "wall 7 m) from (0, 0, 1.6) m looking along +Y, tilted 5 deg down, "
       << capture.width << " x " << capture.height << " pixels of " << fixed(capture.hfov_deg, 0)
       << " deg, held as 16-bit linear RGBA. The tracked camera's rays meet a plane facing the capture camera at "
          "`depth_m` (0: at infinity, a pure rotation and zoom) and are looked up there. Error: PSNR (dB, after the "
          "BT.709 OETF, peak 1) of one 1080i59.94 field (top, 50 deg) against the direct ray-cast render of the "
          "same camera; pixels showing the border (black) count against it. Border: the share of lookup-grid "
          "nodes outside the photo. Time: `StillImage::render_planar` of one field (prepare + every row, "
          "OpenCV's pool), median and p99 of "
       << kTimedFields
       << ". The map is one homography per field interpolated in homogeneous coordinates, so `map_step` changes "
          "only how many nodes are computed, not the picture; a camera away from the capture point sees the "
          "parallax a single photograph cannot give, least at the depth of the plane.\n\n"
       << "| camera | moved (m) | turned (deg) | depth_m | map_step | PSNR (dB) | border | median (ms) | p99 (ms) | "
          "notes |\n"
       << "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|\n";
    const auto row = [&](std::size_t view, double depth, int step) {
        progress(std::string("still: ") + views[view].name + ", depth " + fixed(depth, 1) + ", map_step " +
                 std::to_string(step));
        render::StillImage still(photo, step, depth);
        cv::Mat out;
        still.render_planar(views[view].camera, format, 0, out);
        const double psnr = sim::psnr_709(out, truths[view]);
        const render::StillStats stats = still.last_stats();
        const Stats t = time_calls(kTimedFields, [&] { still.render_planar(views[view].camera, format, 0, out); });
        md << "| " << views[view].name << " | " << fixed(views[view].moved_m, 1) << " | "
           << fixed(views[view].turned_deg, 0) << " | " << fixed(depth, 1) << " | " << step << " | " << fixed(psnr, 2)
           << " | " << fixed(100.0 * stats.border / std::max(1, stats.nodes), 1) << " % | " << ms(t.median) << " | "
           << ms(t.p99) << " | " << (depth == 0.0 && step == 8 ? "the defaults" : "") << " |\n";
    };
    for (std::size_t v = 0; v < views.size(); ++v) {
        for (const double depth : {0.0, 3.5, 7.0}) {
            row(v, depth, 8);
        }
    }
    for (const int step : {1, 4, 16, 32, 64}) {
        row(2, 3.5, step);
    }
    row(views.size() - 1, 0.0, 1);
    md << "\n";
}

}  // namespace vset::bench
