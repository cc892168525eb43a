#include "render/clean_plate_file.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <functional>
#include <stdexcept>
#include <string>

#include <opencv2/imgcodecs.hpp>

#include "core/video_format.hpp"
#include "render/settings.hpp"

namespace vset::render {
namespace {

std::string temp_path(const std::string& name) {
    const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
    const auto dir = std::filesystem::temp_directory_path() / ("vset_plate_" + std::string(info->name()));
    std::filesystem::create_directories(dir);
    return (dir / name).string();
}

VideoFormat fmt(const char* name) {
    return *find_format(name);
}

// A field of a screen-like gradient, different per parity (so swapped fields would show).
cv::Mat field(const VideoFormat& f, float offset) {
    cv::Mat m(f.field_height(), f.width, CV_32FC3);
    for (int r = 0; r < m.rows; ++r) {
        for (int c = 0; c < m.cols; ++c) {
            m.at<cv::Vec3f>(r, c) = cv::Vec3f(0.05f + 0.0001f * c, 0.4f + offset + 0.0003f * r, 0.09f);
        }
    }
    return m;
}

std::string what(const std::function<void()>& f) {
    try {
        f();
    } catch (const std::exception& e) {
        return e.what();
    }
    return "no error";
}

TEST(CleanPlateFile, AnInterlacedPlateComesBackFieldForFieldWithinTheFilesStep) {
    const VideoFormat f = fmt("486i59.94");
    CleanPlate plate{field(f, 0.f), field(f, 0.1f)};
    const std::string path = temp_path("plate.png");
    save_clean_plate(path, plate, f);
    // The file is the frame: field row r of parity p at frame row 2r + p, RGB (not BGR) in order.
    const cv::Mat frame = cv::imread(path, cv::IMREAD_UNCHANGED);
    ASSERT_EQ(frame.type(), CV_16UC3);
    ASSERT_EQ(frame.size(), cv::Size(f.width, f.height));
    EXPECT_NEAR(frame.at<cv::Vec3w>(7, 3)[1] / 65535.0, plate.odd.at<cv::Vec3f>(3, 3)[1], 1e-5);
    EXPECT_NEAR(frame.at<cv::Vec3w>(6, 3)[2] / 65535.0, plate.even.at<cv::Vec3f>(3, 3)[0], 1e-5);
    const CleanPlate back = load_clean_plate(path, f);
    ASSERT_FALSE(back.odd.empty());
    EXPECT_LT(cv::norm(back.even, plate.even, cv::NORM_INF), 0.5 / 65535.0 + 1e-7);
    EXPECT_LT(cv::norm(back.odd, plate.odd, cv::NORM_INF), 0.5 / 65535.0 + 1e-7);
}

TEST(CleanPlateFile, AProgressivePlateAndAOneFieldPlateOfAnInterlacedFormat) {
    const VideoFormat p = fmt("720p59.94");
    const std::string path = temp_path("p.png");
    save_clean_plate(path, CleanPlate{field(p, 0.f), {}}, p);
    const CleanPlate back = load_clean_plate(path, p);
    EXPECT_TRUE(back.odd.empty());
    EXPECT_LT(cv::norm(back.even, field(p, 0.f), cv::NORM_INF), 1e-5);
    // One field serves both parities: both fields of the file are it.
    const VideoFormat i = fmt("486i59.94");
    save_clean_plate(path, CleanPlate{field(i, 0.f), {}}, i);
    const CleanPlate both = load_clean_plate(path, i);
    EXPECT_LT(cv::norm(both.even, both.odd, cv::NORM_INF), 1e-7);
}

TEST(CleanPlateFile, OutOfRangeLightIsClampedNotWrapped) {
    const VideoFormat p = fmt("720p59.94");
    cv::Mat m(p.height, p.width, CV_32FC3, cv::Scalar(1.5, -0.2, 0.5));
    const std::string path = temp_path("clamp.png");
    save_clean_plate(path, CleanPlate{m, {}}, p);
    const CleanPlate back = load_clean_plate(path, p);
    const cv::Vec3f v = back.even.at<cv::Vec3f>(10, 10);
    EXPECT_FLOAT_EQ(v[0], 1.f);
    EXPECT_FLOAT_EQ(v[1], 0.f);
    EXPECT_NEAR(v[2], 0.5f, 1e-5);
}

TEST(CleanPlateFile, BadFilesAreRefusedNamingTheFileAndTheProblem) {
    const VideoFormat i = fmt("486i59.94");
    const std::string missing = temp_path("missing.png");
    std::filesystem::remove(missing);
    EXPECT_NE(what([&] { load_clean_plate(missing, i); }).find("no such file"), std::string::npos);
    // 8-bit: a picture, not a plate of linear light.
    const std::string eight = temp_path("eight.png");
    cv::imwrite(eight, cv::Mat(i.height, i.width, CV_8UC3, cv::Scalar(20, 100, 20)));
    EXPECT_NE(what([&] { load_clean_plate(eight, i); }).find("not a 16-bit RGB"), std::string::npos);
    // Another raster: both sizes named.
    const std::string small = temp_path("small.png");
    cv::imwrite(small, cv::Mat(10, 12, CV_16UC3, cv::Scalar(0, 0, 0)));
    const std::string e = what([&] { load_clean_plate(small, i); });
    EXPECT_NE(e.find("12 x 10"), std::string::npos) << e;
    EXPECT_NE(e.find("720 x 486"), std::string::npos) << e;
    EXPECT_NE(e.find(small), std::string::npos) << e;
    // Garbage bytes with a .png name.
    const std::string garbage = temp_path("garbage.png");
    {
        std::FILE* out = std::fopen(garbage.c_str(), "wb");
        std::fputs("not a png at all", out);
        std::fclose(out);
    }
    EXPECT_NE(what([&] { load_clean_plate(garbage, i); }).find("not a picture"), std::string::npos);
    // Saving: a plate of the wrong size, a folder that does not exist.
    EXPECT_THROW(save_clean_plate(temp_path("x.png"), CleanPlate{field(fmt("720p59.94"), 0.f), {}}, i),
                 std::invalid_argument);
    EXPECT_THROW(save_clean_plate("/nonexistent-folder/plate.png", CleanPlate{field(i, 0.f), {}}, i),
                 std::runtime_error);
}

RenderSettings parse(const std::string& text, const std::string& dir = "") {
    auto doc = config::Document::parse_string(text, "test.toml");
    auto root = doc->root();
    auto render = root.table("render");
    return render_settings_from(*render, dir);
}

TEST(CleanPlateFile, TheKeyerNamesItsPlateOnlyForTheCleanPlateKeyerRelativeToTheConfig) {
    const RenderSettings s =
        parse("[render.keyer]\ntype = \"clean_plate\"\nclean_plate = \"plates/wide.png\"\n", "/etc/vset");
    EXPECT_EQ(s.keyer.clean_plate, "/etc/vset/plates/wide.png");
    EXPECT_EQ(s.clean_plate, nullptr);  // loaded by the daemon, which knows the format
    const RenderSettings a = parse("[render.keyer]\ntype = \"clean_plate\"\nclean_plate = \"/srv/p.png\"\n", "/etc");
    EXPECT_EQ(a.keyer.clean_plate, "/srv/p.png");
    const std::string without = what([] { parse("[render.keyer]\ntype = \"clean_plate\"\n"); });
    EXPECT_NE(without.find("clean_plate"), std::string::npos) << without;
    EXPECT_NE(without.find("--capture-clean-plate"), std::string::npos) << without;
    const std::string stray = what([] { parse("[render.keyer]\nclean_plate = \"p.png\"\n"); });
    EXPECT_NE(stray.find("only the clean-plate keyer"), std::string::npos) << stray;
}

}  // namespace
}  // namespace vset::render
