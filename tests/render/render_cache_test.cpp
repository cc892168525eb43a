#include "render/render_cache.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <string>

#include "gltf_builder.hpp"
#include "tests/support/temp_dir.hpp"
#include "view_helpers.hpp"

namespace vset::render {
namespace {

using tracking::CameraState;

using testing::test_format;

CameraState camera(double pan_deg, double x = 0.3) {
    CameraState c;
    c.pose.position = {x, -1.0, 1.7};
    c.pose.orientation =
        tracking::orientation_from_ptr({tracking::deg_to_rad(pan_deg), tracking::deg_to_rad(-10.0), 0});
    c.hfov = 1.0;
    return c;
}

// The example studio (floor mirror off: reprojection carries only view-independent light).
GltfSet studio(bool mirror) {
    testing::GltfBuilder b = testing::studio_set();
    const auto dir = test_support::process_temp_dir("vset_render_cache");
    std::filesystem::create_directories(dir);
    const std::string path = (dir / "studio.gltf").string();
    b.write_gltf(path);
    GltfRenderSettings s;
    s.light_samples = 4;
    s.mirror = mirror;
    s.sky = {0.05f, 0.06f, 0.09f};
    return GltfSet(load_gltf(path), s);
}

double rms(const cv::Mat& a, const cv::Mat& b) {
    return cv::norm(a, b, cv::NORM_L2) / std::sqrt(static_cast<double>(a.total()));
}

TEST(RenderCache, TheFirstFieldAndAFieldAfterResetAreTracedInFullAndAStillCameraKeepsItExactly) {
    const GltfSet set = studio(true);
    const VideoFormat f = test_format(64, 36, false);
    RenderCache cache(set, 1);
    cv::Mat full;
    set.render_planar(camera(5.0), f, 0, full);
    cv::Mat out;
    cache.render_planar(camera(5.0), f, 0, out);
    EXPECT_TRUE(cache.last().full);
    EXPECT_EQ(cache.last().traced, 64 * 36);
    EXPECT_EQ(cv::norm(out, full, cv::NORM_INF), 0.0);
    // Still: every sample lands back in its own pixel, one pixel is traced again (to the same value).
    for (int field = 0; field < 3; ++field) {
        cache.render_planar(camera(5.0), f, 0, out);
        EXPECT_FALSE(cache.last().full);
        EXPECT_EQ(cache.last().holes, 0);
        EXPECT_EQ(cache.last().reprojected, 64 * 36);
        EXPECT_EQ(cache.last().traced, 1);
        EXPECT_EQ(cv::norm(out, full, cv::NORM_INF), 0.0);
    }
    cache.reset();  // a cut: everything traced again
    cache.render_planar(camera(5.0), f, 0, out);
    EXPECT_TRUE(cache.last().full);
    EXPECT_THROW(cache.set_budget(0), std::invalid_argument);
}

TEST(RenderCache, TheDepthIsTheFullRendersForAStillCameraAndFollowsTheSamplesOnAPan) {
    const GltfSet set = studio(false);
    const VideoFormat f = test_format(64, 36, false);
    RenderCache cache(set, 64);
    cv::Mat out, depth, full, full_depth;
    set.render_planar(camera(5.0), f, 0, full, &full_depth);
    cache.render_planar(camera(5.0), f, 0, out, &depth);
    const auto close = [](const cv::Mat& a, const cv::Mat& b, double rel) {
        int bad = 0;
        for (int r = 0; r < a.rows; ++r) {
            for (int c = 0; c < a.cols; ++c) {
                const float x = a.at<float>(r, c), y = b.at<float>(r, c);
                const bool ok = std::isinf(x) || std::isinf(y) ? x == y : std::abs(x - y) <= rel * y;
                bad += ok ? 0 : 1;
            }
        }
        return bad;
    };
    // Traced in full: the same rays (the depth recomputed from each sample's float point).
    EXPECT_EQ(close(depth, full_depth, 1e-5), 0);
    // Still: every pixel keeps its sample, and its depth.
    cache.render_planar(camera(5.0), f, 0, out, &depth);
    EXPECT_EQ(close(depth, full_depth, 1e-5), 0);
    EXPECT_GT(cv::countNonZero(full_depth < 1e6), 64 * 36 / 2);  // mostly surfaces
    // A small pan: reprojected samples carry their own depth, which is the full render's within
    // the pixel they drifted by (a few per cent at most on the floor's slope), nearly everywhere.
    cache.render_planar(camera(5.5), f, 0, out, &depth);
    set.render_planar(camera(5.5), f, 0, full, &full_depth);
    EXPECT_LT(close(depth, full_depth, 0.05), 64 * 36 / 50);
}

TEST(RenderCache, ABudgetOfEveryPixelIsTheFullRenderWhateverTheMove) {
    const GltfSet set = studio(true);
    const VideoFormat f = test_format(48, 32, true);
    RenderCache cache(set, 48 * 16);
    cv::Mat out;
    cv::Mat full;
    for (int field = 0; field < 4; ++field) {
        const CameraState c = camera(2.0 * field, 0.3 + 0.05 * field);
        cache.render_planar(c, f, field % 2, out);
        set.render_planar(c, f, field % 2, full);
        EXPECT_EQ(cv::norm(out, full, cv::NORM_INF), 0.0) << "field " << field;
        EXPECT_EQ(cache.last().traced, 48 * 16);
    }
}

TEST(RenderCache, APanReprojectsTheSeenAndTracesTheRevealedStrip) {
    const GltfSet set = studio(false);
    const VideoFormat f = test_format(96, 54, false);
    const int n = 96 * 54;
    RenderCache cache(set, n / 4);
    cv::Mat out;
    cv::Mat previous;
    cache.render_planar(camera(0.0), f, 0, previous);
    // Pan right by about 3 pixels (1 rad over 96 pixels: 0.6 deg per pixel).
    const CameraState moved = camera(1.8);
    cache.render_planar(moved, f, 0, out);
    cv::Mat full;
    set.render_planar(moved, f, 0, full);
    const CacheFieldStats& st = cache.last();
    EXPECT_GE(st.holes, 2 * 54);  // at least the strip the pan reveals on the right
    EXPECT_LT(st.holes, n / 4);   // all of them traced
    EXPECT_EQ(st.filled, 0);
    EXPECT_EQ(st.traced, n / 4);
    EXPECT_EQ(st.reprojected + st.recovered + st.holes, n);
    // The revealed strip (the right 2 columns) is exactly the full render.
    for (int ch = 0; ch < 3; ++ch) {
        const cv::Rect strip(ch * 96 + 94, 0, 2, 54);
        EXPECT_EQ(cv::norm(out(strip), full(strip), cv::NORM_INF), 0.0);
    }
    // Reprojected samples are close to the truth, far closer than the last field unmoved; what
    // differs is sub-pixel resampling at edges.
    const double cached = rms(out, full);
    const double stale = rms(previous, full);
    EXPECT_LT(cached, 0.5 * stale) << cached << " vs " << stale;
}

// Pixels off the full render by more than `tolerance` in some channel.
int pixels_off(const cv::Mat& a, const cv::Mat& b, int width, double tolerance) {
    int off = 0;
    for (int r = 0; r < a.rows; ++r) {
        for (int c = 0; c < width; ++c) {
            bool any = false;
            for (int ch = 0; ch < 3; ++ch) {
                any = any || std::abs(a.at<float>(r, ch * width + c) - b.at<float>(r, ch * width + c)) > tolerance;
            }
            off += any ? 1 : 0;
        }
    }
    return off;
}

TEST(RenderCache, EdgesAreTracedRightAfterTheHolesSoNoReprojectedPixelShowsTheWrongSide) {
    // Mirror on, interlaced with the parity alternating: the hard case for reprojection.
    const GltfSet set = studio(true);
    const VideoFormat f = test_format(96, 54, true);
    const int n = 96 * 27;
    RenderCache cache(set, n / 2);
    cv::Mat out;
    cv::Mat full;
    cache.render_planar(camera(0.0), f, 0, out);
    for (int field = 1; field <= 8; ++field) {
        const CameraState c = camera(0.9 * field);  // about 1.5 pixels per field
        cache.render_planar(c, f, field % 2, out);
        const CacheFieldStats& st = cache.last();
        ASSERT_LE(st.holes + st.edges, n / 2) << "field " << field;  // the budget covers them
        EXPECT_GT(st.edges, 2 * 27) << "field " << field;            // the set's edges are found
        set.render_planar(c, f, field % 2, full);
        // A sample reprojected off its pixel's ray is wrong mainly where the picture changes
        // sharply, and there it was traced again (before edges were traced: 70-150 pixels here,
        // RMS 0.02-0.04); what is left is the shading's slow change over a pixel and a few
        // pixels beside an edge the last field did not show.
        EXPECT_LE(pixels_off(out, full, 96, 0.05), 10) << "field " << field;
        EXPECT_LT(rms(out, full), 0.012) << "field " << field;
    }
}

TEST(RenderCache, TheRefreshReachesEveryPixelWhenTheBudgetDoesNotDivideTheField) {
    GltfSet set = studio(false);
    const VideoFormat f = test_format(40, 24, false);
    const int n = 40 * 24;  // 960 = 137 * 7 + 1
    RenderCache cache(set, 7);
    cv::Mat out;
    cache.render_planar(camera(3.0), f, 0, out);
    // The set changes (the governor's light samples): a still picture refreshed pixel by pixel.
    set.set_light_samples(1);
    cv::Mat full;
    set.render_planar(camera(3.0), f, 0, full);
    ASSERT_GT(cv::norm(out, full, cv::NORM_INF), 0.0);
    for (int field = 0; field < (n + 6) / 7; ++field) {
        cache.render_planar(camera(3.0), f, 0, out);
        EXPECT_EQ(cache.last().traced, 7);
        EXPECT_EQ(cache.last().edges, 0);  // held still, every sample is on its ray
    }
    EXPECT_EQ(cv::norm(out, full, cv::NORM_INF), 0.0);
}

TEST(RenderCache, CracksBetweenDriftedSamplesAreRecoveredThroughTheirViewRaysSoHolesDoNotGrow) {
    const GltfSet set = studio(false);
    const VideoFormat f = test_format(96, 54, false);
    RenderCache cache(set, 96 * 54 / 20);  // 5 %: samples drift inside their pixels between refreshes
    cv::Mat out;
    cache.render_planar(camera(0.0), f, 0, out);
    int first_holes = 0;
    int recovered = 0;
    for (int field = 1; field <= 12; ++field) {
        cache.render_planar(camera(1.1 * field), f, 0, out);  // about 1.8 pixels per field
        first_holes = field == 1 ? cache.last().holes : first_holes;
        recovered += cache.last().recovered;
        EXPECT_LE(cache.last().holes, 2 * first_holes) << "field " << field;
        EXPECT_EQ(cache.last().filled, 0) << "field " << field;
    }
    EXPECT_GT(recovered, 0);
    cv::Mat full;
    set.render_planar(camera(1.1 * 12), f, 0, full);
    EXPECT_LT(rms(out, full), 0.05);
}

TEST(RenderCache, HolesBeyondTheBudgetShowTheirNeighboursAndAreTracedFirstAfter) {
    const GltfSet set = studio(false);
    const VideoFormat f = test_format(64, 36, false);
    RenderCache cache(set, 20);
    cv::Mat out;
    cache.render_planar(camera(0.0), f, 0, out);
    // A 12 degree pan: a strip of ~20 columns revealed, far more holes than 20 pixels.
    cache.render_planar(camera(12.0), f, 0, out);
    const CacheFieldStats st = cache.last();
    EXPECT_GT(st.holes, 300);
    EXPECT_EQ(st.traced, 20);
    EXPECT_EQ(st.filled, st.holes - 20);
    // Filled from neighbours, the picture is nearer the truth than the last field unmoved.
    cv::Mat full;
    set.render_planar(camera(12.0), f, 0, full);
    cv::Mat stale;
    set.render_planar(camera(0.0), f, 0, stale);
    EXPECT_LT(rms(out, full), rms(stale, full));
    // The filled holes stay holes, traced first: a still camera has exactly them as holes next.
    cache.render_planar(camera(12.0), f, 0, out);
    EXPECT_EQ(cache.last().holes, st.filled);
    EXPECT_EQ(cache.last().traced, 20);
    // Once every hole is traced and the refresh has gone round every pixel, the still picture
    // is the full render.
    for (int field = 0; field < st.filled / 20 + 2; ++field) {
        cache.render_planar(camera(12.0), f, 0, out);
    }
    EXPECT_EQ(cache.last().holes, 0);
    // The edges the pan left off their rays are traced next, once each: held still, a traced
    // sample is on its ray and no longer an edge to trace.
    for (int field = 0; field < 64 * 36 / 20 && cache.last().edges > 0; ++field) {
        cache.render_planar(camera(12.0), f, 0, out);
    }
    EXPECT_EQ(cache.last().edges, 0);
    for (int field = 0; field < 64 * 36 / 20 + 2; ++field) {
        cache.render_planar(camera(12.0), f, 0, out);
    }
    EXPECT_EQ(cv::norm(out, full, cv::NORM_INF), 0.0);
}

}  // namespace
}  // namespace vset::render
