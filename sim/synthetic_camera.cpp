#include "sim/synthetic_camera.hpp"

#include "core/parallel.hpp"
#include "sim/sample_random.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include <opencv2/calib3d.hpp>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgproc.hpp>

#include "config/reader.hpp"
#include "sim/camera_script.hpp"

namespace vset::sim {

namespace {

constexpr std::size_t kNoiseBankSize = std::size_t{1} << 20;
constexpr int kStripes = 16;   // rows are split into this many stripes, each with its own scratch
constexpr float kFar = 1e30f;  // "no part here" distance, and the s of rays that miss the plane
constexpr int kMiss = std::numeric_limits<int>::min();  // lattice class of a ray that misses the board plane
// The distortion table: r_u / r_d at kUndistortNodes + 1 values of q = r_d^2 in [0, kUndistortQMax]
// (r_d up to 4: a corner of the frame at 150 degrees of view). Linear interpolation in q is within
// 1e-7 of the exact scale, a thousandth of a pixel at any focal length.
constexpr int kUndistortNodes = 16384;
constexpr double kUndistortQMax = 16.0;

// r_u / r_d at distorted (xd, yd) from the distortion table: linear in q = r_d^2 between nodes,
// the last node beyond the table.
inline float undistort_scale_at(const float* table, float inv_step, float xd, float yd) {
    const float pos = std::min((xd * xd + yd * yd) * inv_step, static_cast<float>(kUndistortNodes));
    const int i = std::min(static_cast<int>(pos), kUndistortNodes - 1);
    const float f = pos - static_cast<float>(i);
    return table[i] + f * (table[i + 1] - table[i]);
}

// Uneven lighting of the backing over unit world directions: brighter towards the upper right,
// falling off to the left and towards the floor, as with a few soft lights on a cyclorama. The
// cubic saturation keeps it C1 where the polynomial would leave [-1, 1]. Branch-free so that the
// per-row loop vectorises.
inline float illumination_shape(float nx, float nz) {
    const float x = std::min(1.f, std::max(-1.f, 0.7f * nx + 1.1f * nz + 0.2f - 1.2f * nx * nx));
    return 1.5f * x - 0.5f * x * x * x;
}

inline float ramp(float sd, float inv_soft) {
    return std::min(1.f, std::max(0.f, 0.5f - sd * inv_soft));
}

}  // namespace

// One opaque part of the figure in plane coordinates (metres): a rounded box (centre, half size,
// corner radius), a capsule (segment a-b, radius) or an ellipse (centre, radii). Signed distances
// are negative inside. The scalar reference (talent_at) and the row kernels share these functions.
struct SyntheticCamera::Part {
    enum Kind { box, capsule, ellipse } kind = box;
    float p0 = 0.f, p1 = 0.f;  // box/ellipse: centre; capsule: end a
    float q0 = 0.f, q1 = 0.f;  // box: half size; ellipse: radii; capsule: end b
    float r = 0.f;
    Rgb colour;
    float s_min = 0.f, s_max = 0.f, h_min = 0.f, h_max = 0.f;  // bounding box, for culling

    static float box_distance(const Part& p, float s, float h) {
        const float qx = std::abs(s - p.p0) - p.q0 + p.r;
        const float qy = std::abs(h - p.p1) - p.q1 + p.r;
        const float ox = std::max(qx, 0.f);
        const float oy = std::max(qy, 0.f);
        return std::sqrt(ox * ox + oy * oy) + std::min(std::max(qx, qy), 0.f) - p.r;
    }
    static float capsule_distance(const Part& p, float s, float h) {
        const float px = s - p.p0, py = h - p.p1;
        const float bx = p.q0 - p.p0, by = p.q1 - p.p1;
        const float t = std::min(1.f, std::max(0.f, (px * bx + py * by) / (bx * bx + by * by)));
        const float dx = px - bx * t, dy = py - by * t;
        return std::sqrt(dx * dx + dy * dy) - p.r;
    }
    static float ellipse_distance(const Part& p, float s, float h) {
        // First-order distance (k - 1) k / |grad k| of the implicit k = |p / radii|: right along the
        // boundary's normal to first order, which is all soft edges need. k / |grad k| lies between
        // the radii; at the very centre (0 / 0) use the smaller radius.
        const float ex = (s - p.p0) / p.q0, ey = (h - p.p1) / p.q1;
        const float k = std::sqrt(ex * ex + ey * ey);
        const float gx = ex / p.q0, gy = ey / p.q1;
        const float g = std::sqrt(gx * gx + gy * gy);
        const float ratio = g > 1e-9f ? k / std::max(g, 1e-9f) : std::min(p.q0, p.q1);
        return (k - 1.f) * ratio;
    }
    float distance(float s, float h) const {
        switch (kind) {
            case box:
                return box_distance(*this, s, h);
            case capsule:
                return capsule_distance(*this, s, h);
            case ellipse:
            default:
                return ellipse_distance(*this, s, h);
        }
    }
};

// Per-stripe scratch: one row of every intermediate, structure of arrays. The grid's rows may be
// wider than the frame (`grid_width`: the margin a defocus blur needs) and have one more corner
// than pixels.
struct SyntheticCamera::Scratch {
    std::vector<float> s, h, best, illum, a, pr, pg, pb, depth, out_r, out_g, out_b, encode;
    std::vector<int> which;
    std::vector<float> ray_x, ray_y, ray_z;             // world rays of a distorted row
    std::vector<float> cover, paper;                    // the grid's pattern of one row
    std::vector<float> bx0, by0, bx1, by1, wr, wd, wn;  // board coordinates of pixel corners
    std::vector<int> kx0, ky0, kx1, ky1;                // their lattice classes
    std::vector<int> edge_pixels;                       // pixels that pattern edges cross
    std::vector<int> cell_index;                        // per pixel: its lattice cell, -1 on an edge
    Scratch(int width, int grid_width) {
        const auto w = static_cast<std::size_t>(width);
        for (auto* v :
             {&s, &h, &best, &illum, &a, &pr, &pg, &pb, &depth, &out_r, &out_g, &out_b, &ray_x, &ray_y, &ray_z}) {
            v->assign(w, 0.f);
        }
        encode.assign(3 * w, 0.f);
        which.assign(w, -1);
        if (grid_width > 0) {
            const auto g = static_cast<std::size_t>(grid_width) + 1;
            for (auto* v : {&cover, &paper, &bx0, &by0, &bx1, &by1, &wr, &wd, &wn}) {
                v->assign(g, 0.f);
            }
            for (auto* v : {&kx0, &ky0, &kx1, &ky1, &edge_pixels, &cell_index}) {
                v->assign(g, 0);
            }
        }
    }
};

// One camera's view of the board: intrinsics, and the board frame (right, down, normal) against
// the camera's axes, so that a camera-axes direction (x, 1, -y) has board components
// w = m * (x, 1, -y) and meets the plane at t = num / w_n (in front when num * w_n > 0), board
// coordinates (cr + t w_r, cd + t w_d).
struct SyntheticCamera::GridView {
    double fx = 1.0, fy = 1.0, cx = 0.0, cy = 0.0;
    double m[3][3] = {};
    double num = 0.0, cr = 0.0, cd = 0.0;

    GridView(const tracking::GridBoard& board, const VideoFormat& f, const tracking::CameraState& cam) {
        const auto k = tracking::Intrinsics::from_hfov(cam.hfov, f.width, f.height, f.pixel_aspect.value());
        fx = k.fx, fy = k.fy, cx = k.cx, cy = k.cy;
        const glm::dvec3 o = board.board_to_world(0.0, 0.0);
        const glm::dvec3 axes[3] = {board.board_to_world(1.0, 0.0) - o, board.board_to_world(0.0, 1.0) - o,
                                    board.normal()};
        const glm::dmat3 rot = glm::mat3_cast(cam.pose.orientation);  // columns: camera axes in world
        for (int i = 0; i < 3; ++i) {
            for (int j = 0; j < 3; ++j) {
                m[i][j] = glm::dot(axes[i], rot[j]);
            }
        }
        const glm::dvec3 rel = cam.pose.position - o;
        num = -glm::dot(rel, axes[2]);
        cr = glm::dot(rel, axes[0]);
        cd = glm::dot(rel, axes[1]);
    }
};

namespace {

using PartT = SyntheticCamera::Part;

// Nearest-part distances over a span of columns, one kernel per part kind so the loop vectorises.
template <float (*Distance)(const PartT&, float, float)>
void nearest_part(const PartT& p, int index, const float* s, const float* h, float* best, int* which, int c0, int c1) {
    for (int i = c0; i < c1; ++i) {
        const float d = Distance(p, s[i], h[i]);
        const bool closer = d < best[i];
        best[i] = closer ? d : best[i];
        // A mask, not a ternary: GCC 12 does not if-convert an int select on a float compare.
        const int m = -static_cast<int>(closer);
        which[i] = (which[i] & ~m) | (index & m);
    }
}

// Colour of the opaque figure where part `which` is nearest; hair covers the top of the head.
inline Rgb body_colour(const std::vector<PartT>& parts, int which, float h, float scale) {
    if (which == 0 && h > parts[0].p1 + 0.025f * scale) {
        return TalentColours::hair;
    }
    return parts[static_cast<std::size_t>(which)].colour;
}

// Fringe: strands radiating from the top and sides of the head, fading outwards; each strand is
// a narrow peak of a cosine in the angle, with lengths varying around the head. Returns the
// strands' coverage at (s, h), 0 away from the fringe.
inline float fringe_alpha(const PartT& head, float s, float h, float scale) {
    const float ex = (s - head.p0) / head.q0;
    const float ey = (h - head.p1) / head.q1;
    const float k = std::sqrt(ex * ex + ey * ey);
    const float out_m = (k - 1.f) * 0.5f * (head.q0 + head.q1);
    const float max_len = 0.035f * scale;
    if (k < 0.98f || out_m >= max_len || ey <= -0.35f) {
        return 0.f;
    }
    const float theta = std::atan2(ex, ey);  // 0 at the crown
    const float len = max_len * (0.55f + 0.45f * (0.5f + 0.5f * std::sin(7.f * theta + 1.f) * std::cos(3.f * theta)));
    const float along = std::clamp(1.f - out_m / len, 0.f, 1.f);
    const float wave = 0.5f + 0.5f * std::cos(110.f * theta + 9.f * out_m / max_len);
    const float w2 = wave * wave;
    return 0.8f * w2 * w2 * w2 * along * std::clamp((ey + 0.35f) * 3.f, 0.f, 1.f);
}

// Adds a layer behind (`over` false) or in front of (`over` true) what is there.
inline void layer_behind(float add_alpha, const Rgb& c, float& a, float& pr, float& pg, float& pb) {
    const float w = add_alpha * (1.f - a);
    pr += c.r * w, pg += c.g * w, pb += c.b * w;
    a += w;
}
inline void layer_in_front(float av, const Rgb& c, float& a, float& pr, float& pg, float& pb) {
    pr = c.r * av + (1.f - av) * pr, pg = c.g * av + (1.f - av) * pg, pb = c.b * av + (1.f - av) * pb;
    a = av + (1.f - av) * a;
}

void add_noise(std::uint8_t* __restrict p, const std::int8_t* __restrict n, int count) {
    // Codes 0 and 255 are reserved for SDI timing references: clip to 1..254.
    for (int i = 0; i < count; ++i) {
        p[i] = static_cast<std::uint8_t>(std::min(254, std::max(1, p[i] + n[i])));
    }
}

// The row loops below take restrict pointers: without them GCC gives up on the many alias checks.
void veil_span(const PartT& veil, float veil_alpha, float inv_soft, const float* __restrict s,
               const float* __restrict h, float* __restrict a, float* __restrict pr, float* __restrict pg,
               float* __restrict pb, int c0, int c1) {
    for (int col = c0; col < c1; ++col) {
        const float av = veil_alpha * ramp(PartT::box_distance(veil, s[col], h[col]), inv_soft);
        layer_in_front(av, veil.colour, a[col], pr[col], pg[col], pb[col]);
    }
}

// Linear-light composite: premultiplied talent + green spill + (1 - alpha) * lit backing.
void composite_span(const float* __restrict a, const float* __restrict pr, const float* __restrict pg,
                    const float* __restrict pb, const float* __restrict depth, const float* __restrict illum,
                    Rgb backing, float spill, float inv_spill_depth, float* __restrict r, float* __restrict g,
                    float* __restrict b, int c0, int c1) {
    for (int col = c0; col < c1; ++col) {
        // Green light bounced off the backing, strongest at the outline.
        const float f = std::max(0.f, 1.f - depth[col] * inv_spill_depth);
        const float spill_g = a[col] * spill * f * f * illum[col];
        const float bgw = (1.f - a[col]) * illum[col];
        r[col] = pr[col] + bgw * backing.r;
        g[col] = pg[col] + spill_g + bgw * backing.g;
        b[col] = pb[col] + bgw * backing.b;
    }
}

void interleave_span(const float* __restrict pr, const float* __restrict pg, const float* __restrict pb,
                     float* __restrict out, int c0, int c1) {
    for (int col = c0; col < c1; ++col) {
        out[3 * col + 0] = pr[col], out[3 * col + 1] = pg[col], out[3 * col + 2] = pb[col];
    }
}

void backing_span(const float* __restrict illum, Rgb backing, float* __restrict r, float* __restrict g,
                  float* __restrict b, int c0, int c1) {
    for (int col = c0; col < c1; ++col) {
        r[col] = illum[col] * backing.r;
        g[col] = illum[col] * backing.g;
        b[col] = illum[col] * backing.b;
    }
}

// The backing with the grid: the plain backing off the board, ink and paper on it, all lit alike.
void grid_backing_span(const float* __restrict illum, const float* __restrict cover, const float* __restrict paper,
                       Rgb backing, Rgb ink, Rgb light, float* __restrict r, float* __restrict g, float* __restrict b,
                       int c0, int c1) {
    for (int col = c0; col < c1; ++col) {
        const float c = cover[col], p = paper[col];
        r[col] = illum[col] * (backing.r + c * (ink.r - backing.r) + p * (light.r - ink.r));
        g[col] = illum[col] * (backing.g + c * (ink.g - backing.g) + p * (light.g - ink.g));
        b[col] = illum[col] * (backing.b + c * (ink.b - backing.b) + p * (light.b - ink.b));
    }
}

// composite_span over the grid: the backing's colour per pixel is the mix of plain backing, ink
// and paper. The same arithmetic, so that where the board is not seen the bytes are the plain ones.
void grid_composite_span(const float* __restrict a, const float* __restrict pr, const float* __restrict pg,
                         const float* __restrict pb, const float* __restrict depth, const float* __restrict illum,
                         const float* __restrict cover, const float* __restrict paper, Rgb backing, Rgb ink, Rgb light,
                         float spill, float inv_spill_depth, float* __restrict r, float* __restrict g,
                         float* __restrict b, int c0, int c1) {
    for (int col = c0; col < c1; ++col) {
        const float c = cover[col], p = paper[col];
        const float f = std::max(0.f, 1.f - depth[col] * inv_spill_depth);
        const float spill_g = a[col] * spill * f * f * illum[col];
        const float bgw = (1.f - a[col]) * illum[col];
        r[col] = pr[col] + bgw * (backing.r + c * (ink.r - backing.r) + p * (light.r - ink.r));
        g[col] = pg[col] + spill_g + bgw * (backing.g + c * (ink.g - backing.g) + p * (light.g - ink.g));
        b[col] = pb[col] + bgw * (backing.b + c * (ink.b - backing.b) + p * (light.b - ink.b));
    }
}

// Share of a pixel where a function of the image position is below `level`, from its values at
// the pixel's corners (top-left, top-right, bottom-left, bottom-right) taken as affine across the
// pixel: the area of a unit square on one side of a line.
float area_below(float f00, float f10, float f01, float f11, float level) {
    float a = std::abs(0.5f * (f10 - f00 + f11 - f01));
    float b = std::abs(0.5f * (f01 - f00 + f11 - f10));
    if (a > b) {
        std::swap(a, b);
    }
    // The centred square: a x + b y < e - (a + b) / 2 over x, y in [-1/2, 1/2].
    const float e = level - 0.25f * (f00 + f10 + f01 + f11) + 0.5f * (a + b);
    if (e <= 0.f) {
        return 0.f;
    }
    if (e >= a + b) {
        return 1.f;
    }
    if (a <= 1e-6f * b) {
        return e / b;
    }
    if (e < a) {
        return e * e / (2.f * a * b);
    }
    if (e <= b) {
        return (e - 0.5f * a) / b;
    }
    const float rest = a + b - e;
    return 1.f - rest * rest / (2.f * a * b);
}

// r_u / r_d over q = r_d^2 for OpenCV's radial model, from cv::undistortPoints at the table's
// nodes. Each node is checked against the forward model; where it has no inverse (a barrel lens
// folds back beyond some radius) or OpenCV's iteration does not converge, the table holds the last
// good undistorted radius (those pixels see the ring at the fold). Returns the fold's q and r_u^2.
std::vector<float> undistort_table(double k1, double k2, double& fold_q, double& fold_ru2) {
    const double step = kUndistortQMax / kUndistortNodes;
    std::vector<cv::Point2d> distorted(kUndistortNodes + 1), undistorted;
    for (int i = 0; i <= kUndistortNodes; ++i) {
        distorted[static_cast<std::size_t>(i)] = cv::Point2d(std::sqrt(i * step), 0.0);
    }
    const cv::Matx33d identity = cv::Matx33d::eye();
    const cv::Vec4d coefficients(k1, k2, 0.0, 0.0);
    cv::undistortPoints(distorted, undistorted, identity, coefficients, cv::noArray(), cv::noArray(),
                        cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 200, 1e-15));
    std::vector<float> table(kUndistortNodes + 1, 1.f);
    double last_ru = 0.0;
    fold_q = kUndistortQMax;
    bool folded = false;
    for (int i = 1; i <= kUndistortNodes; ++i) {
        const double rd = distorted[static_cast<std::size_t>(i)].x;
        const double ru = undistorted[static_cast<std::size_t>(i)].x;
        const double r2 = ru * ru;
        const bool good = !folded && std::isfinite(ru) && ru > last_ru &&
                          std::abs(ru * (1.0 + k1 * r2 + k2 * r2 * r2) - rd) <= 1e-9 * (1.0 + rd);
        if (good) {
            last_ru = ru;
        } else if (!folded) {
            folded = true;
            fold_q = (i - 1) * step;
        }
        table[static_cast<std::size_t>(i)] = static_cast<float>(last_ru / rd);
    }
    fold_ru2 = last_ru * last_ru;
    return table;
}

}  // namespace

SyntheticCamera::SyntheticCamera(const VideoFormat& format, const SceneSettings& scene)
    : format_(format), scene_(scene), codec_(format.matrix), scale_(scene.talent_height_m / 1.8) {
    const auto sc = static_cast<float>(scale_);
    auto box = [&](float cx, float cy, float hx, float hy, float r, Rgb c) {
        Part p;
        p.kind = Part::box;
        p.p0 = cx * sc, p.p1 = cy * sc, p.q0 = hx * sc, p.q1 = hy * sc, p.r = r * sc, p.colour = c;
        p.s_min = p.p0 - p.q0, p.s_max = p.p0 + p.q0, p.h_min = p.p1 - p.q1, p.h_max = p.p1 + p.q1;
        return p;
    };
    auto capsule = [&](float ax, float ay, float bx, float by, float r, Rgb c) {
        Part p;
        p.kind = Part::capsule;
        p.p0 = ax * sc, p.p1 = ay * sc, p.q0 = bx * sc, p.q1 = by * sc, p.r = r * sc, p.colour = c;
        p.s_min = std::min(p.p0, p.q0) - p.r, p.s_max = std::max(p.p0, p.q0) + p.r;
        p.h_min = std::min(p.p1, p.q1) - p.r, p.h_max = std::max(p.p1, p.q1) + p.r;
        return p;
    };
    auto ellipse = [&](float cx, float cy, float rx, float ry, Rgb c) {
        Part p;
        p.kind = Part::ellipse;
        p.p0 = cx * sc, p.p1 = cy * sc, p.q0 = rx * sc, p.q1 = ry * sc, p.colour = c;
        p.s_min = p.p0 - p.q0, p.s_max = p.p0 + p.q0, p.h_min = p.p1 - p.q1, p.h_max = p.p1 + p.q1;
        return p;
    };
    using C = TalentColours;
    // Order matters only for the head (index 0: hair is drawn relative to it) and the veil (last).
    parts_ = {
        ellipse(0.f, 1.655f, 0.085f, 0.105f, C::skin),               // head, top at 1.76 m
        box(-0.10f, 0.45f, 0.075f, 0.45f, 0.03f, C::trousers),       // left leg (a 5 cm gap between)
        box(0.10f, 0.45f, 0.075f, 0.45f, 0.03f, C::trousers),        // right leg
        box(0.f, 1.12f, 0.21f, 0.33f, 0.09f, C::shirt),              // torso with rounded shoulders
        box(0.f, 1.50f, 0.05f, 0.07f, 0.02f, C::skin),               // neck
        capsule(-0.20f, 1.38f, -0.29f, 0.86f, 0.045f, C::shirt),     // left arm
        capsule(0.20f, 1.38f, 0.29f, 0.86f, 0.045f, C::shirt),       // right arm
        ellipse(-0.30f, 0.80f, 0.04f, 0.06f, C::skin),               // left hand
        ellipse(0.30f, 0.80f, 0.04f, 0.06f, C::skin),                // right hand
        box(0.38f, 1.08f, 0.075f, 0.32f, 0.03f, scene.veil_colour),  // sheer scarf (veil), in front
    };

    // Noise is drawn once; each row of each field reads it at a pseudo-random offset.
    noise_bank_.resize(2 * kNoiseBankSize);
    if (scene_.noise_sigma > 0.0) {
        cv::RNG rng(scene_.noise_seed);
        for (std::size_t i = 0; i < noise_bank_.size(); ++i) {
            // Second half: chroma, at half the luma sigma (4:2:2 chroma is filtered).
            const double sigma = i < kNoiseBankSize ? scene_.noise_sigma : 0.5 * scene_.noise_sigma;
            noise_bank_[i] = static_cast<std::int8_t>(std::clamp(std::lround(rng.gaussian(sigma)), -127L, 127L));
        }
    }
    if (scene_.distortion_k1 != 0.0 || scene_.distortion_k2 != 0.0) {
        undistort_scale_ =
            undistort_table(scene_.distortion_k1, scene_.distortion_k2, undistort_fold_q_, undistort_fold_ru2_);
        undistort_inv_step_ = static_cast<float>(kUndistortNodes / kUndistortQMax);
    }
    int grid_width = 0;
    if (scene_.grid) {
        // The lattice of the printed pattern within one square (the same across and down): the
        // paper margin, the marker's cells (its ink border and bits), the margin again; markers sit
        // centred in their squares (OpenCV's ChArUco layout, as GridBoard::paper_at draws it).
        const tracking::GridBoard& board = *scene_.grid;
        const auto& gs = board.settings();
        grid_square_ = static_cast<float>(gs.square_m);
        grid_marker_ = static_cast<float>(gs.marker_m);
        grid_margin_ = static_cast<float>(0.5 * (gs.square_m - gs.marker_m));
        grid_bits_ = board.dictionary()->markerSize;
        grid_cell_ = static_cast<float>(gs.marker_m / (grid_bits_ + 2));
        grid_per_square_ = grid_bits_ + 4;
        grid_offsets_.assign(static_cast<std::size_t>(grid_per_square_), 0.f);
        for (int k = 1; k < grid_per_square_; ++k) {
            grid_offsets_[static_cast<std::size_t>(k)] = static_cast<float>(
                k == grid_per_square_ - 1 ? gs.square_m - grid_margin_ : grid_margin_ + (k - 1) * grid_cell_);
        }
        // The colour of every lattice cell, from the middle of the cell (safely off its edges).
        const int nx = gs.squares_x * grid_per_square_, ny = gs.squares_y * grid_per_square_;
        auto middle = [&](int k) {
            const int sq = k / grid_per_square_, c = k % grid_per_square_;
            const double lo = sq * gs.square_m + grid_offsets_[static_cast<std::size_t>(c)];
            const double hi = c + 1 == grid_per_square_
                                  ? (sq + 1) * gs.square_m
                                  : sq * gs.square_m + grid_offsets_[static_cast<std::size_t>(c) + 1];
            return 0.5 * (lo + hi);
        };
        grid_paper_.assign(static_cast<std::size_t>(nx) * static_cast<std::size_t>(ny) + 1, 0.f);  // + off the board
        for (int ky = 0; ky < ny; ++ky) {
            for (int kx = 0; kx < nx; ++kx) {
                grid_paper_[static_cast<std::size_t>(ky) * static_cast<std::size_t>(nx) +
                            static_cast<std::size_t>(kx)] = board.paper_at(middle(kx), middle(ky));
            }
        }
        // N-rooks subsamples on a k x k grid: every row and column of the pixel's n x n subgrid
        // holds one, so an edge in any direction moves the coverage in steps of 1/n.
        const int n = std::max(1, static_cast<int>(std::lround(std::sqrt(std::max(1, scene_.grid_samples)))));
        for (int a = 0; a < n; ++a) {
            for (int b = 0; b < n; ++b) {
                subsample_.push_back((static_cast<float>(a * n + b) + 0.5f) / static_cast<float>(n * n));
                subsample_.push_back((static_cast<float>(b * n + (n - 1 - a)) + 0.5f) / static_cast<float>(n * n));
            }
        }
        if (scene_.defocus_px > 0.0) {
            defocus_margin_ = static_cast<int>(std::ceil(4.0 * scene_.defocus_px)) + 1;
        }
        grid_width = format_.width + 2 * defocus_margin_;
    }
    scratch_.reserve(kStripes);
    for (int i = 0; i < kStripes; ++i) {
        scratch_.emplace_back(format_.width, grid_width);
    }
}

SyntheticCamera::~SyntheticCamera() = default;

double SyntheticCamera::backing_illumination(const glm::dvec3& d) const {
    const glm::dvec3 n = glm::normalize(d);
    return 1.0 + scene_.unevenness * illumination_shape(static_cast<float>(n.x), static_cast<float>(n.z));
}

Rgb SyntheticCamera::backing_colour(const glm::dvec3& d) const {
    const auto k = static_cast<float>(backing_illumination(d));
    return Rgb{scene_.backing.r * k, scene_.backing.g * k, scene_.backing.b * k};
}

glm::dvec3 SyntheticCamera::talent_point(double s_m, double h_m) const {
    return scene_.talent_position + glm::dvec3(s_m, 0.0, h_m);
}

glm::dvec3 SyntheticCamera::talent_anchor() const {
    return talent_point(0.0, 1.12 * scale_);
}

TalentSample SyntheticCamera::talent_at(double s_m, double h_m) const {
    const auto s = static_cast<float>(s_m);
    const auto h = static_cast<float>(h_m);
    const auto sc = static_cast<float>(scale_);
    const float inv_soft = static_cast<float>(1.0 / scene_.edge_softness_m);
    float best = kFar;
    int which = -1;
    for (std::size_t i = 0; i + 1 < parts_.size(); ++i) {
        const float d = parts_[i].distance(s, h);
        if (d < best) {
            best = d, which = static_cast<int>(i);
        }
    }
    TalentSample out;
    float a = ramp(best, inv_soft);
    float pr = 0.f, pg = 0.f, pb = 0.f;
    if (which >= 0) {
        const Rgb c = body_colour(parts_, which, h, sc);
        pr = c.r * a, pg = c.g * a, pb = c.b * a;
    }
    if (a < 1.f) {
        layer_behind(fringe_alpha(parts_[0], s, h, sc), TalentColours::hair, a, pr, pg, pb);
    }
    const Part& veil = parts_.back();
    layer_in_front(static_cast<float>(scene_.veil_alpha) * ramp(veil.distance(s, h), inv_soft), veil.colour, a, pr, pg,
                   pb);
    out.alpha = a;
    out.premultiplied = Rgb{pr, pg, pb};
    out.body_depth_m = std::max(0.f, -best);
    return out;
}

void SyntheticCamera::undistort(float xd, float yd, float& x, float& y) const {
    const float scale =
        undistort_scale_.empty() ? 1.f : undistort_scale_at(undistort_scale_.data(), undistort_inv_step_, xd, yd);
    x = xd * scale, y = yd * scale;
}

namespace {

// One axis of the grid's lattice: classes -1 before the board, `beyond` after it, otherwise
// square * per_square + the cell within the square (0 margin, 1 .. bits + 2 the marker's cells,
// bits + 3 the far margin), the same cells GridBoard::paper_at tells apart.
struct LatticeAxis {
    float extent, square, inv_square, margin, marker, inv_cell;
    int squares, beyond, bits, per_square;
};

// Classes of n board coordinates; kMiss where the ray misses the plane (num * wn <= 0) or meets it
// so far out that the coordinate means nothing. In float with selects only (classes are small
// integers, exact in float), so that GCC vectorises it.
__attribute__((target_clones("avx2", "default"))) void lattice_classes(const LatticeAxis& g, const float* __restrict x,
                                                                       const float* __restrict wn, float num,
                                                                       int* __restrict k, int n) {
    const auto last_square = static_cast<float>(g.squares - 1), last_cell = static_cast<float>(g.bits + 1);
    const auto per_square = static_cast<float>(g.per_square), far_margin = static_cast<float>(g.bits + 3);
    const auto beyond = static_cast<float>(g.beyond), miss = static_cast<float>(kMiss);
    for (int j = 0; j < n; ++j) {
        const bool hit = (num * wn[j] > 0.f) & (std::abs(x[j]) < 1e6f);  // & not &&: no branch
        const float xv = hit ? x[j] : 0.f;
        const float sq = std::min(std::max(static_cast<float>(static_cast<int>(xv * g.inv_square)), 0.f), last_square);
        const float l = xv - sq * g.square - g.margin;
        const float cell =
            1.f + std::min(std::max(static_cast<float>(static_cast<int>(l * g.inv_cell)), 0.f), last_cell);
        float c = l < 0.f ? 0.f : cell;
        c = l >= g.marker ? far_margin : c;
        c = sq * per_square + c;
        c = xv >= g.extent ? beyond : c;
        c = xv >= 0.f ? c : -1.f;
        k[j] = static_cast<int>(hit ? c : miss);
    }
}

// World rays (x, 1, -y) rotated by `axes` (camera axes in world, column-major) of undistorted
// positions given in x (x) and z (y), and the backing's illumination along them.
void distorted_rays(const float axes[3][3], float unevenness, float* __restrict x_dx, float* __restrict dy_out,
                    float* __restrict y_dz, float* __restrict illum, int n) {
    for (int col = 0; col < n; ++col) {
        const float x = x_dx[col], y = y_dz[col];
        const float dx = axes[0][0] * x + axes[1][0] - axes[2][0] * y;
        const float dy = axes[0][1] * x + axes[1][1] - axes[2][1] * y;
        const float dz = axes[0][2] * x + axes[1][2] - axes[2][2] * y;
        x_dx[col] = dx, dy_out[col] = dy, y_dz[col] = dz;
        const float inv_len = 1.f / std::sqrt(dx * dx + dy * dy + dz * dz);
        illum[col] = 1.f + unevenness * illumination_shape(dx * inv_len, dz * inv_len);
    }
}

// Undistorted positions of the distorted row (x0 + j dx, yd), j = 0 .. n - 1, into x and y.
// Gathers from the table: AVX2 vectorises them.
__attribute__((target_clones("avx2", "default"))) void undistort_span(const float* __restrict table, float inv_step,
                                                                      float x0, float dx, float yd, float* __restrict x,
                                                                      float* __restrict y, int n) {
    for (int j = 0; j < n; ++j) {
        const float xd = x0 + static_cast<float>(j) * dx;
        const float scale = undistort_scale_at(table, inv_step, xd, yd);
        x[j] = xd * scale, y[j] = yd * scale;
    }
}

// Board coordinates where the rays w = a + j b (board components, j = 0 .. n - 1) meet the board
// plane (t = num / w_n); `wn` keeps w_n for the hit test.
__attribute__((target_clones("avx2", "default"))) void board_points_linear(float ar, float ad, float an, float br,
                                                                           float bd, float bn, float num, float cr,
                                                                           float cd, float* __restrict bx,
                                                                           float* __restrict by, float* __restrict wn,
                                                                           int n) {
    for (int j = 0; j < n; ++j) {
        const auto fj = static_cast<float>(j);
        const float w = an + fj * bn;
        const float t = num / w;
        bx[j] = cr + t * (ar + fj * br);
        by[j] = cd + t * (ad + fj * bd);
        wn[j] = w;
    }
}

// The same for rays given one by one (through a lens).
void board_points(const float* __restrict wr, const float* __restrict wd, const float* __restrict wn, float num,
                  float cr, float cd, float* __restrict bx, float* __restrict by, int n) {
    for (int j = 0; j < n; ++j) {
        const float t = num / wn[j];
        bx[j] = cr + t * wr[j];
        by[j] = cd + t * wd[j];
    }
}

// Per pixel of a row, from the lattice classes of its corners (top row kx0/ky0, bottom kx1/ky1):
// -1 when they differ (an edge crosses the pixel), else the index of their cell in the board's
// table (`off_board` beside the board).
__attribute__((target_clones("avx2", "default"))) void same_cell(const int* __restrict kx0, const int* __restrict kx1,
                                                                 const int* __restrict ky0, const int* __restrict ky1,
                                                                 int beyond_x, int beyond_y, int off_board,
                                                                 int* __restrict at, int n) {
    for (int i = 0; i < n; ++i) {
        const int x = kx0[i], y = ky0[i];
        const bool same = (x == kx0[i + 1]) & (x == kx1[i]) & (x == kx1[i + 1]) & (y == ky0[i + 1]) & (y == ky1[i]) &
                          (y == ky1[i + 1]);
        const bool inside = (x >= 0) & (x < beyond_x) & (y >= 0) & (y < beyond_y);
        const int cell = inside ? y * beyond_x + x : off_board;
        at[i] = same ? cell : -1;
    }
}

// Area of the unit pixel where two affine functions (corner values as in area_below) are both
// below their levels: the square clipped by two half-planes (Sutherland-Hodgman), then its area.
float area_below_both(const float fa[4], float la, const float fb[4], float lb) {
    // Affine fits f = c + gx x + gy y over x, y in [0, 1].
    auto fit = [](const float f[4], float level, float& c, float& gx, float& gy) {
        gx = 0.5f * (f[1] - f[0] + f[3] - f[2]);
        gy = 0.5f * (f[2] - f[0] + f[3] - f[1]);
        c = level - (0.25f * (f[0] + f[1] + f[2] + f[3]) - 0.5f * (gx + gy));  // level - f(0, 0)
    };
    float ca = 0.f, ax = 0.f, ay = 0.f, cb = 0.f, bx = 0.f, by = 0.f;
    fit(fa, la, ca, ax, ay);
    fit(fb, lb, cb, bx, by);
    float px[8] = {0.f, 1.f, 1.f, 0.f}, py[8] = {0.f, 0.f, 1.f, 1.f};
    int count = 4;
    auto clip = [&](float c, float gx, float gy) {  // keep c - gx x - gy y > 0
        float qx[8], qy[8];
        int m = 0;
        for (int i = 0; i < count; ++i) {
            const int j = (i + 1) % count;
            const float di = c - gx * px[i] - gy * py[i], dj = c - gx * px[j] - gy * py[j];
            if (di > 0.f) {
                qx[m] = px[i], qy[m] = py[i], ++m;
            }
            if ((di > 0.f) != (dj > 0.f)) {
                const float t = di / (di - dj);
                qx[m] = px[i] + t * (px[j] - px[i]), qy[m] = py[i] + t * (py[j] - py[i]), ++m;
            }
        }
        std::copy_n(qx, m, px);
        std::copy_n(qy, m, py);
        count = m;
    };
    clip(ca, ax, ay);
    clip(cb, bx, by);
    float twice = 0.f;
    for (int i = 0; i < count; ++i) {
        const int j = (i + 1) % count;
        twice += px[i] * py[j] - px[j] * py[i];
    }
    return std::clamp(0.5f * std::abs(twice), 0.f, 1.f);
}

}  // namespace

void SyntheticCamera::grid_corner_row(const GridView& g, double v, int u_begin, int n, float* bx, float* by, int* kx,
                                      int* ky, Scratch& w) const {
    float* wr = w.wr.data();
    float* wd = w.wd.data();
    float* wn = w.wn.data();
    if (undistort_scale_.empty()) {
        // (x, 1, -y) with x = (u - cx) / fx: the board components are linear along the row.
        const double y = (v - g.cy) / g.fy;
        const double x0 = (u_begin - g.cx) / g.fx;
        double a[3], b[3];
        for (int i = 0; i < 3; ++i) {
            a[i] = g.m[i][0] * x0 + g.m[i][1] - g.m[i][2] * y;
            b[i] = g.m[i][0] / g.fx;
        }
        board_points_linear(static_cast<float>(a[0]), static_cast<float>(a[1]), static_cast<float>(a[2]),
                            static_cast<float>(b[0]), static_cast<float>(b[1]), static_cast<float>(b[2]),
                            static_cast<float>(g.num), static_cast<float>(g.cr), static_cast<float>(g.cd), bx, by, wn,
                            n);
    } else {
        float m[3][3];
        for (int i = 0; i < 3; ++i) {
            for (int j = 0; j < 3; ++j) {
                m[i][j] = static_cast<float>(g.m[i][j]);
            }
        }
        const auto yd = static_cast<float>((v - g.cy) / g.fy);
        const auto inv_fx = static_cast<float>(1.0 / g.fx);
        const auto x0 = static_cast<float>((u_begin - g.cx) / g.fx);
        undistort_span(undistort_scale_.data(), undistort_inv_step_, x0, inv_fx, yd, wr, wd, n);
        for (int j = 0; j < n; ++j) {
            const float x = wr[j], y = wd[j];
            wr[j] = m[0][0] * x + m[0][1] - m[0][2] * y;
            wd[j] = m[1][0] * x + m[1][1] - m[1][2] * y;
            wn[j] = m[2][0] * x + m[2][1] - m[2][2] * y;
        }
        board_points(wr, wd, wn, static_cast<float>(g.num), static_cast<float>(g.cr), static_cast<float>(g.cd), bx, by,
                     n);
    }
    const auto num = static_cast<float>(g.num);
    const auto& gs = scene_.grid->settings();
    const float inv_square = 1.f / grid_square_, inv_cell = 1.f / grid_cell_;
    const LatticeAxis across{static_cast<float>(scene_.grid->width_m()),
                             grid_square_,
                             inv_square,
                             grid_margin_,
                             grid_marker_,
                             inv_cell,
                             gs.squares_x,
                             gs.squares_x * grid_per_square_,
                             grid_bits_,
                             grid_per_square_};
    const LatticeAxis down{static_cast<float>(scene_.grid->height_m()),
                           grid_square_,
                           inv_square,
                           grid_margin_,
                           grid_marker_,
                           inv_cell,
                           gs.squares_y,
                           gs.squares_y * grid_per_square_,
                           grid_bits_,
                           grid_per_square_};
    lattice_classes(across, bx, wn, num, kx, n);
    lattice_classes(down, by, wn, num, ky, n);
}

void SyntheticCamera::grid_cell(int kx, int ky, float& cover, float& paper) const {
    const auto& gs = scene_.grid->settings();
    const int nx = gs.squares_x * grid_per_square_;
    if (kx < 0 || ky < 0 || kx >= nx || ky >= gs.squares_y * grid_per_square_) {
        cover = 0.f, paper = 0.f;
        return;
    }
    cover = 1.f;
    paper = grid_paper_[static_cast<std::size_t>(ky) * static_cast<std::size_t>(nx) + static_cast<std::size_t>(kx)];
}

void SyntheticCamera::grid_supersample(const GridView& g, double u, double v, float& cover, float& paper) const {
    const tracking::GridBoard& board = *scene_.grid;
    int on = 0;
    float sum = 0.f;
    const std::size_t n = subsample_.size() / 2;
    for (std::size_t i = 0; i < n; ++i) {
        double x = (u + subsample_[2 * i] - g.cx) / g.fx;
        double y = (v + subsample_[2 * i + 1] - g.cy) / g.fy;
        if (!undistort_scale_.empty()) {
            float xu = 0.f, yu = 0.f;
            undistort(static_cast<float>(x), static_cast<float>(y), xu, yu);
            x = xu, y = yu;
        }
        const double wn = g.m[2][0] * x + g.m[2][1] - g.m[2][2] * y;
        if (!(g.num * wn > 0.0)) {
            continue;
        }
        const double t = g.num / wn;
        const double bx = g.cr + t * (g.m[0][0] * x + g.m[0][1] - g.m[0][2] * y);
        const double by = g.cd + t * (g.m[1][0] * x + g.m[1][1] - g.m[1][2] * y);
        if (board.contains(bx, by)) {
            ++on;
            sum += board.paper_at(bx, by);
        }
    }
    cover = static_cast<float>(on) / static_cast<float>(n);
    paper = sum / static_cast<float>(n);
}

void SyntheticCamera::grid_row(const GridView& g, double v_top, int u_begin, int count, Scratch& w, float* cover,
                               float* paper) const {
    float* bx0 = w.bx0.data();
    float* by0 = w.by0.data();
    float* bx1 = w.bx1.data();
    float* by1 = w.by1.data();
    int* kx0 = w.kx0.data();
    int* ky0 = w.ky0.data();
    int* kx1 = w.kx1.data();
    int* ky1 = w.ky1.data();
    grid_corner_row(g, v_top, u_begin, count + 1, bx0, by0, kx0, ky0, w);
    grid_corner_row(g, v_top + 1.0, u_begin, count + 1, bx1, by1, kx1, ky1, w);
    const auto& gs = scene_.grid->settings();
    const int beyond_x = gs.squares_x * grid_per_square_, beyond_y = gs.squares_y * grid_per_square_;
    auto lower_edge = [&](int k) {
        return static_cast<float>(k / grid_per_square_) * grid_square_ +
               grid_offsets_[static_cast<std::size_t>(k % grid_per_square_)];
    };
    auto cell = [&](int kx, int ky, float& c, float& p) { grid_cell(kx, ky, c, p); };
    // First the pixels whose four corners share a lattice cell (or all miss the plane): they take
    // that cell's colour; the others are listed for the exact treatment below.
    int* at = w.cell_index.data();
    const int off_board = static_cast<int>(grid_paper_.size()) - 1;  // the table's last entry: 0
    same_cell(kx0, kx1, ky0, ky1, beyond_x, beyond_y, off_board, at, count);
    int* edges = w.edge_pixels.data();
    int edge_count = 0;
    const float* table = grid_paper_.data();
    for (int i = 0; i < count; ++i) {
        const int a = at[i];
        edges[edge_count] = i;
        edge_count += a < 0 ? 1 : 0;
        const int cell_at = a < 0 ? off_board : a;
        cover[i] += cell_at == off_board ? 0.f : 1.f;
        paper[i] += table[cell_at];
    }
    for (int e = 0; e < edge_count; ++e) {
        const int i = edges[e];
        const int x00 = kx0[i], x10 = kx0[i + 1], x01 = kx1[i], x11 = kx1[i + 1];
        const int y00 = ky0[i], y10 = ky0[i + 1], y01 = ky1[i], y11 = ky1[i + 1];
        float c = 0.f, p = 0.f;
        const int min_x = std::min(std::min(x00, x10), std::min(x01, x11));
        const int max_x = std::max(std::max(x00, x10), std::max(x01, x11));
        const int min_y = std::min(std::min(y00, y10), std::min(y01, y11));
        const int max_y = std::max(std::max(y00, y10), std::max(y01, y11));
        if (min_x == kMiss) {
            grid_supersample(g, u_begin + i, v_top, c, p);  // some of the pixel looks away from the plane
        } else if (max_x < 0 || max_y < 0 || min_x >= beyond_x || min_y >= beyond_y) {
            // wholly beside the board: the plain backing
        } else if (max_x - min_x <= 1 && max_y - min_y <= 1) {
            // At most one line across and one down: the pixel lies in these (up to four) cells.
            // Where they have one colour (a line inside a colour, as in the ink squares) it is
            // uniform; otherwise each cell gets its exact area.
            float c00 = 0.f, p00 = 0.f, c10 = 0.f, p10 = 0.f, c01 = 0.f, p01 = 0.f, c11 = 0.f, p11 = 0.f;
            cell(min_x, min_y, c00, p00);
            cell(max_x, min_y, c10, p10);
            cell(min_x, max_y, c01, p01);
            cell(max_x, max_y, c11, p11);
            if (c00 == c10 && c00 == c01 && c00 == c11 && p00 == p10 && p00 == p01 && p00 == p11) {
                c = c00, p = p00;
            } else {
                const float fx[4] = {bx0[i], bx0[i + 1], bx1[i], bx1[i + 1]};
                const float fy[4] = {by0[i], by0[i + 1], by1[i], by1[i + 1]};
                // Shares of the pixel before the x line (ax), above the y line (ay), and both.
                const float ax = min_x == max_x ? 1.f : area_below(fx[0], fx[1], fx[2], fx[3], lower_edge(max_x));
                const float ay = min_y == max_y ? 1.f : area_below(fy[0], fy[1], fy[2], fy[3], lower_edge(max_y));
                const float both = min_x == max_x   ? ay
                                   : min_y == max_y ? ax
                                                    : area_below_both(fx, lower_edge(max_x), fy, lower_edge(max_y));
                const float s10 = std::max(0.f, ay - both), s01 = std::max(0.f, ax - both);
                const float s11 = std::max(0.f, 1.f - ax - ay + both);
                c = both * c00 + s10 * c10 + s01 * c01 + s11 * c11;
                p = both * p00 + s10 * p10 + s01 * p01 + s11 * p11;
            }
        } else {
            grid_supersample(g, u_begin + i, v_top, c, p);  // several lines: a distant view
        }
        cover[i] += c;
        paper[i] += p;
    }
}

void SyntheticCamera::render(const tracking::CameraState& cam, int parity, std::uint64_t noise_key, Image422& out,
                             cv::Mat* alpha, cv::Mat* foreground) {
    render_views(cam, std::span<const tracking::CameraState>(&cam, 1), parity, noise_key, out, alpha, foreground);
}

void SyntheticCamera::render_views(const tracking::CameraState& cam, std::span<const tracking::CameraState> grid_views,
                                   int parity, std::uint64_t noise_key, Image422& out, cv::Mat* alpha,
                                   cv::Mat* foreground) {
    const int width = format_.width;
    const int rows = format_.field_height();
    out.create(width, rows);
    if (alpha) {
        alpha->create(rows, width, CV_32FC1);
    }
    if (foreground) {
        foreground->create(rows, width, CV_32FC3);
    }
    const tracking::Intrinsics k =
        tracking::Intrinsics::from_hfov(cam.hfov, width, format_.height, format_.pixel_aspect.value());
    const glm::dmat3 rot = glm::mat3_cast(cam.pose.orientation);
    const glm::dvec3 c = cam.pose.position;
    const glm::dvec3 t = scene_.talent_position;
    const double dist = t.y - c.y;  // camera to the talent plane along world Y
    const bool interlaced = format_.interlaced();
    const auto sc = static_cast<float>(scale_);

    // Conservative image box of the talent: the projection of its plane rectangle. When a corner is
    // behind the camera the box is unknown and every pixel is tested.
    const float s_lo = -0.40f * sc, s_hi = 0.50f * sc;
    const float h_lo = -0.02f * sc, h_hi = 1.84f * sc;
    double u0 = 0.0, u1 = width, v0 = -1e300, v1 = 1e300;
    bool any_talent = std::abs(dist) > 1e-9;
    const bool distorted = !undistort_scale_.empty();
    if (distorted) {
        // The rectangle's edges bend: project points along them through the lens. When the frame
        // reaches beyond the lens's fold, or a point lies behind the camera, every pixel is tested.
        const double corner_q = (k.cx / k.fx) * (k.cx / k.fx) + (k.cy / k.fy) * (k.cy / k.fy);
        bool boxed = corner_q <= undistort_fold_q_;
        std::vector<cv::Point3d>& points = box_points_;
        points.clear();
        constexpr int kPerEdge = 32;
        const glm::dquat to_camera = glm::conjugate(cam.pose.orientation);
        for (int i = 0; boxed && i < 4 * kPerEdge; ++i) {
            const float f = static_cast<float>(i % kPerEdge) / kPerEdge;
            const int edge = i / kPerEdge;
            const float s = edge == 0   ? s_lo + f * (s_hi - s_lo)
                            : edge == 1 ? s_hi
                            : edge == 2 ? s_hi - f * (s_hi - s_lo)
                                        : s_lo;
            const float h = edge == 0   ? h_lo
                            : edge == 1 ? h_lo + f * (h_hi - h_lo)
                            : edge == 2 ? h_hi
                                        : h_hi - f * (h_hi - h_lo);
            const glm::dvec3 p = to_camera * (talent_point(s, h) - c);
            const double x = p.x / p.y, y = p.z / p.y;
            boxed = p.y > 1e-9 && x * x + y * y <= undistort_fold_ru2_;
            points.emplace_back(p.x, -p.z, p.y);  // OpenCV camera axes: x right, y down, z forward
        }
        if (boxed) {
            std::vector<cv::Point2d>& image = box_image_;
            const cv::Matx33d kk(k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0);
            cv::projectPoints(points, cv::Vec3d(0.0, 0.0, 0.0), cv::Vec3d(0.0, 0.0, 0.0), kk,
                              cv::Vec4d(scene_.distortion_k1, scene_.distortion_k2, 0.0, 0.0), image);
            double umin = 1e300, umax = -1e300, vmin = 1e300, vmax = -1e300;
            for (const auto& q : image) {
                umin = std::min(umin, q.x), umax = std::max(umax, q.x);
                vmin = std::min(vmin, q.y), vmax = std::max(vmax, q.y);
            }
            u0 = std::max(0.0, umin - 3.0), u1 = std::min<double>(width, umax + 3.0);
            v0 = vmin - 3.0, v1 = vmax + 3.0;
            any_talent = any_talent && u0 < u1;
        }
    } else {
        double umin = 1e300, umax = -1e300, vmin = 1e300, vmax = -1e300;
        bool all_front = true;
        for (float s : {s_lo, s_hi}) {
            for (float h : {h_lo, h_hi}) {
                const auto p = tracking::project_point(k, cam.pose, talent_point(s, h));
                if (!p) {
                    all_front = false;
                    continue;
                }
                umin = std::min(umin, p->x), umax = std::max(umax, p->x);
                vmin = std::min(vmin, p->y), vmax = std::max(vmax, p->y);
            }
        }
        if (all_front) {
            u0 = std::max(0.0, umin - 2.0), u1 = std::min<double>(width, umax + 2.0);
            v0 = vmin - 2.0, v1 = vmax + 2.0;
            any_talent = any_talent && u0 < u1;
        }
    }
    const int col0 = std::clamp(static_cast<int>(std::floor(u0)), 0, width);
    const int col1 = std::clamp(static_cast<int>(std::ceil(u1)), col0, width);

    const float inv_soft = static_cast<float>(1.0 / scene_.edge_softness_m);
    const float veil_alpha = static_cast<float>(scene_.veil_alpha);
    const float unevenness = static_cast<float>(scene_.unevenness);
    const Rgb backing = scene_.backing;
    const float spill = static_cast<float>(scene_.spill);
    const float inv_spill_depth = static_cast<float>(1.0 / scene_.spill_depth_m);
    // Parts farther than this from a pixel contribute no alpha (the ramp ends at soft / 2).
    const float margin = static_cast<float>(scene_.edge_softness_m);
    const float fringe_reach = 0.04f * sc;
    const bool noisy = scene_.noise_sigma > 0.0;
    const std::uint64_t noise_base = splitmix64(scene_.noise_seed ^ splitmix64(noise_key));
    const Part& head = parts_[0];
    const Part& veil = parts_.back();

    // The grid: one view per instant of the shutter; with defocus, the whole frame's pattern (and
    // a margin) first, blurred, then read row by row.
    const bool grid = scene_.grid != nullptr;
    std::vector<GridView>& views = grid_views_;  // kept: a render allocates nothing once warm
    views.clear();
    if (grid) {
        for (const auto& view : grid_views) {
            views.emplace_back(*scene_.grid, format_, view);
        }
    }
    const float inv_views = views.empty() ? 1.f : 1.f / static_cast<float>(views.size());
    const bool defocus = grid && scene_.defocus_px > 0.0;
    const int margin_px = defocus_margin_;
    auto pattern_row = [&](double v_top, int u_begin, int count, Scratch& w, float* cover, float* paper) {
        std::fill(cover, cover + count, 0.f);
        std::fill(paper, paper + count, 0.f);
        for (const GridView& view : views) {
            grid_row(view, v_top, u_begin, count, w, cover, paper);
        }
        if (views.size() > 1) {
            for (int i = 0; i < count; ++i) {
                cover[i] *= inv_views, paper[i] *= inv_views;
            }
        }
    };
    auto in_stripes = [&](int total, auto&& one) {  // a template: no std::function to allocate
        auto stripes = [&](const cv::Range& r) {
            for (int stripe = r.start; stripe < r.end; ++stripe) {
                Scratch& w = scratch_[static_cast<std::size_t>(stripe)];
                for (int i = total * stripe / kStripes; i < total * (stripe + 1) / kStripes; ++i) {
                    one(i, w);
                }
            }
        };
        if (parallel_) {
            vset::parallel_for(cv::Range(0, kStripes), stripes, kStripes);
        } else {
            stripes(cv::Range(0, kStripes));
        }
    };
    if (defocus) {
        const int fw = width + 2 * margin_px, fh = format_.height + 2 * margin_px;
        defocus_cover_.create(fh, fw, CV_32FC1);
        defocus_paper_.create(fh, fw, CV_32FC1);
        in_stripes(fh, [&](int j, Scratch& w) {
            pattern_row(j - margin_px, -margin_px, fw, w, defocus_cover_.ptr<float>(j), defocus_paper_.ptr<float>(j));
        });
        // The margin holds the pattern beyond the frame, so the border rule never shows.
        cv::GaussianBlur(defocus_cover_, blurred_cover_, cv::Size(0, 0), scene_.defocus_px, scene_.defocus_px,
                         cv::BORDER_REPLICATE);
        cv::GaussianBlur(defocus_paper_, blurred_paper_, cv::Size(0, 0), scene_.defocus_px, scene_.defocus_px,
                         cv::BORDER_REPLICATE);
    }
    const Rgb ink = grid ? scene_.grid->settings().ink : Rgb{};
    const Rgb light = grid ? scene_.grid->settings().paper : Rgb{};
    // Camera axes in world (glm is column-major), for the rays of a distorted row.
    float axes[3][3];
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) {
            axes[i][j] = static_cast<float>(rot[i][j]);
        }
    }

    auto do_row = [&](int row, Scratch& w) {
        const double v = interlaced ? 2.0 * row + parity + 0.5 : row + 0.5;
        // The camera ray of column u is a + u * b (world, unnormalised).
        const glm::dvec3 bd = rot * glm::dvec3(1.0 / k.fx, 0.0, 0.0);
        const glm::dvec3 ad = rot * glm::dvec3(-k.cx / k.fx, 1.0, -(v - k.cy) / k.fy);
        const auto ax = static_cast<float>(ad.x), ay = static_cast<float>(ad.y), az = static_cast<float>(ad.z);
        const auto bx = static_cast<float>(bd.x), by = static_cast<float>(bd.y), bz = static_cast<float>(bd.z);
        const auto fdist = static_cast<float>(dist);
        const auto rel_x = static_cast<float>(c.x - t.x), rel_z = static_cast<float>(c.z - t.z);
        float* illum = w.illum.data();
        float* ray_x = w.ray_x.data();
        float* ray_y = w.ray_y.data();
        float* ray_z = w.ray_z.data();
        if (!distorted) {
            for (int col = 0; col < width; ++col) {
                const float u = static_cast<float>(col) + 0.5f;
                const float dx = ax + u * bx, dy = ay + u * by, dz = az + u * bz;
                const float inv_len = 1.f / std::sqrt(dx * dx + dy * dy + dz * dz);
                illum[col] = 1.f + unevenness * illumination_shape(dx * inv_len, dz * inv_len);
            }
        } else {
            // Through the lens: the ray of each pixel from its undistorted position (x, 1, -y).
            const auto yd = static_cast<float>((v - k.cy) / k.fy);
            const auto inv_fx = static_cast<float>(1.0 / k.fx);
            const auto x0 = static_cast<float>((0.5 - k.cx) / k.fx);
            undistort_span(undistort_scale_.data(), undistort_inv_step_, x0, inv_fx, yd, ray_x, ray_z, width);
            distorted_rays(axes, unevenness, ray_x, ray_y, ray_z, illum, width);
        }

        int t0 = 0, t1 = 0;  // columns where the talent may be
        if (any_talent && v >= v0 && v <= v1) {
            t0 = col0, t1 = col1;
            // Only rays with dy * dist > 0 meet the plane in front of the camera; dy is linear in u,
            // so they form one interval of columns (through a lens, each column is tested instead).
            if (distorted) {
            } else if (std::abs(by) < 1e-12f) {
                t1 = ay * fdist > 0.f ? t1 : t0;
            } else {
                // Clamped before the conversion: with the talent behind the camera u_star can lie
                // far outside the raster (or overflow an int), and [t0, t1) must stay inside it.
                const float u_star = -ay / by;  // dy = 0
                const int c_star =
                    static_cast<int>(std::clamp(std::floor(u_star - 0.5f), -1.f, static_cast<float>(width)));
                if (by * fdist > 0.f) {
                    t0 = std::max(t0, c_star + 1);
                } else {
                    t1 = std::min(t1, c_star + 1);
                }
                t0 = std::min(t0, col1);
                t1 = std::max(t0, t1);
            }
        }
        float* s = w.s.data();
        float* h = w.h.data();
        float* best = w.best.data();
        int* which = w.which.data();
        float* a = w.a.data();
        float* pr = w.pr.data();
        float* pg = w.pg.data();
        float* pb = w.pb.data();
        float* depth = w.depth.data();
        if (t0 < t1) {
            float row_h_lo = -kFar, row_h_hi = kFar;
            bool monotone = false;
            if (!distorted) {
                for (int col = t0; col < t1; ++col) {
                    const float u = static_cast<float>(col) + 0.5f;
                    const float dy = ay + u * by;
                    const bool hit = dy * fdist > 0.f;  // the ray meets the plane in front of the camera
                    const float lam = fdist / (hit ? dy : 1.f);
                    s[col] = hit ? rel_x + lam * (ax + u * bx) : kFar;
                    h[col] = hit ? rel_z + lam * (az + u * bz) : kFar;
                    best[col] = kFar;
                    which[col] = -1;
                }
                // Along a row s and h are monotone functions of u (Moebius) while the ray stays on the
                // plane's side, so a part's columns follow from its s range and its rows from h.
                const float ua = static_cast<float>(t0) + 0.5f, ub = static_cast<float>(t1) - 0.5f;
                monotone = (ay + ua * by) * fdist > 0.f && (ay + ub * by) * fdist > 0.f;
                row_h_lo = monotone ? std::min(h[t0], h[t1 - 1]) : -kFar;
                row_h_hi = monotone ? std::max(h[t0], h[t1 - 1]) : kFar;
            } else {
                // A distorted row is curved on the plane: no monotony, but its h range still culls.
                row_h_lo = kFar, row_h_hi = -kFar;
                for (int col = t0; col < t1; ++col) {
                    const float dy = ray_y[col];
                    const bool hit = dy * fdist > 0.f;
                    const float lam = fdist / (hit ? dy : 1.f);
                    s[col] = hit ? rel_x + lam * ray_x[col] : kFar;
                    h[col] = hit ? rel_z + lam * ray_z[col] : kFar;
                    best[col] = kFar;
                    which[col] = -1;
                    row_h_lo = hit ? std::min(row_h_lo, h[col]) : row_h_lo;
                    row_h_hi = hit ? std::max(row_h_hi, h[col]) : row_h_hi;
                }
            }
            auto columns = [&](float lo_s, float hi_s, float lo_h, float hi_h, int& c0, int& c1) {
                c0 = t0, c1 = t1;
                if (hi_h < row_h_lo || lo_h > row_h_hi) {
                    c0 = c1 = t0;
                    return;
                }
                if (!monotone) {
                    return;
                }
                auto u_of = [&](float sv) {
                    const float rs = sv - rel_x;
                    const float den = rs * by - fdist * bx;
                    return std::abs(den) < 1e-12f ? std::numeric_limits<float>::quiet_NaN()
                                                  : (fdist * ax - rs * ay) / den;
                };
                const float ul = u_of(lo_s), uh = u_of(hi_s);
                if (std::isnan(ul) || std::isnan(uh)) {
                    return;
                }
                c0 = std::max(t0, static_cast<int>(std::floor(std::min(ul, uh) - 0.5f)) - 1);
                c1 = std::min(t1, static_cast<int>(std::ceil(std::max(ul, uh) - 0.5f)) + 2);
                c1 = std::max(c0, c1);
            };
            for (std::size_t i = 0; i + 1 < parts_.size(); ++i) {
                const Part& p = parts_[i];
                int c0 = 0, c1 = 0;
                columns(p.s_min - margin, p.s_max + margin, p.h_min - margin, p.h_max + margin, c0, c1);
                const int idx = static_cast<int>(i);
                switch (p.kind) {
                    case Part::box:
                        nearest_part<&Part::box_distance>(p, idx, s, h, best, which, c0, c1);
                        break;
                    case Part::capsule:
                        nearest_part<&Part::capsule_distance>(p, idx, s, h, best, which, c0, c1);
                        break;
                    case Part::ellipse:
                        nearest_part<&Part::ellipse_distance>(p, idx, s, h, best, which, c0, c1);
                        break;
                }
            }
            for (int col = t0; col < t1; ++col) {
                float al = 0.f, r = 0.f, g = 0.f, bl = 0.f;
                if (which[col] >= 0) {
                    al = ramp(best[col], inv_soft);
                    const Rgb cc = body_colour(parts_, which[col], h[col], sc);
                    r = cc.r * al, g = cc.g * al, bl = cc.b * al;
                }
                a[col] = al, pr[col] = r, pg[col] = g, pb[col] = bl;
                depth[col] = which[col] >= 0 ? std::max(0.f, -best[col]) : 0.f;
            }
            int c0 = 0, c1 = 0;
            columns(head.s_min - fringe_reach, head.s_max + fringe_reach, head.p1 - 0.5f * head.q1,
                    head.h_max + fringe_reach, c0, c1);
            for (int col = c0; col < c1; ++col) {
                if (a[col] < 1.f) {
                    layer_behind(fringe_alpha(head, s[col], h[col], sc), TalentColours::hair, a[col], pr[col], pg[col],
                                 pb[col]);
                }
            }
            columns(veil.s_min - margin, veil.s_max + margin, veil.h_min - margin, veil.h_max + margin, c0, c1);
            veil_span(veil, veil_alpha, inv_soft, s, h, a, pr, pg, pb, c0, c1);
        }

        float* r = w.out_r.data();
        float* g = w.out_g.data();
        float* b = w.out_b.data();
        float* arow = alpha ? alpha->ptr<float>(row) : nullptr;
        float* frow = foreground ? foreground->ptr<float>(row) : nullptr;
        if (!grid) {
            backing_span(illum, backing, r, g, b, 0, t0);
            composite_span(a, pr, pg, pb, depth, illum, backing, spill, inv_spill_depth, r, g, b, t0, t1);
            backing_span(illum, backing, r, g, b, t1, width);
        } else {
            const float* cover = nullptr;
            const float* paper = nullptr;
            if (defocus) {
                const int frame_row = interlaced ? 2 * row + parity : row;
                cover = blurred_cover_.ptr<float>(frame_row + margin_px) + margin_px;
                paper = blurred_paper_.ptr<float>(frame_row + margin_px) + margin_px;
            } else {
                pattern_row(v - 0.5, 0, width, w, w.cover.data(), w.paper.data());
                cover = w.cover.data(), paper = w.paper.data();
            }
            grid_backing_span(illum, cover, paper, backing, ink, light, r, g, b, 0, t0);
            grid_composite_span(a, pr, pg, pb, depth, illum, cover, paper, backing, ink, light, spill, inv_spill_depth,
                                r, g, b, t0, t1);
            grid_backing_span(illum, cover, paper, backing, ink, light, r, g, b, t1, width);
        }
        if (arow) {
            std::fill(arow, arow + t0, 0.f);
            std::copy(a + t0, a + t1, arow + t0);
            std::fill(arow + t1, arow + width, 0.f);
        }
        if (frow) {
            std::fill(frow, frow + 3 * t0, 0.f);
            interleave_span(pr, pg, pb, frow, t0, t1);
            std::fill(frow + 3 * t1, frow + 3 * width, 0.f);
        }

        std::uint8_t* y = out.y.ptr<std::uint8_t>(row);
        std::uint8_t* cb = out.cb.ptr<std::uint8_t>(row);
        std::uint8_t* cr = out.cr.ptr<std::uint8_t>(row);
        codec_.encode(r, g, b, width, y, cb, cr, w.encode.data());
        if (noisy) {
            const std::uint64_t hsh = splitmix64(noise_base + static_cast<std::uint64_t>(row));
            const std::size_t span = kNoiseBankSize - static_cast<std::size_t>(width);
            const std::int8_t* ny = noise_bank_.data() + (hsh % span);
            const std::int8_t* nb = noise_bank_.data() + kNoiseBankSize + ((hsh >> 21) % span);
            const std::int8_t* nr = noise_bank_.data() + kNoiseBankSize + ((hsh >> 42) % span);
            add_noise(y, ny, width);
            add_noise(cb, nb, width / 2);
            add_noise(cr, nr, width / 2);
        }
    };

    in_stripes(rows, do_row);
}

void SyntheticCamera::render_field(const CameraScript& script, std::int64_t index, MonoInstant capture, VideoField& out,
                                   cv::Mat* alpha, cv::Mat* foreground) {
    out.index = index;
    out.parity = format_.parity_of_field(index);
    out.interlaced = format_.interlaced();
    out.capture = capture;
    const tracking::CameraState camera = script.at(capture);
    const int samples = scene_.shutter_samples;
    if (!scene_.grid || !(scene_.shutter > 0.0) || samples <= 1) {
        render(camera, out.parity, static_cast<std::uint64_t>(index), out.image, alpha, foreground);
        return;
    }
    // Instants spread evenly over the open shutter, centred on the capture instant.
    const Rational rate = format_.field_rate();
    const double open_ns = scene_.shutter * 1e9 * static_cast<double>(rate.den) / static_cast<double>(rate.num);
    std::vector<tracking::CameraState>& views = shutter_views_;
    views.clear();
    for (int i = 0; i < samples; ++i) {
        const double offset = open_ns * ((i + 0.5) / samples - 0.5);
        views.push_back(script.at(capture + Duration{std::llround(offset)}));
    }
    // Only the grid is blurred: the talent, alpha and foreground stay those of the capture instant.
    render_views(camera, views, out.parity, static_cast<std::uint64_t>(index), out.image, alpha, foreground);
}

SceneSettings scene_settings_from(config::Table& t) {
    SceneSettings s;
    s.backing = t.colour("backing", s.backing);
    s.unevenness = t.number("unevenness", s.unevenness, 0.0, 0.5);
    s.noise_sigma = t.number("noise_sigma", s.noise_sigma, 0.0, 20.0);
    s.spill = t.number("spill", s.spill, 0.0, 1.0);
    s.spill_depth_m = t.number("spill_depth_m", s.spill_depth_m, 0.001, 1.0);
    const glm::dvec3& tp = s.talent_position;
    const auto p = t.triple("talent_position", {tp.x, tp.y, tp.z}, -100.0, 100.0);
    s.talent_position = glm::dvec3(p[0], p[1], p[2]);
    s.talent_height_m = t.number("talent_height_m", s.talent_height_m, 0.1, 10.0);
    s.edge_softness_m = t.number("edge_softness_m", s.edge_softness_m, 0.0001, 0.1);
    s.veil_alpha = t.number("veil_alpha", s.veil_alpha, 0.0, 1.0);
    s.veil_colour = t.colour("veil_colour", s.veil_colour);
    s.noise_seed =
        static_cast<std::uint64_t>(t.integer("noise_seed", static_cast<std::int64_t>(s.noise_seed), 0, INT64_MAX));
    s.grid_samples = static_cast<int>(t.integer("grid_samples", s.grid_samples, 1, 256));
    const int root = static_cast<int>(std::lround(std::sqrt(s.grid_samples)));
    if (root * root != s.grid_samples) {
        t.fail("grid_samples", "a square number of rays per pixel (1, 4, 9, 16, ..., 256)");
    }
    if (t.has("distortion")) {
        const auto d = t.numbers("distortion", 2, 2, -1.0, 1.0);
        s.distortion_k1 = d[0];
        s.distortion_k2 = d[1];
    }
    s.defocus_px = t.number("defocus_px", s.defocus_px, 0.0, 20.0);
    s.shutter = t.number("shutter", s.shutter, 0.0, 1.0);
    s.shutter_samples = static_cast<int>(t.integer("shutter_samples", s.shutter_samples, 1, 64));
    t.finish();
    return s;
}

}  // namespace vset::sim
