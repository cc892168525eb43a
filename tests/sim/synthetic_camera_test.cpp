#include "sim/synthetic_camera.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <opencv2/core/utility.hpp>

#include "config/reader.hpp"
#include "sim/camera_script.hpp"

namespace vset::sim {
namespace {

using tracking::CameraState;
using tracking::deg_to_rad;

const VideoFormat& hd() {
    static const VideoFormat f = *find_format("1080i59.94");
    return f;
}

CameraState camera(glm::dvec3 position, double pan_deg, double tilt_deg, double roll_deg, double hfov_deg) {
    CameraState c;
    c.pose.position = position;
    c.pose.orientation =
        tracking::orientation_from_ptr({deg_to_rad(pan_deg), deg_to_rad(tilt_deg), deg_to_rad(roll_deg)});
    c.hfov = deg_to_rad(hfov_deg);
    return c;
}

// A still camera 3.5 m from the talent, seeing it from the knees up to above the hair.
CameraState wide() {
    return camera({0.0, 0.0, 1.0}, 0.0, 0.0, 0.0, 50.0);
}

tracking::Intrinsics intrinsics(const CameraState& c) {
    return tracking::Intrinsics::from_hfov(c.hfov, 1920, 1080);
}

// Field pixel (col, row) of parity p whose centre is nearest to frame coordinates (u, v).
cv::Point field_pixel(glm::dvec2 uv, int parity) {
    return {static_cast<int>(std::floor(uv.x)), static_cast<int>(std::lround((uv.y - 0.5 - parity) / 2.0))};
}

glm::dvec2 project(const SyntheticCamera& cam, const CameraState& c, double s, double h) {
    const auto p = tracking::project_point(intrinsics(c), c.pose, cam.talent_point(s, h));
    EXPECT_TRUE(p.has_value());
    return p.value_or(glm::dvec2(-1.0));
}

// NaN (failing every comparison) for a point outside the field.
float alpha_at(const cv::Mat& alpha, cv::Point p) {
    const bool inside = p.x >= 0 && p.y >= 0 && p.x < alpha.cols && p.y < alpha.rows;
    EXPECT_TRUE(inside) << p;
    return inside ? alpha.at<float>(p.y, p.x) : std::nanf("");
}

// Where the ray of a field pixel meets the talent plane, in plane coordinates (double precision).
glm::dvec2 plane_coords(const SyntheticCamera& cam, const CameraState& c, int col, int row, int parity) {
    const glm::dvec3 d =
        tracking::ray_direction(intrinsics(c), c.pose.orientation, col + 0.5, 2.0 * row + parity + 0.5);
    const glm::dvec3 t = cam.scene().talent_position;
    const double lam = (t.y - c.pose.position.y) / d.y;
    const glm::dvec3 p = c.pose.position + lam * d;
    return {p.x - t.x, p.z - t.z};
}

Rgb decode(const SyntheticCamera& cam, const Image422& img, cv::Point p) {
    const ColourCodec codec(cam.format().matrix);
    const int col = p.x & ~1;  // even: chroma co-sited
    return codec.decode_pixel(img.y.at<std::uint8_t>(p.y, col), img.cb.at<std::uint8_t>(p.y, col / 2),
                              img.cr.at<std::uint8_t>(p.y, col / 2));
}

// Mean decoded colour of a (2n+1)^2 patch of even columns around p.
Rgb decode_patch(const SyntheticCamera& cam, const Image422& img, cv::Point p, int n) {
    Rgb sum;
    int count = 0;
    for (int dy = -n; dy <= n; ++dy) {
        for (int dx = -n; dx <= n; ++dx) {
            const Rgb c = decode(cam, img, {p.x + 2 * dx, p.y + dy});
            sum.r += c.r, sum.g += c.g, sum.b += c.b;
            ++count;
        }
    }
    return Rgb{sum.r / count, sum.g / count, sum.b / count};
}

void expect_rgb_near(const Rgb& got, const Rgb& want, float tol, const std::string& what) {
    EXPECT_NEAR(got.r, want.r, tol) << what;
    EXPECT_NEAR(got.g, want.g, tol) << what;
    EXPECT_NEAR(got.b, want.b, tol) << what;
}

SceneSettings quiet() {
    SceneSettings s;
    s.noise_sigma = 0.0;
    return s;
}

TEST(SyntheticCamera, AlphaIsOneOnTheBodyZeroAwayAndFractionalOnVeilAndFringe) {
    SyntheticCamera cam(hd());
    const CameraState c = wide();
    Image422 img;
    cv::Mat alpha;
    cam.render(c, 0, 1, img, &alpha);
    ASSERT_EQ(alpha.rows, 540);
    ASSERT_EQ(alpha.cols, 1920);
    EXPECT_EQ(img.width(), 1920);
    EXPECT_EQ(img.height(), 540);
    auto at = [&](double s, double h) { return alpha_at(alpha, field_pixel(project(cam, c, s, h), 0)); };
    EXPECT_EQ(at(0.0, 1.12), 1.f);    // chest (the anchor)
    EXPECT_EQ(at(-0.10, 0.45), 1.f);  // legs
    EXPECT_EQ(at(0.10, 0.45), 1.f);
    EXPECT_EQ(at(0.0, 1.60), 1.f);      // face
    EXPECT_EQ(at(0.0, 0.30), 0.f);      // the gap between the legs
    EXPECT_EQ(at(0.8, 1.0), 0.f);       // beside the talent
    EXPECT_EQ(at(0.0, 1.86), 0.f);      // above the hair
    const float veil = at(0.40, 1.10);  // the scarf beyond the arm
    EXPECT_NEAR(veil, 0.45f, 1e-3f);
    EXPECT_GT(veil, 0.3f);
    EXPECT_LT(veil, 0.6f);

    // The fringe above the crown: fine strands, partly transparent, with gaps between them.
    const cv::Point tl = field_pixel(project(cam, c, -0.06, 1.79), 0);
    const cv::Point br = field_pixel(project(cam, c, 0.06, 1.766), 0);
    int fractional = 0;
    float lo = 1.f, hi = 0.f;
    for (int r = tl.y; r <= br.y; ++r) {
        for (int col = tl.x; col <= br.x; ++col) {
            const float a = alpha.at<float>(r, col);
            fractional += (a > 0.05f && a < 0.95f) ? 1 : 0;
            lo = std::min(lo, a), hi = std::max(hi, a);
        }
    }
    EXPECT_GE(fractional, 20);
    EXPECT_LT(hi, 0.85f);
    EXPECT_LT(lo, 0.05f);
}

TEST(SyntheticCamera, RenderedAlphaMatchesTheAnalyticTalent) {
    // The row kernels cull parts and run in float; they must agree with the scalar reference.
    SyntheticCamera cam(hd(), quiet());
    const CameraState c = camera({0.1, 0.4, 1.3}, 2.0, -3.0, 1.0, 38.0);
    Image422 img;
    cv::Mat alpha;
    cv::Mat fg;
    cam.render(c, 1, 0, img, &alpha, &fg);
    int on_talent = 0, edges = 0;
    for (int r = 0; r < alpha.rows; r += 3) {
        for (int col = 0; col < alpha.cols; col += 5) {
            const glm::dvec2 sh = plane_coords(cam, c, col, r, 1);
            const TalentSample ref = cam.talent_at(sh.x, sh.y);
            ASSERT_NEAR(alpha.at<float>(r, col), ref.alpha, 2e-3f) << "col " << col << " row " << r;
            const cv::Vec3f f = fg.at<cv::Vec3f>(r, col);
            ASSERT_NEAR(f[0], ref.premultiplied.r, 2e-3f);
            ASSERT_NEAR(f[1], ref.premultiplied.g, 2e-3f);
            ASSERT_NEAR(f[2], ref.premultiplied.b, 2e-3f);
            on_talent += ref.alpha > 0.f ? 1 : 0;
            edges += (ref.alpha > 0.f && ref.alpha < 1.f) ? 1 : 0;
        }
    }
    EXPECT_GT(on_talent, 5000);  // the comparison covered the figure, not just backing
    EXPECT_GT(edges, 100);
}

TEST(SyntheticCamera, BackingDecodesToTheLitBackingColour) {
    SyntheticCamera cam(hd(), quiet());
    const CameraState c = camera({0.0, 0.0, 1.5}, -10.0, -5.0, 0.0, 60.0);
    Image422 img;
    cv::Mat alpha;
    cam.render(c, 0, 0, img, &alpha);
    const tracking::Intrinsics k = intrinsics(c);
    double illum_min = 10, illum_max = 0;
    for (const cv::Point p : {cv::Point(40, 20), cv::Point(1880, 20), cv::Point(40, 520), cv::Point(1880, 520),
                              cv::Point(300, 270), cv::Point(1700, 100)}) {
        ASSERT_EQ(alpha_at(alpha, p), 0.f);
        const glm::dvec3 d = tracking::ray_direction(k, c.pose.orientation, p.x + 0.5, 2.0 * p.y + 0.5);
        const Rgb want = cam.backing_colour(d);
        expect_rgb_near(decode(cam, img, p), want, 0.006f, "pixel " + std::to_string(p.x) + "," + std::to_string(p.y));
        const double il = cam.backing_illumination(d);
        illum_min = std::min(illum_min, il), illum_max = std::max(illum_max, il);
    }
    // The lighting is uneven, and the pixels follow it.
    EXPECT_GT(illum_max - illum_min, 0.05);
    EXPECT_LE(illum_max, 1.0 + cam.scene().unevenness + 1e-9);
    EXPECT_GE(illum_min, 1.0 - cam.scene().unevenness - 1e-9);

    // With sensor noise the mean of a patch still decodes to the lit backing.
    SyntheticCamera noisy(hd());
    noisy.render(c, 0, 0, img, nullptr);
    const cv::Point p(300, 270);
    const glm::dvec3 d = tracking::ray_direction(k, c.pose.orientation, p.x + 0.5, 2.0 * p.y + 0.5);
    expect_rgb_near(decode_patch(noisy, img, p, 5), noisy.backing_colour(d), 0.008f, "noisy patch");
}

TEST(SyntheticCamera, BodyDecodesToItsColourAndSpillGreensTheEdges) {
    SyntheticCamera cam(hd(), quiet());
    const CameraState c = wide();
    Image422 img;
    cam.render(c, 0, 0, img);
    auto px = [&](double s, double h) { return field_pixel(project(cam, c, s, h), 0); };
    expect_rgb_near(decode(cam, img, px(0.0, 1.12)), TalentColours::shirt, 0.004f, "shirt");
    expect_rgb_near(decode(cam, img, px(0.0, 1.60)), TalentColours::skin, 0.01f, "face");
    expect_rgb_near(decode(cam, img, px(-0.10, 0.45)), TalentColours::trousers, 0.005f, "leg");

    // 6 mm inside the left leg's outer edge: extra green only.
    const Rgb deep = decode(cam, img, px(-0.10, 0.5));
    const Rgb edge = decode(cam, img, px(-0.175 + 0.006, 0.5));
    EXPECT_GT(edge.g - deep.g, 0.015f);
    EXPECT_NEAR(edge.r, deep.r, 0.006f);
    EXPECT_NEAR(edge.b, deep.b, 0.006f);

    SyntheticCamera noisy(hd());
    noisy.render(c, 0, 0, img);
    expect_rgb_near(decode_patch(noisy, img, px(0.0, 1.12), 5), TalentColours::shirt, 0.006f, "noisy shirt");
}

TEST(SyntheticCamera, IsDeterministic) {
    SyntheticCamera a(hd());
    SyntheticCamera b(hd());
    const CameraState c = camera({0.0, 0.2, 1.4}, 4.0, -4.0, 0.5, 30.0);
    Image422 ia, ib;
    cv::Mat aa, ab;
    a.render(c, 1, 77, ia, &aa);
    const int threads = cv::getNumThreads();
    cv::setNumThreads(1);  // the split over threads must not matter either
    b.render(c, 1, 77, ib, &ab);
    cv::setNumThreads(threads);
    EXPECT_EQ(cv::norm(ia.y, ib.y, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(ia.cb, ib.cb, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(ia.cr, ib.cr, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(aa, ab, cv::NORM_INF), 0.0);

    // Another field's noise differs; its alpha does not.
    b.render(c, 1, 78, ib, &ab);
    EXPECT_GT(cv::countNonZero(ia.y != ib.y), 1920 * 540 / 3);
    EXPECT_EQ(cv::norm(aa, ab, cv::NORM_INF), 0.0);
}

TEST(SyntheticCamera, NoiseHasTheConfiguredSigma) {
    SceneSettings s;
    s.noise_sigma = 1.5;
    SyntheticCamera noisy(hd(), s);
    SyntheticCamera clean(hd(), quiet());
    const CameraState c = camera({0, 0, 1.5}, 180.0, 0.0, 0.0, 40.0);  // backing only
    Image422 n, q;
    noisy.render(c, 0, 5, n);
    clean.render(c, 0, 5, q);
    cv::Mat diff;
    cv::subtract(n.y, q.y, diff, cv::noArray(), CV_32F);
    cv::Scalar mean, sd;
    cv::meanStdDev(diff, mean, sd);
    EXPECT_NEAR(mean[0], 0.0, 0.05);
    EXPECT_NEAR(sd[0], 1.5, 0.1);
    cv::subtract(n.cb, q.cb, diff, cv::noArray(), CV_32F);
    cv::meanStdDev(diff, mean, sd);
    EXPECT_NEAR(sd[0], 0.75, 0.1);
}

// Sub-line row position (in field rows) where alpha crosses 0.5 going down column `col`.
double crossing_row(const cv::Mat& alpha, int col) {
    for (int r = 0; r + 1 < alpha.rows; ++r) {
        const float a0 = alpha.at<float>(r, col), a1 = alpha.at<float>(r + 1, col);
        if (a0 < 0.5f && a1 >= 0.5f) {
            return r + (0.5 - a0) / (a1 - a0);
        }
    }
    return -1.0;
}

TEST(SyntheticCamera, FieldsOfBothParitiesSampleTheirOwnFrameLines) {
    // The camera looks straight at the flat top edge of the shoulders (h = 1.45 m), so the edge
    // lies on frame line v = 540. Zoomed in, the 3 mm soft edge spans about ten frame lines.
    SyntheticCamera cam(hd(), quiet());
    const CameraState c = camera({0.10, 0.0, 1.45}, 0.0, 0.0, 0.0, 10.0);
    Image422 img;
    cv::Mat a0, a1;
    cam.render(c, 0, 0, img, &a0);
    cam.render(c, 1, 0, img, &a1);
    const double y0 = crossing_row(a0, 960);
    const double y1 = crossing_row(a1, 960);
    ASSERT_GT(y0, 0.0);
    ASSERT_GT(y1, 0.0);
    // In field rows the bottom field sees the edge half a field line (one frame line) higher ...
    EXPECT_NEAR(y0 - y1, 0.5, 0.02);
    // ... because both fields place it on the same frame line, where the camera model projects it.
    const double v0 = 2.0 * y0 + 0 + 0.5;
    const double v1 = 2.0 * y1 + 1 + 0.5;
    EXPECT_NEAR(v0, 540.0, 0.05);
    EXPECT_NEAR(v1, 540.0, 0.05);
    EXPECT_NEAR(project(cam, c, 0.10, 1.45).y, 540.0, 1e-9);
}

TEST(SyntheticCamera, ProjectedTalentPointsLandWhereTheAlphaSaysSo) {
    SyntheticCamera cam(hd(), quiet());
    const CameraState c = camera({0.2, 0.3, 1.2}, 3.0, -2.0, 1.5, 35.0);
    Image422 img;
    const glm::dvec2 anchor = *tracking::project_point(intrinsics(c), c.pose, cam.talent_anchor());
    const glm::dvec2 edge = project(cam, c, -0.175, 0.75);  // the left leg's outer edge
    ASSERT_GT(edge.y, 10.0);
    ASSERT_LT(edge.y, 1070.0);
    const int frame_row = static_cast<int>(std::floor(edge.y));
    const int parity = frame_row % 2;
    cv::Mat alpha;
    cam.render(c, parity, 0, img, &alpha);
    const int row = (frame_row - parity) / 2;
    double u_cross = -1.0;
    for (int col = static_cast<int>(edge.x) - 8; col < static_cast<int>(edge.x) + 8; ++col) {
        const float a = alpha.at<float>(row, col), b = alpha.at<float>(row, col + 1);
        if (a < 0.5f && b >= 0.5f) {
            u_cross = col + 0.5 + (0.5 - a) / (b - a);
        }
    }
    ASSERT_GT(u_cross, 0.0);
    EXPECT_NEAR(u_cross, edge.x, 0.3);

    cv::Mat alpha0;
    cam.render(c, 0, 0, img, &alpha0);
    EXPECT_EQ(alpha_at(alpha0, field_pixel(anchor, 0)), 1.f);
    EXPECT_EQ(alpha_at(alpha0, field_pixel(project(cam, c, 0.0, 0.6), 0)), 0.f);  // between the legs
}

TEST(SyntheticCamera, ACameraTurnedAwaySeesOnlyBacking) {
    SyntheticCamera cam(hd(), quiet());
    const CameraState c = camera({0.0, 0.0, 1.5}, 180.0, 0.0, 0.0, 40.0);
    Image422 img;
    cv::Mat alpha, fg;
    cam.render(c, 0, 0, img, &alpha, &fg);
    double amax = 0.0;
    cv::minMaxLoc(alpha, nullptr, &amax);
    EXPECT_EQ(amax, 0.0);
    EXPECT_EQ(cv::norm(fg, cv::NORM_INF), 0.0);
    const glm::dvec3 d = tracking::ray_direction(intrinsics(c), c.pose.orientation, 960.5, 540.5);
    expect_rgb_near(decode(cam, img, {960, 270}), cam.backing_colour(d), 0.006f, "centre");

    // Standing behind the talent plane and looking away from it: also nothing.
    const CameraState behind = camera({0.0, 5.0, 1.5}, 0.0, 0.0, 0.0, 40.0);
    cam.render(behind, 1, 0, img, &alpha);
    cv::minMaxLoc(alpha, nullptr, &amax);
    EXPECT_EQ(amax, 0.0);
}

TEST(SyntheticCamera, RenderFieldFollowsTheScriptAndTheFieldClock) {
    SyntheticCamera cam(hd());
    const CameraScript script = CameraScript::default_move();
    const TickClock clock(hd().field_rate());
    for (std::int64_t n : {1000, 1001}) {
        VideoField f;
        cv::Mat alpha;
        const MonoInstant t{clock.instant_ns(n)};
        cam.render_field(script, n, t, f, &alpha);
        EXPECT_EQ(f.index, n);
        EXPECT_EQ(f.parity, hd().parity_of_field(n));
        EXPECT_TRUE(f.interlaced);
        EXPECT_EQ(f.capture, t);
        Image422 direct;
        cv::Mat direct_alpha;
        cam.render(script.at(t), f.parity, static_cast<std::uint64_t>(n), direct, &direct_alpha);
        EXPECT_EQ(cv::norm(direct.y, f.image.y, cv::NORM_INF), 0.0);
        EXPECT_EQ(cv::norm(direct_alpha, alpha, cv::NORM_INF), 0.0);
    }
}

TEST(SyntheticCamera, ProgressiveFormatsUseEveryLine) {
    const VideoFormat f = *find_format("720p50");
    SyntheticCamera cam(f, quiet());
    const CameraState c = wide();
    Image422 img;
    cv::Mat alpha;
    cam.render(c, 0, 0, img, &alpha);
    ASSERT_EQ(img.height(), 720);
    ASSERT_EQ(img.width(), 1280);
    const auto k = tracking::Intrinsics::from_hfov(c.hfov, 1280, 720);
    const glm::dvec2 p = *tracking::project_point(k, c.pose, cam.talent_point(0.0, 1.12));
    EXPECT_EQ(alpha.at<float>(static_cast<int>(p.y), static_cast<int>(p.x)), 1.f);
    const glm::dvec2 gap = *tracking::project_point(k, c.pose, cam.talent_point(0.0, 0.3));
    EXPECT_EQ(alpha.at<float>(static_cast<int>(gap.y), static_cast<int>(gap.x)), 0.f);
}

TEST(SceneSettings, ReadsAndValidatesConfig) {
    auto doc = config::Document::parse_string(
        "[sim.scene]\nbacking = [0.1, 0.5, 0.1]\nnoise_sigma = 0\ntalent_position = [1, 4, 0]\n", "scene.toml");
    auto t = doc->root().table("sim")->table("scene");
    const SceneSettings s = scene_settings_from(*t);
    EXPECT_FLOAT_EQ(s.backing.g, 0.5f);
    EXPECT_EQ(s.noise_sigma, 0.0);
    EXPECT_EQ(s.talent_position, glm::dvec3(1, 4, 0));
    EXPECT_DOUBLE_EQ(s.unevenness, SceneSettings{}.unevenness);

    auto bad = config::Document::parse_string("[sim.scene]\nspill = 0.1\nnoise = 2\n", "scene.toml");
    auto tb = bad->root().table("sim")->table("scene");
    try {
        (void)scene_settings_from(*tb);
        ADD_FAILURE() << "unknown key accepted";
    } catch (const config::ConfigError& e) {
        EXPECT_EQ(e.key, "sim.scene.noise");
        EXPECT_EQ(e.line, 3);
    }
}

// The talent behind the camera (a scene that keeps it out of view): nothing of it is drawn, and
// the per-row column interval stays inside the raster whatever the camera's pan (it once ran past
// the row buffers when the interval's end lay far outside the picture).
TEST(SyntheticCamera, TalentBehindTheCameraIsNotDrawnAtAnyPan) {
    SceneSettings scene;
    scene.talent_position = glm::dvec3(0.0, -5.0, 0.0);
    scene.noise_sigma = 0.0;
    const VideoFormat fmt = *find_format("720p59.94");
    SyntheticCamera cam(fmt, scene);
    for (double pan : {-60.0, -4.7, 0.0, 0.3, 4.7, 60.0}) {
        tracking::CameraState c;
        c.pose.position = glm::dvec3(0.0, 0.0, 1.5);
        c.pose.orientation =
            tracking::orientation_from_ptr({tracking::deg_to_rad(pan), tracking::deg_to_rad(-4.6), 0.0});
        Image422 img;
        cv::Mat alpha;
        cam.render(c, 0, 1, img, &alpha);
        double lo = 0, hi = 0;
        cv::minMaxLoc(alpha, &lo, &hi);
        EXPECT_EQ(hi, 0.0) << "pan " << pan;
    }
}

}  // namespace
}  // namespace vset::sim
