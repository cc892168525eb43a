#include "tracking/grid_tracker.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <stdexcept>

#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>
#include <glm/mat3x3.hpp>
#include <opencv2/aruco.hpp>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/hal/intrin.hpp>
#include <opencv2/imgproc.hpp>

#include "core/row_codec.hpp"

namespace vset::tracking {

namespace {

// The detection channel in 8 bits: ink at 64, paper at 192, so the +-12% of uneven light (which
// moves the projection by about 0.3 for the default greens) and noise stay inside 0..255.
constexpr float kChannelInk = 64.f;
constexpr float kChannelGain = 128.f;

// Two refined planar solutions whose sums of squared residuals differ by less than this many
// residual variances are the fronto-parallel ambiguity (a likelihood ratio below e^4.5, ~90).
constexpr double kAmbiguityChi2 = 9.0;
// Both planar solutions are refined unless the second's closed-form RMS is this many times the first's.
constexpr double kRefineBothRatio = 3.0;
// Refined solutions closer than this (radians) are one solution.
constexpr double kSameSolutionRad = 1e-3;
// Board points whose spread has its smallest singular value below this fraction of its largest
// lie too close to a line to fix a pose.
constexpr double kMinSpreadRatio = 0.05;
constexpr double kMinHfov = deg_to_rad(0.5);
constexpr double kMaxHfov = deg_to_rad(150.0);
// Adaptive-threshold windows (working pixels): the first, and the step to the next.
constexpr int kThresholdWindowMin = 15;
constexpr int kThresholdWindowStep = 16;
// auto_scale: the smaller markers (first quartile) stay at least this many working pixels across,
// at most 1 / kCoarsestN of the field's columns.
constexpr double kAutoMarkerPx = 24.0;
constexpr int kCoarsestN = 4;
// A full-resolution window at least this many working pixels and kReachMinPx pixels wide refines
// a predicted corner without the working-scale pass first (smaller windows converge short of it:
// 0.23 against 0.12 px RMS with 6-pixel windows at 640 x 360).
constexpr double kReachWorkingPx = 3.0;
constexpr int kReachMinPx = 10;
// After the fit, residuals beyond this many robust standard deviations (and the floor, pixels)
// are outliers.
constexpr double kResidualSigmas = 4.0;
constexpr double kResidualFloorPx = 0.3;
// The smallest per-coordinate standard deviation the covariance assumes (pixels): sharp, noise-free
// corners still scatter by about this much (8-bit codes, 4:2:2 chroma, pixel sampling).
constexpr double kSigmaFloorPx = 0.07;
// Refinement windows fill this fraction of the margin between a corner and its markers.
constexpr double kWindowFill = 0.8;
// How far (pixels) a refined corner may move before it is treated as lost in its window.
constexpr double kMaxRefineShift = 1.0;

std::int64_t elapsed_ns(std::chrono::steady_clock::time_point since) {
    return std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now() - since).count();
}

bool finite(double v) {
    return std::isfinite(v);
}

// World (camera.hpp's vset camera axes: x right, y forward, z up) vs OpenCV's camera axes
// (x right, y down, z forward): OpenCV cam = (x, -z, y) of vset cam.
const cv::Matx33d kVsetToCv(1, 0, 0, 0, 0, -1, 0, 1, 0);

cv::Matx33d skew(const cv::Vec3d& v) {
    return cv::Matx33d(0, -v[2], v[1], v[2], 0, -v[0], -v[1], v[0], 0);
}

glm::dquat quat_from(const cv::Matx33d& m) {
    glm::dmat3 g;
    for (int r = 0; r < 3; ++r) {
        for (int c = 0; c < 3; ++c) {
            g[c][r] = m(r, c);  // glm is column-major
        }
    }
    return glm::normalize(glm::quat_cast(g));
}

// Focal length (pixels) of the pinhole with principal point `c`, square pixels after dividing
// rows by `aspect` and zero skew that maps the board plane by `h` (board metres -> pixels): the
// two constraints of a planar homography on the image of the absolute conic (Zhang), solved in
// the least-squares sense for 1 / f^2. 0 when the view does not determine it (square-on).
double focal_from_homography(const cv::Matx33d& h, const cv::Point2d& c, double aspect, double unit) {
    // To coordinates centred on the principal point, in units of `unit` pixels, square pixels.
    const cv::Matx33d t(1.0 / unit, 0, -c.x / unit, 0, 1.0 / (unit * aspect), -c.y / (unit * aspect), 0, 0, 1);
    cv::Matx33d n = t * h;
    n *= 1.0 / cv::norm(n);
    const double a1 = n(0, 0), b1 = n(1, 0), c1 = n(2, 0);
    const double a2 = n(0, 1), b2 = n(1, 1), c2 = n(2, 1);
    const double p = a1 * a2 + b1 * b2, q = c1 * c2;                                // p w + q = 0
    const double r = a1 * a1 + b1 * b1 - a2 * a2 - b2 * b2, s = c1 * c1 - c2 * c2;  // r w + s = 0
    const double den = p * p + r * r;
    if (!(den > 0.0)) {
        return 0.0;
    }
    const double w = -(p * q + r * s) / den;
    if (!(w > 0.0) || !finite(w)) {
        return 0.0;
    }
    return unit / std::sqrt(w);
}

// The reprojection residuals of the pose (board -> OpenCV camera rotation vector, translation)
// and, when it is estimated, the focal length (in units of `unit` pixels), with their Jacobian
// from cv::projectPoints.
class Reprojection {
public:
    // `f`: the focal length when it is known (6 parameters), 0 to estimate it (7).
    Reprojection(const std::vector<cv::Point3f>& object, const std::vector<cv::Point2f>& image, const cv::Point2d& c,
                 double aspect, double unit, double f, const cv::Mat& dist)
        : object_(object), image_(image), c_(c), aspect_(aspect), unit_(unit), f_(f), dist_(dist) {}

    int parameters() const { return f_ == 0.0 ? 7 : 6; }

    // Residuals (2n x 1) at x; the Jacobian (2n x parameters) when j is given. False when x is
    // not a camera.
    bool operator()(const cv::Mat& x, cv::Mat& r, cv::Mat* j) const {
        const double* p = x.ptr<double>();
        const double f = f_ == 0.0 ? p[6] * unit_ : f_;
        if (!(f > 0.0) || !finite(f)) {
            return false;
        }
        const cv::Matx33d k(f, 0, c_.x, 0, f * aspect_, c_.y, 0, 0, 1);
        const cv::Vec3d rvec(p[0], p[1], p[2]), tvec(p[3], p[4], p[5]);
        const int n = static_cast<int>(object_.size());
        if (j) {
            cv::projectPoints(object_, rvec, tvec, k, dist_, projected_, jacobian_);
            j->create(2 * n, parameters(), CV_64F);
            for (int i = 0; i < 2 * n; ++i) {
                const double* src = jacobian_.ptr<double>(i);
                double* dst = j->ptr<double>(i);
                std::copy_n(src, 6, dst);
                if (f_ == 0.0) {
                    dst[6] = (src[6] + aspect_ * src[7]) * unit_;  // fx = f, fy = aspect f
                }
            }
        } else {
            cv::projectPoints(object_, rvec, tvec, k, dist_, projected_);
        }
        r.create(2 * n, 1, CV_64F);
        for (int i = 0; i < n; ++i) {
            const std::size_t u = static_cast<std::size_t>(i);
            r.at<double>(2 * i) = projected_[u].x - image_[u].x;
            r.at<double>(2 * i + 1) = projected_[u].y - image_[u].y;
        }
        return cv::checkRange(r);
    }

private:
    const std::vector<cv::Point3f>& object_;
    const std::vector<cv::Point2f>& image_;
    cv::Point2d c_;
    double aspect_;
    double unit_;
    double f_;
    cv::Mat dist_;
    mutable std::vector<cv::Point2f> projected_;
    mutable cv::Mat jacobian_;
};

// Levenberg-Marquardt (Marquardt's scaling by diag(J^T J)) on the residuals, at most `iterations`
// Jacobians. Neither cv::solvePnPRefineLM nor cv::LMSolver is used: in the long valley of a narrow
// lens, where rotation and translation trade off (J^T J conditioned ~1e6), both stop where their
// first Gauss-Newton step overshoots, at 0.21 px RMS where the minimum has 0.15 px.
void levenberg_marquardt(const Reprojection& fn, cv::Mat& x, int iterations) {
    cv::Mat r, j;
    if (!fn(x, r, &j)) {
        return;
    }
    double cost = r.dot(r);
    double lambda = 1e-3;
    cv::Mat r_new, x_new;
    for (int it = 0; it < iterations; ++it) {
        const cv::Mat a = j.t() * j;
        const cv::Mat g = j.t() * r;
        bool accepted = false;
        while (!accepted && lambda < 1e12) {
            cv::Mat damped = a.clone();
            for (int k = 0; k < a.rows; ++k) {
                damped.at<double>(k, k) += lambda * std::max(a.at<double>(k, k), 1e-12);
            }
            cv::Mat dx;
            if (!cv::solve(damped, -g, dx, cv::DECOMP_CHOLESKY)) {
                lambda *= 10.0;
                continue;
            }
            x_new = x + dx;
            if (fn(x_new, r_new, nullptr) && r_new.dot(r_new) < cost) {
                const double gain = cost - r_new.dot(r_new);
                accepted = true;
                x_new.copyTo(x);
                cost -= gain;
                lambda = std::max(lambda * 0.1, 1e-12);
                if (gain <= 1e-14 * cost || cv::norm(dx) <= 1e-12 * (cv::norm(x) + 1e-12)) {
                    return;  // converged
                }
            } else {
                lambda *= 10.0;
            }
        }
        if (!accepted || !fn(x, r, &j)) {
            return;  // no step lowers the cost: a minimum
        }
    }
}

}  // namespace

struct GridTracker::Impl {
    VideoFormat format;
    RowCodec codec;
    MatteFunction matte_fn;
    cv::Ptr<cv::aruco::DetectorParameters> params;
    int base_n = 1;  // 1 / settings.scale
    int next_n = 0;  // auto_scale's choice for the next field (0: base_n)
    int nx = 1;      // working pixel = nx field columns x ny field rows
    int ny = 1;
    int work_w = 0;  // working raster
    int work_h = 0;
    double aspect = 1.0;  // pixel aspect (width / height)
    // 8-bit channel = offset + w . rgb (linear).
    float wr = 0.f, wg = 0.f, wb = 0.f, offset = 0.f;
    // Own corner interpolation: board marker index of each dictionary id (-1: not on the board),
    // and the corners each board marker is a nearest neighbour of.
    std::vector<int> marker_index;
    std::vector<std::vector<int>> marker_corners;

    cv::Mat channel;       // working scale, CV_8UC1
    cv::Mat matte;         // working scale, CV_32FC1
    cv::Mat full_channel;  // field resolution, CV_8UC1, filled only around corners
    std::vector<float> row_r, row_g, row_b;
    cv::Mat small_y, small_cb, small_cr;  // the field's planes shrunk to the working scale
    std::array<cv::Mat, 2> halves;        // intermediate steps of area_shrink
    std::vector<GridPoint> points;

    // The previous measured field (board -> OpenCV camera), for the planar ambiguity and the ROI.
    bool have_previous = false;
    cv::Vec3d prev_rvec, prev_tvec;
    double prev_hfov = 0.0;
    cv::Rect prev_box;      // field coordinates of the board's outline at the previous pose
    bool used_roi = false;  // the last measure() looked only inside a predicted region

    Impl(const VideoFormat& f, MatteFunction m) : format(f), codec(f.matrix), matte_fn(std::move(m)) {}

    // Working pixels of n field columns by as many rows as keep them square in the frame.
    void set_scale(int n) {
        nx = n;
        ny = format.interlaced() ? std::max(1, n / 2) : n;
        work_w = (format.width / nx) & ~1;
        work_h = format.field_height() / ny;
        if (channel.rows != work_h || channel.cols != work_w) {
            channel.create(work_h, work_w, CV_8UC1);
            channel.setTo(cv::Scalar(kChannelInk));
            if (matte_fn) {
                matte.create(work_h, work_w, CV_32FC1);
                matte.setTo(cv::Scalar(0.0));
            }
            small_y.create(work_h, work_w, CV_8UC1);
            small_cb.create(work_h, work_w / 2, CV_8UC1);
            small_cr.create(work_h, work_w / 2, CV_8UC1);
        }
    }

    // Decodes field row `row` between columns x0 (even) and x0 + width (even) into row_r/g/b.
    void decode_field_row(const Image422& img, int row, int x0, int width) {
        const std::uint8_t* y = img.y.ptr<std::uint8_t>(row) + x0;
        const std::uint8_t* cb = img.cb.ptr<std::uint8_t>(row) + x0 / 2;
        const std::uint8_t* cr = img.cr.ptr<std::uint8_t>(row) + x0 / 2;
        codec.decode(y, cb, cr, width, row_r.data(), row_g.data(), row_b.data());
    }

    void to_channel(int width, std::uint8_t* out) const {
        const float* r = row_r.data();
        const float* g = row_g.data();
        const float* b = row_b.data();
        const cv::v_float32x4 vr = cv::v_setall_f32(wr), vg = cv::v_setall_f32(wg), vb = cv::v_setall_f32(wb);
        const cv::v_float32x4 vo = cv::v_setall_f32(offset);
        const auto four = [&](int k) __attribute__((always_inline)) {
            return cv::v_round(cv::v_fma(cv::v_load(b + k), vb,
                                         cv::v_fma(cv::v_load(g + k), vg, cv::v_fma(cv::v_load(r + k), vr, vo))));
        };
        int i = 0;
        for (; i + 8 <= width; i += 8) {
            cv::v_pack_u_store(out + i, cv::v_pack(four(i), four(i + 4)));  // saturating: clamps to 0..255
        }
        for (; i < width; ++i) {
            const float v = offset + wr * r[i] + wg * g[i] + wb * b[i];
            out[i] = static_cast<std::uint8_t>(static_cast<int>(std::min(255.f, std::max(0.f, v)) + 0.5f));
        }
    }

    // The field's planes inside working rectangle `roi` (x and width even) shrunk to the working
    // scale: each working pixel the mean of its nx x ny field codes (cv::resize's area average).
    void shrink(const Image422& img, const cv::Rect& roi) {
        const cv::Rect fy(roi.x * nx, roi.y * ny, roi.width * nx, roi.height * ny);
        const cv::Rect fc(fy.x / 2, fy.y, fy.width / 2, fy.height);
        const cv::Size luma(roi.width, roi.height), chroma(roi.width / 2, roi.height);
        cv::Mat y = small_y(cv::Rect(cv::Point(0, 0), luma)), cb = small_cb(cv::Rect(cv::Point(0, 0), chroma)),
                cr = small_cr(cv::Rect(cv::Point(0, 0), chroma));
        area_shrink(img.y(fy), y);
        area_shrink(img.cb(fc), cb);
        area_shrink(img.cr(fc), cr);
    }

    // cv::resize's area average by nx x ny into dst (whose size is set), halving while both
    // factors are even: OpenCV's 2 x 2 path is several times faster than its general one
    // (0.05 ms against 0.33 ms for a quarter of a 1080 plane).
    void area_shrink(const cv::Mat& src, cv::Mat& dst) {
        int fx = nx, fy = ny;
        cv::Mat cur = src;
        for (int step = 0; fx % 2 == 0 && fy % 2 == 0 && fx * fy > 4; ++step) {
            cv::Mat& half = halves[static_cast<std::size_t>(step % 2)];
            cv::resize(cur, half, cv::Size(cur.cols / 2, cur.rows / 2), 0, 0, cv::INTER_AREA);
            cur = half;
            fx /= 2;
            fy /= 2;
        }
        cv::resize(cur, dst, dst.size(), 0, 0, cv::INTER_AREA);
    }

    // The working-scale channel (and matte) inside `roi` (x and width even).
    void prepare(const Image422& img, const cv::Rect& roi) {
        const bool shrunk = nx > 1 || ny > 1;
        if (shrunk) {
            shrink(img, roi);
        }
        for (int wy = roi.y; wy < roi.y + roi.height; ++wy) {
            if (shrunk) {
                const int k = wy - roi.y;
                codec.decode(small_y.ptr<std::uint8_t>(k), small_cb.ptr<std::uint8_t>(k), small_cr.ptr<std::uint8_t>(k),
                             roi.width, row_r.data(), row_g.data(), row_b.data());
            } else {
                decode_field_row(img, wy, roi.x, roi.width);
            }
            to_channel(roi.width, channel.ptr<std::uint8_t>(wy) + roi.x);
            if (matte_fn) {
                matte_fn(row_r.data(), row_g.data(), row_b.data(), roi.width, matte.ptr<float>(wy) + roi.x);
            }
        }
    }

    // Fills full_channel in the field rectangle `r` (clipped to the field).
    void prepare_full(const Image422& img, cv::Rect r) {
        r &= cv::Rect(0, 0, img.width(), img.height());
        if (r.empty()) {
            return;
        }
        // From a multiple of 8 columns: RowCodec reads luma and chroma four bytes at a time, and
        // keeps those reads aligned then.
        const int x0 = r.x & ~7;
        int w = r.x + r.width - x0;
        w += w & 1;
        // One more pixel pair on the right where there is one, so the last odd pixel's chroma is
        // interpolated as in a whole-row decode, not repeated.
        const int w_decode = std::min(w + 2, img.width() - x0);
        for (int row = r.y; row < r.y + r.height; ++row) {
            decode_field_row(img, row, x0, w_decode);
            to_channel(w, full_channel.ptr<std::uint8_t>(row) + x0);
        }
    }
};

GridTracker::GridTracker(const GridBoard& board, const VideoFormat& format, const GridTrackerSettings& settings,
                         MatteFunction matte)
    : board_(board), settings_(settings), impl_(std::make_unique<Impl>(format, std::move(matte))) {
    const GridTrackerSettings& s = settings_;
    if (!(s.scale >= 0.2 && s.scale <= 1.0)) {
        throw std::invalid_argument("grid tracker: scale must lie in [0.2, 1]");
    }
    if (s.min_points < 4 || (s.max_points != 0 && s.max_points < s.min_points) || s.refine_iterations < 0 ||
        s.subpixel_window < 2 || s.threshold_windows < 1 || s.threshold_windows > 3) {
        throw std::invalid_argument(
            "grid tracker: need min_points >= 4, max_points 0 or >= min_points, refine_iterations >= 0, "
            "subpixel_window >= 2, threshold_windows 1..3");
    }
    if (!(s.ransac_px > 0.0) || !(s.max_rms_px > 0.0) || !(s.matte_max >= 0.0) || !(s.max_hfov_rel_sigma > 0.0) ||
        !(s.min_marker_fraction > 0.0 && s.min_marker_fraction < 1.0)) {
        throw std::invalid_argument(
            "grid tracker: ransac_px, max_rms_px, max_hfov_rel_sigma must be positive, matte_max >= 0, "
            "min_marker_fraction in (0, 1)");
    }
    if (format.width < 16 || format.height < 16 || format.width % 2 != 0) {
        throw std::invalid_argument("grid tracker: the format needs an even width and at least 16 x 16 pixels");
    }
    Impl& m = *impl_;
    m.base_n = std::max(1, static_cast<int>(std::lround(1.0 / s.scale)));
    m.aspect = format.pixel_aspect.value();
    m.full_channel.create(format.field_height(), format.width, CV_8UC1);
    const std::size_t row = static_cast<std::size_t>(format.width) + 4;
    for (auto* v : {&m.row_r, &m.row_g, &m.row_b}) {
        v->resize(row);
    }
    m.set_scale(m.base_n);
    const auto& cb = *board.charuco();
    m.marker_index.assign(static_cast<std::size_t>(board.dictionary()->bytesList.rows), -1);
    for (std::size_t i = 0; i < cb.ids.size(); ++i) {
        m.marker_index[static_cast<std::size_t>(cb.ids[i])] = static_cast<int>(i);
    }
    m.marker_corners.assign(cb.ids.size(), {});
    for (std::size_t c = 0; c < cb.nearestMarkerIdx.size(); ++c) {
        for (int mi : cb.nearestMarkerIdx[c]) {
            m.marker_corners[static_cast<std::size_t>(mi)].push_back(static_cast<int>(c));
        }
    }

    // Projection onto the ink -> paper axis: (rgb - ink) . d / |d|^2 is 0 at ink, 1 at paper.
    const Rgb& ink = board.settings().ink;
    const Rgb& paper = board.settings().paper;
    const float dr = paper.r - ink.r, dg = paper.g - ink.g, db = paper.b - ink.b;
    const float d2 = dr * dr + dg * dg + db * db;
    m.wr = kChannelGain * dr / d2;
    m.wg = kChannelGain * dg / d2;
    m.wb = kChannelGain * db / d2;
    m.offset = kChannelInk - (m.wr * ink.r + m.wg * ink.g + m.wb * ink.b);

    // Detector parameters for this picture: high-contrast markers of known polarity, tens of
    // pixels across, on a clean channel.
    m.params = cv::aruco::DetectorParameters::create();
    cv::aruco::DetectorParameters& p = *m.params;
    p.adaptiveThreshWinSizeMin = kThresholdWindowMin;
    p.adaptiveThreshWinSizeStep = kThresholdWindowStep;
    p.adaptiveThreshWinSizeMax = kThresholdWindowMin + (s.threshold_windows - 1) * kThresholdWindowStep;
    // Above the channel's noise (about 10 levels at 1.2 code values of sensor noise), well below
    // the ink-paper contrast (128).
    p.adaptiveThreshConstant = 20.0;
    p.cornerRefinementMethod = cv::aruco::CORNER_REFINE_NONE;  // the ChArUco corners are refined instead
    p.useAruco3Detection = s.aruco3;
    p.minMarkerLengthRatioOriginalImg = static_cast<float>(s.min_marker_fraction);
    p.minSideLengthCanonicalImg = 32;
}

GridTracker::~GridTracker() = default;

void GridTracker::predict_corners(const std::vector<std::vector<cv::Point2f>>& marker_corners,
                                  const std::vector<int>& marker_ids, const cv::Rect& roi,
                                  std::vector<cv::Point2f>& corners, std::vector<int>& corner_ids) const {
    const Impl& m = *impl_;
    const auto& cb = *board_.charuco();
    // Each corner: the mean of its predictions from the markers beside it, kept when every one of
    // them (two, diagonally across the corner) was seen.
    std::vector<cv::Point2f> sum(cb.chessboardCorners.size(), cv::Point2f(0.f, 0.f));
    std::vector<int> count(cb.chessboardCorners.size(), 0);
    std::vector<int> touched;
    for (std::size_t k = 0; k < marker_ids.size(); ++k) {
        const int mi = m.marker_index[static_cast<std::size_t>(marker_ids[k])];
        std::array<cv::Point2f, 4> obj;
        for (int j = 0; j < 4; ++j) {
            obj[static_cast<std::size_t>(j)] =
                cv::Point2f(cb.objPoints[static_cast<std::size_t>(mi)][static_cast<std::size_t>(j)].x,
                            cb.objPoints[static_cast<std::size_t>(mi)][static_cast<std::size_t>(j)].y);
        }
        const cv::Matx33d h(cv::getPerspectiveTransform(obj.data(), marker_corners[k].data()));
        for (int c : m.marker_corners[static_cast<std::size_t>(mi)]) {
            const cv::Point3f& p = cb.chessboardCorners[static_cast<std::size_t>(c)];
            const cv::Matx31d q = h * cv::Matx31d(p.x, p.y, 1.0);
            if (!(std::abs(q(2)) > 1e-12)) {
                continue;
            }
            if (count[static_cast<std::size_t>(c)] == 0) {
                touched.push_back(c);
            }
            sum[static_cast<std::size_t>(c)] +=
                cv::Point2f(static_cast<float>(q(0) / q(2)), static_cast<float>(q(1) / q(2)));
            ++count[static_cast<std::size_t>(c)];
        }
    }
    std::sort(touched.begin(), touched.end());
    corners.clear();
    corner_ids.clear();
    // Marker corners are relative to the detection region; corners too near its edge cannot be refined.
    const cv::Point2f offset(static_cast<float>(roi.x), static_cast<float>(roi.y));
    const cv::Rect2f inside(static_cast<float>(roi.x) + 2.f, static_cast<float>(roi.y) + 2.f,
                            static_cast<float>(roi.width) - 4.f, static_cast<float>(roi.height) - 4.f);
    for (int c : touched) {
        const std::size_t ci = static_cast<std::size_t>(c);
        if (count[ci] < static_cast<int>(cb.nearestMarkerIdx[ci].size()) || count[ci] < 2) {
            continue;
        }
        const cv::Point2f p = sum[ci] * (1.f / static_cast<float>(count[ci])) + offset;
        if (inside.contains(p)) {
            corners.push_back(p);
            corner_ids.push_back(c);
        }
    }
}

void GridTracker::reset() {
    impl_->have_previous = false;
    impl_->next_n = 0;
}

const cv::Mat& GridTracker::channel() const {
    return impl_->channel;
}

const cv::Mat& GridTracker::matte() const {
    return impl_->matte;
}

const std::vector<GridPoint>& GridTracker::points() const {
    return impl_->points;
}

GridResult GridTracker::track(const VideoField& field, const GridLens& lens) {
    try {
        Impl& m = *impl_;
        const int n = settings_.auto_scale && m.next_n > 0 ? m.next_n : m.base_n;
        m.set_scale(n);
        GridResult r = measure(field, lens, true);
        if (r.lost && (m.used_roi || n != m.base_n)) {
            // The grid left the predicted region, or the coarser scale lost it: the whole field
            // at the configured scale after all, with both attempts' time.
            m.set_scale(m.base_n);
            GridResult again = measure(field, lens, false);
            again.prepare_ns += r.prepare_ns;
            again.detect_ns += r.detect_ns;
            again.markers_ns += r.markers_ns;
            again.fit_ns += r.fit_ns;
            r = again;
        }
        m.next_n = r.lost ? 0 : m.next_n;
        return r;
    } catch (const cv::Exception&) {
        // OpenCV asserts on degenerate input we did not foresee: a lost field, never an exception.
        impl_->points.clear();
        GridResult r;
        r.lost = "numerically unstable";
        return r;
    }
}

GridResult GridTracker::measure(const VideoField& field, const GridLens& lens, bool allow_roi) {
    Impl& m = *impl_;
    const GridTrackerSettings& s = settings_;
    const VideoFormat& fmt = m.format;
    GridResult res;
    m.points.clear();
    const Image422& img = field.image;
    const bool interlaced = fmt.interlaced();
    if (img.width() != fmt.width || img.height() != fmt.field_height() || img.cb.cols * 2 != img.width() ||
        img.cr.cols * 2 != img.width() || img.cb.rows != img.height() || img.cr.rows != img.height()) {
        res.lost = "field does not match the format";
        return res;
    }
    const int parity = interlaced ? (field.parity != 0 ? 1 : 0) : 0;
    if (lens.hfov && !(*lens.hfov > kMinHfov && *lens.hfov < kMaxHfov)) {
        res.lost = "lens field of view out of range";
        return res;
    }
    if (!finite(lens.k1) || !finite(lens.k2)) {
        res.lost = "numerically unstable";
        return res;
    }

    // --- Prepare: decode, detection channel, matte (working scale).
    res.scale = 1.0 / m.nx;
    auto t0 = std::chrono::steady_clock::now();
    const cv::Rect whole(0, 0, m.work_w, m.work_h);
    cv::Rect roi = whole;
    m.used_roi = false;
    if (allow_roi && s.roi_margin >= 0.0 && m.have_previous && !m.prev_box.empty()) {
        // The board where the previous pose puts it, grown by the margin.
        const int gx = static_cast<int>(s.roi_margin * m.work_w), gy = static_cast<int>(s.roi_margin * m.work_h);
        const cv::Rect& b = m.prev_box;  // field pixels -> working pixels
        roi = cv::Rect(b.x / m.nx - gx, b.y / m.ny - gy, b.width / m.nx + 2 * gx + 1, b.height / m.ny + 2 * gy + 1) &
              whole;
        roi.x &= ~1;
        roi.width = std::min(m.work_w - roi.x, (roi.width + 1) & ~1);
        if (roi.empty()) {
            roi = whole;
        }
    }
    m.used_roi = roi != whole;
    res.roi = m.used_roi;
    m.prepare(img, roi);
    res.prepare_ns = elapsed_ns(t0);

    // --- Detect: markers, then the ChArUco corners they name.
    t0 = std::chrono::steady_clock::now();
    std::vector<int> marker_ids;
    std::vector<std::vector<cv::Point2f>> marker_corners, rejected;
    cv::Mat detect_view = m.channel(roi);
    cv::aruco::detectMarkers(detect_view, board_.dictionary(), marker_corners, marker_ids, m.params, rejected);
    // Markers whose id is not on the board (another dictionary code seen in noise) name nothing;
    // an id seen twice (a second print of the board, a reflection) names two places: neither is trusted.
    {
        std::size_t keep = 0;
        for (std::size_t i = 0; i < marker_ids.size(); ++i) {
            const int id = marker_ids[i];
            const bool on_board = id >= 0 && id < static_cast<int>(m.marker_index.size()) &&
                                  m.marker_index[static_cast<std::size_t>(id)] >= 0;
            if (on_board && std::count(marker_ids.begin(), marker_ids.end(), id) == 1) {
                marker_ids[keep] = marker_ids[i];
                marker_corners[keep] = marker_corners[i];
                ++keep;
            }
        }
        marker_ids.resize(keep);
        marker_corners.resize(keep);
    }
    res.markers = static_cast<int>(marker_ids.size());
    res.markers_ns = elapsed_ns(t0);
    if (marker_ids.empty()) {
        res.detect_ns = res.markers_ns;
        res.lost = "no grid in view";
        return res;
    }
    std::vector<cv::Point2f> corners;  // working coordinates
    std::vector<int> corner_ids;
    if (s.opencv_interpolation) {
        cv::aruco::interpolateCornersCharuco(marker_corners, marker_ids, detect_view, board_.charuco(), corners,
                                             corner_ids);
        const cv::Point2f roi_origin(static_cast<float>(roi.x), static_cast<float>(roi.y));
        for (auto& c : corners) {
            c += roi_origin;
        }
    } else {
        predict_corners(marker_corners, marker_ids, roi, corners, corner_ids);
    }
    res.corners = static_cast<int>(corner_ids.size());

    // Field coordinates (OpenCV's: pixel centres at integers) of a working-scale point, and back.
    const double fx_per_w = m.nx, fy_per_w = m.ny;
    const auto work_to_field = [&](const cv::Point2d& w) {
        return cv::Point2d((w.x + 0.5) * fx_per_w - 0.5, (w.y + 0.5) * fy_per_w - 0.5);
    };
    const auto field_to_work = [&](const cv::Point2d& f) {
        return cv::Point2d((f.x + 0.5) / fx_per_w - 0.5, (f.y + 0.5) / fy_per_w - 0.5);
    };

    // The clean part of the squares around each corner (the paper margin between the corner and
    // the markers) bounds the refinement and matte windows: its extent in field pixels from the
    // local board -> field Jacobian of a homography through the corners.
    cv::Matx33d h_field;
    bool have_h = false;
    if (corners.size() >= 4) {
        std::vector<cv::Point2f> obj, fld;
        for (std::size_t i = 0; i < corners.size(); ++i) {
            const glm::dvec2 b = board_.corner_board(corner_ids[i]);
            obj.emplace_back(static_cast<float>(b.x), static_cast<float>(b.y));
            fld.emplace_back(work_to_field(corners[i]));
        }
        const cv::Mat h = cv::findHomography(obj, fld, cv::RANSAC, 3.0 * fx_per_w);
        if (!h.empty()) {
            h_field = cv::Matx33d(h);
            have_h = true;
        }
    }
    const double margin_m = 0.5 * (board_.settings().square_m - board_.settings().marker_m);
    // Field rows per field column of the same length in the scene: the box shape of the windows.
    const double squash = (interlaced ? 0.5 : 1.0) * m.aspect;
    // Half-sizes in field pixels of the largest window (of that shape) inside the margin square.
    const auto field_window = [&](int id) {
        double wx = 3.0 * fx_per_w;
        if (have_h) {
            const glm::dvec2 b = board_.corner_board(id);
            const cv::Matx31d q = h_field * cv::Matx31d(b.x, b.y, 1.0);
            const double z = q(2);
            cv::Matx22d a;  // d(field) / d(board)
            for (int r = 0; r < 2; ++r) {
                for (int c = 0; c < 2; ++c) {
                    a(r, c) = (h_field(r, c) - q(r) / z * h_field(2, c)) / z;
                }
            }
            const cv::Matx22d ai = a.inv();
            // The box (wx, squash wx) maps inside the margin square when every row of
            // d(board)/d(field) keeps |row| . (wx, squash wx) <= margin.
            const double need = std::max(std::abs(ai(0, 0)) + std::abs(ai(0, 1)) * squash,
                                         std::abs(ai(1, 0)) + std::abs(ai(1, 1)) * squash);
            if (need > 0.0 && finite(need)) {
                wx = margin_m / need;
            }
        }
        return cv::Point2d(wx, wx * squash);
    };
    // In pixels of a picture of (px, py) field pixels per pixel, kept clear of the markers: the
    // box's corners come nearest the markers' own corners (diagonally across the margin), and
    // cornerSubPix reads a pixel beyond its window (a window reaching the marker's corner moved a
    // corner by 1.8 px).
    const auto window_in = [&](const cv::Point2d& wf, double px, double py) {
        const auto clampi = [&](double v) {
            return static_cast<int>(
                std::clamp(std::floor(kWindowFill * v - 1.0), 2.0, static_cast<double>(s.subpixel_window)));
        };
        return cv::Size(clampi(wf.x / px), clampi(wf.y / py));
    };

    // Sub-pixel refinement: on the working-scale picture, then on the full field.
    const bool full_res = s.subpixel && (m.nx > 1 || m.ny > 1) && s.refine_full_res;
    std::vector<cv::Point2d> field_pts(corners.size());
    std::vector<char> wandered(corners.size(), 0);
    std::vector<cv::Point2d> wf(corners.size());
    const cv::TermCriteria criteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 30, 0.005);
    for (std::size_t i = 0; i < corners.size(); ++i) {
        wf[i] = field_window(corner_ids[i]);
        const cv::Size win = window_in(wf[i], fx_per_w, fy_per_w);
        const cv::Size fwin = window_in(wf[i], 1.0, 1.0);
        // The working-scale pass brings a predicted corner (a working pixel or two off) within
        // reach of the full-resolution window; a window several working pixels wide reaches it
        // alone. OpenCV's interpolation has refined at working scale already.
        const bool reach = std::min(fwin.width, fwin.height) >= kReachMinPx &&
                           fwin.width >= kReachWorkingPx * fx_per_w && fwin.height >= kReachWorkingPx * fy_per_w;
        const bool working_pass = s.subpixel && !(full_res && (s.opencv_interpolation || reach));
        if (working_pass) {
            std::vector<cv::Point2f> one{corners[i]};
            cv::cornerSubPix(m.channel, one, win, cv::Size(-1, -1), criteria);
            const cv::Point2f moved = one[0] - corners[i];
            if (std::abs(moved.x) > win.width || std::abs(moved.y) > win.height) {
                wandered[i] = 1;
            }
            corners[i] = one[0];
        }
        field_pts[i] = work_to_field(corners[i]);
        if (full_res && !wandered[i]) {
            const cv::Point2d f = field_pts[i];
            const int pad = 3;
            m.prepare_full(img, cv::Rect(static_cast<int>(std::floor(f.x)) - fwin.width - pad,
                                         static_cast<int>(std::floor(f.y)) - fwin.height - pad,
                                         2 * (fwin.width + pad) + 1, 2 * (fwin.height + pad) + 1));
            std::vector<cv::Point2f> one{cv::Point2f(f)};
            cv::cornerSubPix(m.full_channel, one, fwin, cv::Size(-1, -1), criteria);
            const cv::Point2d moved = cv::Point2d(one[0]) - f;
            // Refined from a working-scale corner it moves within a working pixel; from a prediction,
            // within the window.
            const double allow_x = working_pass ? kMaxRefineShift * fx_per_w + 1.0 : fwin.width;
            const double allow_y = working_pass ? kMaxRefineShift * fy_per_w + 1.0 : fwin.height;
            if (std::abs(moved.x) > allow_x || std::abs(moved.y) > allow_y) {
                wandered[i] = 1;
            }
            field_pts[i] = cv::Point2d(one[0]);
        }
    }

    // Corners on the talent: any opaque matte in the larger of the two refinement windows (the
    // full-resolution one reaches further than the working one rounds to), plus the pixel
    // cornerSubPix reads beyond it.
    std::vector<char> masked(corners.size(), 0);
    if (m.matte_fn) {
        for (std::size_t i = 0; i < corners.size(); ++i) {
            const cv::Size win = window_in(wf[i], fx_per_w, fy_per_w);
            const cv::Size fwin = full_res ? window_in(wf[i], 1.0, 1.0) : cv::Size(0, 0);
            const int hx = std::max(win.width, static_cast<int>(std::ceil(fwin.width / fx_per_w))) + 1;
            const int hy = std::max(win.height, static_cast<int>(std::ceil(fwin.height / fy_per_w))) + 1;
            const cv::Point2d w = field_to_work(field_pts[i]);
            const cv::Rect r = cv::Rect(static_cast<int>(std::floor(w.x)) - hx, static_cast<int>(std::floor(w.y)) - hy,
                                        2 * hx + 2, 2 * hy + 2) &
                               whole;
            double amax = 1.0;
            if (!r.empty()) {
                cv::minMaxLoc(m.matte(r), nullptr, &amax);
            }
            if (amax > s.matte_max) {
                masked[i] = 1;
                ++res.masked;
            }
        }
    }

    // Frame coordinates (OpenCV convention here; camera.hpp's +0.5 only in points()).
    m.points.resize(corners.size());
    std::vector<cv::Point2f> frame_pts;
    std::vector<int> cand;  // indices into corners of the candidates for the fit
    for (std::size_t i = 0; i < corners.size(); ++i) {
        const cv::Point2d f = field_pts[i];
        const cv::Point2d p(f.x, interlaced ? 2.0 * f.y + parity : f.y);
        GridPoint& gp = m.points[i];
        gp.id = corner_ids[i];
        gp.image = glm::dvec2(p.x + 0.5, p.y + 0.5);
        gp.use = masked[i] ? GridPoint::Use::masked : wandered[i] ? GridPoint::Use::outlier : GridPoint::Use::unused;
        frame_pts.emplace_back(p);
        if (!masked[i] && !wandered[i] && finite(p.x) && finite(p.y)) {
            cand.push_back(static_cast<int>(i));
        }
    }
    res.detect_ns += elapsed_ns(t0);

    // --- Fit.
    t0 = std::chrono::steady_clock::now();
    const auto lost = [&](const char* why) {
        // A lost field carries no pose: nothing half-computed can be mistaken for a measurement.
        res.lost = why;
        res.camera = CameraState{};
        res.covariance.fill(0.0);
        res.hfov_sigma = 0.0;
        res.rms_px = 0.0;
        res.fit_ns = elapsed_ns(t0);
        for (GridPoint& p : m.points) {
            if (p.use == GridPoint::Use::inlier) {
                p.use = GridPoint::Use::unused;
            }
        }
        return res;
    };
    if (static_cast<int>(cand.size()) < s.min_points) {
        return lost("too few points");
    }
    // Points on the board nearly on a line fix no pose.
    const auto spread_ok = [&](const std::vector<int>& idx) {
        cv::Matx22d c = cv::Matx22d::zeros();
        glm::dvec2 mean(0.0);
        for (int i : idx) {
            mean += board_.corner_board(corner_ids[static_cast<std::size_t>(i)]);
        }
        mean /= static_cast<double>(idx.size());
        for (int i : idx) {
            const glm::dvec2 d = board_.corner_board(corner_ids[static_cast<std::size_t>(i)]) - mean;
            c(0, 0) += d.x * d.x;
            c(0, 1) += d.x * d.y;
            c(1, 1) += d.y * d.y;
        }
        c(1, 0) = c(0, 1);
        cv::Matx21d ev;
        cv::eigen(c, ev);
        return ev(0) > 0.0 && std::sqrt(std::max(0.0, ev(1)) / ev(0)) >= kMinSpreadRatio;
    };
    if (!spread_ok(cand)) {
        return lost("points nearly collinear");
    }

    // max_points: a subset spread over the view, round-robin over a grid of buckets.
    if (s.max_points > 0 && static_cast<int>(cand.size()) > s.max_points) {
        const int g = std::max(1, static_cast<int>(std::ceil(std::sqrt(static_cast<double>(s.max_points)))));
        std::vector<std::vector<int>> buckets(static_cast<std::size_t>(g * g));
        for (int i : cand) {
            const cv::Point2f p = frame_pts[static_cast<std::size_t>(i)];
            const int bx = std::clamp(static_cast<int>(p.x * g / fmt.width), 0, g - 1);
            const int by = std::clamp(static_cast<int>(p.y * g / fmt.height), 0, g - 1);
            buckets[static_cast<std::size_t>(by * g + bx)].push_back(i);
        }
        std::vector<int> chosen;
        for (std::size_t round = 0; static_cast<int>(chosen.size()) < s.max_points; ++round) {
            for (const auto& b : buckets) {
                if (round < b.size() && static_cast<int>(chosen.size()) < s.max_points) {
                    chosen.push_back(b[round]);
                }
            }
        }
        std::sort(chosen.begin(), chosen.end());
        cand = std::move(chosen);
    }

    const double width = fmt.width;
    const cv::Point2d pp(0.5 * fmt.width - 0.5, 0.5 * fmt.height - 0.5);  // principal point, OpenCV convention
    const bool distorted = lens.k1 != 0.0 || lens.k2 != 0.0;
    const cv::Mat dist = distorted ? (cv::Mat_<double>(1, 4) << lens.k1, lens.k2, 0.0, 0.0) : cv::Mat();
    const auto camera_matrix = [&](double f) { return cv::Matx33d(f, 0, pp.x, 0, f * m.aspect, pp.y, 0, 0, 1); };

    std::vector<cv::Point3f> obj;
    std::vector<cv::Point2f> obj2, raw;
    for (int i : cand) {
        const glm::dvec2 b = board_.corner_board(corner_ids[static_cast<std::size_t>(i)]);
        obj.emplace_back(static_cast<float>(b.x), static_cast<float>(b.y), 0.f);
        obj2.emplace_back(static_cast<float>(b.x), static_cast<float>(b.y));
        raw.push_back(frame_pts[static_cast<std::size_t>(i)]);
    }
    std::vector<cv::Point2f> ideal = raw;  // undistorted pixel coordinates
    const auto undistort = [&](double f) {
        if (distorted) {
            const cv::Matx33d k = camera_matrix(f);
            cv::undistortPoints(raw, ideal, k, dist, cv::noArray(), k);
        }
    };

    const bool estimate = !lens.hfov.has_value();
    double f = 0.0;
    if (!estimate) {
        f = 0.5 * width / std::tan(0.5 * *lens.hfov);
        undistort(f);
    } else if (distorted) {
        // Undistorting needs the focal length it helps to find: start from the previous field's
        // (or a fit that ignores the distortion) and iterate.
        f = m.have_previous ? 0.5 * width / std::tan(0.5 * m.prev_hfov) : 0.0;
        for (int iter = 0; iter < 3; ++iter) {
            if (f > 0.0) {
                undistort(f);
            }
            const cv::Mat h = cv::findHomography(obj2, ideal, cv::RANSAC, 4.0 * s.ransac_px);
            if (h.empty()) {
                break;
            }
            const double fi = focal_from_homography(cv::Matx33d(h), pp, m.aspect, 0.5 * width);
            if (!(fi > 0.0)) {
                break;
            }
            f = fi;
        }
        if (f > 0.0) {
            undistort(f);
        }
    }

    // RANSAC on the plane -> image homography: points on the talent the matte missed, corners
    // named wrongly.
    std::vector<unsigned char> inlier_mask;
    const cv::Mat h_mat = cv::findHomography(obj2, ideal, cv::RANSAC, s.ransac_px, inlier_mask, 2000, 0.995);
    if (h_mat.empty()) {
        return lost("fit failed");
    }
    // The inliers of the final homography (refined on the sample's consensus), not of the
    // minimal sample: a good point at the edge of the view can fall just outside the latter.
    {
        std::vector<cv::Point2f> mapped;
        cv::perspectiveTransform(obj2, mapped, h_mat);
        for (std::size_t k = 0; k < cand.size(); ++k) {
            inlier_mask[k] = cv::norm(mapped[k] - ideal[k]) <= s.ransac_px ? 1 : 0;
        }
    }
    std::vector<int> in_idx;  // positions in cand
    for (std::size_t k = 0; k < cand.size(); ++k) {
        if (inlier_mask[k]) {
            in_idx.push_back(static_cast<int>(k));
        } else {
            m.points[static_cast<std::size_t>(cand[k])].use = GridPoint::Use::outlier;
        }
    }
    if (static_cast<int>(in_idx.size()) < s.min_points) {
        return lost("too few points");
    }
    {
        std::vector<int> corner_idx;
        for (int k : in_idx) {
            corner_idx.push_back(cand[static_cast<std::size_t>(k)]);
        }
        if (!spread_ok(corner_idx)) {
            return lost("points nearly collinear");
        }
    }
    const auto select = [&](const auto& v) {
        std::remove_cvref_t<decltype(v)> out;
        for (int k : in_idx) {
            out.push_back(v[static_cast<std::size_t>(k)]);
        }
        return out;
    };
    obj = select(obj);
    obj2 = select(obj2);
    raw = select(raw);
    ideal = select(ideal);
    int npts = static_cast<int>(obj.size());

    if (estimate) {
        // Least-squares homography on the inliers, then the closed-form focal length.
        const cv::Mat h = cv::findHomography(obj2, ideal, 0);
        f = h.empty() ? 0.0 : focal_from_homography(cv::Matx33d(h), pp, m.aspect, 0.5 * width);
        const double hfov = f > 0.0 ? 2.0 * std::atan(0.5 * width / f) : 0.0;
        if (!(hfov > kMinHfov && hfov < kMaxHfov)) {
            return lost("field of view not measurable");
        }
    }

    // Both planar solutions (IPPE), each refined by Levenberg-Marquardt on the measured
    // (distorted) points: with weak perspective each sits in its own minimum of the reprojection
    // error and the closed-form ranking is not the refined one. The better refined fit wins; when
    // the data cannot tell them apart (the fronto-parallel ambiguity), the one nearer the
    // previous field's pose.
    std::vector<cv::Mat> rvecs, tvecs;
    cv::Mat ippe_rms;
    const int nsol = cv::solvePnPGeneric(obj, ideal, camera_matrix(f), cv::noArray(), rvecs, tvecs, false,
                                         cv::SOLVEPNP_IPPE, cv::noArray(), cv::noArray(), ippe_rms);
    if (nsol < 1) {
        return lost("fit failed");
    }
    ippe_rms.convertTo(ippe_rms, CV_64F);  // float for float points
    struct Solution {
        cv::Vec3d rvec, tvec;
        double f = 0.0;
        double ssr = 0.0;
        bool ok = false;
    };
    const auto sum_squares = [&](const Solution& c) {
        std::vector<cv::Point2f> proj;
        cv::projectPoints(obj, c.rvec, c.tvec, camera_matrix(c.f), dist, proj);
        double ssr = 0.0;
        for (int i = 0; i < npts; ++i) {
            const cv::Point2f d = proj[static_cast<std::size_t>(i)] - raw[static_cast<std::size_t>(i)];
            ssr += static_cast<double>(d.x) * d.x + static_cast<double>(d.y) * d.y;
        }
        return ssr;
    };
    const auto refine = [&](Solution c) {
        if (s.refine_iterations > 0) {
            const double unit = 0.5 * width;
            const Reprojection fn(obj, raw, pp, m.aspect, unit, estimate ? 0.0 : c.f, dist);
            cv::Mat x = (cv::Mat_<double>(fn.parameters(), 1) << c.rvec[0], c.rvec[1], c.rvec[2], c.tvec[0], c.tvec[1],
                         c.tvec[2]);
            if (estimate) {
                x = (cv::Mat_<double>(7, 1) << c.rvec[0], c.rvec[1], c.rvec[2], c.tvec[0], c.tvec[1], c.tvec[2],
                     c.f / unit);
            }
            levenberg_marquardt(fn, x, s.refine_iterations);
            c.rvec = cv::Vec3d(x.at<double>(0), x.at<double>(1), x.at<double>(2));
            c.tvec = cv::Vec3d(x.at<double>(3), x.at<double>(4), x.at<double>(5));
            if (estimate) {
                c.f = x.at<double>(6) * unit;
            }
        }
        c.ok = c.f > 0.0 && finite(c.f) && finite(c.rvec[0]) && finite(c.rvec[1]) && finite(c.rvec[2]) &&
               finite(c.tvec[0]) && finite(c.tvec[1]) && finite(c.tvec[2]);
        if (c.ok) {
            c.ssr = sum_squares(c);
            c.ok = finite(c.ssr);
        }
        return c;
    };
    std::vector<Solution> sols;
    for (int k = 0; k < std::min(nsol, 2); ++k) {
        // A second solution that fits several times worse before refinement is the wrong minimum
        // of a view with clear perspective: not worth refining.
        if (k == 1 && ippe_rms.at<double>(1) > kRefineBothRatio * ippe_rms.at<double>(0)) {
            break;
        }
        Solution c;
        c.rvec = cv::Vec3d(rvecs[static_cast<std::size_t>(k)]);
        c.tvec = cv::Vec3d(tvecs[static_cast<std::size_t>(k)]);
        c.f = f;
        c = refine(c);
        if (c.ok) {
            sols.push_back(c);
        }
    }
    if (sols.empty()) {
        return lost("numerically unstable");
    }
    // Both starts may refine into one minimum: then there is one solution.
    if (sols.size() == 2) {
        cv::Matx33d r0, r1;
        cv::Rodrigues(sols[0].rvec, r0);
        cv::Rodrigues(sols[1].rvec, r1);
        cv::Vec3d d;
        cv::Rodrigues(r1 * r0.t(), d);
        if (cv::norm(d) < kSameSolutionRad) {
            if (sols[1].ssr < sols[0].ssr) {
                std::swap(sols[0], sols[1]);
            }
            sols.resize(1);
        }
    }
    std::size_t best = 0;
    if (sols.size() == 2) {
        best = sols[1].ssr < sols[0].ssr ? 1 : 0;
        const double lo = sols[best].ssr, hi = sols[1 - best].ssr;
        const int dof_fit = estimate ? 7 : 6;
        const double sigma2 = std::max(lo, 1e-12) / std::max(1, 2 * npts - dof_fit);
        if (hi - lo < kAmbiguityChi2 * sigma2) {
            res.ambiguous = true;
            if (m.have_previous) {
                cv::Matx33d rp;
                cv::Rodrigues(m.prev_rvec, rp);
                double angle[2];
                for (std::size_t k = 0; k < 2; ++k) {
                    cv::Matx33d rk;
                    cv::Rodrigues(sols[k].rvec, rk);
                    cv::Vec3d d;
                    cv::Rodrigues(rk * rp.t(), d);
                    angle[k] = cv::norm(d);
                }
                best = angle[1] < angle[0] ? 1 : 0;
            }
        }
    }
    Solution chosen = sols[best];

    // Residual outliers that RANSAC's threshold let through (a corner refined half onto the
    // talent's edge, 1.8 px off among 0.1 px neighbours, tilts the pose by 0.2 degrees): points
    // beyond kResidualSigmas robust standard deviations are dropped and the fit refined once more.
    {
        std::vector<cv::Point2f> proj;
        cv::projectPoints(obj, chosen.rvec, chosen.tvec, camera_matrix(chosen.f), dist, proj);
        std::vector<double> e(static_cast<std::size_t>(npts));
        for (std::size_t i = 0; i < e.size(); ++i) {
            e[i] = cv::norm(proj[i] - raw[i]);
        }
        std::vector<double> sorted = e;
        std::nth_element(sorted.begin(), sorted.begin() + static_cast<std::ptrdiff_t>(sorted.size() / 2), sorted.end());
        // The median of a 2-D Gaussian residual's length is 1.1774 sigma.
        const double limit = std::max(kResidualSigmas * sorted[sorted.size() / 2] / 1.1774, kResidualFloorPx);
        std::vector<int> keep;
        for (std::size_t i = 0; i < e.size(); ++i) {
            if (e[i] <= limit) {
                keep.push_back(static_cast<int>(i));
            } else {
                m.points[static_cast<std::size_t>(cand[static_cast<std::size_t>(in_idx[i])])].use =
                    GridPoint::Use::outlier;
            }
        }
        if (static_cast<int>(keep.size()) < npts) {
            if (static_cast<int>(keep.size()) < s.min_points) {
                return lost("too few points");
            }
            const auto subset = [&](const auto& v) {
                std::remove_cvref_t<decltype(v)> out;
                for (int k : keep) {
                    out.push_back(v[static_cast<std::size_t>(k)]);
                }
                return out;
            };
            obj = subset(obj);
            obj2 = subset(obj2);
            raw = subset(raw);
            ideal = subset(ideal);
            in_idx = subset(in_idx);
            npts = static_cast<int>(obj.size());
            std::vector<int> corner_idx;
            for (int k : in_idx) {
                corner_idx.push_back(cand[static_cast<std::size_t>(k)]);
            }
            if (!spread_ok(corner_idx)) {
                return lost("points nearly collinear");
            }
            chosen = refine(chosen);
            if (!chosen.ok) {
                return lost("numerically unstable");
            }
        }
    }
    const cv::Vec3d rvec = chosen.rvec, tvec = chosen.tvec;
    f = chosen.f;
    const double hfov = 2.0 * std::atan(0.5 * width / f);
    if (!(hfov > kMinHfov && hfov < kMaxHfov)) {
        return lost("implausible pose");
    }

    // Residuals and the Jacobian of the projection.
    std::vector<cv::Point2f> proj;
    cv::Mat jac;
    cv::projectPoints(obj, rvec, tvec, camera_matrix(f), dist, proj, jac);
    double ssr = 0.0;
    for (int i = 0; i < npts; ++i) {
        const cv::Point2f d = proj[static_cast<std::size_t>(i)] - raw[static_cast<std::size_t>(i)];
        ssr += static_cast<double>(d.x) * d.x + static_cast<double>(d.y) * d.y;
    }
    res.rms_px = std::sqrt(ssr / npts);
    res.inliers = npts;

    // Board -> world: X_w = origin + B X_b with B = [right down normal].
    const GridBoardSettings& bs = board_.settings();
    const glm::dvec3 gr = glm::normalize(bs.right), gd = glm::normalize(bs.down), gn = board_.normal();
    const cv::Matx33d bmat(gr.x, gd.x, gn.x, gr.y, gd.y, gn.y, gr.z, gd.z, gn.z);
    const cv::Vec3d origin(bs.origin.x, bs.origin.y, bs.origin.z);
    cv::Matx33d rb;
    cv::Rodrigues(rvec, rb);
    const cv::Vec3d cam_board = -(rb.t() * tvec);
    if (!(cam_board[2] < 0.0)) {
        // The printed face looks along -z of the board: a camera at z >= 0 sees it from behind.
        return lost("implausible pose");
    }
    const cv::Matx33d r_wc = rb * bmat.t();  // world -> OpenCV camera
    const cv::Vec3d position = origin + bmat * cam_board;

    // Covariance: sigma^2 (J^T J)^-1 over (rotation vector in world axes, position, [hfov]).
    const int dof = estimate ? 7 : 6;
    if (2 * npts <= dof) {
        return lost("too few points");
    }
    // The residuals' variance, not below the corners' own floor: with few points the residuals
    // can come out smaller than any corner is really placed.
    const double sigma2 = std::max(ssr / (2 * npts - dof), kSigmaFloorPx * kSigmaFloorPx);
    cv::Mat jw(2 * npts, dof, CV_64F);
    const double dfdh = -0.25 * width / std::pow(std::sin(0.5 * hfov), 2.0);
    for (int i = 0; i < npts; ++i) {
        const cv::Point3f& ob = obj[static_cast<std::size_t>(i)];
        const cv::Vec3d xw = origin + bmat * cv::Vec3d(ob.x, ob.y, ob.z);
        const cv::Matx33d d_rot = r_wc * skew(xw - position);  // d X_cam / d rotation vector (world)
        for (int row = 0; row < 2; ++row) {
            const double* jr = jac.ptr<double>(2 * i + row);
            const cv::Matx13d dp_dx(jr[3], jr[4], jr[5]);  // d pixel / d X_cam (= d / d tvec)
            const cv::Matx13d a = dp_dx * d_rot;
            const cv::Matx13d b = -(dp_dx * r_wc);
            double* out = jw.ptr<double>(2 * i + row);
            for (int c = 0; c < 3; ++c) {
                out[c] = a(c);
                out[3 + c] = b(c);
            }
            if (estimate) {
                out[6] = (jr[6] + m.aspect * jr[7]) * dfdh;
            }
        }
    }
    // Invert with the columns normalised (radians, metres and pixels differ by orders).
    cv::Mat scale_cols(1, dof, CV_64F);
    for (int c = 0; c < dof; ++c) {
        const double nrm = cv::norm(jw.col(c));
        if (!(nrm > 0.0) || !finite(nrm)) {
            return lost("numerically unstable");
        }
        scale_cols.at<double>(c) = 1.0 / nrm;
        jw.col(c) *= 1.0 / nrm;
    }
    cv::Mat jtj = jw.t() * jw, inv;
    const double rcond = cv::invert(jtj, inv, cv::DECOMP_SVD);
    if (!(rcond > 1e-12) || !finite(rcond)) {
        return lost("numerically unstable");
    }
    for (int r = 0; r < dof; ++r) {
        for (int c = 0; c < dof; ++c) {
            inv.at<double>(r, c) *= sigma2 * scale_cols.at<double>(r) * scale_cols.at<double>(c);
        }
    }
    for (int r = 0; r < 6; ++r) {
        for (int c = 0; c < 6; ++c) {
            const double v = inv.at<double>(r, c);
            if (!finite(v)) {
                return lost("numerically unstable");
            }
            res.covariance[static_cast<std::size_t>(r * 6 + c)] = v;
        }
    }
    if (estimate) {
        res.hfov_sigma = std::sqrt(std::max(0.0, inv.at<double>(6, 6)));
        if (!finite(res.hfov_sigma)) {
            return lost("numerically unstable");
        }
        if (res.hfov_sigma > s.max_hfov_rel_sigma * hfov) {
            return lost("field of view not measurable");
        }
    }
    if (!(res.rms_px <= s.max_rms_px)) {
        return lost("poor fit");
    }

    // Camera -> world orientation in vset camera axes: R_cw = R_wc^T M (M: vset -> OpenCV camera).
    const cv::Matx33d r_cw = r_wc.t() * kVsetToCv;
    res.camera.pose.position = glm::dvec3(position[0], position[1], position[2]);
    res.camera.pose.orientation = quat_from(r_cw);
    res.camera.hfov = hfov;
    res.camera.focus_m = 0.0;
    const glm::dquat& q = res.camera.pose.orientation;
    if (!finite(q.w) || !finite(q.x) || !finite(q.y) || !finite(q.z)) {
        return lost("numerically unstable");
    }

    for (int k : in_idx) {
        m.points[static_cast<std::size_t>(cand[static_cast<std::size_t>(k)])].use = GridPoint::Use::inlier;
    }
    // Remember this field for the next one.
    m.have_previous = true;
    m.prev_rvec = rvec;
    m.prev_tvec = tvec;
    m.prev_hfov = hfov;
    // The board's outline as this pose projects it (field coordinates): where to look next field.
    {
        const double bw = board_.width_m(), bh = board_.height_m();
        const std::vector<cv::Point3f> outline{{0.f, 0.f, 0.f},
                                               {static_cast<float>(bw), 0.f, 0.f},
                                               {static_cast<float>(bw), static_cast<float>(bh), 0.f},
                                               {0.f, static_cast<float>(bh), 0.f}};
        bool in_front = true;
        for (const cv::Point3f& o : outline) {
            in_front = in_front && (rb * cv::Vec3d(o.x, o.y, o.z) + tvec)[2] > 0.0;
        }
        m.prev_box = cv::Rect();
        if (in_front) {
            std::vector<cv::Point2f> projected;
            cv::projectPoints(outline, rvec, tvec, camera_matrix(f), dist, projected);
            for (cv::Point2f& corner : projected) {
                corner.y = interlaced ? (corner.y - static_cast<float>(parity)) * 0.5f : corner.y;
            }
            const cv::Rect field_rect(0, 0, fmt.width, fmt.field_height());
            m.prev_box = cv::boundingRect(projected) & field_rect;
        }
    }
    // auto_scale: the coarsest working scale (up to 1/4) at which the smaller markers of this
    // field would still be kAutoMarkerPx working pixels across.
    if (s.auto_scale) {
        std::vector<double> sides;
        for (const auto& quad : marker_corners) {
            double side = 1e9;
            for (std::size_t k = 0; k < 4; ++k) {
                // In frame-geometry pixels: working pixels are nx field columns wide.
                side = std::min(side, cv::norm(quad[k] - quad[(k + 1) % 4]));
            }
            sides.push_back(side * m.nx);
        }
        std::nth_element(sides.begin(), sides.begin() + static_cast<std::ptrdiff_t>(sides.size() / 4), sides.end());
        const double small = sides[sides.size() / 4];
        m.next_n = std::clamp(static_cast<int>(small / kAutoMarkerPx), m.base_n, kCoarsestN);
    }
    res.fit_ns = elapsed_ns(t0);
    return res;
}

}  // namespace vset::tracking
