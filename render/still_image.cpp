#include "render/still_image.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <stdexcept>

#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>
#include <glm/matrix.hpp>

#include "config/reader.hpp"
#include "core/parallel.hpp"
#include "render/texture16.hpp"

namespace vset::render {

namespace {

constexpr double kMaxHfovDeg = 179.0;
// The tracked camera this close to the depth plane sees it edge-on: every ray shows the border.
constexpr double kOnPlaneM = 1e-9;

const char* pose_problem(const tracking::Pose& pose, double hfov) {
    const glm::dvec3& p = pose.position;
    const glm::dquat& q = pose.orientation;
    if (!std::isfinite(p.x + p.y + p.z)) {
        return "position is not finite";
    }
    if (!std::isfinite(q.w + q.x + q.y + q.z) || glm::length(q) < 1e-9) {
        return "orientation is not finite";
    }
    if (!(hfov > 0.0 && hfov < tracking::deg_to_rad(kMaxHfovDeg))) {
        return "hfov must be in (0, 179) degrees";
    }
    return nullptr;
}

}  // namespace

StillImage::StillImage(const StillPhoto& photo, int map_step, double depth_m, const glm::vec3& border)
    : pose_(photo.pose), hfov_(photo.hfov), border_(border) {
    if (photo.linear_rgb.empty()) {
        throw std::invalid_argument("still image: the photo is empty");
    }
    if (const char* problem = pose_problem(photo.pose, photo.hfov)) {
        throw std::invalid_argument(std::string("still image: capture camera ") + problem);
    }
    if (!std::isfinite(border.r + border.g + border.b)) {
        throw std::invalid_argument("still image: the border colour is not finite");
    }
    width_ = photo.linear_rgb.cols;
    height_ = photo.linear_rgb.rows;
    texture_ = padded_rgba16(photo.linear_rgb, "still image: the photo");
    texels_ = texture_.ptr<std::uint16_t>(0);
    step_ = texture_.step1();
    pose_.orientation = glm::normalize(pose_.orientation);
    to_pixels_ = pixel_matrix(tracking::Intrinsics::from_hfov(hfov_, width_, height_)) *
                 glm::transpose(glm::dmat3(glm::mat3_cast(pose_.orientation)));
    set_map_step(map_step);
    set_depth(depth_m);
}

StillIndex StillImage::read_index(const std::string& path) {
    const auto doc = config::Document::parse_file(path);
    config::Table root = doc->root();
    auto t = root.table("still");
    if (!t) {
        root.fail("still", "is required: the photo's file and its capture camera");
    }
    StillIndex index;
    const std::string file = t->require_string("file");
    index.transfer = t->choice("transfer", "srgb", {"srgb", "bt709"}) == "bt709" ? Transfer::bt709 : Transfer::srgb;
    if (!t->has("position")) {
        t->fail("position", "is required: [x, y, z] in metres");
    }
    const auto p = t->triple("position", {0.0, 0.0, 0.0}, -1e4, 1e4);
    index.photo.pose.position = {p[0], p[1], p[2]};
    const double pan = t->number("pan", 0.0, -360.0, 360.0);
    const double tilt = t->number("tilt", 0.0, -90.0, 90.0);
    const double roll = t->number("roll", 0.0, -180.0, 180.0);
    index.photo.pose.orientation = tracking::orientation_from_ptr(
        {tracking::deg_to_rad(pan), tracking::deg_to_rad(tilt), tracking::deg_to_rad(roll)});
    const double hfov_deg = t->require_number("hfov", 0.0, kMaxHfovDeg);
    if (!(hfov_deg > 0.0 && hfov_deg < kMaxHfovDeg)) {
        t->fail("hfov", "must be in (0, 179) degrees");
    }
    index.photo.hfov = tracking::deg_to_rad(hfov_deg);
    t->finish();
    const std::string base = std::filesystem::path(path).parent_path().string();
    index.file = std::filesystem::path(file).is_absolute()
                     ? file
                     : (std::filesystem::path(base) / file).lexically_normal().string();
    try {
        index.photo.linear_rgb = linear_rgb16_from_bgr8(read_image_bgr8(index.file, "still image"), index.transfer);
    } catch (const std::runtime_error& e) {
        t->fail("file", e.what());
    }
    root.finish();
    return index;
}

StillImage StillImage::from_index(const std::string& path, int map_step, double depth_m, const glm::vec3& border) {
    return StillImage(read_index(path).photo, map_step, depth_m, border);
}

void StillImage::set_map_step(int step) {
    if (step < 1 || step > 64) {
        throw std::invalid_argument("still image: map_step must be in 1..64");
    }
    map_step_ = step;
}

void StillImage::set_depth(double metres) {
    if (!(metres == 0.0 || (metres >= 0.1 && metres <= 1000.0))) {
        throw std::invalid_argument("still image: depth_m must be 0 (infinity) or 0.1 .. 1000 m");
    }
    depth_m_ = metres;
}

glm::dmat3 StillImage::ray_map(const glm::dvec3& eye) const {
    if (depth_m_ == 0.0) {
        return to_pixels_;
    }
    // In the capture camera's axes the ray e' + t d' meets y' = D at P' = e' + t d' with
    // t = (D - e'_y) / d'_y, so P' d'_y = e' d'_y + (D - e'_y) d': linear in d'. Its third
    // homogeneous pixel coordinate is D d'_y; times the sign of (D - e'_y) it is > 0 exactly
    // where t > 0 (the plane in front of the tracked camera).
    const glm::dmat3 to_capture = glm::transpose(glm::dmat3(glm::mat3_cast(pose_.orientation)));
    const glm::dvec3 e = to_capture * (eye - pose_.position);
    const double s = depth_m_ - e.y;
    if (!(std::abs(s) > kOnPlaneM)) {
        return glm::dmat3(0.0);
    }
    // e' y'^T + s I, column-major: column 1 gains e'.
    glm::dmat3 a(s);
    a[1] += e;
    const double sign = s > 0.0 ? 1.0 : -1.0;
    return sign * pixel_matrix(tracking::Intrinsics::from_hfov(hfov_, width_, height_)) * a * to_capture;
}

std::optional<glm::dvec2> StillImage::texel_of(const glm::dvec3& origin, const glm::dvec3& direction) const {
    const glm::dvec3 h = ray_map(origin) * direction;
    if (!(h.z > 0.0)) {
        return std::nullopt;
    }
    const double u = h.x / h.z - 0.5;
    const double v = h.y / h.z - 0.5;
    if (!(u >= -0.5 && u <= width_ - 0.5 && v >= -0.5 && v <= height_ - 0.5)) {
        return std::nullopt;
    }
    return glm::dvec2(u, v);
}

void StillImage::prepare(const tracking::CameraState& camera, const VideoFormat& format, int parity) {
    const FieldLens l = field_lens(camera, format, parity, "still image render");
    if (const char* problem = pose_problem(camera.pose, hfov_)) {
        throw std::invalid_argument(std::string("still image render: the camera's ") + problem);
    }
    const int step = map_step_;
    const glm::dmat3 rot = glm::mat3_cast(glm::normalize(camera.pose.orientation));
    const glm::dmat3 map = ray_map(camera.pose.position);
    grid_cols_ = (l.width - 1 + step - 1) / step + 1;
    grid_rows_ = (l.rows - 1 + step - 1) / step + 1;
    grid_step_ = step;
    field_width_ = l.width;
    const std::size_t n = static_cast<std::size_t>(grid_cols_) * static_cast<std::size_t>(grid_rows_);
    if (grid_x_.size() != n) {
        grid_x_.resize(n);
        grid_y_.resize(n);
        grid_w_.resize(n);
    }
    if (row_border_.size() != static_cast<std::size_t>(grid_rows_)) {
        row_border_.resize(static_cast<std::size_t>(grid_rows_));
        row_nodes_.resize(static_cast<std::size_t>(grid_rows_));
    }
    // Homogeneous coordinates keep float precision best at a common scale near 1.
    const double scale = 1.0 / std::max(1e-300, std::abs(map[1][2]) + std::abs(map[0][2]) + std::abs(map[2][2]));
    prepare_grid_nodes(l, camera.hfov, step, grid_cols_, grid_rows_);
    vset::parallel_for(cv::Range(0, grid_rows_), [&](const cv::Range& range) {
        for (int i = range.start; i < range.end; ++i) {
            const std::size_t at = static_cast<std::size_t>(i) * static_cast<std::size_t>(grid_cols_);
            int border_here = 0;
            int inside_here = 0;
            for (int j = 0; j < grid_cols_; ++j) {
                const glm::dvec2 c = grid_node(l, step, i, j);
                const glm::dvec3 h = scale * (map * (rot[0] * c.x + rot[1] + rot[2] * c.y));
                grid_x_[at + static_cast<std::size_t>(j)] = static_cast<float>(h.x);
                grid_y_[at + static_cast<std::size_t>(j)] = static_cast<float>(h.y);
                grid_w_[at + static_cast<std::size_t>(j)] = static_cast<float>(h.z);
                // Counted only where the node is a pixel of the field (the last ones may lie past it).
                if (j * step < l.width && i * step < l.rows) {
                    const double u = h.x / h.z;
                    const double v = h.y / h.z;
                    border_here += h.z > 0.0 && u >= 0.0 && u <= width_ && v >= 0.0 && v <= height_ ? 0 : 1;
                    ++inside_here;
                }
            }
            row_border_[static_cast<std::size_t>(i)] = border_here;
            row_nodes_[static_cast<std::size_t>(i)] = inside_here;
        }
    });
    stats_ = {0, 0};
    for (std::size_t i = 0; i < row_border_.size(); ++i) {
        stats_.nodes += row_nodes_[i];
        stats_.border += row_border_[i];
    }
    ++fields_;
    fields_with_border_ += stats_.border > 0 ? 1 : 0;
}

std::string StillImage::status() const {
    char last[32];
    std::snprintf(last, sizeof last, "%.1f", 100.0 * stats_.border / std::max(1, stats_.nodes));
    return "still image: " + std::to_string(fields_with_border_) + " of " + std::to_string(fields_) +
           " fields showed the border (last field " + last + " % of the picture)" +
           (lens_status().empty() ? "" : "; " + lens_status());
}

void StillImage::render_row(int row, float* __restrict r, float* __restrict g, float* __restrict b,
                            float* scratch) const {
    const int width = field_width_;
    float* __restrict xs = scratch;
    float* __restrict ys = scratch + width;
    float* __restrict ws = scratch + 2 * width;
    const GridRows around = grid_rows_around(row, grid_step_, grid_rows_);
    grid_row_values(grid_x_.data(), grid_cols_, around, grid_step_, width, xs);
    grid_row_values(grid_y_.data(), grid_cols_, around, grid_step_, width, ys);
    grid_row_values(grid_w_.data(), grid_cols_, around, grid_step_, width, ws);
    // The division and the photo test four pixels at a time; a pixel outside the photo gets x = -1
    // (inside ones are clamped to [0, W - 1]). Written so that NaN (0 / 0: a ray parallel to the
    // plane) fails every test and shows the border too.
    const cv::v_float32x4 zero = cv::v_setzero_f32();
    const cv::v_float32x4 half = cv::v_setall_f32(0.5f);
    const cv::v_float32x4 w_f = cv::v_setall_f32(static_cast<float>(width_));
    const cv::v_float32x4 h_f = cv::v_setall_f32(static_cast<float>(height_));
    const cv::v_float32x4 x_max = cv::v_setall_f32(static_cast<float>(width_ - 1));
    const cv::v_float32x4 y_max = cv::v_setall_f32(static_cast<float>(height_ - 1));
    const cv::v_float32x4 outside = cv::v_setall_f32(-1.f);
    int c = 0;
    for (; c + 4 <= width; c += 4) {
        const cv::v_float32x4 w = cv::v_load(ws + c);
        const cv::v_float32x4 u = cv::v_load(xs + c) / w;  // pixel centres at +0.5
        const cv::v_float32x4 v = cv::v_load(ys + c) / w;
        const cv::v_float32x4 in = (w > zero) & (u >= zero) & (u <= w_f) & (v >= zero) & (v <= h_f);
        cv::v_store(xs + c, cv::v_select(in, cv::v_min(x_max, cv::v_max(zero, u - half)), outside));
        cv::v_store(ys + c, cv::v_min(y_max, cv::v_max(zero, v - half)));
    }
    for (; c < width; ++c) {
        const float w = ws[c];
        const float u = xs[c] / w;
        const float v = ys[c] / w;
        const bool in =
            w > 0.f && u >= 0.f && u <= static_cast<float>(width_) && v >= 0.f && v <= static_cast<float>(height_);
        xs[c] = in ? std::clamp(u - 0.5f, 0.f, static_cast<float>(width_ - 1)) : -1.f;
        ys[c] = in ? std::clamp(v - 0.5f, 0.f, static_cast<float>(height_ - 1)) : 0.f;
    }
    const cv::v_float32x4 border(border_.r, border_.g, border_.b, 0.f);
    const auto pixel = [&](int i) __attribute__((always_inline)) {
        return xs[i] < 0.f ? border : bilinear_rgba16(texels_, step_, xs[i], ys[i]);
    };
    store_planar_row(width, pixel, r, g, b);
}

void StillImage::render_planar(const tracking::CameraState& camera, const VideoFormat& format, int parity,
                               cv::Mat& out) {
    render_background_planar(*this, camera, format, parity, out, band_scratch_);
}

void write_still_index(const std::string& path, const std::string& file, const tracking::Pose& pose, double hfov,
                       Transfer transfer) {
    std::ofstream f(path);
    f << std::setprecision(10);
    const tracking::PanTiltRoll a = tracking::ptr_from_orientation(pose.orientation);
    f << "# A still image and its capture camera (render/still_image.hpp), in the world of\n"
         "# tracking/camera.hpp (metres, degrees).\n"
      << "[still]\nfile = \"" << file << "\"\ntransfer = \"" << (transfer == Transfer::bt709 ? "bt709" : "srgb")
      << "\"\nposition = [" << pose.position.x << ", " << pose.position.y << ", " << pose.position.z
      << "]\npan = " << tracking::rad_to_deg(a.pan) << "\ntilt = " << tracking::rad_to_deg(a.tilt)
      << "\nroll = " << tracking::rad_to_deg(a.roll) << "\nhfov = " << tracking::rad_to_deg(hfov) << "\n";
    if (!f) {
        throw std::runtime_error("still image: cannot write index '" + path + "'");
    }
}

}  // namespace vset::render
