#include "render/light_field.hpp"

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

// Positions closer than this to the track line (and its height) count as on it.
constexpr double kOnTrackM = 1e-3;
// |horizontal component across the track| / |ray| below this: the ray is parallel to the track.
constexpr double kParallel = 1e-9;

glm::dvec3 horizontal(const glm::dvec3& v) {
    return {v.x, v.y, 0.0};
}

// What is wrong with image i's pose given image 0 and the last one (which fix the track), or "".
std::string pose_problem(const std::vector<LightFieldImage>& images, std::size_t i) {
    const LightFieldImage& im = images[i];
    const glm::dvec3& p = im.pose.position;
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) {
        return "position is not finite";
    }
    if (!(im.hfov > 0.0 && im.hfov < tracking::deg_to_rad(179.0))) {
        return "hfov must be in (0, 179) degrees";
    }
    const glm::dvec3 o = images.front().pose.position;
    const glm::dvec3 along = horizontal(images.back().pose.position - o);
    if (glm::length(along) < kOnTrackM) {
        return "the first and last images are at the same place: the track has no direction";
    }
    const glm::dvec3 t = glm::normalize(along);
    if (std::abs(p.z - o.z) > kOnTrackM) {
        return "is at height " + std::to_string(p.z) + " m, the track at " + std::to_string(o.z) +
               " m (a track is horizontal)";
    }
    const glm::dvec3 rel = horizontal(p - o);
    if (std::abs(rel.x * t.y - rel.y * t.x) > kOnTrackM) {
        return "is off the line from the first image to the last one";
    }
    if (i > 0 && glm::dot(rel, t) <= glm::dot(horizontal(images[i - 1].pose.position - o), t) + kOnTrackM) {
        return "is not past the image before it along the track (images go in track order, 1 mm apart at least)";
    }
    return {};
}

}  // namespace

LightFieldInterpolation light_field_interpolation_from(const std::string& name) {
    if (name == "nearest") {
        return LightFieldInterpolation::nearest;
    }
    if (name == "linear") {
        return LightFieldInterpolation::linear;
    }
    throw std::invalid_argument("light field interpolation must be nearest or linear, got '" + name + "'");
}

LightField::LightField(const std::vector<LightFieldImage>& images, LightFieldInterpolation interpolation, int map_step,
                       double focal_depth_m)
    : interpolation_(interpolation) {
    if (images.size() < 2) {
        throw std::invalid_argument("light field: needs two or more images");
    }
    width_ = images.front().linear_rgb.cols;
    height_ = images.front().linear_rgb.rows;
    if (width_ < 2 || height_ < 2) {
        throw std::invalid_argument("light field: images must be at least 2 x 2 pixels");
    }
    track_origin_ = images.front().pose.position;
    for (std::size_t i = 0; i < images.size(); ++i) {
        const std::string where = "light field image " + std::to_string(i) + ": ";
        if (const std::string problem = pose_problem(images, i); !problem.empty()) {
            throw std::invalid_argument(where + problem);
        }
        if (images[i].linear_rgb.cols != width_ || images[i].linear_rgb.rows != height_) {
            throw std::invalid_argument(where + "is " + std::to_string(images[i].linear_rgb.cols) + " x " +
                                        std::to_string(images[i].linear_rgb.rows) + ", the first image " +
                                        std::to_string(width_) + " x " + std::to_string(height_));
        }
    }
    track_dir_ = glm::normalize(horizontal(images.back().pose.position - track_origin_));
    first_k_ = tracking::Intrinsics::from_hfov(images.front().hfov, width_, height_);
    const glm::dmat3 first_rot = glm::mat3_cast(glm::normalize(images.front().pose.orientation));
    first_to_camera_ = glm::transpose(first_rot);
    const glm::dvec3 across(-track_dir_.y, track_dir_.x, 0.0);
    front_ = glm::dot(first_rot[1], across) < 0.0 ? -across : across;
    for (std::size_t i = 0; i < images.size(); ++i) {
        const LightFieldImage& im = images[i];
        Slot slot;
        try {
            slot.texture = padded_rgba16(im.linear_rgb, "the image");
        } catch (const std::invalid_argument& e) {
            throw std::invalid_argument("light field image " + std::to_string(i) + ": " + e.what());
        }
        slot.s = glm::dot(horizontal(im.pose.position - track_origin_), track_dir_);
        const glm::dmat3 rot = glm::mat3_cast(glm::normalize(im.pose.orientation));
        const glm::dmat3 to_pixels =
            pixel_matrix(tracking::Intrinsics::from_hfov(im.hfov, width_, height_)) * glm::transpose(rot);
        slot.from_first = glm::mat3(to_pixels * first_rot);
        slot.offset = glm::vec3(to_pixels * (im.pose.position - track_origin_));
        // Same orientation and lens as the first image up to float noise.
        slot.same_as_first = std::abs(glm::dot(glm::normalize(im.pose.orientation),
                                               glm::normalize(images.front().pose.orientation))) > 1.0 - 1e-12 &&
                             std::abs(im.hfov - images.front().hfov) < 1e-12;
        all_same_ = all_same_ && slot.same_as_first;
        slot.texels = slot.texture.ptr<std::uint16_t>(0);
        slot.step = slot.texture.step1();
        slots_.push_back(std::move(slot));
    }
    set_map_step(map_step);
    set_focal_depth(focal_depth_m);
}

LightField LightField::from_index(const std::string& path, LightFieldInterpolation interpolation, int map_step,
                                  double focal_depth_m) {
    const auto doc = config::Document::parse_file(path);
    config::Table root = doc->root();
    Transfer transfer = Transfer::srgb;
    if (auto lf = root.table("light_field")) {
        transfer = lf->choice("transfer", "srgb", {"srgb", "bt709"}) == "bt709" ? Transfer::bt709 : Transfer::srgb;
        lf->finish();
    }
    std::vector<config::Table> tables = root.tables("image");
    if (tables.size() < 2) {
        root.fail("image", "a light field needs two or more [[image]] tables");
    }
    const std::string base = std::filesystem::path(path).parent_path().string();
    std::vector<LightFieldImage> images;
    for (config::Table& t : tables) {
        LightFieldImage im;
        const std::string file = t.require_string("file");
        if (!t.has("position")) {
            t.fail("position", "is required: [x, y, z] in metres");
        }
        const auto p = t.triple("position", {0.0, 0.0, 0.0}, -1e4, 1e4);
        im.pose.position = {p[0], p[1], p[2]};
        const double pan = t.number("pan", 0.0, -360.0, 360.0);
        const double tilt = t.number("tilt", 0.0, -90.0, 90.0);
        const double roll = t.number("roll", 0.0, -180.0, 180.0);
        im.pose.orientation = tracking::orientation_from_ptr(
            {tracking::deg_to_rad(pan), tracking::deg_to_rad(tilt), tracking::deg_to_rad(roll)});
        im.hfov = tracking::deg_to_rad(t.require_number("hfov", 1.0, 179.0));
        t.finish();
        cv::Mat bgr;
        try {
            bgr = read_image_bgr8(std::filesystem::path(file).is_absolute()
                                      ? file
                                      : (std::filesystem::path(base) / file).lexically_normal().string(),
                                  "light field");
        } catch (const std::runtime_error& e) {
            t.fail("file", e.what());
        }
        if (!images.empty() &&
            (bgr.cols != images.front().linear_rgb.cols || bgr.rows != images.front().linear_rgb.rows)) {
            t.fail("file", "is " + std::to_string(bgr.cols) + " x " + std::to_string(bgr.rows) + ", the first image " +
                               std::to_string(images.front().linear_rgb.cols) + " x " +
                               std::to_string(images.front().linear_rgb.rows) + " (all images must be the same size)");
        }
        im.linear_rgb = linear_rgb16_from_bgr8(bgr, transfer);
        images.push_back(std::move(im));
    }
    for (std::size_t i = 0; i < images.size(); ++i) {
        if (const std::string problem = pose_problem(images, i); !problem.empty()) {
            tables[i].fail(problem.rfind("hfov", 0) == 0 ? "hfov" : "position", problem);
        }
    }
    root.finish();
    return LightField(images, interpolation, map_step, focal_depth_m);
}

void LightField::set_map_step(int step) {
    if (step < 1 || step > 64) {
        throw std::invalid_argument("light field: map_step must be in 1..64");
    }
    map_step_ = step;
}

void LightField::set_focal_depth(double metres) {
    if (!(metres == 0.0 || (metres >= 0.1 && metres <= 1000.0))) {
        throw std::invalid_argument("light field: focal depth must be 0 (infinity) or 0.1 .. 1000 m");
    }
    focal_depth_m_ = metres;
    point_weight_ = metres > 0.0 ? 1.f : 0.f;
}

std::size_t LightField::bytes() const {
    std::size_t n = 0;
    for (const Slot& s : slots_) {
        n += s.texture.total() * s.texture.elemSize();
    }
    return n;
}

double LightField::image_index_of(const glm::dvec3& origin, const glm::dvec3& direction, bool* clamped,
                                  bool* parallel) const {
    // Horizontal crossing of the ray's line with the track line o + s t: with n across the track,
    // origin + lambda d meets it where lambda (d . n) = (o - origin) . n.
    const glm::dvec3 n(-track_dir_.y, track_dir_.x, 0.0);
    const double dn = glm::dot(direction, n);
    double s = glm::dot(horizontal(origin - track_origin_), track_dir_);
    const bool is_parallel = !(std::abs(dn) > kParallel * glm::length(direction));
    if (!is_parallel) {
        s += glm::dot(track_origin_ - origin, n) / dn * glm::dot(direction, track_dir_);
    }
    if (parallel != nullptr) {
        *parallel = is_parallel;
    }
    const double s_first = slots_.front().s;
    const double s_last = slots_.back().s;
    if (clamped != nullptr) {
        *clamped = !(s >= s_first && s <= s_last);  // NaN (a zero direction) too
    }
    if (!(s > s_first)) {
        return 0.0;
    }
    if (!(s < s_last)) {
        return static_cast<double>(slots_.size() - 1);
    }
    const auto it =
        std::upper_bound(slots_.begin(), slots_.end(), s, [](double v, const Slot& slot) { return v < slot.s; });
    const auto k = static_cast<std::size_t>(it - slots_.begin()) - 1;
    return static_cast<double>(k) + (s - slots_[k].s) / (slots_[k + 1].s - slots_[k].s);
}

void LightField::prepare(const tracking::CameraState& camera, const VideoFormat& format, int parity) {
    const FieldLens l = field_lens(camera, format, parity, "light field render");
    const glm::dvec3& p = camera.pose.position;
    const glm::dquat& q = camera.pose.orientation;
    // A non-finite pose would reach the texture lookup as a NaN coordinate.
    if (!std::isfinite(p.x + p.y + p.z) || !std::isfinite(q.w + q.x + q.y + q.z) || glm::length(q) < 1e-9) {
        throw std::invalid_argument("light field render: the camera pose is not finite");
    }
    const int step = map_step_;
    const glm::dmat3 rot = glm::mat3_cast(glm::normalize(camera.pose.orientation));
    grid_cols_ = (l.width - 1 + step - 1) / step + 1;
    grid_rows_ = (l.rows - 1 + step - 1) / step + 1;
    grid_step_ = step;
    field_width_ = l.width;
    const std::size_t n = static_cast<std::size_t>(grid_cols_) * static_cast<std::size_t>(grid_rows_);
    if (grid_f_.size() != n) {
        grid_f_.resize(n);
        grid_x_.resize(n);
        grid_y_.resize(n);
        grid_z_.resize(n);
    }
    const bool raster = raster_grid();
    const glm::dvec3& eye = camera.pose.position;
    // How far in front of the focal plane the camera is (negative: behind it, the usual case).
    const double eye_depth = glm::dot(horizontal(eye - track_origin_), front_) - focal_depth_m_;
    // Far outside the first image, node coordinates are held to a band around it so the
    // interpolation between nodes stays finite; the pixels clamp to its edge anyway.
    const double x_lo = -static_cast<double>(width_);
    const double x_hi = 2.0 * width_;
    const double y_lo = -static_cast<double>(height_);
    const double y_hi = 2.0 * height_;
    if (row_clamped_.size() != static_cast<std::size_t>(grid_rows_)) {
        row_clamped_.resize(static_cast<std::size_t>(grid_rows_));
        row_parallel_.resize(static_cast<std::size_t>(grid_rows_));
    }
    prepare_grid_nodes(l, camera.hfov, step, grid_cols_, grid_rows_);
    vset::parallel_for(cv::Range(0, grid_rows_), [&](const cv::Range& range) {
        for (int i = range.start; i < range.end; ++i) {
            const std::size_t at = static_cast<std::size_t>(i) * static_cast<std::size_t>(grid_cols_);
            int clamped_here = 0;
            int parallel_here = 0;
            for (int j = 0; j < grid_cols_; ++j) {
                const glm::dvec2 ray = grid_node(l, step, i, j);
                const glm::dvec3 d = rot[0] * ray.x + rot[1] + rot[2] * ray.y;
                bool clamped = false;
                bool parallel = false;
                grid_f_[at + static_cast<std::size_t>(j)] =
                    static_cast<float>(image_index_of(camera.pose.position, d, &clamped, &parallel));
                clamped_here += clamped ? 1 : 0;
                parallel_here += parallel ? 1 : 0;
                const std::size_t node = at + static_cast<std::size_t>(j);
                if (!raster) {
                    // The ray's point on the focal plane, relative to image 0; a ray that does not
                    // reach the plane (or no plane) keeps its direction, as seen from far away.
                    glm::dvec3 c = first_to_camera_ * d;
                    const double toward = glm::dot(d, front_);
                    if (focal_depth_m_ > 0.0 && toward > 0.0 && eye_depth < 0.0) {
                        c = first_to_camera_ * (eye - track_origin_ + (-eye_depth / toward) * d);
                    } else if (focal_depth_m_ > 0.0) {
                        c *= 1e4 / glm::length(c);
                    }
                    grid_x_[node] = static_cast<float>(c.x);
                    grid_y_[node] = static_cast<float>(c.y);
                    grid_z_[node] = static_cast<float>(c.z);
                    continue;
                }
                const glm::dvec3 c = first_to_camera_ * d;
                // Behind the first image: toward its edge in the direction's sideways sense.
                const double y = std::max(c.y, 1e-6 * glm::length(c));
                grid_x_[node] = static_cast<float>(std::clamp(first_k_.cx + first_k_.fx * c.x / y - 0.5, x_lo, x_hi));
                grid_y_[node] = static_cast<float>(std::clamp(first_k_.cy - first_k_.fy * c.z / y - 0.5, y_lo, y_hi));
            }
            row_clamped_[static_cast<std::size_t>(i)] = clamped_here;
            row_parallel_[static_cast<std::size_t>(i)] = parallel_here;
        }
    });
    stats_ = {static_cast<int>(n), 0, 0};
    for (std::size_t i = 0; i < row_clamped_.size(); ++i) {
        stats_.clamped += row_clamped_[i];
        stats_.parallel += row_parallel_[i];
    }
    ++counts_.fields;
    counts_.clamped += stats_.clamped > 0 ? 1 : 0;
    counts_.parallel += stats_.parallel > 0 ? 1 : 0;
}

std::string LightField::status() const {
    char last[32];
    std::snprintf(last, sizeof last, "%.1f", 100.0 * stats_.clamped / std::max(1, stats_.nodes));
    return "light field: " + std::to_string(counts_.clamped) + " of " + std::to_string(counts_.fields) +
           " fields reached past the track's ends (last field " + last + " % of rays), " +
           std::to_string(counts_.parallel) + " had rays parallel to the track" +
           (lens_status().empty() ? "" : "; " + lens_status());
}

cv::v_float32x4 LightField::sample(int i, float cx, float cy, float cz) const {
    const Slot& slot = slots_[static_cast<std::size_t>(i)];
    // A point is seen from this image's position (weight 1), a direction from anywhere (0).
    const glm::vec3 p = slot.from_first * glm::vec3(cx, cy, cz) - point_weight_ * slot.offset;
    float x = 0.f;
    float y = 0.f;
    if (p.z > 0.f) {
        const float inv = 1.f / p.z;
        x = p.x * inv - 0.5f;
        y = p.y * inv - 0.5f;
    } else {  // behind this image: its far edge
        x = p.x > 0.f ? static_cast<float>(width_) : -1.f;
        y = p.y > 0.f ? static_cast<float>(height_) : -1.f;
    }
    x = std::clamp(x, 0.f, static_cast<float>(width_ - 1));
    y = std::clamp(y, 0.f, static_cast<float>(height_ - 1));
    return bilinear_rgba16(slot.texels, slot.step, x, y);
}

void LightField::render_row(int row, float* __restrict r, float* __restrict g, float* __restrict b,
                            float* scratch) const {
    const int width = field_width_;
    const int step = grid_step_;
    float* __restrict fs = scratch;
    float* __restrict xs = scratch + width;
    float* __restrict ys = scratch + 2 * width;
    float* __restrict zs = scratch + 3 * width;
    const bool raster = raster_grid();
    // The row's values between its grid nodes, linearly (as the panorama's lookup, without a seam).
    const GridRows around = grid_rows_around(row, step, grid_rows_);
    grid_row_values(grid_f_.data(), grid_cols_, around, step, width, fs);
    grid_row_values(grid_x_.data(), grid_cols_, around, step, width, xs);
    grid_row_values(grid_y_.data(), grid_cols_, around, step, width, ys);
    if (!raster) {  // the raster grid's lookups read x and y only
        grid_row_values(grid_z_.data(), grid_cols_, around, step, width, zs);
    }
    const int last = static_cast<int>(slots_.size()) - 1;
    if (raster) {
        // One raster for every image: clamp the coordinates once, four at a time.
        const cv::v_float32x4 zero = cv::v_setzero_f32();
        const cv::v_float32x4 x_max = cv::v_setall_f32(static_cast<float>(width_ - 1));
        const cv::v_float32x4 y_max = cv::v_setall_f32(static_cast<float>(height_ - 1));
        const cv::v_float32x4 f_max = cv::v_setall_f32(static_cast<float>(last));
        int c = 0;
        for (; c + 4 <= width; c += 4) {
            cv::v_store(xs + c, cv::v_min(x_max, cv::v_max(zero, cv::v_load(xs + c))));
            cv::v_store(ys + c, cv::v_min(y_max, cv::v_max(zero, cv::v_load(ys + c))));
            cv::v_store(fs + c, cv::v_min(f_max, cv::v_max(zero, cv::v_load(fs + c))));
        }
        for (; c < width; ++c) {
            xs[c] = std::clamp(xs[c], 0.f, static_cast<float>(width_ - 1));
            ys[c] = std::clamp(ys[c], 0.f, static_cast<float>(height_ - 1));
            fs[c] = std::clamp(fs[c], 0.f, static_cast<float>(last));
        }
    }
    const auto at = [&](int image, int c) __attribute__((always_inline)) {
        if (raster) {
            const Slot& slot = slots_[static_cast<std::size_t>(image)];
            return bilinear_rgba16(slot.texels, slot.step, xs[c], ys[c]);
        }
        return sample(image, xs[c], ys[c], zs[c]);
    };
    const auto pixel = [&](int c) __attribute__((always_inline)) {
        const float f = std::clamp(fs[c], 0.f, static_cast<float>(last));
        if (interpolation_ == LightFieldInterpolation::nearest) {
            return at(static_cast<int>(f + 0.5f), c);
        }
        const int i0 = std::min(static_cast<int>(f), last);
        const float w = f - static_cast<float>(i0);
        const cv::v_float32x4 a = at(i0, c);
        if (w <= 0.f) {
            return a;
        }
        return cv::v_fma(at(std::min(i0 + 1, last), c) - a, cv::v_setall_f32(w), a);
    };
    store_planar_row(width, pixel, r, g, b);
}

void LightField::render_planar(const tracking::CameraState& camera, const VideoFormat& format, int parity,
                               cv::Mat& out) {
    render_background_planar(*this, camera, format, parity, out, band_scratch_);
}

void write_light_field_index(const std::string& path, const std::vector<LightFieldIndexEntry>& entries,
                             Transfer transfer) {
    std::ofstream f(path);
    f << std::setprecision(10);
    f << "# A linear-track light field (render/light_field.hpp): images in track order, poses in the\n"
         "# world of tracking/camera.hpp (metres, degrees).\n"
      << "[light_field]\ntransfer = \"" << (transfer == Transfer::bt709 ? "bt709" : "srgb") << "\"\n";
    for (const LightFieldIndexEntry& e : entries) {
        const tracking::PanTiltRoll a = tracking::ptr_from_orientation(e.pose.orientation);
        f << "\n[[image]]\nfile = \"" << e.file << "\"\nposition = [" << e.pose.position.x << ", " << e.pose.position.y
          << ", " << e.pose.position.z << "]\npan = " << tracking::rad_to_deg(a.pan)
          << "\ntilt = " << tracking::rad_to_deg(a.tilt) << "\nroll = " << tracking::rad_to_deg(a.roll)
          << "\nhfov = " << tracking::rad_to_deg(e.hfov) << "\n";
    }
    if (!f) {
        throw std::runtime_error("light field: cannot write index '" + path + "'");
    }
}

}  // namespace vset::render
