#include "sim/synthetic_camera.hpp"

#include "sim/sample_random.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include <opencv2/core/utility.hpp>

#include "config/reader.hpp"
#include "sim/camera_script.hpp"

namespace vset::sim {

namespace {

constexpr std::size_t kNoiseBankSize = std::size_t{1} << 20;
constexpr int kStripes = 16;   // rows are split into this many stripes, each with its own scratch
constexpr float kFar = 1e30f;  // "no part here" distance, and the s of rays that miss the plane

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

// Per-stripe scratch: one row of every intermediate, structure of arrays.
struct SyntheticCamera::Scratch {
    std::vector<float> s, h, best, illum, a, pr, pg, pb, depth, out_r, out_g, out_b, encode;
    std::vector<int> which;
    explicit Scratch(int width) {
        const auto w = static_cast<std::size_t>(width);
        for (auto* v : {&s, &h, &best, &illum, &a, &pr, &pg, &pb, &depth, &out_r, &out_g, &out_b}) {
            v->assign(w, 0.f);
        }
        encode.assign(3 * w, 0.f);
        which.assign(w, -1);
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
    scratch_.reserve(kStripes);
    for (int i = 0; i < kStripes; ++i) {
        scratch_.emplace_back(format_.width);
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

void SyntheticCamera::render(const tracking::CameraState& cam, int parity, std::uint64_t noise_key, Image422& out,
                             cv::Mat* alpha, cv::Mat* foreground) {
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
    {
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
        for (int col = 0; col < width; ++col) {
            const float u = static_cast<float>(col) + 0.5f;
            const float dx = ax + u * bx, dy = ay + u * by, dz = az + u * bz;
            const float inv_len = 1.f / std::sqrt(dx * dx + dy * dy + dz * dz);
            illum[col] = 1.f + unevenness * illumination_shape(dx * inv_len, dz * inv_len);
        }

        int t0 = 0, t1 = 0;  // columns where the talent may be
        if (any_talent && v >= v0 && v <= v1) {
            t0 = col0, t1 = col1;
            // Only rays with dy * dist > 0 meet the plane in front of the camera; dy is linear in u,
            // so they form one interval of columns.
            if (std::abs(by) < 1e-12f) {
                t1 = ay * fdist > 0.f ? t1 : t0;
            } else {
                const float u_star = -ay / by;  // dy = 0
                const int c_star = static_cast<int>(std::floor(u_star - 0.5f));
                if (by * fdist > 0.f) {
                    t0 = std::max(t0, c_star + 1);
                } else {
                    t1 = std::min(t1, c_star + 1);
                }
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
            const bool monotone = (ay + ua * by) * fdist > 0.f && (ay + ub * by) * fdist > 0.f;
            const float row_h_lo = monotone ? std::min(h[t0], h[t1 - 1]) : -kFar;
            const float row_h_hi = monotone ? std::max(h[t0], h[t1 - 1]) : kFar;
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
        backing_span(illum, backing, r, g, b, 0, t0);
        composite_span(a, pr, pg, pb, depth, illum, backing, spill, inv_spill_depth, r, g, b, t0, t1);
        backing_span(illum, backing, r, g, b, t1, width);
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

    auto stripes = [&](const cv::Range& r) {
        for (int stripe = r.start; stripe < r.end; ++stripe) {
            Scratch& w = scratch_[static_cast<std::size_t>(stripe)];
            const int row_begin = rows * stripe / kStripes;
            const int row_end = rows * (stripe + 1) / kStripes;
            for (int row = row_begin; row < row_end; ++row) {
                do_row(row, w);
            }
        }
    };
    if (parallel_) {
        cv::parallel_for_(cv::Range(0, kStripes), stripes, kStripes);
    } else {
        stripes(cv::Range(0, kStripes));
    }
}

void SyntheticCamera::render_field(const CameraScript& script, std::int64_t index, MonoInstant capture, VideoField& out,
                                   cv::Mat* alpha, cv::Mat* foreground) {
    out.index = index;
    out.parity = format_.parity_of_field(index);
    out.interlaced = format_.interlaced();
    out.capture = capture;
    render(script.at(capture), out.parity, static_cast<std::uint64_t>(index), out.image, alpha, foreground);
}

SceneSettings scene_settings_from(config::Table& t) {
    SceneSettings s;
    if (t.has("backing")) {
        const auto b = t.numbers("backing", 3, 3, 0.0, 1.0);
        s.backing = Rgb{static_cast<float>(b[0]), static_cast<float>(b[1]), static_cast<float>(b[2])};
    }
    s.unevenness = t.number("unevenness", s.unevenness, 0.0, 0.5);
    s.noise_sigma = t.number("noise_sigma", s.noise_sigma, 0.0, 20.0);
    s.spill = t.number("spill", s.spill, 0.0, 1.0);
    s.spill_depth_m = t.number("spill_depth_m", s.spill_depth_m, 0.001, 1.0);
    if (t.has("talent_position")) {
        const auto p = t.numbers("talent_position", 3, 3, -100.0, 100.0);
        s.talent_position = glm::dvec3(p[0], p[1], p[2]);
    }
    s.talent_height_m = t.number("talent_height_m", s.talent_height_m, 0.1, 10.0);
    s.edge_softness_m = t.number("edge_softness_m", s.edge_softness_m, 0.0001, 0.1);
    s.veil_alpha = t.number("veil_alpha", s.veil_alpha, 0.0, 1.0);
    if (t.has("veil_colour")) {
        const auto c = t.numbers("veil_colour", 3, 3, 0.0, 1.0);
        s.veil_colour = Rgb{static_cast<float>(c[0]), static_cast<float>(c[1]), static_cast<float>(c[2])};
    }
    s.noise_seed =
        static_cast<std::uint64_t>(t.integer("noise_seed", static_cast<std::int64_t>(s.noise_seed), 0, INT64_MAX));
    t.finish();
    return s;
}

}  // namespace vset::sim
