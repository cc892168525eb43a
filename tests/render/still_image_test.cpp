#include "render/still_image.hpp"

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include <glm/geometric.hpp>
#include <glm/gtc/quaternion.hpp>

#include "polygon_test_util.hpp"
#include "render/compositor.hpp"
#include "render/scene.hpp"
#include "render/settings.hpp"
#include "render/shadow.hpp"
#include "sim/synthetic_set.hpp"
#include "view_helpers.hpp"

namespace vset::render {
namespace {

using test::camera_at;
using test::pose_at;
using test::test_format;

// The photo through 16 bits (what the still holds), row-planar.
cv::Mat quantised(const cv::Mat& linear_rgb) {
    cv::Mat q;
    linear_rgb.convertTo(q, CV_16UC3, 65535.0);
    q.convertTo(q, CV_32FC3, 1.0 / 65535.0);
    return q;
}
cv::Mat planar_of(const cv::Mat& rgb32) {
    std::vector<cv::Mat> planes;
    cv::split(rgb32, planes);
    cv::Mat out;
    cv::hconcat(planes, out);
    return out;
}

StillPhoto synthetic_photo(const tracking::Pose& pose, double hfov_deg, int w, int h) {
    StillPhoto p;
    p.pose = pose;
    p.hfov = tracking::deg_to_rad(hfov_deg);
    p.linear_rgb = sim::SyntheticSet{}.render_image(p.pose, p.hfov, w, h);
    return p;
}

bool all_finite(const cv::Mat& m) {
    return cv::checkRange(m, true, nullptr, -1e30, 1e30);
}

// Every pixel of a row-planar render is `c`.
bool all_equal(const cv::Mat& planar, const glm::vec3& c) {
    const int w = planar.cols / 3;
    for (int r = 0; r < planar.rows; ++r) {
        for (int x = 0; x < w; ++x) {
            for (int k = 0; k < 3; ++k) {
                if (planar.at<float>(r, k * w + x) != c[k]) {
                    return false;
                }
            }
        }
    }
    return true;
}

TEST(StillImage, TheCameraAtTheCapturePoseReproducesThePhoto) {
    const StillPhoto photo = synthetic_photo(pose_at({0.3, -0.5, 1.5}, 15.0, -5.0, 3.0), 80.0, 64, 36);
    const cv::Mat expected = planar_of(quantised(photo.linear_rgb));
    for (const double depth : {0.0, 4.0}) {
        for (const int step : {1, 8}) {
            StillImage still(photo, step, depth);
            cv::Mat out;
            still.render_planar(camera_at(photo.pose, photo.hfov), test_format(64, 36, false), 0, out);
            EXPECT_LT(cv::norm(out, expected, cv::NORM_INF), 1e-3) << "depth " << depth << " step " << step;
            EXPECT_EQ(still.last_stats().border, 0);
        }
    }
}

// The reprojection computed per pixel on its own: the view ray (tracking::ray_direction), its
// meeting with the plane (or its direction), tracking::project_point into the capture camera,
// cv::remap of the 16-bit photo. Pixels whose photo coordinate lies within 0.01 px of the photo's
// edge are marked NaN (either side is right).
cv::Mat reference_render(const StillPhoto& photo, double depth, const tracking::CameraState& camera,
                         const VideoFormat& format, int parity, const glm::vec3& border) {
    const int w = format.width;
    const int rows = format.field_height();
    const tracking::Intrinsics k = tracking::Intrinsics::from_hfov(camera.hfov, w, format.height);
    const int pw = photo.linear_rgb.cols;
    const int ph = photo.linear_rgb.rows;
    const tracking::Intrinsics kc = tracking::Intrinsics::from_hfov(photo.hfov, pw, ph);
    const glm::dvec3 forward = glm::mat3_cast(photo.pose.orientation) * glm::dvec3(0.0, 1.0, 0.0);
    cv::Mat map_x(rows, w, CV_64FC1, cv::Scalar(0));
    cv::Mat map_y(rows, w, CV_64FC1, cv::Scalar(0));
    cv::Mat state(rows, w, CV_8UC1);  // 0 photo, 1 border, 2 ambiguous
    for (int r = 0; r < rows; ++r) {
        const double v = format.interlaced() ? 2.0 * r + parity + 0.5 : r + 0.5;
        for (int c = 0; c < w; ++c) {
            const glm::dvec3 d = tracking::ray_direction(k, camera.pose.orientation, c + 0.5, v);
            std::optional<glm::dvec2> uv;
            if (depth == 0.0) {
                uv = tracking::project_direction(kc, photo.pose.orientation, d);
            } else {
                const glm::dvec3 on_plane = photo.pose.position + depth * forward;
                const double t = glm::dot(on_plane - camera.pose.position, forward) / glm::dot(d, forward);
                if (t > 0.0) {
                    uv = tracking::project_point(kc, photo.pose, camera.pose.position + t * d);
                }
            }
            std::uint8_t s = 1;
            if (uv) {
                const double m = std::min({uv->x, pw - uv->x, uv->y, ph - uv->y});
                s = m > 0.01 ? 0 : (m < -0.01 ? 1 : 2);
                map_x.at<double>(r, c) = uv->x - 0.5;
                map_y.at<double>(r, c) = uv->y - 0.5;
            }
            state.at<std::uint8_t>(r, c) = s;
        }
    }
    // Bilinear in double on the 16-bit photo, edges clamped.
    const cv::Mat q = quantised(photo.linear_rgb);
    cv::Mat sampled(rows, w, CV_32FC3, cv::Scalar(0, 0, 0));
    for (int r = 0; r < rows; ++r) {
        for (int c = 0; c < w; ++c) {
            if (state.at<std::uint8_t>(r, c) == 1) {
                continue;
            }
            const double x = std::clamp(map_x.at<double>(r, c), 0.0, pw - 1.0);
            const double y = std::clamp(map_y.at<double>(r, c), 0.0, ph - 1.0);
            const int x0 = static_cast<int>(x);
            const int y0 = static_cast<int>(y);
            const int x1 = std::min(x0 + 1, pw - 1);
            const int y1 = std::min(y0 + 1, ph - 1);
            const double fx = x - x0;
            const double fy = y - y0;
            for (int ch = 0; ch < 3; ++ch) {
                const double top = q.at<cv::Vec3f>(y0, x0)[ch] * (1 - fx) + q.at<cv::Vec3f>(y0, x1)[ch] * fx;
                const double bot = q.at<cv::Vec3f>(y1, x0)[ch] * (1 - fx) + q.at<cv::Vec3f>(y1, x1)[ch] * fx;
                sampled.at<cv::Vec3f>(r, c)[ch] = static_cast<float>(top * (1 - fy) + bot * fy);
            }
        }
    }
    cv::Mat out = planar_of(sampled);
    for (int r = 0; r < rows; ++r) {
        for (int c = 0; c < w; ++c) {
            const std::uint8_t s = state.at<std::uint8_t>(r, c);
            for (int ch = 0; ch < 3; ++ch) {
                if (s != 0) {
                    out.at<float>(r, ch * w + c) = s == 1 ? border[ch] : std::nanf("");
                }
            }
        }
    }
    return out;
}

// Max |a - b| over the pixels where the reference is not NaN.
double max_diff(const cv::Mat& out, const cv::Mat& reference) {
    double worst = 0.0;
    for (int r = 0; r < out.rows; ++r) {
        for (int c = 0; c < out.cols; ++c) {
            const float ref = reference.at<float>(r, c);
            if (!std::isnan(ref)) {
                worst = std::max(worst, static_cast<double>(std::abs(out.at<float>(r, c) - ref)));
            }
        }
    }
    return worst;
}

TEST(StillImage, MatchesAnIndependentReprojectionAtEveryMapStep) {
    const StillPhoto photo = synthetic_photo(pose_at({0.0, 0.0, 1.6}, 5.0, -3.0), 90.0, 160, 90);
    const glm::vec3 border{0.2f, 0.4f, 0.6f};
    // Moved, turned and zoomed so the border shows on one side; interlaced, both parities.
    const tracking::CameraState camera = camera_at(pose_at({0.5, 0.4, 1.3}, 30.0, 4.0, 2.0), tracking::deg_to_rad(70));
    const VideoFormat format = test_format(96, 54, true);
    for (const double depth : {0.0, 1.5, 5.0}) {
        for (const int parity : {0, 1}) {
            const cv::Mat reference = reference_render(photo, depth, camera, format, parity, border);
            for (const int step : {1, 4, 16, 64}) {
                StillImage still(photo, step, depth, border);
                cv::Mat out;
                still.render_planar(camera, format, parity, out);
                EXPECT_LT(max_diff(out, reference), 2e-3)
                    << "depth " << depth << " parity " << parity << " step " << step;
                if (step <= 16) {  // coarser grids have too few nodes on the field to meet the border
                    EXPECT_GT(still.last_stats().border, 0);
                    EXPECT_LT(still.last_stats().border, still.last_stats().nodes);
                }
            }
        }
    }
}

TEST(StillImage, APlaneAtTheSceneryDepthBeatsInfinityForAMovedCamera) {
    // A photo of the back wall's left part, 7 m ahead (nothing in front of it in this view);
    // seen from 0.4 m aside and 1 m nearer, the plane at 7 m lines it up, infinity does not.
    const StillPhoto photo = synthetic_photo(pose_at({-2.5, 0.0, 2.2}), 24.0, 320, 180);
    const tracking::CameraState camera = camera_at(pose_at({-2.9, 1.0, 2.2}), tracking::deg_to_rad(16.0));
    const VideoFormat format = test_format(128, 72, false);
    cv::Mat truth;
    sim::SyntheticSet{}.render_planar(camera, format, 0, truth);
    StillImage still(photo, 8, 7.0);
    cv::Mat at_wall;
    still.render_planar(camera, format, 0, at_wall);
    EXPECT_EQ(still.last_stats().border, 0);
    still.set_depth(0.0);
    cv::Mat at_infinity;
    still.render_planar(camera, format, 0, at_infinity);
    EXPECT_GT(sim::psnr_709(at_wall, truth), 28.0);
    EXPECT_GT(sim::psnr_709(at_wall, truth), sim::psnr_709(at_infinity, truth) + 6.0);
}

TEST(StillImage, RaysThatMissThePlaneOrLookBehindTheCaptureCameraShowTheBorder) {
    const StillPhoto photo = synthetic_photo(pose_at({0.0, 0.0, 1.6}), 80.0, 64, 36);
    const glm::vec3 border{0.25f, 0.5f, 0.75f};
    const VideoFormat format = test_format(48, 28, false);
    cv::Mat out;
    // Looking back, at infinity and with a plane ahead of the capture camera.
    for (const double depth : {0.0, 3.0}) {
        StillImage still(photo, 8, depth, border);
        still.render_planar(camera_at(pose_at({0.0, 0.0, 1.6}, 180.0), 1.0), format, 0, out);
        EXPECT_TRUE(all_equal(out, border)) << "depth " << depth;
        EXPECT_EQ(still.last_stats().border, still.last_stats().nodes);
    }
    // Standing on the plane: every ray is in it or leaves it at once.
    StillImage on_plane(photo, 8, 3.0, border);
    on_plane.render_planar(camera_at(pose_at({0.0, 3.0, 1.6}), 1.0), format, 0, out);
    EXPECT_TRUE(all_equal(out, border));
    // Looking along the plane (pan 90 from beside it, tilt 0): the middle row's rays are parallel
    // to it at infinity too; nothing is NaN and the half that turns away shows the border.
    for (const double depth : {0.0, 3.0}) {
        StillImage still(photo, 1, depth, border);
        still.render_planar(camera_at(pose_at({0.0, 1.0, 1.6}, 90.0), 1.0), format, 0, out);
        EXPECT_TRUE(all_finite(out));
        EXPECT_GT(still.last_stats().border, still.last_stats().nodes / 2);
    }
    // Past the plane, looking on: the plane is behind.
    StillImage behind(photo, 4, 2.0, border);
    behind.render_planar(camera_at(pose_at({0.0, 2.5, 1.6}), 1.0), format, 0, out);
    EXPECT_TRUE(all_equal(out, border));
    EXPECT_EQ(behind.fields(), 1);
    EXPECT_EQ(behind.fields_with_border(), 1);
    EXPECT_NE(behind.status().find("1 of 1 fields showed the border"), std::string::npos) << behind.status();
}

TEST(StillImage, FieldOfViewExtremes) {
    const StillPhoto photo = synthetic_photo(pose_at({0.0, 0.0, 1.6}), 80.0, 64, 36);
    const VideoFormat format = test_format(32, 18, false);
    StillImage still(photo, 8, 0.0, {1.f, 0.f, 1.f});
    cv::Mat out;
    // 0.01 degree: the whole picture is the bilinear middle of the photo (between 4 texels).
    still.render_planar(camera_at(photo.pose, tracking::deg_to_rad(0.01)), format, 0, out);
    const cv::Mat q = quantised(photo.linear_rgb);
    for (int ch = 0; ch < 3; ++ch) {
        const double mid = 0.25 * (q.at<cv::Vec3f>(17, 31)[ch] + q.at<cv::Vec3f>(17, 32)[ch] +
                                   q.at<cv::Vec3f>(18, 31)[ch] + q.at<cv::Vec3f>(18, 32)[ch]);
        EXPECT_NEAR(out.at<float>(9, ch * 32 + 16), mid, 1e-3);
        EXPECT_NEAR(out.at<float>(0, ch * 32), mid, 3e-3);
    }
    // Nearly 180 degrees: the photo in the middle, the border around it, nothing NaN.
    still.render_planar(camera_at(photo.pose, tracking::deg_to_rad(179.9)), format, 0, out);
    EXPECT_TRUE(all_finite(out));
    EXPECT_GT(still.last_stats().border, 0);
    EXPECT_EQ(out.at<float>(0, 0), 1.f);
    // The photo's own limits.
    StillPhoto wide = photo;
    wide.hfov = tracking::deg_to_rad(178.9);
    EXPECT_NO_THROW(StillImage{wide});
    wide.hfov = tracking::deg_to_rad(179.0);
    EXPECT_THROW(StillImage{wide}, std::invalid_argument);
    wide.hfov = 0.0;
    EXPECT_THROW(StillImage{wide}, std::invalid_argument);
}

TEST(StillImage, AOnePixelPhotoIsOneColourInsideAndTheBorderOutside) {
    StillPhoto photo;
    photo.pose = pose_at({0.0, 0.0, 1.6});
    photo.hfov = tracking::deg_to_rad(30.0);
    photo.linear_rgb = cv::Mat(1, 1, CV_32FC3, cv::Scalar(0.3, 0.5, 0.7));
    const glm::vec3 border{0.f, 0.f, 0.f};
    StillImage still(photo, 8, 0.0, border);
    cv::Mat out;
    // The photo covers the middle third of a 90 degree view: tan(15) / tan(45) of the half width.
    still.render_planar(camera_at(photo.pose, tracking::deg_to_rad(90.0)), test_format(60, 60, false), 0, out);
    EXPECT_NEAR(out.at<float>(30, 30), 0.3f, 1e-4);
    EXPECT_NEAR(out.at<float>(30, 60 + 30), 0.5f, 1e-4);
    EXPECT_NEAR(out.at<float>(30, 120 + 30), 0.7f, 1e-4);
    EXPECT_EQ(out.at<float>(30, 2), 0.f);
    EXPECT_EQ(out.at<float>(2, 30), 0.f);
    const double half = 30.0 * std::tan(tracking::deg_to_rad(15.0));  // 8.04 px
    EXPECT_NEAR(out.at<float>(30, static_cast<int>(30 + half - 1.0)), 0.3f, 1e-4);
    EXPECT_EQ(out.at<float>(30, static_cast<int>(30 + half + 1.0)), 0.f);
}

TEST(StillImage, BadArgumentsAreRefused) {
    StillPhoto photo = synthetic_photo(pose_at({0.0, 0.0, 1.6}), 80.0, 16, 9);
    EXPECT_THROW(StillImage(photo, 0), std::invalid_argument);
    EXPECT_THROW(StillImage(photo, 65), std::invalid_argument);
    EXPECT_THROW(StillImage(photo, 8, 0.05), std::invalid_argument);
    EXPECT_THROW(StillImage(photo, 8, -1.0), std::invalid_argument);
    EXPECT_THROW(StillImage(photo, 8, 0.0, {std::nanf(""), 0.f, 0.f}), std::invalid_argument);
    StillPhoto bad = photo;
    bad.pose.position.x = std::nan("");
    EXPECT_THROW(StillImage{bad}, std::invalid_argument);
    bad = photo;
    bad.linear_rgb = cv::Mat();
    EXPECT_THROW(StillImage{bad}, std::invalid_argument);
    bad.linear_rgb = cv::Mat(4, 4, CV_8UC3);
    EXPECT_THROW(StillImage{bad}, std::invalid_argument);
    StillImage still(photo);
    tracking::CameraState cam = camera_at(photo.pose, 1.0);
    cam.pose.position.y = std::numeric_limits<double>::infinity();
    cv::Mat out;
    EXPECT_THROW(still.render_planar(cam, test_format(16, 9, false), 0, out), std::invalid_argument);
}

class StillIndexTest : public ::testing::Test {
protected:
    void SetUp() override {
        dir_ = std::filesystem::temp_directory_path() /
               ("vset_still_" + std::to_string(::testing::UnitTest::GetInstance()->random_seed()) + "_" +
                ::testing::UnitTest::GetInstance()->current_test_info()->name());
        std::filesystem::create_directories(dir_);
        cv::Mat bgr(9, 16, CV_8UC3, cv::Scalar(40, 120, 200));
        ASSERT_TRUE(cv::imwrite((dir_ / "photo.png").string(), bgr));
    }
    void TearDown() override { std::filesystem::remove_all(dir_); }
    std::string write(const std::string& text) {
        const std::string path = (dir_ / "index.toml").string();
        std::ofstream(path) << text;
        return path;
    }
    // The key a broken index is reported at, after checking the message names the index file.
    std::string error_key(const std::string& text) {
        const std::string path = write(text);
        try {
            StillImage::from_index(path);
        } catch (const config::ConfigError& e) {
            EXPECT_NE(std::string(e.what()).find("index.toml"), std::string::npos) << e.what();
            return e.key;
        }
        return "(no error)";
    }
    std::filesystem::path dir_;
};

TEST_F(StillIndexTest, AnIndexWrittenIsReadBack) {
    const tracking::Pose pose = pose_at({1.0, -2.0, 1.5}, 20.0, -10.0, 5.0);
    write_still_index((dir_ / "index.toml").string(), "photo.png", pose, tracking::deg_to_rad(72.0), Transfer::bt709);
    const StillIndex index = StillImage::read_index((dir_ / "index.toml").string());
    EXPECT_EQ(index.transfer, Transfer::bt709);
    EXPECT_NEAR(glm::length(index.photo.pose.position - pose.position), 0.0, 1e-9);
    EXPECT_NEAR(std::abs(glm::dot(index.photo.pose.orientation, pose.orientation)), 1.0, 1e-9);
    EXPECT_NEAR(index.photo.hfov, tracking::deg_to_rad(72.0), 1e-9);
    EXPECT_EQ(index.photo.linear_rgb.cols, 16);
    EXPECT_EQ(index.photo.linear_rgb.rows, 9);
    EXPECT_EQ(index.photo.linear_rgb.type(), CV_16UC3);
}

TEST_F(StillIndexTest, ABrokenIndexNamesFileAndKey) {
    const std::string ok = "file = \"photo.png\"\nposition = [0, 0, 1.6]\nhfov = 60\n";
    EXPECT_EQ(error_key("[still]\n" + ok), "(no error)");
    EXPECT_EQ(error_key("[photo]\n" + ok), "still");
    EXPECT_EQ(error_key("[still]\nposition = [0, 0, 1.6]\nhfov = 60\n"), "still.file");
    EXPECT_EQ(error_key("[still]\nfile = \"missing.png\"\nposition = [0, 0, 1.6]\nhfov = 60\n"), "still.file");
    EXPECT_EQ(error_key("[still]\nfile = \"photo.png\"\nhfov = 60\n"), "still.position");
    EXPECT_EQ(error_key("[still]\nfile = \"photo.png\"\nposition = [0, 0, 1.6]\n"), "still.hfov");
    EXPECT_EQ(error_key("[still]\n" + ok + "hfov_deg = 3\n"), "still.hfov_deg");
    EXPECT_EQ(error_key("[still]\nfile = \"photo.png\"\nposition = [0, 0, 1.6]\nhfov = 0\n"), "still.hfov");
    EXPECT_EQ(error_key("[still]\nfile = \"photo.png\"\nposition = [0, 0]\nhfov = 60\n"), "still.position");
    EXPECT_EQ(error_key("[still]\n" + ok + "transfer = \"pq\"\n"), "still.transfer");
    EXPECT_EQ(error_key("[still]\n" + ok + "tilt = 95\n"), "still.tilt");
    EXPECT_EQ(error_key("[still]\n" + ok + "[extra]\n"), "extra");
}

TEST_F(StillIndexTest, TheSceneReadsAStillBackground) {
    write("[still]\nfile = \"photo.png\"\nposition = [0, 0, 1.6]\nhfov = 60\n");
    const std::string scene = (dir_ / "scene.toml").string();
    std::ofstream(scene) << "[background]\ntype = \"still\"\nstill = \"index.toml\"\ndepth_m = 4.5\n"
                            "border = [0.1, 0.2, 0.3]\nmap_step = 4\n";
    const Scene s = load_scene(scene);
    EXPECT_EQ(s.background.type, "still");
    EXPECT_EQ(s.background.still, (dir_ / "index.toml").lexically_normal().string());
    EXPECT_DOUBLE_EQ(s.background.depth_m, 4.5);
    const std::unique_ptr<Background> bg = make_background(s.background);
    ASSERT_NE(dynamic_cast<StillImage*>(bg.get()), nullptr);
    EXPECT_EQ(bg->name(), "still");
    EXPECT_EQ(bg->map_step(), 4);
    EXPECT_DOUBLE_EQ(dynamic_cast<StillImage*>(bg.get())->depth(), 4.5);
    EXPECT_FLOAT_EQ(dynamic_cast<StillImage*>(bg.get())->border().b, 0.3f);

    const auto key = [&](const std::string& text) {
        std::ofstream(scene) << "[background]\ntype = \"still\"\n" << text;
        return test::config_error_key([&] { load_scene(scene); });
    };
    EXPECT_EQ(key(""), "background.still");
    EXPECT_EQ(key("still = \"\"\n"), "background.still");
    EXPECT_EQ(key("still = \"index.toml\"\ndepth_m = 0.05\n"), "background.depth_m");
    EXPECT_EQ(key("still = \"index.toml\"\nborder = [2, 0, 0]\n"), "background.border");
    EXPECT_EQ(key("still = \"index.toml\"\nimage = \"x.png\"\n"), "background.image");
    EXPECT_EQ(key("still = \"index.toml\"\nfocal_depth_m = 3\n"), "background.focal_depth_m");
}

TEST(StillImage, TheExampleSceneComposesOverThePhotoWithBothCapturedModes) {
    RenderSettings settings = default_render_settings();
    settings.scene = load_scene(std::string(VSET_SOURCE_DIR) + "/config/scenes/still.toml");
    ASSERT_EQ(settings.scene.shadow_modes.size(), 2u);
    const VideoFormat f = test_format(64, 36, true);
    FieldCompositor comp(settings, f);
    const auto* still = dynamic_cast<const StillImage*>(&comp.background_source());
    ASSERT_NE(still, nullptr);
    ASSERT_EQ(comp.passes().size(), 1u);
    const auto* modes = dynamic_cast<const ShadowModesPass*>(comp.passes()[0].get());
    ASSERT_NE(modes, nullptr);
    EXPECT_EQ(modes->modes().size(), 2u);
    // The committed modes are the synthetic set's two lights (sim::StillCapture's defaults).
    const sim::StillCapture capture;
    for (std::size_t i = 0; i < 2; ++i) {
        const glm::dvec3 truth = glm::normalize(capture.lights[i].direction);
        const ShadowSettings& mode = modes->modes()[i]->settings();
        EXPECT_GT(glm::dot(glm::normalize(mode.light_direction), truth), std::cos(tracking::deg_to_rad(3.0)));
        EXPECT_NEAR(mode.strength, capture.lights[i].strength, 0.03);
    }
    // The first field (no matte yet, so no shadow): the background is the photo reprojected.
    const VideoField live = testing::grey_live_field(f, 0);
    VideoField out;
    cv::Mat matte;
    const tracking::CameraState cam = camera_at(still->capture_pose(), tracking::deg_to_rad(60.0));
    comp.process(live, cam, out, matte);
    const StillIndex index = StillImage::read_index(std::string(VSET_SOURCE_DIR) + "/config/scenes/still/index.toml");
    StillImage reference(index.photo, 8, 3.8);
    cv::Mat expected;
    reference.render_planar(cam, f, 0, expected);
    ASSERT_EQ(comp.background().size(), expected.size());
    EXPECT_EQ(cv::norm(comp.background(), expected, cv::NORM_INF), 0.0);
    EXPECT_GT(cv::norm(expected, cv::NORM_INF), 0.1);
}

}  // namespace
}  // namespace vset::render
