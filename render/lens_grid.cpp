#include "render/lens_grid.hpp"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <limits>

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "core/parallel.hpp"

namespace vset::render {

namespace {

double distorted_radius(double k1, double k2, double r) {
    const double r2 = r * r;
    return r * (1.0 + k1 * r2 + k2 * r2 * r2);
}

// The undistorted radius of distorted radius `rd` on [0, hi], where r_d(r_u) grows monotonically.
double bisect_radius(double k1, double k2, double rd, double hi) {
    double lo = 0.0;
    for (int it = 0; it < 200 && hi - lo > 1e-15 * hi; ++it) {
        const double mid = 0.5 * (lo + hi);
        (distorted_radius(k1, k2, mid) < rd ? lo : hi) = mid;
    }
    return 0.5 * (lo + hi);
}

}  // namespace

double fold_radius(double k1, double k2) {
    // 1 + 3 k1 s + 5 k2 s^2 = 0 in s = r^2: its smallest positive root.
    constexpr double inf = std::numeric_limits<double>::infinity();
    const double a = 5.0 * k2, b = 3.0 * k1;
    double s = inf;
    if (a == 0.0) {
        s = b < 0.0 ? -1.0 / b : inf;
    } else {
        const double disc = b * b - 4.0 * a;
        if (disc >= 0.0) {
            const double q = -0.5 * (b + std::copysign(std::sqrt(disc), b));
            for (const double root : {q / a, q != 0.0 ? 1.0 / q : inf}) {
                if (root > 0.0) {
                    s = std::min(s, root);
                }
            }
        }
    }
    return std::sqrt(s);
}

GridDistortion::GridDistortion(const LensDistortionSettings& settings) : settings_(settings) {}

void GridDistortion::prepare(const FieldLens& lens, double hfov, int step, int cols, int rows) {
    lens_ = lens;
    current_ = lens.interlaced && lens.parity != 0 ? 1 : 0;
    Cache& c = cache_[current_];
    if (c.hfov < 0.0 || c.step != step || c.cols != cols || c.rows != rows ||
        !(std::abs(hfov - c.hfov) <= tracking::deg_to_rad(settings_.hfov_tolerance_deg))) {
        build(c, lens, hfov, step, cols, rows);
    }
    ++fields_;
    fields_clamped_ += c.clamped > 0 ? 1 : 0;
}

void GridDistortion::build(Cache& c, const FieldLens& lens, double hfov, int step, int cols, int rows) {
    c.id = ++builds_;
    c.hfov = hfov;
    c.step = step;
    c.cols = cols;
    c.rows = rows;
    c.clamped = 0;
    const std::size_t n = static_cast<std::size_t>(cols) * static_cast<std::size_t>(rows);
    if (c.scale.size() != n) {  // a new grid size: the only allocation
        c.scale.resize(n);
        c.distorted.resize(2 * n);
        c.undistorted.resize(2 * n);
    }
    const auto [k1, k2] = settings_.coefficients(hfov);
    c.identity = k1 == 0.0 && k2 == 0.0;
    if (c.identity) {
        std::fill(c.scale.begin(), c.scale.end(), 1.0);
        return;
    }
    const double r_fold = fold_radius(k1, k2);
    const double rd_fold = std::isinf(r_fold) ? r_fold : distorted_radius(k1, k2, r_fold);
    const cv::Matx33d K(lens.k.fx, 0.0, lens.k.cx, 0.0, lens.k.fy, lens.k.cy, 0.0, 0.0, 1.0);
    const cv::Vec4d d(k1, k2, 0.0, 0.0);
    const double tolerance = 1e-6 / lens.k.fx;  // normalised: 1e-6 px
    std::atomic<std::int64_t> clamped{0};
    vset::parallel_for(cv::Range(0, rows), [&](const cv::Range& band) {
        const std::size_t first = static_cast<std::size_t>(band.start) * static_cast<std::size_t>(cols);
        const int count = (band.end - band.start) * cols;
        double* in = c.distorted.data() + 2 * first;
        double* out = c.undistorted.data() + 2 * first;
        for (int i = band.start; i < band.end; ++i) {
            for (int j = 0; j < cols; ++j) {
                double* p = in + 2 * (static_cast<std::size_t>(i - band.start) * cols + j);
                p[0] = static_cast<double>(j) * step + 0.5;
                p[1] = lens.frame_v(static_cast<double>(i) * step);
            }
        }
        const cv::Mat src(1, count, CV_64FC2, in), dst(1, count, CV_64FC2, out);
        // To 1e-9 px: far below what shows (1e-12 costs 45 % more).
        cv::undistortPoints(src, dst, K, d, cv::noArray(), cv::noArray(),
                            cv::TermCriteria(cv::TermCriteria::COUNT + cv::TermCriteria::EPS, 100, 1e-9));
        std::int64_t here = 0;
        for (int m = 0; m < count; ++m) {
            const double xd = (in[2 * m] - lens.k.cx) / lens.k.fx;
            const double yd = (in[2 * m + 1] - lens.k.cy) / lens.k.fy;
            const double rd = std::hypot(xd, yd);
            double ru = std::hypot(out[2 * m], out[2 * m + 1]);
            if (rd >= rd_fold) {
                ru = r_fold;  // no undistorted point images here: held at the fold
                ++here;
            } else if (!(std::abs(distorted_radius(k1, k2, ru) - rd) <= tolerance) || ru > r_fold) {
                // Not converged, or onto the branch past the fold.
                double hi = std::isinf(r_fold) ? std::max(rd, 1e-6) : r_fold;
                while (std::isinf(r_fold) && distorted_radius(k1, k2, hi) < rd) {
                    hi *= 2.0;
                }
                ru = bisect_radius(k1, k2, rd, hi);
            }
            c.scale[first + static_cast<std::size_t>(m)] = rd > 0.0 ? ru / rd : 1.0;
        }
        clamped += here;
    });
    c.clamped = clamped;
}

std::string GridDistortion::status() const {
    if (fields_clamped_ == 0) {
        return {};
    }
    return "lens distortion: " + std::to_string(fields_clamped_) + " of " + std::to_string(fields_) +
           " fields reached past the lens's fold (held there; last field " + std::to_string(nodes_clamped()) +
           " grid nodes)";
}

}  // namespace vset::render
