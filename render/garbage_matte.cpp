#include "render/garbage_matte.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <limits>
#include <span>
#include <stdexcept>

#include <glm/geometric.hpp>
#include <opencv2/imgproc.hpp>

#include "core/parallel.hpp"
#include "render/quad_raster.hpp"
#include "render/video_polygon.hpp"

namespace vset::render {

namespace {

constexpr double kNearClipM = 0.01;

}  // namespace

cv::Mat reference_screen_coverage(const GarbageMatteSettings& settings, const VideoFormat& format,
                                  const tracking::CameraState& camera, int parity, int rays) {
    const tracking::Intrinsics k = intrinsics_of(camera, format);
    const FieldLines lines = field_lines(format, parity);
    cv::Mat out(format.field_height(), format.width, CV_32FC1);
    const float share = 1.f / static_cast<float>(rays * rays);
    vset::parallel_for(cv::Range(0, out.rows), [&](const cv::Range& range) {
        for (int r = range.start; r < range.end; ++r) {
            for (int x = 0; x < out.cols; ++x) {
                int in = 0;
                for (int j = 0; j < rays; ++j) {
                    for (int i = 0; i < rays; ++i) {
                        const double u = x + (i + 0.5) / rays;
                        const double v = lines.a * (r + (j + 0.5) / rays) + lines.b;
                        const glm::dvec3 d = tracking::ray_direction(k, camera.pose.orientation, u, v);
                        bool any = false;
                        for (const ScreenQuad& q : settings.screens) {
                            any = any || ray_meets_quad(camera.pose.position, d, q) > 0.0;
                        }
                        in += any ? 1 : 0;
                    }
                }
                out.at<float>(r, x) = static_cast<float>(in) * share;
            }
        }
    });
    return out;
}

GarbageMattePass::GarbageMattePass(const GarbageMatteSettings& settings, const VideoFormat& format)
    : settings_(settings), format_(format) {
    if (format.width <= 0 || format.field_height() <= 0) {
        throw std::invalid_argument("garbage_matte: format " + format.name + " has no raster");
    }
    if (settings.screens.empty()) {
        throw std::invalid_argument("garbage_matte: no screen given");
    }
    if (!(settings.feather_px >= 0.0 && settings.feather_px <= kMaxGarbageFeatherPx)) {
        throw std::invalid_argument("garbage_matte: feather_px must be in 0..32");
    }
    for (const ScreenQuad& q : settings.screens) {
        if (const char* problem = screen_problem(q)) {
            throw std::invalid_argument(std::string("garbage_matte: screen: ") + problem);
        }
        planes_.push_back(quad_plane(q));
    }
    matte_.create(format.field_height(), format.width, CV_8UC1);
    matte_.setTo(255);
    row_open_.assign(static_cast<std::size_t>(format.field_height()), 1);
}

std::string GarbageMattePass::describe() const {
    char buf[96];
    std::snprintf(buf, sizeof buf, "%zu screen quad(s), feather %.1f px", planes_.size(), settings_.feather_px);
    return buf;
}

void GarbageMattePass::begin_field(const tracking::CameraState& camera, int parity, const PreviousField&) {
    ++stats_.fields;
    if (!camera_usable(camera)) {
        // No pinhole, no screen to place: keep what the keyer keyed rather than cut it all.
        ++stats_.unusable_camera;
        fill_rows(matte_, std::uint8_t{255});
        std::fill(row_open_.begin(), row_open_.end(), std::uint8_t{1});
        return;
    }
    const tracking::Intrinsics k = intrinsics_of(camera, format_);
    const FieldLines lines = field_lines(format_, parity);
    fill_rows(matte_, std::uint8_t{0});
    for (const QuadPlane& plane : planes_) {
        const cv::Matx33d to_frame = plane_to_frame(k, camera.pose, plane.origin, plane.axis_a, plane.axis_b);
        std::array<cv::Point2d, 8> pts;
        const int n = quad_in_field(to_frame, plane, lines, kNearClipM, pts);
        // The clipped screen stays convex: a convex quad cut by a plane, mapped by a homography
        // with every vertex in front of the camera.
        for_each_convex_span(std::span<const cv::Point2d>(pts.data(), static_cast<std::size_t>(std::max(n, 0))),
                             matte_.rows, matte_.cols, [&](int r, int c0, int c1) {
                                 std::memset(matte_.ptr<std::uint8_t>(r) + c0, 255, static_cast<std::size_t>(c1 - c0));
                             });
    }
    if (settings_.feather_px > 0.0) {
        // Frame pixels across, field rows down (a field row is lines.a frame rows).
        cv::GaussianBlur(matte_, matte_, cv::Size(0, 0), settings_.feather_px, settings_.feather_px / lines.a,
                         cv::BORDER_REPLICATE);
    }
    bool all = true;
    for (int r = 0; r < matte_.rows; ++r) {
        // Stops at the first pixel off the screen: a row with studio in it costs a few bytes.
        const std::uint8_t* m = matte_.ptr<std::uint8_t>(r);
        const bool open = std::all_of(m, m + matte_.cols, [](std::uint8_t v) { return v == 255; });
        row_open_[static_cast<std::size_t>(r)] = open ? 1 : 0;
        all = all && open;
    }
    stats_.all_screen += all ? 1 : 0;
}

void GarbageMattePass::run(const KeyedRow& row) const {
    if (row.row < 0 || row.row >= matte_.rows || row_open_[static_cast<std::size_t>(row.row)] != 0) {
        return;
    }
    // No screen, no shadow on it either.
    scale_by_matte(row, matte_.ptr<std::uint8_t>(row.row), std::min(row.width, matte_.cols));
}

std::string GarbageMattePass::status() const {
    return pass_status(name(), stats_.fields, stats_.fields - stats_.unusable_camera - stats_.all_screen, "cut",
                       {{"all on the screen", stats_.all_screen}, {"unusable camera", stats_.unusable_camera}});
}

}  // namespace vset::render
