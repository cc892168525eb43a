#include "tracking/lens.hpp"

#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>

#include <gtest/gtest.h>

#include "config/reader.hpp"
#include "tracking/camera.hpp"

namespace vset::tracking {
namespace {

LensTable three_point() {
    return LensTable({0.0, 1000.0, 3000.0}, {deg_to_rad(60.0), deg_to_rad(30.0), deg_to_rad(10.0)});
}

TEST(LensTable, InterpolatesPiecewiseLinearly) {
    const LensTable l = three_point();
    bool clamped = true;
    EXPECT_DOUBLE_EQ(l.hfov_for_zoom(500.0, &clamped), deg_to_rad(45.0));
    EXPECT_FALSE(clamped);
    EXPECT_DOUBLE_EQ(l.hfov_for_zoom(2000.0), deg_to_rad(20.0));
    EXPECT_DOUBLE_EQ(l.hfov_for_zoom(1000.0), deg_to_rad(30.0));
    EXPECT_DOUBLE_EQ(l.hfov_for_zoom(2500.0), deg_to_rad(15.0));
    clamped = true;
    EXPECT_DOUBLE_EQ(l.hfov_for_zoom(0.0, &clamped), deg_to_rad(60.0));
    EXPECT_FALSE(clamped);  // the ends belong to the table
    EXPECT_DOUBLE_EQ(l.hfov_for_zoom(3000.0, &clamped), deg_to_rad(10.0));
    EXPECT_FALSE(clamped);
}

TEST(LensTable, ClampsAndSaysSo) {
    const LensTable l = three_point();
    bool clamped = false;
    EXPECT_DOUBLE_EQ(l.hfov_for_zoom(-5.0, &clamped), deg_to_rad(60.0));
    EXPECT_TRUE(clamped);
    clamped = false;
    EXPECT_DOUBLE_EQ(l.hfov_for_zoom(1e7, &clamped), deg_to_rad(10.0));
    EXPECT_TRUE(clamped);
    clamped = false;
    EXPECT_DOUBLE_EQ(l.hfov_for_zoom(std::nan(""), &clamped), deg_to_rad(60.0));
    EXPECT_TRUE(clamped);
    clamped = false;
    EXPECT_DOUBLE_EQ(l.zoom_for_hfov(deg_to_rad(90.0), &clamped), 0.0);
    EXPECT_TRUE(clamped);
    clamped = false;
    EXPECT_DOUBLE_EQ(l.zoom_for_hfov(deg_to_rad(1.0), &clamped), 3000.0);
    EXPECT_TRUE(clamped);
}

TEST(LensTable, InverseUndoesForward) {
    const LensTable down = three_point();
    const LensTable up({-100.0, 0.0, 50.0, 400.0}, {0.1, 0.2, 0.5, 1.5});
    for (double z = 0.0; z <= 3000.0; z += 37.5) {
        bool clamped = true;
        EXPECT_NEAR(down.zoom_for_hfov(down.hfov_for_zoom(z), &clamped), z, 1e-9) << z;
        EXPECT_FALSE(clamped);
    }
    for (double z = -100.0; z <= 400.0; z += 12.5) {
        EXPECT_NEAR(up.zoom_for_hfov(up.hfov_for_zoom(z)), z, 1e-9) << z;
    }
    EXPECT_DOUBLE_EQ(down.zoom_for_hfov(deg_to_rad(20.0)), 2000.0);
}

TEST(LensTable, EmptyTableReportsNothing) {
    const LensTable l;
    EXPECT_TRUE(l.empty());
    bool clamped = true;
    EXPECT_EQ(l.hfov_for_zoom(100.0, &clamped), 0.0);
    EXPECT_FALSE(clamped);
}

TEST(LensTable, RejectsInvalidTables) {
    EXPECT_THROW(LensTable({0.0, 1.0}, {0.5}), std::invalid_argument);
    EXPECT_THROW(LensTable({0.0}, {0.5}), std::invalid_argument);
    EXPECT_THROW(LensTable({0.0, 0.0}, {0.5, 0.4}), std::invalid_argument);  // zoom not increasing
    EXPECT_THROW(LensTable({1.0, 0.0}, {0.5, 0.4}), std::invalid_argument);
    EXPECT_THROW(LensTable({0.0, 1.0, 2.0}, {0.5, 0.4, 0.45}), std::invalid_argument);  // not monotonic
    EXPECT_THROW(LensTable({0.0, 1.0}, {0.5, 0.5}), std::invalid_argument);
    EXPECT_THROW(LensTable({0.0, 1.0}, {0.0, 0.5}), std::invalid_argument);
    EXPECT_THROW(LensTable({0.0, 1.0}, {0.5, std::numbers::pi}), std::invalid_argument);
    EXPECT_THROW(LensTable({0.0, std::nan("")}, {0.5, 0.4}), std::invalid_argument);
    EXPECT_NO_THROW(LensTable({0.0, 1.0}, {0.5, 0.6}));
}

LensTable parse(const std::string& text) {
    auto doc = config::Document::parse_string(text, "lens.toml");
    auto t = doc->root().table("lens");
    if (!t) {
        throw std::logic_error("no [lens] table");
    }
    return lens_table_from(*t);
}

void expect_error(const std::string& text, int line, const std::string& key) {
    try {
        (void)parse(text);
        ADD_FAILURE() << "no error for:\n" << text;
    } catch (const config::ConfigError& e) {
        EXPECT_EQ(e.file, "lens.toml");
        EXPECT_EQ(e.line, line) << e.what();
        EXPECT_EQ(e.key, key) << e.what();
    }
}

TEST(LensConfig, ReadsDegreesIntoRadians) {
    const LensTable l = parse("[lens]\nzoom = [0, 32768, 65536]\nhfov_deg = [60, 20.5, 5]\n");
    EXPECT_DOUBLE_EQ(l.hfov_for_zoom(32768), deg_to_rad(20.5));
    EXPECT_DOUBLE_EQ(l.hfov_for_zoom(65536), deg_to_rad(5.0));
}

TEST(LensConfig, InvalidTablesAreLocated) {
    expect_error("[lens]\nzoom = [0, 10, 20]\nhfov_deg = [40, 30]\n", 3, "lens.hfov_deg");  // lengths differ
    expect_error("[lens]\nzoom = [0, 10, 10]\nhfov_deg = [40, 30, 20]\n", 2, "lens.zoom");  // not increasing
    expect_error("[lens]\nzoom = [5, 0]\nhfov_deg = [40, 30]\n", 2, "lens.zoom");
    expect_error("[lens]\nzoom = [0, 10, 20]\nhfov_deg = [40, 30, 35]\n", 3, "lens.hfov_deg");  // not monotonic
    expect_error("[lens]\nzoom = [0, 10]\nhfov_deg = [180, 30]\n", 3, "lens.hfov_deg");         // not < 180
    expect_error("[lens]\nzoom = [0, 10]\nhfov_deg = [0, 30]\n", 3, "lens.hfov_deg");           // not > 0
    expect_error("[lens]\nzoom = [0, 10]\nhfov_deg = [-1, 30]\n", 3, "lens.hfov_deg");
    expect_error("[lens]\nzoom = [0]\nhfov_deg = [40]\n", 2, "lens.zoom");  // too short
    expect_error("[lens]\nzoom = \"wide\"\nhfov_deg = [40, 30]\n", 2, "lens.zoom");
    expect_error("[lens]\nhfov_deg = [40, 30]\n", 1, "lens.zoom");  // missing
}

}  // namespace
}  // namespace vset::tracking
