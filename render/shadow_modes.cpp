#include "render/shadow_modes.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <stdexcept>

#include <glm/geometric.hpp>
#include <opencv2/imgcodecs.hpp>

#include "config/reader.hpp"
#include "render/shadow_settings.hpp"

namespace vset::render {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
// The still darker than this (linear luminance) says nothing about a shadow.
constexpr double kBlack = 1e-4;

cv::Mat luminance(const cv::Mat& linear_rgb) {
    cv::Mat f;
    if (linear_rgb.type() == CV_16UC3) {
        linear_rgb.convertTo(f, CV_32FC3, 1.0 / 65535.0);
    } else {
        f = linear_rgb;
    }
    cv::Mat y;
    cv::transform(f, y, cv::Matx13f(0.2126f, 0.7152f, 0.0722f));  // BT.709, R G B order
    return y;
}

}  // namespace

double cylinder_hit(const TestCylinder& c, const glm::dvec3& o, const glm::dvec3& d) {
    double best = kInf;
    // The side: |(o + t d - base)_xy| = r with 0 <= z <= height.
    const double px = o.x - c.base.x;
    const double py = o.y - c.base.y;
    const double a = d.x * d.x + d.y * d.y;
    if (a > 0.0) {
        const double b = px * d.x + py * d.y;
        const double disc = b * b - a * (px * px + py * py - c.radius_m * c.radius_m);
        if (disc >= 0.0) {
            const double root = std::sqrt(disc);
            for (const double t : {(-b - root) / a, (-b + root) / a}) {
                const double z = o.z + t * d.z;
                if (t > 0.0 && z >= 0.0 && z <= c.height_m) {
                    best = std::min(best, t);
                    break;
                }
            }
        }
    }
    // The top.
    if (d.z != 0.0) {
        const double t = (c.height_m - o.z) / d.z;
        const double x = px + t * d.x;
        const double y = py + t * d.y;
        if (t > 0.0 && x * x + y * y <= c.radius_m * c.radius_m) {
            best = std::min(best, t);
        }
    }
    return best;
}

ShadowModeEstimate estimate_shadow_mode(const cv::Mat& still, const cv::Mat& with_object, const tracking::Pose& camera,
                                        double hfov, const TestCylinder& cylinder, double threshold, int min_pixels) {
    if (still.empty() || with_object.empty()) {
        throw std::invalid_argument("shadow modes: an image is empty");
    }
    if (still.size() != with_object.size()) {
        throw std::invalid_argument("shadow modes: the still is " + std::to_string(still.cols) + " x " +
                                    std::to_string(still.rows) + ", the image with the test object " +
                                    std::to_string(with_object.cols) + " x " + std::to_string(with_object.rows) +
                                    " (both must be taken with the same camera)");
    }
    for (const cv::Mat* m : {&still, &with_object}) {
        if (m->type() != CV_16UC3 && m->type() != CV_32FC3) {
            throw std::invalid_argument("shadow modes: images must be CV_16UC3 or CV_32FC3 linear RGB");
        }
    }
    if (!(cylinder.radius_m > 0.0 && cylinder.height_m > 0.0 && std::isfinite(cylinder.base.x + cylinder.base.y))) {
        throw std::invalid_argument("shadow modes: the test cylinder needs a finite base, radius > 0 and height > 0");
    }
    if (!(threshold > 0.0 && threshold < 1.0)) {
        throw std::invalid_argument("shadow modes: threshold must be in (0, 1)");
    }
    const int w = still.cols;
    const int h = still.rows;
    const tracking::Intrinsics k = tracking::Intrinsics::from_hfov(hfov, w, h);
    const cv::Mat y0 = luminance(still);
    const cv::Mat y1 = luminance(with_object);
    ShadowModeEstimate e;
    e.attenuation.create(h, w, CV_32FC1);
    struct FloorPoint {
        glm::dvec2 p;
        double darkening;
    };
    std::vector<FloorPoint> floor;
    double darkening_sum = 0.0;
    for (int r = 0; r < h; ++r) {
        for (int c = 0; c < w; ++c) {
            const glm::dvec3 d = tracking::ray_direction(k, camera.orientation, c + 0.5, r + 0.5);
            float& a = e.attenuation.at<float>(r, c);
            a = 1.f;
            const double floor_t = d.z < 0.0 ? -camera.position.z / d.z : kInf;
            if (cylinder_hit(cylinder, camera.position, d) < floor_t) {
                continue;  // the test object itself
            }
            const double base = y0.at<float>(r, c);
            if (!(base > kBlack)) {
                continue;
            }
            a = static_cast<float>(std::clamp(y1.at<float>(r, c) / base, 0.0, 1.0));
            const double darkening = 1.0 - a;
            if (!(darkening > threshold)) {
                continue;
            }
            ++e.shadowed_pixels;
            darkening_sum += darkening;
            e.clipped = e.clipped || r == 0 || c == 0 || r == h - 1 || c == w - 1;
            if (std::isfinite(floor_t)) {
                const glm::dvec3 p = camera.position + floor_t * d;
                floor.push_back({{p.x, p.y}, darkening});
            }
        }
    }
    if (e.shadowed_pixels < min_pixels) {
        e.problem = "no shadow visible: " + std::to_string(e.shadowed_pixels) + " pixels darkened by more than " +
                    std::to_string(threshold) + " (at least " + std::to_string(min_pixels) + " wanted)";
        return e;
    }
    e.strength = darkening_sum / e.shadowed_pixels;
    double weight = 0.0;
    glm::dvec2 sum(0.0);
    for (const FloorPoint& f : floor) {
        sum += f.darkening * f.p;
        weight += f.darkening;
    }
    const glm::dvec2 from_base = weight > 0.0 ? sum / weight - cylinder.base : glm::dvec2(0.0);
    if (!(glm::length(from_base) > 0.25 * cylinder.radius_m)) {
        // Straight overhead (or nothing on the floor): no direction to speak of.
        e.problem = "no shadow direction: the shadow's centroid on the floor is at the test object's base";
        return e;
    }
    e.visible = true;
    e.centroid = cylinder.base + from_base;
    e.direction = glm::normalize(from_base);
    double far = 0.0;
    for (const FloorPoint& f : floor) {
        far = std::max(far, glm::dot(f.p - cylinder.base, e.direction));
    }
    e.length_m = std::max(far - cylinder.radius_m, 0.5 * cylinder.radius_m);
    e.elevation = std::atan2(cylinder.height_m, e.length_m);
    e.light_direction = {e.direction.x * std::cos(e.elevation), e.direction.y * std::cos(e.elevation),
                         -std::sin(e.elevation)};
    return e;
}

std::vector<ShadowModeEstimate> estimate_shadow_modes(const std::string& index_path,
                                                      const std::vector<std::string>& images,
                                                      const TestCylinder& cylinder, const std::string& modes_path,
                                                      double threshold) {
    const StillIndex index = StillImage::read_index(index_path);
    std::vector<ShadowModeEstimate> estimates;
    std::vector<std::string> attenuation_files;
    for (std::size_t i = 0; i < images.size(); ++i) {
        const cv::Mat with = linear_rgb16_from_bgr8(read_image_bgr8(images[i], "shadow modes"), index.transfer);
        try {
            estimates.push_back(estimate_shadow_mode(index.photo.linear_rgb, with, index.photo.pose, index.photo.hfov,
                                                     cylinder, threshold));
        } catch (const std::invalid_argument& e) {
            throw std::runtime_error("shadow modes: image '" + images[i] + "' against the still '" + index.file +
                                     "': " + e.what());
        }
        char name[48];
        std::snprintf(name, sizeof name, "attenuation_%03zu.png", i);
        attenuation_files.emplace_back(name);
    }
    write_shadow_modes(modes_path, estimates, attenuation_files);
    return estimates;
}

void write_shadow_modes(const std::string& path, const std::vector<ShadowModeEstimate>& estimates,
                        const std::vector<std::string>& attenuation_files) {
    if (!attenuation_files.empty() && attenuation_files.size() != estimates.size()) {
        throw std::invalid_argument("shadow modes: one attenuation file per estimate, or none");
    }
    const std::filesystem::path dir = std::filesystem::path(path).parent_path();
    if (!dir.empty()) {
        std::filesystem::create_directories(dir);
    }
    std::ofstream f(path);
    f << std::setprecision(8);
    f << "# Shadow modes (render/shadow_modes.hpp): each an equivalent directional light and the share of\n"
         "# the light its shadow removes, estimated from a still with and without a test object.\n";
    for (std::size_t i = 0; i < estimates.size(); ++i) {
        const ShadowModeEstimate& e = estimates[i];
        if (!attenuation_files.empty() && !e.attenuation.empty()) {
            cv::Mat grey;
            e.attenuation.convertTo(grey, CV_16UC1, 65535.0);
            const std::string file = (dir / attenuation_files[i]).string();
            if (!cv::imwrite(file, grey)) {
                throw std::runtime_error("shadow modes: cannot write '" + file + "'");
            }
        }
        if (!e.visible) {
            f << "\n# mode " << i << " left out: " << e.problem << "\n";
            continue;
        }
        f << "\n[[mode]]\n# " << e.shadowed_pixels << " pixels, " << tracking::rad_to_deg(e.elevation)
          << " deg above the floor" << (e.clipped ? ", cut by the photo's edge (the elevation is a bound)" : "")
          << "\nlight_direction = [" << e.light_direction.x << ", " << e.light_direction.y << ", "
          << e.light_direction.z << "]\nstrength = " << e.strength << "\n";
        if (!attenuation_files.empty()) {
            f << "attenuation = \"" << attenuation_files[i] << "\"\n";
        }
    }
    if (!f) {
        throw std::runtime_error("shadow modes: cannot write '" + path + "'");
    }
}

std::vector<ShadowModeLight> read_shadow_modes(const std::string& path) {
    const auto doc = config::Document::parse_file(path);
    config::Table root = doc->root();
    std::vector<config::Table> tables = root.tables("mode");
    if (tables.empty()) {
        root.fail("mode", "a modes file needs one or more [[mode]] tables (no shadow was visible in any?)");
    }
    const std::filesystem::path dir = std::filesystem::path(path).parent_path();
    std::vector<ShadowModeLight> modes;
    for (config::Table& t : tables) {
        ShadowModeLight m;
        const std::vector<double> d = t.numbers("light_direction", 3, 3, -1e6, 1e6);
        m.light_direction = {d[0], d[1], d[2]};
        if (const char* problem = light_direction_problem(m.light_direction)) {
            t.fail("light_direction", problem);
        }
        m.strength = t.require_number("strength", 0.0, 1.0);
        const std::string file = t.string("attenuation", "");
        if (!file.empty()) {
            m.attenuation = std::filesystem::path(file).is_absolute() ? file : (dir / file).lexically_normal().string();
            if (!std::filesystem::is_regular_file(m.attenuation)) {
                t.fail("attenuation", "no file '" + m.attenuation + "'");
            }
        }
        t.finish();
        modes.push_back(std::move(m));
    }
    root.finish();
    return modes;
}

}  // namespace vset::render
