#include "render/panorama.hpp"

#include <gtest/gtest.h>

#include <opencv2/imgcodecs.hpp>

#include "core/colour.hpp"
#include "tests/render/polygon_test_util.hpp"
#include "tests/support/simd_paths.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace vset::render {
namespace {

using tracking::deg_to_rad;

// The built-in studio is slow to draw (about a second): build it once for the whole program.
Panorama& studio() {
    static Panorama p = make_builtin_panorama(4096);
    return p;
}

VideoFormat format(const char* name) {
    auto f = find_format(name);
    EXPECT_TRUE(f.has_value()) << name;
    return *f;
}

tracking::CameraState camera(double pan_deg, double tilt_deg, double roll_deg, double hfov_deg) {
    tracking::CameraState c;
    c.pose.orientation =
        tracking::orientation_from_ptr({deg_to_rad(pan_deg), deg_to_rad(tilt_deg), deg_to_rad(roll_deg)});
    c.hfov = deg_to_rad(hfov_deg);
    return c;
}

// Frame v of the centre of field row `row`.
double frame_v(const VideoFormat& f, int parity, int row) {
    return f.interlaced() ? 2.0 * row + parity + 0.5 : row + 0.5;
}

// Intensity-weighted centroid (above the patch level) of the blob expected at frame coordinates
// `expect`, within `radius` frame pixels, in frame coordinates; nullopt when the window leaves
// the raster.
std::optional<glm::dvec2> blob_centroid(const cv::Mat& field, const VideoFormat& f, int parity, glm::dvec2 expect,
                                        double radius) {
    if (expect.x - radius < 1 || expect.x + radius > f.width - 1 || expect.y - radius < 2 ||
        expect.y + radius > f.height - 2) {
        return std::nullopt;
    }
    double sw = 0.0;
    double su = 0.0;
    double sv = 0.0;
    for (int r = 0; r < field.rows; ++r) {
        const double v = frame_v(f, parity, r);
        if (std::abs(v - expect.y) > radius) {
            continue;
        }
        const auto* row = field.ptr<float>(r);
        const int c0 = std::max(0, static_cast<int>(expect.x - radius));
        const int c1 = std::min(f.width - 1, static_cast<int>(expect.x + radius) + 1);
        for (int c = c0; c <= c1; ++c) {
            const double u = c + 0.5;
            if (std::hypot(u - expect.x, v - expect.y) > radius) {
                continue;
            }
            const double w = std::max(0.0, static_cast<double>(row[3 * c + 1]) - kMarkerPatchLevel);
            sw += w;
            su += w * u;
            sv += w * v;
        }
    }
    if (sw <= 0.0) {
        return std::nullopt;
    }
    return glm::dvec2(su / sw, sv / sw);
}

struct Case {
    const char* format;
    int parity;
    double pan, tilt, roll, hfov;  // degrees
};

// Checks every built-in marker that is fully in view; returns how many were checked.
int check_markers(const Case& k, int map_step, int column_step = 1) {
    const VideoFormat f = format(k.format);
    const tracking::CameraState cam = camera(k.pan, k.tilt, k.roll, k.hfov);
    Panorama& p = studio();
    p.set_map_step(map_step);
    p.set_column_step(column_step);
    cv::Mat field;
    p.render(cam, f, k.parity, field);
    EXPECT_EQ(field.type(), CV_32FC3);
    EXPECT_EQ(field.cols, f.width);
    EXPECT_EQ(field.rows, f.field_height());
    const auto intr = tracking::Intrinsics::from_hfov(cam.hfov, f.width, f.height, f.pixel_aspect.value());
    const double sigma = builtin_marker_sigma(p.width());
    int checked = 0;
    for (const glm::dvec3& m : builtin_markers()) {
        const auto uv = tracking::project_direction(intr, cam.pose.orientation, m);
        if (!uv) {
            continue;
        }
        // Window: 6 sigma of the blob, scaled by the perspective stretch off-axis.
        const double off = std::hypot((uv->x - intr.cx) / intr.fx, (uv->y - intr.cy) / intr.fy);
        const double radius = 6.0 * sigma * intr.fx * (1.0 + off * off) + 3.0;
        const auto got = blob_centroid(field, f, k.parity, *uv, radius);
        if (!got) {
            continue;
        }
        ++checked;
        EXPECT_NEAR(got->x, uv->x, 0.25) << k.format << " parity " << k.parity << " pan " << k.pan << " tilt " << k.tilt
                                         << " hfov " << k.hfov << " step " << map_step;
        EXPECT_NEAR(got->y, uv->y, 0.25) << k.format << " parity " << k.parity << " pan " << k.pan << " tilt " << k.tilt
                                         << " hfov " << k.hfov << " step " << map_step;
    }
    return checked;
}

TEST(Panorama, MarkersLandWhereTheCameraProjectsThem) {
    const std::vector<Case> cases = {
        {"1080i59.94", 0, 180.0, -15.0, 0.0, 5.0},  // marker on the +-180 seam, narrow zoom
        {"1080i59.94", 1, 180.0, -15.0, 0.0, 5.0},
        {"1080i59.94", 0, -175.0, -13.0, 0.0, 25.0},  // view straddling the seam
        {"1080i59.94", 1, 178.0, -12.0, 15.0, 30.0},
        {"1080i59.94", 0, -171.0, 5.5, 12.0, 5.0},   // rolled narrow zoom
        {"1080i59.94", 1, 40.0, 10.0, -20.0, 70.0},  // wide, rolled
        {"1080i59.94", 0, 30.0, 89.9, 0.0, 70.0},    // nearly straight up
        {"1080i59.94", 1, 0.0, 90.0, 0.0, 70.0},     // straight up
        {"1080i59.94", 0, 10.0, -89.9, 5.0, 90.0},   // nearly straight down
        {"720p59.94", 0, 100.0, 0.0, 0.0, 60.0},
        {"720p59.94", 0, -60.0, 20.0, -8.0, 40.0},
    };
    for (const Case& k : cases) {
        for (int step : {8, 1}) {
            EXPECT_GE(check_markers(k, step), 1) << "no marker fully in view: pan " << k.pan << " tilt " << k.tilt;
        }
        // Every other column sampled: the markers still land where the camera puts them.
        EXPECT_GE(check_markers(k, 8, 2), 1) << "no marker fully in view: pan " << k.pan << " tilt " << k.tilt;
    }
    studio().set_map_step(8);
    studio().set_column_step(1);
}

// column_step 2: the even columns are column_step 1's samples, each odd column the mean of its
// neighbours, and the last column (even widths) its own sample. Widths even and odd, across the
// seam, near the pole, at a grid step the stride divides, one it does not, and 1.
TEST(Panorama, ColumnStepTwoSamplesTheEvenColumnsAndAveragesBetween) {
    Panorama& p = studio();
    for (const VideoFormat& f :
         {format("1080i59.94"), test::test_format(1917, 64, true), test::test_format(1918, 64, false)}) {
        for (const auto& cam :
             {camera(180.0, 0.0, 0.0, 40.0), camera(37.0, 89.9, 3.0, 70.0), camera(-20.0, -30.0, 25.0, 5.0)}) {
            for (const int step : {8, 3, 1}) {
                p.set_map_step(step);
                cv::Mat full;
                cv::Mat half;
                p.set_column_step(1);
                p.render_planar(cam, f, 1, full);
                p.set_column_step(2);
                p.render_planar(cam, f, 1, half);
                const int w = f.width;
                double even_err = 0.0;
                double odd_err = 0.0;
                double last_err = 0.0;
                double odd_vs_full = 0.0;
                for (int r = 0; r < full.rows; ++r) {
                    for (int ch = 0; ch < 3; ++ch) {
                        const float* a = full.ptr<float>(r) + ch * w;
                        const float* b = half.ptr<float>(r) + ch * w;
                        for (int c = 0; c < w; c += 2) {
                            even_err = std::max(even_err, static_cast<double>(std::abs(a[c] - b[c])));
                        }
                        for (int c = 1; c + 1 < w; c += 2) {
                            odd_err =
                                std::max(odd_err, std::abs(b[c] - 0.5 * (static_cast<double>(b[c - 1]) + b[c + 1])));
                            odd_vs_full = std::max(odd_vs_full, static_cast<double>(std::abs(a[c] - b[c])));
                        }
                        last_err = std::max(last_err, static_cast<double>(std::abs(a[w - 1] - b[w - 1])));
                    }
                }
                const std::string what = f.name + " step " + std::to_string(step);
                EXPECT_LE(even_err, 1e-6) << what;
                EXPECT_LE(odd_err, 1e-6) << what;
                EXPECT_LE(last_err, 1e-6) << what;
                // The odd columns really are interpolated, not sampled: they differ somewhere.
                EXPECT_GT(odd_vs_full, 0.0) << what;
            }
        }
    }
    p.set_map_step(8);
    p.set_column_step(1);
    EXPECT_THROW(p.set_column_step(3), std::invalid_argument);
    EXPECT_THROW(p.set_column_step(0), std::invalid_argument);
}

TEST(Panorama, BuiltinMarkersCoverTheBand) {
    const auto markers = builtin_markers();
    int in_band = 0;
    double min_sep = 10.0;
    for (std::size_t i = 0; i < markers.size(); ++i) {
        EXPECT_NEAR(glm::length(markers[i]), 1.0, 1e-12);
        const double lat = tracking::rad_to_deg(std::asin(markers[i].z));
        in_band += (lat >= -20.0 && lat <= 30.0) ? 1 : 0;
        for (std::size_t j = 0; j < i; ++j) {
            min_sep = std::min(min_sep, std::acos(std::clamp(glm::dot(markers[i], markers[j]), -1.0, 1.0)));
        }
    }
    EXPECT_GE(in_band, 30);
    EXPECT_LE(in_band, 40);
    // Patches (2 degrees square) never touch: blobs stay isolated.
    EXPECT_GT(tracking::rad_to_deg(min_sep), 5.0);
    const double sigma_deg = tracking::rad_to_deg(builtin_marker_sigma(4096));
    EXPECT_GE(2.0 * sigma_deg, 0.15);
    EXPECT_LE(2.0 * sigma_deg, 0.25);
}

TEST(Panorama, MarkerSitsOnADarkPatchInTheTexture) {
    Panorama& p = studio();
    for (const glm::dvec3& m : builtin_markers()) {
        const glm::dvec2 t = p.texel_of(m);
        EXPECT_GT(p.sample(t.x, t.y).g, 0.8);  // bilinear between texels near the peak
        // Half a degree away (5 sigma) the patch is near-black.
        const double lon = std::atan2(m.x, m.y) + deg_to_rad(0.5) / std::cos(std::asin(m.z));
        const glm::dvec2 o = p.texel_of(direction_of(lon, std::asin(m.z)));
        EXPECT_LT(p.sample(o.x, o.y).g, 0.01);
    }
}

TEST(Panorama, InterpolatedLookupIsCloseToExactAwayFromThePoles) {
    Panorama& p = studio();
    const VideoFormat f = format("1080i59.94");
    for (const auto& cam :
         {camera(30.0, 10.0, 5.0, 70.0), camera(179.0, -5.0, 0.0, 40.0), camera(-90.0, 20.0, -10.0, 5.0)}) {
        const LookupError exact = measure_lookup_error(p, cam, f, 0, 1);
        EXPECT_LT(exact.max_px, 0.01);
        const LookupError e8 = measure_lookup_error(p, cam, f, 1, 8);
        EXPECT_LT(e8.max_px, 0.05);
        EXPECT_LT(e8.rms_px, 0.02);
        // The measure is not trivially zero: a coarse grid is visibly worse.
        const LookupError e64 = measure_lookup_error(p, cam, f, 1, 64);
        EXPECT_GT(e64.max_px, e8.max_px);
    }
    const LookupError wide = measure_lookup_error(p, camera(0.0, 0.0, 0.0, 70.0), f, 0, 64);
    EXPECT_GT(wide.max_px, 0.1);
}

TEST(Panorama, OutputIsFiniteAtThePoles) {
    Panorama& p = studio();
    const VideoFormat f = format("1080i59.94");
    for (double tilt : {90.0, 89.9, -90.0, -89.9}) {
        for (int step : {1, 8, 64}) {
            p.set_map_step(step);
            cv::Mat field;
            p.render(camera(37.0, tilt, 3.0, 70.0), f, 1, field);
            EXPECT_TRUE(cv::checkRange(field, true, nullptr, 0.0, 1.0)) << "tilt " << tilt << " step " << step;
        }
    }
    p.set_map_step(8);
}

// The AVX2 sampling loop (core/simd.hpp) gives the SSE2 loop's floats: a full 1080i field, a
// width whose last 6 pixels are left to the 4-pixel and scalar tails, across the seam, near the
// poles, rolled, and at map_step 1.
TEST(Panorama, Avx2AndSse2SamplingGiveTheSameFloats) {
    if (!simd::avx2_available()) {
        GTEST_SKIP() << "this CPU or build has no AVX2 kernels: only the SSE2 path runs";
    }
    Panorama& p = studio();
    for (const VideoFormat& f : {format("1080i59.94"), test::test_format(1918, 200, true)}) {
        for (const auto& cam :
             {camera(180.0, 0.0, 0.0, 40.0), camera(37.0, 89.9, 3.0, 70.0), camera(-20.0, -30.0, 25.0, 5.0)}) {
            for (const int step : {8, 1}) {
                p.set_map_step(step);
                const auto both = vset::test::on_both_paths([&] {
                    cv::Mat out;
                    p.render_planar(cam, f, 1, out);
                    return out;
                });
                ASSERT_EQ(both.baseline.size(), both.avx2.size());
                EXPECT_EQ(cv::norm(both.baseline, both.avx2, cv::NORM_INF), 0.0) << f.name << " step " << step;
                EXPECT_GT(cv::norm(both.avx2, cv::NORM_INF), 0.0);  // a real picture, not two empty ones
            }
        }
    }
    p.set_map_step(8);
}

// A texture of smooth functions of (lon, lat) must come back as the same functions of each
// pixel's ray: checks the orientation conventions, the seam wrap and bilinear sampling.
TEST(Panorama, SamplesAnAnalyticTexture) {
    const int w = 1024;
    const int h = 512;
    const auto fn = [](double lon, double lat) {
        return glm::dvec3(0.5 + 0.4 * std::sin(lon), 0.5 + 0.4 * std::sin(lat),
                          0.5 + 0.3 * std::cos(2.0 * lon) * std::cos(lat));
    };
    cv::Mat tex(h, w, CV_32FC3);
    for (int j = 0; j < h; ++j) {
        for (int i = 0; i < w; ++i) {
            const double lon = ((i + 0.5) / w - 0.5) * 2.0 * std::numbers::pi;
            const double lat = (0.5 - (j + 0.5) / h) * std::numbers::pi;
            const glm::dvec3 v = fn(lon, lat);
            tex.at<cv::Vec3f>(j, i) =
                cv::Vec3f(static_cast<float>(v.x), static_cast<float>(v.y), static_cast<float>(v.z));
        }
    }
    Panorama p(tex);
    const VideoFormat f = format("1080i59.94");
    for (const auto& [step, column_step] : {std::pair{1, 1}, std::pair{8, 1}, std::pair{8, 2}}) {
        p.set_map_step(step);
        p.set_column_step(column_step);
        for (int parity : {0, 1}) {
            const auto cam = camera(175.0, 25.0, 10.0, 60.0);
            cv::Mat field;
            p.render(cam, f, parity, field);
            cv::Mat planar;
            p.render_planar(cam, f, parity, planar);
            ASSERT_EQ(planar.cols, 3 * f.width);
            const auto k = tracking::Intrinsics::from_hfov(cam.hfov, f.width, f.height);
            double worst = 0.0;
            for (int r = 0; r < field.rows; r += 7) {
                for (int c = 0; c < field.cols; c += 5) {
                    const glm::dvec3 d =
                        tracking::ray_direction(k, cam.pose.orientation, c + 0.5, 2 * r + parity + 0.5);
                    const glm::dvec3 want = fn(std::atan2(d.x, d.y), std::asin(d.z));
                    const cv::Vec3f got = field.at<cv::Vec3f>(r, c);
                    for (int ch = 0; ch < 3; ++ch) {
                        worst = std::max(worst, std::abs(got[ch] - want[ch]));
                        ASSERT_EQ(planar.at<float>(r, ch * f.width + c), got[ch]);
                    }
                }
            }
            EXPECT_LT(worst, 3e-4) << "step " << step << " column_step " << column_step << " parity " << parity;
        }
    }
}

TEST(Panorama, RejectsBadInput) {
    EXPECT_THROW(Panorama(cv::Mat(2, 4, CV_32FC3)), std::invalid_argument);
    EXPECT_THROW(Panorama(cv::Mat(32, 64, CV_8UC3)), std::invalid_argument);
    EXPECT_THROW(make_builtin_panorama(100), std::invalid_argument);
    EXPECT_THROW(studio().set_map_step(0), std::invalid_argument);
    EXPECT_THROW(studio().set_map_step(65), std::invalid_argument);
    EXPECT_THROW(Panorama::from_file("/nonexistent/pano.png", Transfer::srgb), std::runtime_error);
}

TEST(Panorama, LoadsAnImageFileAsLinearLight) {
    // 8-bit sRGB 0.5 grey is 0.214 linear; BT.709 0.5 is 0.2597.
    cv::Mat bgr(64, 128, CV_8UC3, cv::Scalar(128, 128, 128));
    bgr(cv::Rect(0, 0, 64, 64)).setTo(cv::Scalar(0, 0, 255));  // left half red (BGR order)
    const std::string path = std::string(VSET_BINARY_DIR) + "/render_test_pano.png";
    ASSERT_TRUE(cv::imwrite(path, bgr));
    const Panorama srgb = Panorama::from_file(path, Transfer::srgb);
    EXPECT_EQ(srgb.width(), 128);
    EXPECT_EQ(srgb.height(), 64);
    const glm::dvec3 grey = srgb.sample(96.0, 32.0);
    EXPECT_NEAR(grey.g, 0.2158, 2e-3);
    const glm::dvec3 red = srgb.sample(32.0, 32.0);
    EXPECT_NEAR(red.r, 1.0, 1e-4);
    EXPECT_NEAR(red.g, 0.0, 1e-4);
    const Panorama bt709 = Panorama::from_file(path, Transfer::bt709);
    EXPECT_NEAR(bt709.sample(96.0, 32.0).g, inverse_oetf_709(128.f / 255.f), 1e-4);
    cv::Mat square(64, 64, CV_8UC3);
    const std::string bad = std::string(VSET_BINARY_DIR) + "/render_test_square.png";
    ASSERT_TRUE(cv::imwrite(bad, square));
    EXPECT_THROW(Panorama::from_file(bad, Transfer::srgb), std::runtime_error);
}

}  // namespace
}  // namespace vset::render
