#include "render/light_field.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

#include "polygon_test_util.hpp"
#include "render/compositor.hpp"
#include "render/scene.hpp"
#include "render/settings.hpp"
#include "sim/synthetic_set.hpp"

namespace vset::render {
namespace {

VideoFormat progressive(int width, int height) {
    VideoFormat f;
    f.name = "test";
    f.width = width;
    f.height = height;
    return f;
}

using test::pose_at;

using test::camera_at;

// An image as the row-planar layout the backgrounds render, through 16-bit like the light field
// holds it.
cv::Mat planar_of(const cv::Mat& linear_rgb) {
    cv::Mat q;
    linear_rgb.convertTo(q, CV_16UC3, 65535.0);
    q.convertTo(q, CV_32FC3, 1.0 / 65535.0);
    std::vector<cv::Mat> planes;
    cv::split(q, planes);
    cv::Mat out;
    cv::hconcat(planes, out);
    return out;
}

double max_abs_diff(const cv::Mat& a, const cv::Mat& b) {
    return cv::norm(a, b, cv::NORM_INF);
}

// Random texture images (independent of any scene), all with one orientation and lens.
std::vector<LightFieldImage> noise_images(const std::vector<double>& xs, int w, int h, double hfov) {
    std::vector<LightFieldImage> images;
    cv::RNG rng(7);
    for (double x : xs) {
        LightFieldImage im;
        im.linear_rgb.create(h, w, CV_32FC3);
        rng.fill(im.linear_rgb, cv::RNG::UNIFORM, 0.0, 1.0);
        im.pose = pose_at({x, 0.0, 1.5});
        im.hfov = hfov;
        images.push_back(std::move(im));
    }
    return images;
}

TEST(LightField, ACameraAtAnImagesPoseReproducesThatImage) {
    // A diagonal track and a panned capture, so the track's frame is not the world's.
    sim::LightFieldCapture cap;
    cap.start = {-1.0, -1.0, 1.5};
    cap.end = {1.0, 0.5, 1.5};
    cap.pan_deg = 20.0;
    cap.hfov_deg = 80.0;
    cap.width = 64;
    cap.height = 36;
    cap.images = 5;
    const std::vector<LightFieldImage> images = sim::capture_light_field_images(sim::SyntheticSet{}, cap);
    const VideoFormat format = progressive(cap.width, cap.height);
    for (auto interp : {LightFieldInterpolation::nearest, LightFieldInterpolation::linear}) {
        for (int step : {1, 8}) {
            LightField lf(images, interp, step);
            for (int k : {0, 2, 4}) {
                cv::Mat out;
                lf.render_planar(camera_at(images[static_cast<std::size_t>(k)].pose, images[0].hfov), format, 0, out);
                EXPECT_LT(max_abs_diff(out, planar_of(images[static_cast<std::size_t>(k)].linear_rgb)), 1e-3)
                    << "image " << k << " step " << step;
                EXPECT_EQ(lf.last_stats().clamped, 0);
            }
        }
    }
}

TEST(LightField, ImagesPosedDifferentlyAreReachedThroughTheirHomography) {
    // Image 1 panned 10 degrees: a camera at its pose still reproduces it, through image 0's raster.
    sim::SyntheticSet set;
    std::vector<LightFieldImage> images(2);
    images[0].pose = pose_at({-0.5, 0.0, 1.5});
    images[1].pose = pose_at({0.5, 0.0, 1.5}, 10.0);
    for (auto& im : images) {
        im.hfov = tracking::deg_to_rad(90.0);
        im.linear_rgb = set.render_image(im.pose, im.hfov, 256, 144);
    }
    LightField lf(images, LightFieldInterpolation::nearest, 1);
    cv::Mat out;
    const tracking::CameraState cam = camera_at(images[1].pose, tracking::deg_to_rad(60.0));
    lf.render_planar(cam, progressive(64, 36), 0, out);
    cv::Mat truth;
    set.render_planar(cam, progressive(64, 36), 0, truth);
    // The narrower view resamples image 1 (bilinear), so compare with the scene itself.
    const double psnr = sim::psnr_709(out, truth);
    EXPECT_GT(psnr, 26.0);
    // Without the homography (image 1 read as if posed like image 0) it is far off.
    images[1].pose.orientation = images[0].pose.orientation;
    LightField unmapped(images, LightFieldInterpolation::nearest, 1);
    unmapped.render_planar(cam, progressive(64, 36), 0, out);
    EXPECT_LT(sim::psnr_709(out, truth), psnr - 6.0);
}

TEST(LightField, LinearHalfwayBetweenTwoImagesIsTheirAverage) {
    const auto images = noise_images({-0.5, 0.5}, 40, 30, 1.2);
    LightField lf(images, LightFieldInterpolation::linear, 4);
    const VideoFormat format = progressive(40, 30);
    cv::Mat out;
    lf.render_planar(camera_at(pose_at({0.0, 0.0, 1.5}), 1.2), format, 0, out);
    const cv::Mat a = planar_of(images[0].linear_rgb);
    const cv::Mat b = planar_of(images[1].linear_rgb);
    EXPECT_LT(max_abs_diff(out, 0.5 * (a + b)), 1e-4);
    // A fifth of the way: weights 0.8 and 0.2; nearest picks the first image.
    lf.render_planar(camera_at(pose_at({-0.3, 0.0, 1.5}), 1.2), format, 0, out);
    EXPECT_LT(max_abs_diff(out, 0.8 * a + 0.2 * b), 1e-4);
    lf.set_interpolation(LightFieldInterpolation::nearest);
    lf.render_planar(camera_at(pose_at({-0.3, 0.0, 1.5}), 1.2), format, 0, out);
    EXPECT_LT(max_abs_diff(out, a), 1e-4);
}

TEST(LightField, BeyondTheEndsTheEndImageIsUsedAndCounted) {
    const auto images = noise_images({-0.5, 0.0, 0.5}, 40, 30, 1.2);
    LightField lf(images, LightFieldInterpolation::linear, 4);
    const VideoFormat format = progressive(40, 30);
    cv::Mat out;
    // Exactly at the ends: not clamped.
    lf.render_planar(camera_at(pose_at({0.5, 0.0, 1.5}), 1.2), format, 0, out);
    EXPECT_EQ(lf.last_stats().clamped, 0);
    EXPECT_LT(max_abs_diff(out, planar_of(images[2].linear_rgb)), 1e-4);
    // On the track's line past either end: every ray is clamped to the end image.
    for (const double x : {-3.0, 0.5001, 9.0}) {
        lf.render_planar(camera_at(pose_at({x, 0.0, 1.5}), 1.2), format, 0, out);
        EXPECT_EQ(lf.last_stats().clamped, lf.last_stats().nodes) << x;
        EXPECT_GT(lf.last_stats().nodes, 0);
        EXPECT_LT(max_abs_diff(out, planar_of(images[x < 0.0 ? 0 : 2].linear_rgb)), 1e-4) << x;
    }
    // Off the track beside its end: the rays toward the track are not clamped, the others are.
    lf.render_planar(camera_at(pose_at({0.8, -1.0, 1.5}), 1.2), format, 0, out);
    EXPECT_GT(lf.last_stats().clamped, 0);
    EXPECT_LT(lf.last_stats().clamped, lf.last_stats().nodes);
    // Counted for the daemon's status line: 5 fields, the last 4 with clamped rays.
    EXPECT_EQ(lf.field_counts().fields, 5);
    EXPECT_EQ(lf.field_counts().clamped, 4);
    EXPECT_EQ(lf.field_counts().parallel, 0);
    EXPECT_NE(lf.status().find("4 of 5 fields reached past the track's ends"), std::string::npos) << lf.status();
    bool clamped = false;
    EXPECT_DOUBLE_EQ(lf.image_index_of({0.8, -1.0, 1.5}, {0.0, 1.0, 0.0}, &clamped), 2.0);
    EXPECT_TRUE(clamped);
    EXPECT_DOUBLE_EQ(lf.image_index_of({0.8, -1.0, 1.5}, {-0.8, 1.0, 0.0}, &clamped), 1.0);
    EXPECT_FALSE(clamped);
}

TEST(LightField, ARayParallelToTheTrackTakesTheCamerasPlaceWithoutNaN) {
    const auto images = noise_images({-0.5, 0.5}, 40, 30, 1.2);
    LightField lf(images, LightFieldInterpolation::linear, 1);
    bool parallel = false;
    bool clamped = true;
    // Along the track, off it, at x = 0.1: the camera's own place, 0.6 of the way.
    EXPECT_DOUBLE_EQ(lf.image_index_of({0.1, -1.0, 1.5}, {1.0, 0.0, 0.0}, &clamped, &parallel), 0.6);
    EXPECT_TRUE(parallel);
    EXPECT_FALSE(clamped);
    // Straight down (no horizontal projection), and against the track.
    EXPECT_DOUBLE_EQ(lf.image_index_of({-0.3, -1.0, 1.5}, {0.0, 0.0, -1.0}, &clamped, &parallel), 0.2);
    EXPECT_TRUE(parallel);
    EXPECT_DOUBLE_EQ(lf.image_index_of({-0.3, -1.0, 1.5}, {-2.0, 0.0, 0.5}, &clamped, &parallel), 0.2);
    EXPECT_TRUE(parallel);
    // Almost parallel: a crossing far away, clamped, finite.
    EXPECT_DOUBLE_EQ(lf.image_index_of({0.1, -1.0, 1.5}, {1.0, 1e-7, 0.0}, &clamped, &parallel), 1.0);
    EXPECT_FALSE(parallel);
    EXPECT_TRUE(clamped);
    // A zero direction: defined too.
    EXPECT_TRUE(std::isfinite(lf.image_index_of({0.1, -1.0, 1.5}, {0.0, 0.0, 0.0}, &clamped, &parallel)));
    // A camera looking along the track (odd width: the centre column is exactly parallel).
    cv::Mat out;
    tracking::CameraState cam = camera_at(pose_at({0.1, -1.0, 1.5}), 1.2);
    cam.pose.orientation = glm::dquat(glm::dvec3(0.0, 0.0, -0.5 * 3.14159265358979323846));  // +Y turned to +X
    lf.render_planar(cam, progressive(41, 31), 0, out);
    EXPECT_GT(lf.last_stats().parallel, 0);
    EXPECT_TRUE(cv::checkRange(out, true, nullptr, 0.0, 1.0 + 1e-6));
}

TEST(LightField, PsnrAgainstTheDirectRenderRisesWithTheNumberOfImages) {
    const sim::SyntheticSet set;
    const VideoFormat format = progressive(96, 54);
    // On the track between the images of every capture, looking a little left. (Off the track, a
    // ray meets the track line at another height than the images': an error more images do not
    // remove; the accuracy table has both.)
    const tracking::CameraState cam = camera_at(pose_at({0.35, 0.0, 1.6}, -8.0), tracking::deg_to_rad(60.0));
    cv::Mat truth;
    set.render_planar(cam, format, 0, truth);
    double previous = 0.0;
    for (const int n : {3, 9, 33}) {
        sim::LightFieldCapture cap;
        cap.width = 256;
        cap.height = 144;
        cap.images = n;
        LightField lf(sim::capture_light_field_images(set, cap), LightFieldInterpolation::linear, 1);
        cv::Mat out;
        lf.render_planar(cam, format, 0, out);
        const double psnr = sim::psnr_709(out, truth);
        EXPECT_GT(psnr, previous + 0.5) << n << " images";
        previous = psnr;
    }
    EXPECT_GT(previous, 20.0);
}

// A wall at y = depth facing the track, with a smooth pattern: linear RGB at a point on it.
cv::Vec3f wall_at(double x, double z) {
    const double a =
        0.5 + 0.4 * std::sin(2.0 * 3.14159265358979 * x / 0.7) * std::cos(2.0 * 3.14159265358979 * z / 0.5);
    return {static_cast<float>(a), static_cast<float>(0.3 + 0.2 * std::sin(x + z)), static_cast<float>(1.0 - a)};
}

// What a pinhole at `pose` sees of the wall, rows x cols, square pixels.
cv::Mat view_of_wall(const tracking::Pose& pose, double hfov, int cols, int rows, double depth) {
    const tracking::Intrinsics k = tracking::Intrinsics::from_hfov(hfov, cols, rows);
    cv::Mat image(rows, cols, CV_32FC3);
    for (int r = 0; r < rows; ++r) {
        for (int c = 0; c < cols; ++c) {
            const glm::dvec3 d = tracking::ray_direction(k, pose.orientation, c + 0.5, r + 0.5);
            const glm::dvec3 p = pose.position + (depth - pose.position.y) / d.y * d;
            image.at<cv::Vec3f>(r, c) = wall_at(p.x, p.z);
        }
    }
    return image;
}

TEST(LightField, AFocalPlaneAtAWallsDepthShowsTheWallFromOffTheTrack) {
    constexpr double kDepth = 3.0;
    std::vector<LightFieldImage> images;
    for (int i = 0; i < 9; ++i) {
        LightFieldImage im;
        im.pose = pose_at({-2.0 + 0.5 * i, 0.0, 1.5});
        im.hfov = tracking::deg_to_rad(100.0);
        im.linear_rgb = view_of_wall(im.pose, im.hfov, 200, 112, kDepth);
        images.push_back(std::move(im));
    }
    // Behind the track, lower than it, looking up a little.
    tracking::CameraState cam = camera_at(pose_at({0.3, -1.0, 1.2}), tracking::deg_to_rad(50.0));
    cam.pose.orientation = tracking::orientation_from_ptr({0.1, 0.1, 0.0});
    const VideoFormat format = progressive(96, 54);
    const cv::Mat truth = planar_of(view_of_wall(cam.pose, cam.hfov, 96, 54, kDepth));
    const auto psnr = [&](double focal_depth, int step) {
        LightField lf(images, LightFieldInterpolation::linear, step, focal_depth);
        cv::Mat out;
        lf.render_planar(cam, format, 0, out);
        return sim::psnr_709(out, truth);
    };
    const double at_infinity = psnr(0.0, 8);
    const double on_the_wall = psnr(kDepth, 8);
    EXPECT_GT(on_the_wall, 38.0);  // what is left: bilinear resampling of the images
    EXPECT_GT(on_the_wall, at_infinity + 10.0) << at_infinity;
    EXPECT_GT(psnr(kDepth, 1), 38.0);
    // A focal plane at the wrong depth is in between.
    const double wrong = psnr(2.0 * kDepth, 8);
    EXPECT_LT(wrong, on_the_wall - 3.0);
    EXPECT_GT(wrong, at_infinity);
}

TEST(LightField, WithAFocalPlaneACameraAtAnImagesPoseStillReproducesIt) {
    const auto images = noise_images({-0.5, 0.0, 0.5}, 40, 30, 1.2);
    LightField lf(images, LightFieldInterpolation::linear, 1, 2.5);
    cv::Mat out;
    lf.render_planar(camera_at(images[1].pose, 1.2), progressive(40, 30), 0, out);
    EXPECT_LT(max_abs_diff(out, planar_of(images[1].linear_rgb)), 1e-3);
    EXPECT_THROW(lf.set_focal_depth(0.05), std::invalid_argument);
    EXPECT_THROW(lf.set_focal_depth(-1.0), std::invalid_argument);
}

TEST(LightField, BadImagesAreRejectedNamingTheImage) {
    auto images = noise_images({-0.5, 0.0, 0.5}, 16, 12, 1.2);
    EXPECT_THROW(LightField({images[0]}, LightFieldInterpolation::linear), std::invalid_argument);
    auto off = images;
    off[1].pose.position.y = 0.2;  // off the line
    EXPECT_THROW(LightField(off, LightFieldInterpolation::linear), std::invalid_argument);
    auto high = images;
    high[1].pose.position.z = 1.7;
    EXPECT_THROW(LightField(high, LightFieldInterpolation::linear), std::invalid_argument);
    auto order = images;
    order[1].pose.position.x = 0.6;  // past the last
    EXPECT_THROW(LightField(order, LightFieldInterpolation::linear), std::invalid_argument);
    auto size = images;
    size[2].linear_rgb = cv::Mat(12, 15, CV_32FC3, cv::Scalar::all(0.5));
    EXPECT_THROW(LightField(size, LightFieldInterpolation::linear), std::invalid_argument);
    EXPECT_THROW(LightField(images, LightFieldInterpolation::linear, 0), std::invalid_argument);
    // A camera with a non-finite pose is refused before any lookup.
    LightField lf(images, LightFieldInterpolation::linear);
    cv::Mat out;
    tracking::CameraState cam = camera_at(pose_at({0.0, std::nan(""), 1.5}), 1.2);
    EXPECT_THROW(lf.render_planar(cam, progressive(16, 12), 0, out), std::invalid_argument);
    cam = camera_at(pose_at({0.0, 0.0, 1.5}), 1.2);
    cam.pose.orientation.x = std::numeric_limits<double>::infinity();
    EXPECT_THROW(lf.render_planar(cam, progressive(16, 12), 0, out), std::invalid_argument);
}

// A scratch directory with a captured light field, removed afterwards.
class LightFieldFiles : public ::testing::Test {
protected:
    void SetUp() override {
        dir_ = std::filesystem::temp_directory_path() /
               ("vset-lf-" + std::string(::testing::UnitTest::GetInstance()->current_test_info()->name()));
        std::filesystem::remove_all(dir_);
        cap_.width = 48;
        cap_.height = 27;
        cap_.images = 4;
        index_ = sim::capture_light_field(sim::SyntheticSet{}, cap_, (dir_ / "track").string());
    }
    void TearDown() override { std::filesystem::remove_all(dir_); }
    std::string text() const {
        std::ifstream f(index_);
        return {std::istreambuf_iterator<char>(f), std::istreambuf_iterator<char>()};
    }
    void rewrite(const std::string& from, const std::string& to) const {
        std::string t = text();
        const auto at = t.find(from);
        ASSERT_NE(at, std::string::npos) << from;
        t.replace(at, from.size(), to);
        std::ofstream(index_) << t;
    }
    config::ConfigError error() const {
        try {
            LightField::from_index(index_, LightFieldInterpolation::linear);
        } catch (const config::ConfigError& e) {
            return e;
        }
        ADD_FAILURE() << "the index was accepted";
        return config::ConfigError(index_, 0, 0, "", "accepted");
    }
    std::filesystem::path dir_;
    sim::LightFieldCapture cap_;
    std::string index_;
};

TEST_F(LightFieldFiles, ACapturedLightFieldLoadsAndMatchesTheSceneThroughAScene) {
    std::ofstream(dir_ / "set.toml") << "[background]\ntype = \"light_field\"\nlight_field = \"track/index.toml\"\n"
                                        "interpolation = \"nearest\"\nmap_step = 4\n";
    RenderSettings settings;
    settings.scene = load_scene((dir_ / "set.toml").string());
    EXPECT_EQ(settings.scene.background.light_field, index_);
    EXPECT_EQ(settings.scene.background.interpolation, LightFieldInterpolation::nearest);
    const VideoFormat format = progressive(48, 27);
    FieldCompositor comp(settings, format);
    EXPECT_EQ(comp.background_source().name(), "light_field");
    EXPECT_EQ(comp.background_source().map_step(), 4);
    VideoField live;
    live.image.create(format.width, format.height);
    live.image.y.setTo(64);
    live.image.cb.setTo(64);  // saturated green: keyed out, the set shows through
    live.image.cr.setTo(64);
    VideoField out;
    cv::Mat matte;
    // At image 1's place: the set as the 8-bit image saw it.
    const tracking::CameraState cam =
        camera_at(pose_at(cap_.start + (cap_.end - cap_.start) / 3.0), tracking::deg_to_rad(cap_.hfov_deg));
    comp.process(live, cam, out, matte);
    cv::Mat truth;
    sim::SyntheticSet{}.render_planar(cam, format, 0, truth);
    EXPECT_GT(sim::psnr_709(comp.background(), truth), 30.0);  // 8-bit sRGB and a row of resampling
}

TEST_F(LightFieldFiles, AMissingImageIsAConfigErrorAtItsFileKey) {
    std::filesystem::remove(dir_ / "track" / "lf_002.png");
    const config::ConfigError e = error();
    EXPECT_EQ(e.key, "image[2].file") << e.what();
    EXPECT_GT(e.line, 0);
    EXPECT_NE(std::string(e.what()).find("lf_002.png"), std::string::npos) << e.what();
}

TEST_F(LightFieldFiles, AnImageOfAnotherSizeIsAConfigErrorAtItsFileKey) {
    cv::imwrite((dir_ / "track" / "lf_001.png").string(), cv::Mat(10, 10, CV_8UC3, cv::Scalar::all(100)));
    const config::ConfigError e = error();
    EXPECT_EQ(e.key, "image[1].file") << e.what();
    EXPECT_NE(std::string(e.what()).find("10 x 10"), std::string::npos) << e.what();
}

TEST_F(LightFieldFiles, ABadPoseIsAConfigErrorAtItsPositionOrHfov) {
    rewrite("position = [-0.6666666667, 0, 1.6]", "position = [-0.6666666667, 0.3, 1.6]");
    config::ConfigError e = error();
    EXPECT_EQ(e.key, "image[1].position") << e.what();
    EXPECT_NE(std::string(e.what()).find("off the line"), std::string::npos) << e.what();
    rewrite("position = [-0.6666666667, 0.3, 1.6]", "position = [0.6666666667, 0, 1.6]");
    e = error();
    EXPECT_EQ(e.key, "image[2].position") << e.what();  // image 2 no longer past image 1
    rewrite("position = [0.6666666667, 0, 1.6]", "position = [-0.6666666667, 0, 1.6]");
    rewrite("pan = 0", "pan = 400");  // image 0's
    e = error();
    EXPECT_EQ(e.key, "image[0].pan") << e.what();
    rewrite("pan = 400", "pan = 0");
    rewrite("hfov = 100", "hfov = 0.5");
    e = error();
    EXPECT_EQ(e.key, "image[0].hfov") << e.what();
}

TEST(LightFieldScene, BackgroundKeysAreChecked) {
    const auto parse = [](const std::string& text) {
        const auto doc = config::Document::parse_string(text, "scene.toml");
        config::Table root = doc->root();
        return scene_from(root, "/srv/sets", "s");
    };
    const Scene s = parse("[background]\ntype = \"light_field\"\nlight_field = \"lf/index.toml\"\n");
    EXPECT_EQ(s.background.light_field, "/srv/sets/lf/index.toml");
    EXPECT_EQ(s.background.interpolation, LightFieldInterpolation::linear);
    EXPECT_EQ(s.background.focal_depth_m, 0.0);
    EXPECT_EQ(parse("[background]\ntype = \"light_field\"\nlight_field = \"i.toml\"\nfocal_depth_m = 4\n")
                  .background.focal_depth_m,
              4.0);
    EXPECT_THROW(parse("[background]\ntype = \"light_field\"\nlight_field = \"i.toml\"\nfocal_depth_m = 0.01\n"),
                 config::ConfigError);
    EXPECT_THROW(parse("[background]\ntype = \"light_field\"\n"), config::ConfigError);
    EXPECT_THROW(parse("[background]\ntype = \"light_field\"\nlight_field = \"i.toml\"\ninterpolation = \"cubic\"\n"),
                 config::ConfigError);
    // The panorama's keys do not belong to a light field.
    EXPECT_THROW(parse("[background]\ntype = \"light_field\"\nlight_field = \"i.toml\"\nimage = \"p.png\"\n"),
                 config::ConfigError);
}

}  // namespace
}  // namespace vset::render
