// Ground-truth views of the grid board for the tracker's tests, independent of the simulator's
// renderer: every pixel traces rays through camera.hpp's pinhole (with OpenCV's radial
// distortion), meets the board plane (GridBoard::intersect) and averages GridBoard::colour_at
// over S x S samples; the row is encoded with RowCodec and Gaussian noise is added in code values.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <optional>
#include <random>
#include <vector>

#include <glm/gtc/quaternion.hpp>
#include <opencv2/core.hpp>

#include "core/image.hpp"
#include "core/row_codec.hpp"
#include "core/video_format.hpp"
#include "tracking/camera.hpp"
#include "tracking/grid_board.hpp"
#include "tracking/grid_tracker.hpp"

namespace vset::tracking::grid_test {

// An opaque talent covering an ellipse of the picture (frame coordinates).
struct Occluder {
    Occluder(double u_, double v_, double ru_, double rv_, std::optional<glm::dvec2> decoy_ = std::nullopt)
        : u(u_), v(v_), ru(ru_), rv(rv_), decoy(decoy_) {}
    double u = 0.0, v = 0.0;    // centre
    double ru = 0.0, rv = 0.0;  // radii
    // When set, the talent wears a print of the board shifted by this much (board metres): the
    // grid seen in the wrong place, with the wrong marker ids.
    std::optional<glm::dvec2> decoy;
    bool covers(double x, double y) const {
        const double a = (x - u) / ru, b = (y - v) / rv;
        return a * a + b * b <= 1.0;
    }
};

struct View {
    CameraState camera;
    std::optional<CameraState> camera_end;  // motion blur: the camera when the shutter closes
    double k1 = 0.0, k2 = 0.0;              // radial distortion of the lens (OpenCV's model)
    double noise_sigma = 0.0;               // Y' code values (chroma: half)
    double unevenness = 0.0;                // the light on the board spans 1 +- unevenness
    std::vector<Occluder> talent;
    // When set, only this board rectangle (board metres: x0, y0, x1, y1) shows; a talent standing
    // against the board covers the rest.
    std::optional<std::array<double, 4>> board_window;
    Rgb talent_colour{0.05f, 0.05f, 0.08f};  // dark shirt
    bool grid = true;                        // false: a plain backing painted in ink
    int supersample = 4;
    std::uint64_t seed = 1;
};

// The talent's matte as a colour-difference keyer would pull it: both greens read as backing.
inline MatteFunction test_matte() {
    return [](const float* r, const float* g, const float* b, int n, float* alpha) {
        for (int i = 0; i < n; ++i) {
            const float d = g[i] - std::max(r[i], b[i]);
            alpha[i] = std::clamp(1.f - d / 0.2f, 0.f, 1.f);
        }
    };
}

inline CameraState lerp_camera(const CameraState& a, const CameraState& b, double t) {
    CameraState c = a;
    c.pose.position = a.pose.position + t * (b.pose.position - a.pose.position);
    c.pose.orientation = glm::slerp(a.pose.orientation, b.pose.orientation, t);
    c.hfov = a.hfov + t * (b.hfov - a.hfov);
    return c;
}

// Undistorted pixel of distorted pixel (u, v): x_d = x (1 + k1 r^2 + k2 r^4) inverted by fixed point.
inline glm::dvec2 undistort_pixel(const Intrinsics& k, double k1, double k2, double u, double v) {
    if (k1 == 0.0 && k2 == 0.0) {
        return glm::dvec2(u, v);
    }
    const double xd = (u - k.cx) / k.fx, yd = (v - k.cy) / k.fy;
    double x = xd, y = yd;
    for (int i = 0; i < 20; ++i) {
        const double r2 = x * x + y * y;
        const double s = 1.0 + k1 * r2 + k2 * r2 * r2;
        x = xd / s;
        y = yd / s;
    }
    return glm::dvec2(k.cx + k.fx * x, k.cy + k.fy * y);
}

// Distorted frame coordinates of a world point (nullopt behind the camera).
inline std::optional<glm::dvec2> project_distorted(const VideoFormat& fmt, const CameraState& cam, double k1, double k2,
                                                   const glm::dvec3& world) {
    const Intrinsics k = Intrinsics::from_hfov(cam.hfov, fmt.width, fmt.height, fmt.pixel_aspect.value());
    const auto p = project_point(k, cam.pose, world);
    if (!p) {
        return std::nullopt;
    }
    const double x = (p->x - k.cx) / k.fx, y = (p->y - k.cy) / k.fy;
    const double r2 = x * x + y * y, s = 1.0 + k1 * r2 + k2 * r2 * r2;
    return glm::dvec2(k.cx + k.fx * x * s, k.cy + k.fy * y * s);
}

// Renders field `parity` of `fmt` (0 for progressive) into out.
inline void render(const GridBoard& board, const VideoFormat& fmt, int parity, const View& view, VideoField& out) {
    const int w = fmt.width, h = fmt.field_height();
    out.image.create(w, h);
    out.interlaced = fmt.interlaced();
    out.parity = fmt.interlaced() ? parity : 0;
    const RowCodec codec(fmt.matrix);
    const int s = std::max(1, view.supersample);
    const int samples = s * s;
    const double aspect = fmt.pixel_aspect.value();
    // Motion blur: each of the S x S samples of a pixel at its own instant of the shutter.
    std::vector<CameraState> cams(static_cast<std::size_t>(samples), view.camera);
    if (view.camera_end) {
        for (int k = 0; k < samples; ++k) {
            cams[static_cast<std::size_t>(k)] = lerp_camera(view.camera, *view.camera_end, (k + 0.5) / samples);
        }
    }
    std::vector<Intrinsics> ks;
    for (const auto& c : cams) {
        ks.push_back(Intrinsics::from_hfov(c.hfov, fmt.width, fmt.height, aspect));
    }
    const Rgb ink = board.settings().ink;
    cv::parallel_for_(cv::Range(0, h), [&](const cv::Range& rows) {
        std::vector<float> r(static_cast<std::size_t>(w)), g(r.size()), b(r.size()), scratch(3 * r.size());
        for (int row = rows.start; row < rows.end; ++row) {
            const int frame_row = VideoFormat::frame_row(row, parity, fmt.interlaced());
            for (int col = 0; col < w; ++col) {
                double sr = 0.0, sg = 0.0, sb = 0.0;
                for (int j = 0; j < s; ++j) {
                    for (int i = 0; i < s; ++i) {
                        const double u = col + (i + 0.5) / s, v = frame_row + (j + 0.5) / s;
                        Rgb c = ink;
                        const Occluder* talent = nullptr;
                        for (const Occluder& o : view.talent) {
                            talent = !talent && o.covers(u, v) ? &o : talent;
                        }
                        if (talent && !talent->decoy) {
                            c = view.talent_colour;
                        } else {
                            // Sample k of the shutter: a permutation of the grid so time and place decorrelate.
                            const int k = ((j * s + i) * 7) % samples;
                            const Intrinsics& kk = ks[static_cast<std::size_t>(k)];
                            const CameraState& cam = cams[static_cast<std::size_t>(k)];
                            const glm::dvec2 p = undistort_pixel(kk, view.k1, view.k2, u, v);
                            const glm::dvec3 dir = ray_direction(kk, cam.pose.orientation, p.x, p.y);
                            const auto hit = board.intersect(cam.pose.position, dir);
                            if (hit && view.grid) {
                                const glm::dvec2 at = talent ? *hit + *talent->decoy : *hit;
                                c = board.colour_at(at.x, at.y);
                            }
                            if (view.board_window) {
                                const auto& bw = *view.board_window;
                                if (!hit || hit->x < bw[0] || hit->y < bw[1] || hit->x > bw[2] || hit->y > bw[3]) {
                                    c = view.talent_colour;
                                }
                            }
                            if (hit && view.unevenness != 0.0) {
                                // Light falling off across the board: smooth, +-unevenness.
                                const double l =
                                    1.0 + view.unevenness * std::sin(0.9 * hit->x + 0.4) * std::cos(1.3 * hit->y - 0.2);
                                c = Rgb{static_cast<float>(c.r * l), static_cast<float>(c.g * l),
                                        static_cast<float>(c.b * l)};
                            }
                        }
                        sr += c.r;
                        sg += c.g;
                        sb += c.b;
                    }
                }
                r[static_cast<std::size_t>(col)] = static_cast<float>(sr / samples);
                g[static_cast<std::size_t>(col)] = static_cast<float>(sg / samples);
                b[static_cast<std::size_t>(col)] = static_cast<float>(sb / samples);
            }
            std::uint8_t* y = out.image.y.ptr<std::uint8_t>(row);
            std::uint8_t* cb = out.image.cb.ptr<std::uint8_t>(row);
            std::uint8_t* cr = out.image.cr.ptr<std::uint8_t>(row);
            codec.encode(r.data(), g.data(), b.data(), w, y, cb, cr, scratch.data());
            if (view.noise_sigma > 0.0) {
                std::mt19937_64 rng(view.seed * 0x9e3779b97f4a7c15ULL + static_cast<std::uint64_t>(row * 2 + parity));
                std::normal_distribution<double> luma(0.0, view.noise_sigma), chroma(0.0, 0.5 * view.noise_sigma);
                const auto add = [](std::uint8_t& code, double n) {
                    code = static_cast<std::uint8_t>(std::clamp(std::lround(code + n), 1L, 254L));
                };
                for (int i = 0; i < w; ++i) {
                    add(y[i], luma(rng));
                }
                for (int i = 0; i < w / 2; ++i) {
                    add(cb[i], chroma(rng));
                    add(cr[i], chroma(rng));
                }
            }
        }
    });
}

// Angle (radians) between two orientations.
inline double angle_between(const glm::dquat& a, const glm::dquat& b) {
    const double d = std::abs(glm::dot(glm::normalize(a), glm::normalize(b)));
    return 2.0 * std::acos(std::min(1.0, d));
}

// A camera at `distance` metres from the board point (bx, by) (board metres), looking at it
// from the direction given by pan/tilt relative to the board's normal, with `roll`.
inline CameraState camera_looking_at(const GridBoard& board, double bx, double by, double distance, double pan,
                                     double tilt, double roll, double hfov) {
    const PanTiltRoll ptr{pan, tilt, roll};
    CameraState c;
    c.pose.orientation = orientation_from_ptr(ptr);
    const glm::dvec3 target = board.board_to_world(bx, by);
    const glm::dvec3 forward = c.pose.orientation * glm::dvec3(0, 1, 0);
    c.pose.position = target - distance * forward;
    c.hfov = hfov;
    return c;
}

}  // namespace vset::tracking::grid_test
