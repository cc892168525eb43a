// Section 12 of the accuracy table: the live lens's effects on the rendered set. The depth of
// field (`[depth_of_field] levels`, `resolution`): the pass against the same blur computed per
// pixel with each pixel's own Gaussian (render::reference_depth_of_field), and its time per field.
// The lens distortion (`[lens_distortion] map_step`): cast through the panorama's lookup grid
// (render/lens_grid.hpp) against the exact per-pixel inversion, with the time of the background's
// render while zooming and steady; then the remap pass, the fallback for the glTF set: its grid
// against the exact map, the round trip through cv::projectPoints, and the time to rebuild
// (every field of a zoom) and to apply it.
#include <cmath>
#include <limits>
#include <ostream>
#include <string>
#include <vector>

#include <opencv2/calib3d.hpp>

#include "bench/accuracy/report.hpp"
#include "core/video_format.hpp"
#include "render/depth_of_field.hpp"
#include "render/lens_distortion.hpp"
#include "render/panorama.hpp"
#include "sim/look_at.hpp"
#include "tracking/camera.hpp"

namespace vset::bench {

namespace {

// A test card, planar: 8 px checks of 0.1 and 0.9 in R and B (B in opposite phase), a ramp in G;
// the studio panorama is too smooth to show a blur's error.
cv::Mat test_card(const VideoFormat& format) {
    cv::Mat set(format.field_height(), 3 * format.width, CV_32FC1);
    for (int r = 0; r < set.rows; ++r) {
        float* p = set.ptr<float>(r);
        for (int x = 0; x < format.width; ++x) {
            const bool check = ((x / 8) + (r / 8)) % 2 == 0;
            p[x] = check ? 0.9f : 0.1f;
            p[format.width + x] = static_cast<float>(x) / static_cast<float>(format.width);
            p[2 * format.width + x] = check ? 0.1f : 0.9f;
        }
    }
    return set;
}

void depth_of_field_rows(std::ostream& md, const VideoFormat& format) {
    tracking::CameraState camera = sim::look_at({0.0, -3.0, 1.6}, {0.0, 3.0, 1.2}, tracking::deg_to_rad(20.0));
    camera.focus_m = 3.0;
    const cv::Mat set = test_card(format);
    // A synthetic depth plane: a floor from 1.5 m (bottom row) to 30 m at mid-field, the sky (+inf)
    // above, and a desk in focus (3 m) across the middle third of the lower half.
    const int rows = format.field_height();
    cv::Mat depth(rows, format.width, CV_32FC1, cv::Scalar(std::numeric_limits<float>::infinity()));
    for (int r = rows / 2; r < rows; ++r) {
        const double t = static_cast<double>(r - rows / 2) / (rows - 1 - rows / 2);
        depth.row(r).setTo(1.0 / (1.0 / 30.0 + t * (1.0 / 1.5 - 1.0 / 30.0)));
    }
    depth(cv::Rect(format.width / 3, rows / 2, format.width / 3, rows / 4)).setTo(3.0);
    render::DepthOfFieldSettings base;
    base.f_number = 2.0;
    constexpr int kRowStep = 8;
    progress("lens: depth of field reference");
    const cv::Mat reference = render::reference_depth_of_field(base, format, camera, set, depth, kRowStep);
    const render::BlurGeometry g = render::blur_geometry(base, camera, format);
    md << "### Depth of field (`[depth_of_field] levels`, `resolution`)\n\n"
       << "One 1080i59.94 field of a test card (8 px checks of 0.1 and 0.9, a ramp in green) through a 20 deg "
          "lens (27 mm on the 9.59 mm sensor) at f/"
       << fixed(base.f_number, 1)
       << " focused at 3 m, over a synthetic depth plane: sky (+inf) in the upper half, "
          "a floor from 30 m at mid-field to 1.5 m at the bottom, a desk in focus at 3 m in the middle third. "
          "Blur (CoC diameter) from 0 to "
       << fixed(4.0 * std::min(g.cap, g.a), 1) << " px (max_blur_px " << fixed(base.max_blur_px, 0)
       << "). Error: against `render::reference_depth_of_field` (each pixel its own Gaussian, cut at 3 sigma, with "
          "the same depth-edge weights), on every "
       << kRowStep
       << "th field row, all three channels (linear light, 0..1): mean and max absolute difference. Time: the "
          "pass's `run` on the field (sigma plane, levels, gather), median of 30, on the field thread with "
          "OpenCV's pool.\n\n"
       << "| levels | resolution | mean abs error | max abs error | time per field median (ms) | p99 (ms) | notes "
          "|\n"
       << "|---:|---:|---:|---:|---:|---:|---|\n";
    for (const int resolution : {1, 2, 4}) {
        for (const int levels : {1, 2, 3, 4, 8}) {
            render::DepthOfFieldSettings s = base;
            s.levels = levels;
            s.resolution = resolution;
            progress("lens: depth of field, levels " + std::to_string(levels) + ", resolution " +
                     std::to_string(resolution));
            render::DepthOfFieldPass pass(s, format);
            cv::Mat out = set.clone();
            cv::Mat d = depth.clone();
            pass.run(out, d, camera, 0);
            double sum = 0.0, worst = 0.0;
            std::size_t n = 0;
            for (int r = 0; r < rows; r += kRowStep) {
                const float* a = out.ptr<float>(r);
                const float* b = reference.ptr<float>(r);
                for (int x = 0; x < 3 * format.width; ++x) {
                    const double e = std::abs(static_cast<double>(a[x]) - b[x]);
                    sum += e;
                    worst = std::max(worst, e);
                    ++n;
                }
            }
            // The set blurred over and over costs what the set does: the cost follows the depth.
            const Stats t = time_fields([&] { pass.run(out, d, camera, 0); });
            const bool is_default = levels == render::DepthOfFieldSettings{}.levels &&
                                    resolution == render::DepthOfFieldSettings{}.resolution;
            md << "| " << levels << " | 1/" << resolution << " | " << fixed(sum / static_cast<double>(n), 5) << " | "
               << fixed(worst, 3) << " | " << ms(t.median) << " | " << ms(t.p99) << " | "
               << (is_default ? "the default" : "") << " |\n";
        }
    }
    double sharp = 0.0;
    std::size_t n = 0;
    for (int r = 0; r < rows; r += kRowStep) {
        for (int x = 0; x < 3 * format.width; ++x) {
            sharp += std::abs(static_cast<double>(set.at<float>(r, x)) - reference.at<float>(r, x));
            ++n;
        }
    }
    md << "\nFor scale: the sharp set differs from the reference by " << fixed(sharp / static_cast<double>(n), 5)
       << " on average.\n\n";
}

// The distortion in the panorama's lookup grid: each node's ray through the inverse distortion,
// the pixels between nodes interpolated as without it.
template <class SettingsAt>
void grid_distortion_rows(std::ostream& md, const VideoFormat& format, const tracking::CameraState& lens,
                          const SettingsAt& settings_at, const render::LensDistortionPass& exact) {
    progress("lens: distortion in the panorama's grid");
    const tracking::CameraState camera =
        camera_at({0.0, 0.0, 0.0}, 30.0, 4.0, tracking::rad_to_deg(lens.hfov));  // the studio's walls and floor
    const render::Panorama studio = render::make_builtin_panorama(4096);
    md << "### Lens distortion (`[lens_distortion] map_step`) in the background's lookup grid\n\n"
       << "The panorama, the light field and the still image cast the rays of their lookup grid (a node every "
          "`[background] map_step` pixels, the same knob) through the inverse distortion: `cv::undistortPoints` at "
          "the nodes only (a 1080i field at map_step 8: 241 x 69 nodes), rebuilt when the field of view moves, "
          "and nothing per pixel. The lens of the remap rows below (k1 = -0.10, k2 = 0.02, 55 deg), the built-in "
          "studio (4096 px "
          "wide) panned 30 deg, tilted 4 deg, field parity 1. Error: for every pixel, the pinhole point the exact "
          "map (an inversion at every pixel) says it shows against the projection of the direction the panorama "
          "samples there (frame pixels); the panorama's own error without distortion, the same measure against "
          "the pixel centres, for scale. Time: the background's render of the field "
          "(`render_background_planar`, all rows on OpenCV's pool): zooming (the field of view changing every "
          "field: the nodes inverted again), steady, and steady without distortion; median of 30.\n\n"
       << "| map_step | rms error (px) | max error (px) | without distortion: max error (px) | zooming median (ms) | "
          "p99 (ms) | steady median (ms) | p99 (ms) | no distortion median (ms) | notes |\n"
       << "|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|\n";
    for (const int step : {1, 4, 8, 16, 32}) {
        progress("lens: distortion in the grid, map_step " + std::to_string(step));
        render::Panorama plain = studio;
        plain.set_map_step(step);
        render::Panorama p = plain;
        p.set_lens_distortion(settings_at(step));
        const render::LookupError e =
            render::measure_lookup_error(p, camera, format, 1, step, &exact.map_x(1), &exact.map_y(1));
        const render::LookupError own = render::measure_lookup_error(plain, camera, format, 1, step);
        cv::Mat out;
        std::vector<float> scratch;
        int field = 0;
        const Stats zoom = time_fields([&] {
            tracking::CameraState z = camera;
            z.hfov = camera.hfov + tracking::deg_to_rad(0.01 * (++field % 2));
            render::render_background_planar(p, z, format, 1, out, scratch);
        });
        const Stats steady = time_fields([&] { render::render_background_planar(p, camera, format, 1, out, scratch); });
        const Stats none =
            time_fields([&] { render::render_background_planar(plain, camera, format, 1, out, scratch); });
        md << "| " << step << " | " << fixed(e.rms_px, 5) << " | " << fixed(e.max_px, 4) << " | "
           << fixed(own.max_px, 4) << " | " << ms(zoom.median) << " | " << ms(zoom.p99) << " | " << ms(steady.median)
           << " | " << ms(steady.p99) << " | " << ms(none.median) << " | "
           << (step == render::LensDistortionSettings{}.map_step ? "the default" : "") << " |\n";
    }
    md << "\n";
}

void distortion_rows(std::ostream& md, const VideoFormat& format) {
    const double hfov = tracking::deg_to_rad(55.0);
    const double k1 = -0.1, k2 = 0.02;  // a broadcast zoom's wide end: barrel
    tracking::CameraState camera;
    camera.hfov = hfov;
    const auto settings_at = [&](int step) {
        render::LensDistortionSettings s;
        s.points = {render::DistortionPoint{0.0, k1, k2}};
        s.map_step = step;
        return s;
    };
    cv::Mat set(format.field_height(), 3 * format.width, CV_32FC1, cv::Scalar(0.5));
    cv::Mat no_depth;
    // The exact map: one inversion per pixel.
    render::LensDistortionPass exact(settings_at(1), format);
    exact.run(set, no_depth, camera, 1);
    const cv::Mat ex = exact.map_x(1).clone(), ey = exact.map_y(1).clone();
    // Its own round trip: each output pixel's source point distorted by cv::projectPoints.
    const tracking::Intrinsics k =
        tracking::Intrinsics::from_hfov(hfov, format.width, format.height, format.pixel_aspect.value());
    std::vector<cv::Point3d> sources;
    std::vector<cv::Point2d> targets;
    for (int r = 0; r < ex.rows; r += 4) {
        for (int x = 0; x < ex.cols; x += 4) {
            const double u = ex.at<float>(r, x) + 0.5, v = 2.0 * ey.at<float>(r, x) + 1.0 + 0.5;
            sources.emplace_back((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
            targets.emplace_back(x + 0.5, 2.0 * r + 1.0 + 0.5);
        }
    }
    std::vector<cv::Point2d> projected;
    const cv::Matx33d K(k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0);
    cv::projectPoints(sources, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), K, cv::Vec4d(k1, k2, 0, 0), projected);
    double round_trip = 0.0;
    for (std::size_t i = 0; i < projected.size(); ++i) {
        round_trip = std::max(round_trip, cv::norm(projected[i] - targets[i]));
    }
    grid_distortion_rows(md, format, camera, settings_at, exact);
    md << "### Lens distortion as a remap pass (the fallback: the glTF set)\n\n"
       << "One 1080i59.94 field (parity 1) at 55 deg with k1 = " << fixed(k1, 2) << ", k2 = " << fixed(k2, 2)
       << " (barrel: " << exact.pixels_outside()
       << " output pixels, at the corners, show points outside the pinhole render and repeat its edge). The exact "
          "map inverts the distortion at every pixel (`cv::undistortPoints`, at most 100 iterations, to 1e-9 px); its "
          "round trip through `cv::projectPoints` lands within "
       << fixed(round_trip, 5)
       << " px of the output pixel (every 4th pixel and row checked). Error: the map of a grid every map_step "
          "pixels, bilinear between nodes, against the exact map (field pixels: columns, and frame rows). "
          "Rebuild: a zoom, the field of view changing every field (the map for the new hfov, then applied); "
          "apply: a steady lens (cv::remap of R, G, B). Median of 30, field thread with OpenCV's pool.\n\n"
       << "| map_step | mean map error (px) | max map error (px) | rebuild + apply median (ms) | p99 (ms) | apply "
          "median (ms) | p99 (ms) | notes |\n"
       << "|---:|---:|---:|---:|---:|---:|---:|---|\n";
    for (const int step : {1, 4, 8, 16, 32}) {
        progress("lens: distortion, map_step " + std::to_string(step));
        render::LensDistortionPass pass(settings_at(step), format);
        pass.run(set, no_depth, camera, 1);
        double sum = 0.0, worst = 0.0;
        for (int r = 0; r < ex.rows; ++r) {
            for (int x = 0; x < ex.cols; ++x) {
                const double dx = pass.map_x(1).at<float>(r, x) - ex.at<float>(r, x);
                const double dy = 2.0 * (pass.map_y(1).at<float>(r, x) - ey.at<float>(r, x));
                const double e = std::hypot(dx, dy);
                sum += e;
                worst = std::max(worst, e);
            }
        }
        int field = 0;
        const Stats rebuild = time_fields([&] {
            tracking::CameraState zoom = camera;
            zoom.hfov = hfov + tracking::deg_to_rad(0.01 * (++field % 2));
            pass.run(set, no_depth, zoom, 1);
        });
        const Stats apply = time_fields([&] { pass.run(set, no_depth, camera, 1); });
        md << "| " << step << " | " << fixed(sum / static_cast<double>(ex.total()), 5) << " | " << fixed(worst, 4)
           << " | " << ms(rebuild.median) << " | " << ms(rebuild.p99) << " | " << ms(apply.median) << " | "
           << ms(apply.p99) << " | " << (step == render::LensDistortionSettings{}.map_step ? "the default" : "")
           << " |\n";
    }
    md << "\n";
}

}  // namespace

void lens_table(std::ostream& md) {
    const VideoFormat format = *find_format("1080i59.94");
    md << "## 12. The live lens: depth of field and distortion of the set\n\n"
       << "Set passes (render/pipeline.hpp `SetPass`): they work on the whole rendered set of the field before "
          "the key, and a scene that does not list them builds none.\n\n";
    depth_of_field_rows(md, format);
    distortion_rows(md, format);
}

}  // namespace vset::bench
