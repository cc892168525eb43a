#include "render/depth_of_field.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include <opencv2/imgproc.hpp>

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
    const int res = std::max(1, settings_.resolution);
    low_w_ = (width_ + res - 1) / res;
    low_h_ = (rows_ + res - 1) / res;
    sigma_.create(rows_, width_, CV_32FC1);
    weight_.create(rows_, width_, CV_32FC1);
    premul_.create(rows_, width_, CV_32FC1);
    if (res > 1) {
        source_.create(low_h_, low_w_, CV_32FC1);  // a level's plane before its blur
    }
    const int levels = std::clamp(settings_.levels, 1, 8);
    level_planes_.resize(static_cast<std::size_t>(levels));
    for (auto& planes : level_planes_) {
        planes.resize(4);
        for (cv::Mat& p : planes) {
            p.create(low_h_, low_w_, CV_32FC1);
        }
    }
    knots_.reserve(static_cast<std::size_t>(levels) + 1);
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
    cv::parallel_for_(cv::Range(0, rows_), [&](const cv::Range& rr) {
        for (int r = rr.start; r < rr.end; ++r) {
            float* s = sigma_.ptr<float>(r);
            if (!have_depth) {
                std::fill(s, s + width_, g.sigma(std::numeric_limits<float>::infinity()));
                continue;
            }
            const float* z = depth.ptr<float>(r);
            for (int x = 0; x < width_; ++x) {
                s[x] = g.sigma(z[x]);
            }
        }
    });
    double lo = 0.0, hi = 0.0;
    cv::minMaxLoc(sigma_, &lo, &hi);
    min_sigma_ = static_cast<float>(lo);
    max_sigma_ = static_cast<float>(hi);
    if (max_sigma_ < kSharpSigma) {
        return;  // all in focus: the set as rendered
    }
    // The levels over this field's own range of blur; knot -1: the sharp set.
    const int n = static_cast<int>(level_planes_.size());
    knots_.clear();
    if (max_sigma_ - min_sigma_ <= 1e-3f * max_sigma_) {
        knots_.push_back(max_sigma_);  // uniform blur (a picture without depth): one exact level
    } else if (min_sigma_ < 0.25f || n == 1) {
        knots_.push_back(-1.f);
        for (int k = 1; k <= n; ++k) {
            knots_.push_back(max_sigma_ * static_cast<float>(k) / static_cast<float>(n));
        }
    } else {
        for (int k = 0; k < n; ++k) {
            knots_.push_back(min_sigma_ +
                             (max_sigma_ - min_sigma_) * static_cast<float>(k) / static_cast<float>(n - 1));
        }
    }
    const int res = std::max(1, settings_.resolution);
    const cv::Rect plane_roi[3] = {cv::Rect(0, 0, width_, rows_), cv::Rect(width_, 0, width_, rows_),
                                   cv::Rect(2 * width_, 0, width_, rows_)};
    // Each level: weight, weighted colour, reduced, blurred (what the reduction and the bilinear
    // read-back blur already taken off the sigma).
    int level = 0;
    for (const float knot : knots_) {
        if (knot < 0.f) {
            continue;
        }
        std::vector<cv::Mat>& planes = level_planes_[static_cast<std::size_t>(level++)];
        cv::parallel_for_(cv::Range(0, rows_), [&](const cv::Range& rr) {
            for (int r = rr.start; r < rr.end; ++r) {
                const float* s = sigma_.ptr<float>(r);
                float* w = weight_.ptr<float>(r);
                for (int x = 0; x < width_; ++x) {
                    w[x] = edge_weight(s[x], knot);
                }
            }
        });
        const double residual = static_cast<double>(knot) * knot - (res > 1 ? 0.25 * res * res : 0.0);
        const double sx = std::sqrt(std::max(0.0, residual)) / res;
        const double sy = sx * g.sigma_scale_y;
        const auto blur = [&](const cv::Mat& full, cv::Mat& out) {
            const cv::Mat* src = &full;
            if (res > 1) {
                cv::resize(full, source_, source_.size(), 0.0, 0.0, cv::INTER_AREA);
                src = &source_;
            }
            if (sx > 0.0) {
                cv::GaussianBlur(*src, out, cv::Size(0, 0), sx, std::max(sy, 1e-3), cv::BORDER_REPLICATE);
            } else {
                src->copyTo(out);
            }
        };
        for (int c = 0; c < 3; ++c) {
            cv::multiply(planar_set(plane_roi[c]), weight_, premul_);
            blur(premul_, planes[static_cast<std::size_t>(c)]);
        }
        blur(weight_, planes[3]);
    }
    levels_used_ = level;

    // The gather: per pixel the two knots around its sigma, each level read back bilinearly.
    const float scale_x = static_cast<float>(low_w_) / static_cast<float>(width_);
    const float scale_y = static_cast<float>(low_h_) / static_cast<float>(rows_);
    const int knots = static_cast<int>(knots_.size());
    cv::parallel_for_(cv::Range(0, rows_), [&](const cv::Range& rr) {
        for (int r = rr.start; r < rr.end; ++r) {
            const float fy =
                std::clamp((static_cast<float>(r) + 0.5f) * scale_y - 0.5f, 0.f, static_cast<float>(low_h_ - 1));
            const int y0 = static_cast<int>(fy);
            const int y1 = std::min(y0 + 1, low_h_ - 1);
            const float ty = fy - static_cast<float>(y0);
            const float* s = sigma_.ptr<float>(r);
            float* out = planar_set.ptr<float>(r);
            for (int x = 0; x < width_; ++x) {
                const float sg = s[x];
                // The knot pair: [k, k + 1] with knots_[k] <= sg (or the first).
                int k = 0;
                while (k + 2 < knots && knots_[static_cast<std::size_t>(k) + 1] < sg) {
                    ++k;
                }
                const float ka = std::max(0.f, knots_[static_cast<std::size_t>(k)]);
                const float kb = knots > 1 ? knots_[static_cast<std::size_t>(k) + 1] : ka;
                const float t = kb > ka ? std::clamp((sg - ka) / (kb - ka), 0.f, 1.f) : 0.f;
                const float fx =
                    std::clamp((static_cast<float>(x) + 0.5f) * scale_x - 0.5f, 0.f, static_cast<float>(low_w_ - 1));
                const int x0 = static_cast<int>(fx);
                const int x1 = std::min(x0 + 1, low_w_ - 1);
                const float tx = fx - static_cast<float>(x0);
                float value[2][3];
                for (int j = 0; j < 2; ++j) {
                    const int knot = std::min(k + j, knots - 1);
                    const bool sharp = knots_[static_cast<std::size_t>(knot)] < 0.f;
                    // Level index: knots after the sharp one are levels 0, 1, ...
                    const int li = knot - (knots_[0] < 0.f ? 1 : 0);
                    float wsum = 0.f;
                    float c[3] = {0.f, 0.f, 0.f};
                    if (!sharp) {
                        const std::vector<cv::Mat>& p = level_planes_[static_cast<std::size_t>(li)];
                        const auto bil = [&](const cv::Mat& m) {
                            const float* a = m.ptr<float>(y0);
                            const float* b = m.ptr<float>(y1);
                            const float top = a[x0] + tx * (a[x1] - a[x0]);
                            const float bottom = b[x0] + tx * (b[x1] - b[x0]);
                            return top + ty * (bottom - top);
                        };
                        wsum = bil(p[3]);
                        for (int ch = 0; ch < 3; ++ch) {
                            c[ch] = bil(p[static_cast<std::size_t>(ch)]);
                        }
                    }
                    for (int ch = 0; ch < 3; ++ch) {
                        // No neighbour as blurred as the level (a sharp pixel among sharp ones): the set itself.
                        value[j][ch] = wsum > 1e-4f ? c[ch] / wsum : out[ch * width_ + x];
                    }
                }
                for (int ch = 0; ch < 3; ++ch) {
                    out[ch * width_ + x] = value[0][ch] + t * (value[1][ch] - value[0][ch]);
                }
            }
        }
    });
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
    cv::parallel_for_(cv::Range(0, (rows + step - 1) / step), [&](const cv::Range& range) {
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
