// The grid source's config and its states without video (its measurements are tested against
// the simulated camera in tests/sim/grid_source_test.cpp).
#include "drivers/grid_source.hpp"

#include <gtest/gtest.h>

#include "config/reader.hpp"
#include "core/video_format.hpp"
#include "drivers/source.hpp"
#include "tests/support/source_table.hpp"

namespace vset::drivers {
namespace {

using test_support::source_table;

GridSourceSettings parse(const std::string& body) {
    auto doc = config::Document::parse_string("[[source]]\ntype = \"grid\"\n" + body, "grid.toml");
    config::Table t = source_table(doc);
    return grid_source_settings_from(t);
}

TEST(GridSourceConfig, DefaultsEstimateTheFieldOfViewAndMaskTheTalent) {
    const GridSourceSettings s = parse("");
    EXPECT_FALSE(s.lens.hfov.has_value());
    EXPECT_EQ(s.lens.k1, 0.0);
    EXPECT_EQ(s.lens.k2, 0.0);
    EXPECT_TRUE(s.use_matte);
    const tracking::GridTrackerSettings d;
    EXPECT_EQ(s.tracker.scale, d.scale);
    EXPECT_EQ(s.tracker.subpixel, d.subpixel);
    EXPECT_EQ(s.tracker.min_points, d.min_points);
    EXPECT_EQ(s.tracker.refine_iterations, d.refine_iterations);
}

TEST(GridSourceConfig, ReadsEveryKnob) {
    const GridSourceSettings s = parse(
        "hfov_deg = 30\ndistortion = [-0.1, 0.02]\nscale = 0.5\nsubpixel = false\nmax_points = 40\n"
        "refine_iterations = 5\nmin_points = 8\nransac_px = 3.5\nmatte_max = 0.1\nmax_rms_px = 1.0\n"
        "use_matte = false\nauto_scale = false\nrefine_full_res = false\nsubpixel_window = 7\n"
        "opencv_interpolation = true\nmax_hfov_rel_sigma = 0.1\nthreshold_windows = 2\naruco3 = true\n"
        "min_marker_fraction = 0.05\nroi_margin = 0.1\n");
    ASSERT_TRUE(s.lens.hfov.has_value());
    EXPECT_NEAR(*s.lens.hfov, tracking::deg_to_rad(30.0), 1e-12);
    EXPECT_EQ(s.lens.k1, -0.1);
    EXPECT_EQ(s.lens.k2, 0.02);
    EXPECT_EQ(s.tracker.scale, 0.5);
    EXPECT_FALSE(s.tracker.subpixel);
    EXPECT_EQ(s.tracker.max_points, 40);
    EXPECT_EQ(s.tracker.refine_iterations, 5);
    EXPECT_EQ(s.tracker.min_points, 8);
    EXPECT_EQ(s.tracker.ransac_px, 3.5);
    EXPECT_EQ(s.tracker.matte_max, 0.1);
    EXPECT_EQ(s.tracker.max_rms_px, 1.0);
    EXPECT_FALSE(s.use_matte);
    EXPECT_FALSE(s.tracker.auto_scale);
    EXPECT_FALSE(s.tracker.refine_full_res);
    EXPECT_EQ(s.tracker.subpixel_window, 7);
    EXPECT_TRUE(s.tracker.opencv_interpolation);
    EXPECT_EQ(s.tracker.max_hfov_rel_sigma, 0.1);
    EXPECT_EQ(s.tracker.threshold_windows, 2);
    EXPECT_TRUE(s.tracker.aruco3);
    EXPECT_EQ(s.tracker.min_marker_fraction, 0.05);
    EXPECT_EQ(s.tracker.roi_margin, 0.1);
}

void expect_error(const std::string& body, const std::string& key) {
    try {
        (void)parse(body);
        ADD_FAILURE() << "no error for:\n" << body;
    } catch (const config::ConfigError& e) {
        EXPECT_EQ(e.file, "grid.toml");
        EXPECT_EQ(e.line, 3) << e.what();
        EXPECT_EQ(e.key, "source[0]." + key) << e.what();
    }
}

TEST(GridSourceConfig, ErrorsAreLocated) {
    expect_error("hfov_deg = 0.1\n", "hfov_deg");
    expect_error("hfov_deg = 170\n", "hfov_deg");
    expect_error("distortion = [0.1]\n", "distortion");
    expect_error("scale = 0.1\n", "scale");
    expect_error("scale = 2\n", "scale");
    expect_error("min_points = 3\n", "min_points");
    expect_error("max_points = 5\n", "max_points");  // below min_points (6)
    expect_error("refine_iterations = -1\n", "refine_iterations");
    expect_error("ransac_px = 0\n", "ransac_px");
    expect_error("matte_max = 1.5\n", "matte_max");
    expect_error("subpixel = 1\n", "subpixel");
    expect_error("threshold_windows = 4\n", "threshold_windows");
    expect_error("subpixel_window = 1\n", "subpixel_window");
    expect_error("latency_ms = 2\n", "latency_ms");  // the grid has no latency: an unknown key
}

TEST(GridSource, IsInTheDriverTable) {
    const DriverInfo* d = find_driver("grid");
    ASSERT_NE(d, nullptr);
    auto doc = config::Document::parse_string("[[source]]\ntype = \"grid\"\nname = \"g\"\n", "grid.toml");
    config::Table t = source_table(doc);
    auto src = d->make("g", t);
    ASSERT_NE(dynamic_cast<GridSource*>(src.get()), nullptr);
    EXPECT_EQ(src->name(), "g");
}

TEST(GridSource, WithoutABoardStartFailsNamingIt) {
    GridSource src("g", GridSourceSettings{});
    try {
        src.start();
        ADD_FAILURE() << "started without a board";
    } catch (const DeviceError& e) {
        EXPECT_NE(std::string(e.what()).find("[grid]"), std::string::npos) << e.what();
    }
}

TEST(GridSource, WithoutVideoItSaysSoAndDeliversNothing) {
    GridSource src("g", GridSourceSettings{});
    src.attach(nullptr, *find_format("720p59.94"),
               std::make_shared<const tracking::GridBoard>(tracking::GridBoardSettings{}), {});
    src.start();
    std::vector<tracking::TrackingSample> out;
    src.drain(out);
    EXPECT_TRUE(out.empty());
    const SourceHealth h = src.health();
    EXPECT_EQ(h.state, "no video input");
    EXPECT_EQ(h.frames_received, 0u);
    src.stop();
}

}  // namespace
}  // namespace vset::drivers
