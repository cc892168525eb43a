#include "render/depth_of_field.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include <opencv2/core/hal/intrin.hpp>
#include <opencv2/imgproc.hpp>

#include "core/parallel.hpp"
#include "render/scene.hpp"

namespace vset::render {

namespace {

// Below this sigma (columns) a pixel is sharp: the pass leaves a field whose largest is below it untouched.
constexpr float kSharpSigma = 0.05f;

// The weight with which a pixel of blur `sigma_q` contributes to a blur of `level`: fully when it is
// at least half as blurred, not at all under a quarter (it is in front, in focus).
inline float edge_weight(float sigma_q, float level) {
    const float h = 0.25f * level;
    return h <= 0.f ? 1.f : std::clamp((sigma_q - h) / h, 0.f, 1.f);
}

}  // namespace

namespace {

// c(z) = |a - b / z| (metres on the sensor) with a = f^2 / (N (s - f)) and b = a s: the thin lens's
// CoC written so that a focus at infinity (a = 0, b = f^2 / N) is no special case.
struct ThinLens {
    double a = 0.0;
    double b = 0.0;
};
ThinLens thin_lens(const DepthOfFieldSettings& s, double hfov, double focus_m) {
    const double f = 1e-3 * s.sensor_width_mm / (2.0 * std::tan(0.5 * hfov));  // metres
    ThinLens l;
    if (std::isinf(focus_m)) {
        l.b = f * f / s.f_number;
        return l;
    }
    const double focus = std::max(focus_m, 1.001 * f);
    l.a = f * f / (s.f_number * (focus - f));
    l.b = l.a * focus;
    return l;
}

}  // namespace

double circle_of_confusion_px(const DepthOfFieldSettings& s, double hfov, double focus_m, double z_m, int width) {
    if (!(z_m > 0.0)) {
        return 0.0;
    }
    const ThinLens l = thin_lens(s, hfov, focus_m);
    return std::abs(l.a - l.b / z_m) / (1e-3 * s.sensor_width_mm) * width;
}

float BlurGeometry::sigma(float z) const {
    if (!(z > 0.f)) {
        return 0.f;
    }
    const double sigma = std::min(cap, std::abs(a - b / static_cast<double>(z)));
    return sigma < kSharpSigma ? 0.f : static_cast<float>(sigma);  // in focus: exactly the set
}

namespace {

// One row of the per-pixel blur (BlurGeometry::sigma), four pixels at a time: |a - b / z| capped,
// 0 for no depth (z NaN or <= 0) and under kSharpSigma.
void sigma_row(const BlurGeometry& g, const float* __restrict z, float* __restrict s, int width) {
    const cv::v_float32x4 va = cv::v_setall_f32(static_cast<float>(g.a)),
                          vb = cv::v_setall_f32(static_cast<float>(g.b));
    const cv::v_float32x4 cap = cv::v_setall_f32(static_cast<float>(g.cap)), sharp = cv::v_setall_f32(kSharpSigma);
    const cv::v_float32x4 zero = cv::v_setzero_f32();
    int x = 0;
    for (; x + 4 <= width; x += 4) {
        const cv::v_float32x4 d = cv::v_load(z + x);
        const cv::v_float32x4 sg = cv::v_min(cap, cv::v_abs(va - vb / d));
        cv::v_store(s + x, cv::v_select((d > zero) & (sg >= sharp), sg, zero));  // NaN fails d > 0
    }
    for (; x < width; ++x) {
        s[x] = g.sigma(z[x]);
    }
}

// One row of a level's weights (edge_weight) and weighted R, G, B, interleaved R, G, B, W.
void weight_row(const float* __restrict s, const float* __restrict set, float level, int width,
                float* __restrict rgbw) {
    const float h = 0.25f * level;
    const cv::v_float32x4 vh = cv::v_setall_f32(h), zero = cv::v_setzero_f32(), one = cv::v_setall_f32(1.f);
    int x = 0;
    for (; h > 0.f && x + 4 <= width; x += 4) {
        const cv::v_float32x4 wx = cv::v_min(one, cv::v_max(zero, (cv::v_load(s + x) - vh) / vh));
        cv::v_store_interleave(rgbw + 4 * x, wx * cv::v_load(set + x), wx * cv::v_load(set + width + x),
                               wx * cv::v_load(set + 2 * width + x), wx);
    }
    for (; x < width; ++x) {
        const float w = edge_weight(s[x], level);
        rgbw[4 * x + 0] = w * set[x];
        rgbw[4 * x + 1] = w * set[width + x];
        rgbw[4 * x + 2] = w * set[2 * width + x];
        rgbw[4 * x + 3] = w;
    }
}

// The tent of knot `knot` of `last + 1` knots `first + i * step` apart: a pixel's share of the knot.
struct Tent {
    float first;
    float step;
    float last;
    float knot;
    float operator()(float sg) const {
        const float u = std::clamp((sg - first) / step, 0.f, last);
        return std::max(0.f, 1.f - std::abs(u - knot));
    }
};

// One row of a knot's share into the accumulated set: the level's normalised blur (the set itself
// where the level has no weight, or at the sharp knot) times the pixel's tent; `first` starts it.
void accumulate_row(const float* __restrict s, const float* __restrict set, const float* __restrict rgbw,
                    const Tent& tent, bool sharp, bool first, int width, float* __restrict acc) {
    const cv::v_float32x4 vfirst = cv::v_setall_f32(tent.first), vstep = cv::v_setall_f32(tent.step);
    const cv::v_float32x4 vlast = cv::v_setall_f32(tent.last), vknot = cv::v_setall_f32(tent.knot);
    const cv::v_float32x4 zero = cv::v_setzero_f32(), one = cv::v_setall_f32(1.f), tiny = cv::v_setall_f32(1e-4f);
    int x = 0;
    for (; x + 4 <= width; x += 4) {
        const cv::v_float32x4 u = cv::v_min(vlast, cv::v_max(zero, (cv::v_load(s + x) - vfirst) / vstep));
        const cv::v_float32x4 t = cv::v_max(zero, one - cv::v_abs(u - vknot));
        cv::v_float32x4 vr = cv::v_load(set + x), vg = cv::v_load(set + width + x),
                        vb = cv::v_load(set + 2 * width + x);
        if (!sharp) {
            // A level no neighbour is blurred enough for (a sharp pixel among sharp ones): the set itself.
            cv::v_float32x4 pr, pg, pb, wx;
            cv::v_load_deinterleave(rgbw + 4 * x, pr, pg, pb, wx);
            const cv::v_float32x4 has = wx > tiny;
            const cv::v_float32x4 inv = one / wx;
            vr = cv::v_select(has, pr * inv, vr);
            vg = cv::v_select(has, pg * inv, vg);
            vb = cv::v_select(has, pb * inv, vb);
        }
        if (first) {
            cv::v_store(acc + x, t * vr);
            cv::v_store(acc + width + x, t * vg);
            cv::v_store(acc + 2 * width + x, t * vb);
        } else {
            cv::v_store(acc + x, cv::v_load(acc + x) + t * vr);
            cv::v_store(acc + width + x, cv::v_load(acc + width + x) + t * vg);
            cv::v_store(acc + 2 * width + x, cv::v_load(acc + 2 * width + x) + t * vb);
        }
    }
    for (; x < width; ++x) {
        const float t = tent(s[x]);
        float vr = set[x], vg = set[width + x], vb = set[2 * width + x];
        const float* p = rgbw + 4 * x;
        if (!sharp && p[3] > 1e-4f) {
            const float inv = 1.f / p[3];
            vr = p[0] * inv;
            vg = p[1] * inv;
            vb = p[2] * inv;
        }
        if (first) {
            acc[x] = t * vr;
            acc[width + x] = t * vg;
            acc[2 * width + x] = t * vb;
        } else {
            acc[x] += t * vr;
            acc[width + x] += t * vg;
            acc[2 * width + x] += t * vb;
        }
    }
}

}  // namespace

BlurGeometry blur_geometry(const DepthOfFieldSettings& s, const tracking::CameraState& camera,
                           const VideoFormat& format) {
    BlurGeometry g;
    g.focus_m = camera.focus_m > 0.0 ? camera.focus_m : s.focus_m;
    const ThinLens l = thin_lens(s, camera.hfov, g.focus_m);
    // sigma of the Gaussian with the disc's second moment: diameter / 4.
    const double to_sigma = 0.25 / (1e-3 * s.sensor_width_mm) * format.width;
    g.a = l.a * to_sigma;
    g.b = l.b * to_sigma;
    g.cap = 0.25 * s.max_blur_px;
    g.sigma_scale_y = format.pixel_aspect.value() * (format.interlaced() ? 0.5 : 1.0);
    return g;
}

DepthOfFieldPass::DepthOfFieldPass(const DepthOfFieldSettings& settings, const VideoFormat& format)
    : settings_(settings), format_(format), width_(format.width), rows_(format.field_height()) {
    if (width_ <= 0 || rows_ <= 0) {
        throw std::invalid_argument("depth_of_field: empty video format");
    }
    settings_.levels = std::clamp(settings_.levels, 1, 8);
    settings_.resolution = std::clamp(settings_.resolution, 1, 4);
    const int res = settings_.resolution;
    sigma_.create(rows_, width_, CV_32FC1);
    accum_.create(rows_, 3 * width_, CV_32FC1);
    full_.create(rows_, width_, CV_32FC4);
    // A level is blurred at the coarsest of 1/2, 1/4 (up to 1/resolution) whose own reduction and
    // read-back blur stays under the level's: buffers for each.
    for (int f = 2, i = 0; f <= res; f *= 2, ++i) {
        Reduced& r = reduced_[i];
        r.factor = f;
        const int lw = (width_ + f - 1) / f, lh = (rows_ + f - 1) / f;
        r.scratch.create(lh, lw, CV_32FC4);
        r.blurred.create(lh, lw, CV_32FC4);
        r.scratch1.create(lh, lw, CV_32FC1);
        r.blurred1.create(lh, lw, CV_32FC1);
    }
}

std::string_view DepthOfFieldPass::name() const {
    return effect_name(Effect::depth_of_field);
}

std::string DepthOfFieldPass::describe() const {
    char buf[200];
    std::snprintf(buf, sizeof buf,
                  "f/%.1f on a %.2f mm wide sensor, focus %.2f m when the lens does not report it, blur up to %.0f "
                  "px, %d levels at 1/%d",
                  settings_.f_number, settings_.sensor_width_mm, settings_.focus_m, settings_.max_blur_px,
                  settings_.levels, settings_.resolution);
    return buf;
}

void DepthOfFieldPass::run(cv::Mat& planar_set, cv::Mat& depth, const tracking::CameraState& camera, int parity) {
    static_cast<void>(parity);
    levels_used_ = 0;
    if (planar_set.rows != rows_ || planar_set.cols != 3 * width_ || planar_set.type() != CV_32FC1 ||
        !(camera.hfov > 0.0 && camera.hfov < 3.14159)) {
        return;
    }
    const BlurGeometry g = blur_geometry(settings_, camera, format_);
    const bool have_depth = depth.rows == rows_ && depth.cols == width_ && depth.type() == CV_32FC1;
    if (!have_depth) {
        // Everything at infinity (a panorama, a light field): one blur of the CoC at infinity.
        min_sigma_ = max_sigma_ = g.sigma(std::numeric_limits<float>::infinity());
        if (max_sigma_ >= kSharpSigma) {
            blur_uniformly(planar_set, max_sigma_, g.sigma_scale_y);
        }
        return;
    }
    vset::parallel_for(cv::Range(0, rows_), [&](const cv::Range& rr) {
        for (int r = rr.start; r < rr.end; ++r) {
            sigma_row(g, depth.ptr<float>(r), sigma_.ptr<float>(r), width_);
        }
    });
    double lo = 0.0, hi = 0.0;
    cv::minMaxLoc(sigma_, &lo, &hi);
    min_sigma_ = static_cast<float>(lo);
    max_sigma_ = static_cast<float>(hi);
    if (max_sigma_ < kSharpSigma) {
        return;  // all in focus: the set as rendered
    }
    if (max_sigma_ - min_sigma_ <= 1e-3f * max_sigma_) {
        blur_uniformly(planar_set, max_sigma_, g.sigma_scale_y);
        return;
    }
    // The levels over this field's own range of blur, evenly spaced: knots first + i * step, the
    // sharp set itself at knot 0 when some pixel is (nearly) sharp. Each pixel takes the two knots
    // around its sigma, weighted by a tent (a linear blend).
    const int n = settings_.levels;
    float first = 0.f, step = 0.f;
    int knots = 0;
    bool sharp_knot = false;
    if (min_sigma_ < 0.25f || n == 1) {
        sharp_knot = true;
        step = max_sigma_ / static_cast<float>(n);
        knots = n + 1;
    } else {
        first = min_sigma_;
        step = (max_sigma_ - min_sigma_) / static_cast<float>(n - 1);
        knots = n;
    }
    for (int knot = 0; knot < knots; ++knot) {
        const bool sharp = sharp_knot && knot == 0;
        const float level = first + step * static_cast<float>(knot);
        if (!sharp) {
            // This level's weights and weighted colour at full resolution, then (reduced,) blurred by
            // what the reduction and the bilinear read-back have not already blurred, and back up.
            vset::parallel_for(cv::Range(0, rows_), [&](const cv::Range& rr) {
                for (int r = rr.start; r < rr.end; ++r) {
                    weight_row(sigma_.ptr<float>(r), planar_set.ptr<float>(r), level, width_, full_.ptr<float>(r));
                }
            });
            // The coarsest raster whose reduction (a box) and bilinear read-back (a tent), variance
            // factor^2 / 4 together, leave some of the level's own blur to do.
            const Raster at = raster_for(level, g.sigma_scale_y);
            const int factor = at.factor;
            const double sx = at.sx, sy = at.sy;
            if (factor == 1) {
                if (sx > 0.0) {
                    cv::GaussianBlur(full_, full_, cv::Size(0, 0), sx, sy, cv::BORDER_REPLICATE);
                }
            } else {
                Reduced& low = reduced_[factor == 2 ? 0 : 1];
                cv::resize(full_, low.scratch, low.scratch.size(), 0.0, 0.0, cv::INTER_AREA);
                if (sx > 0.0) {
                    cv::GaussianBlur(low.scratch, low.blurred, cv::Size(0, 0), sx, sy, cv::BORDER_REPLICATE);
                } else {
                    low.scratch.copyTo(low.blurred);
                }
                cv::resize(low.blurred, full_, full_.size(), 0.0, 0.0, cv::INTER_LINEAR);
            }
            ++levels_used_;
        }
        const Tent tent{first, step, static_cast<float>(knots - 1), static_cast<float>(knot)};
        vset::parallel_for(cv::Range(0, rows_), [&](const cv::Range& rr) {
            for (int r = rr.start; r < rr.end; ++r) {
                accumulate_row(sigma_.ptr<float>(r), planar_set.ptr<float>(r), full_.ptr<float>(r), tent, sharp,
                               knot == 0, width_, accum_.ptr<float>(r));
            }
        });
    }
    cv::swap(planar_set, accum_);  // the compositor's buffer becomes this pass's for the next field
}

DepthOfFieldPass::Raster DepthOfFieldPass::raster_for(float level, double scale_y) const {
    // The coarsest raster whose reduction (a box) and bilinear read-back (a tent), variance
    // factor^2 / 4 together, leave some of the level's own blur to do.
    Raster r;
    r.factor = settings_.resolution;
    while (r.factor > 1 && 0.5 * r.factor > level) {
        r.factor /= 2;
    }
    const double residual = static_cast<double>(level) * level - (r.factor > 1 ? 0.25 * r.factor * r.factor : 0.0);
    r.sx = std::sqrt(std::max(0.0, residual)) / r.factor;
    r.sy = std::max(r.sx * scale_y, 1e-3);
    return r;
}

void DepthOfFieldPass::blur_uniformly(cv::Mat& planar_set, float sigma, double scale_y) {
    // Every weight is 1: each channel blurred where it lies (ISOLATED: an ROI's filter must not
    // read the next channel past its edge).
    const Raster at = raster_for(sigma, scale_y);
    for (int c = 0; c < 3; ++c) {
        cv::Mat plane = planar_set(cv::Rect(c * width_, 0, width_, rows_));
        if (at.factor == 1) {
            cv::GaussianBlur(plane, plane, cv::Size(0, 0), at.sx, at.sy, cv::BORDER_REPLICATE | cv::BORDER_ISOLATED);
            continue;
        }
        Reduced& low = reduced_[at.factor == 2 ? 0 : 1];
        cv::resize(plane, low.scratch1, low.scratch1.size(), 0.0, 0.0, cv::INTER_AREA);
        if (at.sx > 0.0) {
            cv::GaussianBlur(low.scratch1, low.blurred1, cv::Size(0, 0), at.sx, at.sy, cv::BORDER_REPLICATE);
        } else {
            low.scratch1.copyTo(low.blurred1);
        }
        cv::resize(low.blurred1, plane, plane.size(), 0.0, 0.0, cv::INTER_LINEAR);
    }
    levels_used_ = 1;
}

std::unique_ptr<SetPass> DepthOfFieldPass::at_quality(const QualityLevel& level) const {
    DepthOfFieldSettings s = settings_;
    if (level.dof_levels > 0) {
        s.levels = level.dof_levels;
    }
    if (level.dof_resolution > 0) {
        s.resolution = level.dof_resolution;
    }
    if (s.levels == settings_.levels && s.resolution == settings_.resolution) {
        return nullptr;
    }
    return std::make_unique<DepthOfFieldPass>(s, format_);
}

cv::Mat reference_depth_of_field(const DepthOfFieldSettings& s, const VideoFormat& format,
                                 const tracking::CameraState& camera, const cv::Mat& planar_set, const cv::Mat& depth,
                                 int row_step) {
    const int width = format.width;
    const int rows = format.field_height();
    const BlurGeometry g = blur_geometry(s, camera, format);
    cv::Mat sigma(rows, width, CV_32FC1);
    for (int r = 0; r < rows; ++r) {
        for (int x = 0; x < width; ++x) {
            sigma.at<float>(r, x) =
                g.sigma(depth.empty() ? std::numeric_limits<float>::infinity() : depth.at<float>(r, x));
        }
    }
    cv::Mat out = planar_set.clone();
    const int step = std::max(1, row_step);
    vset::parallel_for(cv::Range(0, (rows + step - 1) / step), [&](const cv::Range& range) {
        for (int i = range.start; i < range.end; ++i) {
            const int r = i * step;
            for (int x = 0; x < width; ++x) {
                const float sp = sigma.at<float>(r, x);
                if (sp < kSharpSigma) {
                    continue;
                }
                const double sx = sp;
                const double sy = std::max(1e-3, sp * g.sigma_scale_y);
                const int rx = static_cast<int>(std::ceil(3.0 * sx));
                const int ry = static_cast<int>(std::ceil(3.0 * sy));
                double acc[3] = {0.0, 0.0, 0.0};
                double wsum = 0.0;
                for (int dy = -ry; dy <= ry; ++dy) {
                    const int yy = std::clamp(r + dy, 0, rows - 1);
                    const double gy = std::exp(-0.5 * dy * dy / (sy * sy));
                    const float* srow = sigma.ptr<float>(yy);
                    const float* set = planar_set.ptr<float>(yy);
                    for (int dx = -rx; dx <= rx; ++dx) {
                        const int xx = std::clamp(x + dx, 0, width - 1);
                        const double w = gy * std::exp(-0.5 * dx * dx / (sx * sx)) * edge_weight(srow[xx], sp);
                        wsum += w;
                        for (int c = 0; c < 3; ++c) {
                            acc[c] += w * set[c * width + xx];
                        }
                    }
                }
                if (wsum > 0.0) {
                    for (int c = 0; c < 3; ++c) {
                        out.ptr<float>(r)[c * width + x] = static_cast<float>(acc[c] / wsum);
                    }
                }
            }
        }
    });
    return out;
}

}  // namespace vset::render
