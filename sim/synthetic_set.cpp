#include "sim/synthetic_set.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <numbers>
#include <stdexcept>

#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>
#include <glm/mat3x3.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "config/reader.hpp"
#include "core/colour.hpp"
#include "core/parallel.hpp"
#include "render/background.hpp"
#include "render/shadow_settings.hpp"

namespace vset::sim {

namespace {

constexpr double kTwoPi = 2.0 * std::numbers::pi;

struct Box {
    glm::dvec3 lo;
    glm::dvec3 hi;
    glm::vec3 colour;
};

const glm::dvec3 kRoomLo{-5.0, -3.0, 0.0};
const glm::dvec3 kRoomHi{5.0, 7.0, 3.5};
// Two boxes on the floor and a pillar, at different depths in front of the back wall.
const std::array<Box, 3> kBoxes = {{
    {{-1.6, 2.0, 0.0}, {-0.6, 3.0, 1.0}, {0.55f, 0.22f, 0.08f}},
    {{0.6, 3.2, 0.0}, {1.6, 4.0, 1.8}, {0.12f, 0.35f, 0.45f}},
    {{-0.25, 4.6, 0.0}, {0.25, 5.1, 3.5}, {0.5f, 0.5f, 0.45f}},
}};

double smoothstep(double e0, double e1, double x) {
    const double t = std::clamp((x - e0) / (e1 - e0), 0.0, 1.0);
    return t * t * (3.0 - 2.0 * t);
}

// A checker of `period` metres with soft edges (no aliasing at the sampling of a pixel centre).
double checker(double u, double v, double period) {
    return smoothstep(-0.6, 0.6, std::sin(std::numbers::pi * u / period) * std::sin(std::numbers::pi * v / period));
}

glm::vec3 mix(const glm::vec3& a, const glm::vec3& b, double t) {
    return a + static_cast<float>(t) * (b - a);
}

// Surface texture at point p on the room's side `axis` (0 x, 1 y, 2 z), `high` the side at the
// upper bound.
glm::vec3 room_texture(int axis, bool high, const glm::dvec3& p) {
    if (axis == 2 && !high) {  // floor: tiles with a fine grain
        const glm::vec3 c = mix({0.07f, 0.06f, 0.05f}, {0.36f, 0.30f, 0.24f}, checker(p.x, p.y, 0.5));
        return c * static_cast<float>(1.0 + 0.12 * std::sin(kTwoPi * (p.x + 0.3 * p.y) / 0.3));
    }
    if (axis == 2) {  // ceiling: dim, with light panels
        const double panel = smoothstep(0.7, 0.95, std::abs(std::sin(kTwoPi * p.x / 2.0))) *
                             smoothstep(0.7, 0.95, std::abs(std::sin(kTwoPi * p.y / 2.0)));
        return mix({0.03f, 0.03f, 0.035f}, {0.85f, 0.82f, 0.75f}, panel);
    }
    if (axis == 1 && high) {  // back wall: coloured bands, a sinusoidal relief and a dot grid
        static constexpr std::array<glm::vec3, 5> bands = {{{0.10f, 0.15f, 0.32f},
                                                            {0.34f, 0.15f, 0.05f},
                                                            {0.05f, 0.22f, 0.20f},
                                                            {0.30f, 0.25f, 0.10f},
                                                            {0.20f, 0.08f, 0.25f}}};
        const double at = std::max(0.0, (p.x + 5.0) / 0.8);
        const auto band = static_cast<std::size_t>(at);
        // A soft step into the next band.
        glm::vec3 c = mix(bands[band % 5], bands[(band + 1) % 5], smoothstep(0.85, 1.0, at - std::floor(at)));
        c *= static_cast<float>(1.0 + 0.25 * std::sin(kTwoPi * p.z / 0.6));
        const double dx = std::remainder(p.x, 0.5);
        const double dz = std::remainder(p.z, 0.5);
        const double dot = 1.0 - smoothstep(0.04, 0.1, std::hypot(dx, dz));
        return mix(c, {0.8f, 0.8f, 0.75f}, dot);
    }
    if (axis == 1) {  // front wall, behind the track: plain grey stripes
        return mix({0.12f, 0.12f, 0.12f}, {0.25f, 0.25f, 0.25f}, checker(p.x, p.z, 0.6));
    }
    // Side walls: a blue-teal checker with diagonal stripes.
    const glm::vec3 c = mix(high ? glm::vec3{0.05f, 0.10f, 0.30f} : glm::vec3{0.04f, 0.24f, 0.20f},
                            {0.25f, 0.25f, 0.28f}, checker(p.y, p.z, 0.4));
    return c * static_cast<float>(1.0 + 0.2 * std::sin(kTwoPi * (p.y + p.z) / 0.4));
}

glm::vec3 box_texture(const Box& box, int axis, const glm::dvec3& p) {
    const double u = axis == 0 ? p.y : p.x;
    const double v = axis == 2 ? p.y : p.z;
    const float shade = axis == 2 ? 1.0f : (axis == 0 ? 0.75f : 0.9f);
    return shade * mix(box.colour, 0.35f * box.colour, checker(u, v, 0.25));
}

}  // namespace

glm::vec3 SyntheticSet::radiance(const glm::dvec3& o, const glm::dvec3& d) const {
    return radiance(o, d, nullptr);
}

glm::vec3 SyntheticSet::radiance(const glm::dvec3& o, const glm::dvec3& d, const TestObjectLight* object) const {
    constexpr double kInf = std::numeric_limits<double>::infinity();
    // Where the ray leaves the room.
    double t_best = kInf;
    int axis = 2;
    bool high = false;
    for (int a = 0; a < 3; ++a) {
        if (d[a] != 0.0) {
            const double t = ((d[a] > 0.0 ? kRoomHi[a] : kRoomLo[a]) - o[a]) / d[a];
            if (t < t_best) {
                t_best = t;
                axis = a;
                high = d[a] > 0.0;
            }
        }
    }
    if (!(t_best < kInf)) {
        return {0.f, 0.f, 0.f};  // a zero direction
    }
    const Box* hit = nullptr;
    int hit_axis = 0;
    for (const Box& box : kBoxes) {
        double t_in = -kInf;
        double t_out = kInf;
        int in_axis = 0;
        bool miss = false;
        for (int a = 0; a < 3 && !miss; ++a) {
            if (d[a] == 0.0) {
                miss = o[a] < box.lo[a] || o[a] > box.hi[a];
                continue;
            }
            double t0 = (box.lo[a] - o[a]) / d[a];
            double t1 = (box.hi[a] - o[a]) / d[a];
            if (t0 > t1) {
                std::swap(t0, t1);
            }
            if (t0 > t_in) {
                t_in = t0;
                in_axis = a;
            }
            t_out = std::min(t_out, t1);
        }
        if (!miss && t_in > 0.0 && t_in <= t_out && t_in < t_best) {
            t_best = t_in;
            hit = &box;
            hit_axis = in_axis;
        }
    }
    if (object != nullptr && render::cylinder_hit(object->cylinder, o, d) < t_best) {
        return object->colour;
    }
    const glm::dvec3 p = o + t_best * d;
    const glm::vec3 c = hit != nullptr ? box_texture(*hit, hit_axis, p) : room_texture(axis, high, p);
    // In the object's shadow: the path back toward the light meets it (just off the surface).
    if (object != nullptr && std::isfinite(render::cylinder_hit(object->cylinder, p - 1e-6 * object->light_direction,
                                                                -object->light_direction))) {
        return c * static_cast<float>(1.0 - object->strength);
    }
    return c;
}

void SyntheticSet::render_planar(const tracking::CameraState& camera, const VideoFormat& format, int parity,
                                 cv::Mat& out) const {
    render_planar(camera, format, parity, out, nullptr);
}

void SyntheticSet::render_planar(const tracking::CameraState& camera, const VideoFormat& format, int parity,
                                 cv::Mat& out, const TestObjectLight* object) const {
    const render::FieldLens l = render::field_lens(camera, format, parity, "synthetic set");
    const glm::dmat3 rot = glm::mat3_cast(glm::normalize(camera.pose.orientation));
    out.create(l.rows, 3 * l.width, CV_32FC1);
    vset::parallel_for(cv::Range(0, l.rows), [&](const cv::Range& range) {
        for (int r = range.start; r < range.end; ++r) {
            const double cz = -(l.frame_v(r) - l.k.cy) / l.k.fy;
            float* o = out.ptr<float>(r);
            for (int c = 0; c < l.width; ++c) {
                const double cx = (c + 0.5 - l.k.cx) / l.k.fx;
                const glm::vec3 v = radiance(camera.pose.position, rot[0] * cx + rot[1] + rot[2] * cz, object);
                o[c] = v.r;
                o[l.width + c] = v.g;
                o[2 * l.width + c] = v.b;
            }
        }
    });
}

cv::Mat SyntheticSet::render_image(const tracking::Pose& pose, double hfov, int width, int height,
                                   const TestObjectLight* object) const {
    if (width < 1 || height < 1) {
        throw std::invalid_argument("synthetic set: empty image");
    }
    VideoFormat format;
    format.name = "capture";
    format.width = width;
    format.height = height;
    tracking::CameraState camera;
    camera.pose = pose;
    camera.hfov = hfov;
    cv::Mat planar;
    render_planar(camera, format, 0, planar, object);
    // The planar rows' R, G and B thirds are three planes.
    cv::Mat image;
    cv::merge(std::vector<cv::Mat>{planar.colRange(0, width), planar.colRange(width, 2 * width),
                                   planar.colRange(2 * width, 3 * width)},
              image);
    return image;
}

LightFieldCapture light_field_capture_from(config::Table& t) {
    LightFieldCapture c;
    const auto start = t.triple("start", {c.start.x, c.start.y, c.start.z}, -4.5, 6.5);
    const auto end = t.triple("end", {c.end.x, c.end.y, c.end.z}, -4.5, 6.5);
    c.start = {start[0], start[1], start[2]};
    c.end = {end[0], end[1], end[2]};
    if (std::abs(c.start.z - c.end.z) > 1e-9) {
        t.fail("end", "must be at the height of start (a track is horizontal)");
    }
    if (std::hypot(c.end.x - c.start.x, c.end.y - c.start.y) < 0.01) {
        t.fail("end", "must be at least 1 cm from start");
    }
    if (c.start.z <= kRoomLo.z || c.start.z >= kRoomHi.z) {
        t.fail("start", "must be inside the room (0 < z < 3.5)");
    }
    c.pan_deg = t.number("pan", c.pan_deg, -180.0, 180.0);
    c.tilt_deg = t.number("tilt", c.tilt_deg, -80.0, 80.0);
    c.hfov_deg = t.number("hfov", c.hfov_deg, 5.0, 170.0);
    c.width = static_cast<int>(t.integer("width", c.width, 16, 4096));
    c.height = static_cast<int>(t.integer("height", c.height, 16, 4096));
    c.images = static_cast<int>(t.integer("images", c.images, 2, 1024));
    t.finish();
    return c;
}

namespace {

// A linear CV_32FC3 R, G, B image as an 8-bit sRGB file, through a table of the encoded value of
// every 16-bit linear level.
void write_srgb8(const std::string& path, const cv::Mat& linear, const char* who) {
    static const cv::Mat lut = [] {
        cv::Mat t(1, 65536, CV_8UC1);
        for (int i = 0; i < 65536; ++i) {
            const double lin = i / 65535.0;
            const double s = lin <= 0.0031308 ? 12.92 * lin : 1.055 * std::pow(lin, 1.0 / 2.4) - 0.055;
            t.at<std::uint8_t>(0, i) = static_cast<std::uint8_t>(std::lround(std::clamp(s, 0.0, 1.0) * 255.0));
        }
        return t;
    }();
    cv::Mat rgb16;
    linear.convertTo(rgb16, CV_16UC3, 65535.0);
    cv::Mat bgr(rgb16.size(), CV_8UC3);
    for (int r = 0; r < rgb16.rows; ++r) {
        const auto* src = rgb16.ptr<std::uint16_t>(r);
        auto* dst = bgr.ptr<std::uint8_t>(r);
        for (int c = 0; c < rgb16.cols; ++c) {
            for (int k = 0; k < 3; ++k) {
                dst[3 * c + 2 - k] = lut.at<std::uint8_t>(0, src[3 * c + k]);
            }
        }
    }
    if (!cv::imwrite(path, bgr)) {
        throw std::runtime_error(std::string(who) + ": cannot write '" + path + "'");
    }
}

tracking::Pose capture_pose(const LightFieldCapture& c, int i) {
    tracking::Pose p;
    p.position = c.start + (c.end - c.start) * (static_cast<double>(i) / static_cast<double>(c.images - 1));
    p.orientation =
        tracking::orientation_from_ptr({tracking::deg_to_rad(c.pan_deg), tracking::deg_to_rad(c.tilt_deg), 0.0});
    return p;
}

}  // namespace

std::vector<render::LightFieldImage> capture_light_field_images(const SyntheticSet& set,
                                                                const LightFieldCapture& capture) {
    if (capture.images < 2) {
        throw std::invalid_argument("light field capture: needs two or more images");
    }
    std::vector<render::LightFieldImage> images;
    for (int i = 0; i < capture.images; ++i) {
        render::LightFieldImage im;
        im.pose = capture_pose(capture, i);
        im.hfov = tracking::deg_to_rad(capture.hfov_deg);
        im.linear_rgb = set.render_image(im.pose, im.hfov, capture.width, capture.height);
        images.push_back(std::move(im));
    }
    return images;
}

std::string capture_light_field(const SyntheticSet& set, const LightFieldCapture& capture, const std::string& dir) {
    std::filesystem::create_directories(dir);
    std::vector<render::LightFieldIndexEntry> entries;
    for (int i = 0; i < capture.images; ++i) {
        render::LightFieldIndexEntry e;
        e.pose = capture_pose(capture, i);
        e.hfov = tracking::deg_to_rad(capture.hfov_deg);
        char name[32];
        std::snprintf(name, sizeof name, "lf_%03d.png", i);
        e.file = name;
        write_srgb8((std::filesystem::path(dir) / name).string(),
                    set.render_image(e.pose, e.hfov, capture.width, capture.height), "light field capture");
        entries.push_back(e);
    }
    const std::string index = (std::filesystem::path(dir) / "index.toml").string();
    render::write_light_field_index(index, entries, render::Transfer::srgb);
    return index;
}

tracking::Pose StillCapture::pose() const {
    tracking::Pose p;
    p.position = position;
    p.orientation =
        tracking::orientation_from_ptr({tracking::deg_to_rad(pan_deg), tracking::deg_to_rad(tilt_deg), 0.0});
    return p;
}

StillCapture still_capture_from(config::Table& t) {
    StillCapture c;
    const auto p = t.triple("position", {c.position.x, c.position.y, c.position.z}, -4.5, 6.5);
    c.position = {p[0], p[1], p[2]};
    if (c.position.z <= kRoomLo.z || c.position.z >= kRoomHi.z) {
        t.fail("position", "must be inside the room (0 < z < 3.5)");
    }
    c.pan_deg = t.number("pan", c.pan_deg, -180.0, 180.0);
    c.tilt_deg = t.number("tilt", c.tilt_deg, -80.0, 80.0);
    c.hfov_deg = t.number("hfov", c.hfov_deg, 1.0, 170.0);
    c.width = static_cast<int>(t.integer("width", c.width, 1, 4096));
    c.height = static_cast<int>(t.integer("height", c.height, 1, 4096));
    if (t.has("cylinder")) {
        const std::vector<double> b = t.numbers("cylinder", 2, 2, -4.5, 6.5);
        c.cylinder.base = {b[0], b[1]};
    }
    c.cylinder.radius_m = t.number("cylinder_radius_m", c.cylinder.radius_m, 0.01, 2.0);
    c.cylinder.height_m = t.number("cylinder_height_m", c.cylinder.height_m, 0.05, 3.4);
    std::vector<config::Table> lights = t.tables("light");
    if (!lights.empty()) {
        c.lights.clear();
    }
    for (config::Table& l : lights) {
        const std::vector<double> d = l.numbers("direction", 3, 3, -1e6, 1e6);
        StillCapture::Light light{{d[0], d[1], d[2]}, 0.0};
        if (const char* problem = render::light_direction_problem(light.direction)) {
            l.fail("direction", problem);
        }
        light.strength = l.number("strength", 0.5, 0.0, 1.0);
        l.finish();
        c.lights.push_back(light);
    }
    t.finish();
    return c;
}

namespace {

TestObjectLight object_light(const StillCapture& capture, std::size_t i) {
    TestObjectLight o;
    o.cylinder = capture.cylinder;
    o.light_direction = glm::normalize(capture.lights[i].direction);
    o.strength = capture.lights[i].strength;
    return o;
}

}  // namespace

StillCaptureImages capture_still_images(const SyntheticSet& set, const StillCapture& capture) {
    StillCaptureImages images;
    images.still.pose = capture.pose();
    images.still.hfov = tracking::deg_to_rad(capture.hfov_deg);
    images.still.linear_rgb = set.render_image(images.still.pose, images.still.hfov, capture.width, capture.height);
    for (std::size_t i = 0; i < capture.lights.size(); ++i) {
        const TestObjectLight o = object_light(capture, i);
        images.with_object.push_back(
            set.render_image(images.still.pose, images.still.hfov, capture.width, capture.height, &o));
    }
    return images;
}

std::vector<render::ShadowModeEstimate> capture_still(const SyntheticSet& set, const StillCapture& capture,
                                                      const std::string& dir) {
    std::filesystem::create_directories(dir);
    const std::filesystem::path d(dir);
    const StillCaptureImages images = capture_still_images(set, capture);
    write_srgb8((d / "still.png").string(), images.still.linear_rgb, "still capture");
    render::write_still_index((d / "index.toml").string(), "still.png", images.still.pose, images.still.hfov,
                              render::Transfer::srgb);
    std::vector<std::string> files;
    for (std::size_t i = 0; i < images.with_object.size(); ++i) {
        char name[48];
        std::snprintf(name, sizeof name, "object_%03zu.png", i);
        files.push_back((d / name).string());
        write_srgb8(files.back(), images.with_object[i], "still capture");
    }
    // Estimated from the files as written, as from a real camera's.
    return render::estimate_shadow_modes((d / "index.toml").string(), files, capture.cylinder,
                                         (d / "modes.toml").string());
}

double psnr_709(const cv::Mat& a, const cv::Mat& b) {
    if (a.size() != b.size() || a.type() != CV_32FC1 || b.type() != CV_32FC1) {
        throw std::invalid_argument("psnr_709: two row-planar CV_32FC1 renders of one size");
    }
    cv::Mat ea(a.size(), CV_32FC1);
    cv::Mat eb(b.size(), CV_32FC1);
    for (int r = 0; r < a.rows; ++r) {
        for (int c = 0; c < a.cols; ++c) {
            ea.at<float>(r, c) = oetf_709(std::clamp(a.at<float>(r, c), 0.f, 1.f));
            eb.at<float>(r, c) = oetf_709(std::clamp(b.at<float>(r, c), 0.f, 1.f));
        }
    }
    return cv::PSNR(ea, eb, 1.0);
}

}  // namespace vset::sim
