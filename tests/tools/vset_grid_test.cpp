// vset-grid run as a process: the printed board has the size its dpi asks for, OpenCV finds every
// marker in it, the geometry JSON describes the same board, and errors exit as documented.
#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <set>
#include <string>

#include <nlohmann/json.hpp>
#include <opencv2/aruco.hpp>
#include <opencv2/imgcodecs.hpp>

#include "process.hpp"
#include "tracking/grid_board.hpp"

namespace vset {
namespace {

using testing::run;

const std::string& tool() {
    static const std::string path = testing::binary("tools/vset-grid");
    return path;
}

// 8 x 6 squares of one inch with 4x4 markers, hung at (1, 5, 2.5) and leaning back.
const char* const kConfig = R"([grid]
squares = [8, 6]
square_m = 0.0254
marker_m = 0.02
dictionary = "4x4_50"
origin = [1.0, 5.0, 2.5]
right = [1, 0, 0]
down = [0, 0.6, -0.8]

[render]
# other tables are not vset-grid's business
)";

tracking::GridBoardSettings config_board() {
    tracking::GridBoardSettings s;
    s.squares_x = 8;
    s.squares_y = 6;
    s.square_m = 0.0254;
    s.marker_m = 0.02;
    s.dictionary = "4x4_50";
    s.origin = {1.0, 5.0, 2.5};
    s.down = {0.0, 0.6, -0.8};
    return s;
}

class VsetGrid : public ::testing::Test {
protected:
    void SetUp() override {
        dir_ = testing::make_temp_dir("vset-grid");
        testing::write_file(dir_ + "/vsetd.toml", kConfig);
    }
    void TearDown() override { std::filesystem::remove_all(dir_); }
    std::string dir_;
};

TEST_F(VsetGrid, PrintsTheConfiguredBoardAtItsDpi) {
    const auto r = run({tool(), "--config", dir_ + "/vsetd.toml", "--dpi", "100", "--png", dir_ + "/board.png",
                        "--geometry", dir_ + "/board.json", "--grey"});
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.out.find("8 x 6 squares"), std::string::npos) << r.out;
    EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 1) << r.out;

    // 8 x 6 inches at 100 dpi.
    const cv::Mat image = cv::imread(dir_ + "/board.png", cv::IMREAD_UNCHANGED);
    ASSERT_FALSE(image.empty());
    EXPECT_EQ(image.cols, 800);
    EXPECT_EQ(image.rows, 600);
    EXPECT_EQ(image.type(), CV_8UC1);

    // Every marker of the board, and no other, found by OpenCV in the print.
    const tracking::GridBoard board(config_board());
    std::vector<std::vector<cv::Point2f>> corners;
    std::vector<int> ids;
    cv::aruco::detectMarkers(image, board.dictionary(), corners, ids);
    const std::set<int> found(ids.begin(), ids.end());
    const std::set<int> expected(board.charuco()->ids.begin(), board.charuco()->ids.end());
    EXPECT_EQ(ids.size(), expected.size());
    EXPECT_EQ(found, expected);
    // ... where the board puts them: object metres * 100 px per inch (OpenCV's pixel centres at integers).
    for (std::size_t i = 0; i < ids.size(); ++i) {
        const auto m = static_cast<std::size_t>(
            std::find(board.charuco()->ids.begin(), board.charuco()->ids.end(), ids[i]) - board.charuco()->ids.begin());
        for (std::size_t k = 0; k < 4; ++k) {
            const cv::Point3f& p = board.charuco()->objPoints[m][k];
            EXPECT_NEAR(corners[i][k].x, p.x / 0.0254 * 100.0 - 0.5, 1.5) << "marker " << ids[i];
            EXPECT_NEAR(corners[i][k].y, p.y / 0.0254 * 100.0 - 0.5, 1.5) << "marker " << ids[i];
        }
    }

    // The geometry.
    const auto j = nlohmann::json::parse(testing::read_file(dir_ + "/board.json"));
    EXPECT_EQ(j["squares"], nlohmann::json::array({8, 6}));
    EXPECT_DOUBLE_EQ(j["square_m"].get<double>(), 0.0254);
    EXPECT_DOUBLE_EQ(j["marker_m"].get<double>(), 0.02);
    EXPECT_EQ(j["dictionary"], "4x4_50");
    EXPECT_NEAR(j["size_m"][0].get<double>(), 8 * 0.0254, 1e-12);
    EXPECT_NEAR(j["size_m"][1].get<double>(), 6 * 0.0254, 1e-12);
    EXPECT_EQ(j["image"]["width_px"], 800);
    EXPECT_EQ(j["image"]["height_px"], 600);
    EXPECT_DOUBLE_EQ(j["image"]["dpi"].get<double>(), 100.0);
    EXPECT_EQ(j["image"]["tones"], false);
    EXPECT_NEAR(j["down"][1].get<double>(), 0.6, 1e-12);
    EXPECT_NEAR(j["down"][2].get<double>(), -0.8, 1e-12);
    EXPECT_FLOAT_EQ(j["ink"][1].get<float>(), board.settings().ink.g);
    ASSERT_EQ(j["corner_count"], 7 * 5);
    ASSERT_EQ(j["corners"].size(), 7u * 5u);
    ASSERT_EQ(j["marker_count"], 24);
    ASSERT_EQ(j["markers"].size(), 24u);
    // Each corner's world position is origin + x right + y down, with the JSON's own placement.
    for (const auto& c : j["corners"]) {
        const int id = c["id"];
        const double x = c["board"][0], y = c["board"][1];
        EXPECT_NEAR(x, 0.0254 * (id % 7 + 1), 1e-6);
        EXPECT_NEAR(y, 0.0254 * (id / 7 + 1), 1e-6);
        for (int a = 0; a < 3; ++a) {
            const double want =
                j["origin"][a].get<double>() + x * j["right"][a].get<double>() + y * j["down"][a].get<double>();
            EXPECT_NEAR(c["world"][a].get<double>(), want, 1e-9) << "corner " << id;
        }
    }
    std::set<int> json_ids;
    for (const auto& m : j["markers"]) {
        json_ids.insert(m["id"].get<int>());
        ASSERT_EQ(m["board"].size(), 4u);
        ASSERT_EQ(m["world"].size(), 4u);
        // The top edge of a marker is one marker side long.
        EXPECT_NEAR(m["board"][1][0].get<double>() - m["board"][0][0].get<double>(), 0.02, 1e-6);
    }
    EXPECT_EQ(json_ids, expected);
}

TEST_F(VsetGrid, TonesByDefaultAndTheDefaultBoardWithoutConfig) {
    const auto r = run({tool(), "--dpi", "2.54", "--png", dir_ + "/default.png"});
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.out.find("30 x 15 squares"), std::string::npos) << r.out;
    const cv::Mat image = cv::imread(dir_ + "/default.png", cv::IMREAD_UNCHANGED);
    EXPECT_EQ(image.cols, 600);  // 6 m at 0.1 px per mm
    EXPECT_EQ(image.rows, 300);
    EXPECT_EQ(image.type(), CV_8UC3);
    // Green dominates both tones.
    const cv::Vec3b ink = image.at<cv::Vec3b>(5, 5);
    EXPECT_GT(ink[1], ink[0]);
    EXPECT_GT(ink[1], ink[2]);
    // A config without [grid] is the default board too.
    testing::write_file(dir_ + "/plain.toml", "[render]\n");
    const auto p = run({tool(), "--config", dir_ + "/plain.toml", "--dpi", "2.54", "--png", dir_ + "/plain.png"});
    ASSERT_EQ(p.exit_code, 0) << p.err;
    EXPECT_NE(p.out.find("30 x 15 squares"), std::string::npos) << p.out;
}

TEST_F(VsetGrid, BrokenConfigIsLocatedAndExits2) {
    testing::write_file(dir_ + "/bad.toml", "[grid]\nsquares = [8, 6]\ndictionary = \"4x4_5\"\n");
    const auto r = run({tool(), "--config", dir_ + "/bad.toml", "--png", dir_ + "/x.png"});
    EXPECT_EQ(r.exit_code, 2);
    EXPECT_NE(r.err.find(dir_ + "/bad.toml:3:"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("grid.dictionary"), std::string::npos) << r.err;
    testing::write_file(dir_ + "/unknown.toml", "[grid]\nsquare = 0.2\n");
    const auto u = run({tool(), "--config", dir_ + "/unknown.toml", "--png", dir_ + "/x.png"});
    EXPECT_EQ(u.exit_code, 2);
    EXPECT_NE(u.err.find("grid.square"), std::string::npos) << u.err;
    const auto missing = run({tool(), "--config", dir_ + "/nope.toml", "--png", dir_ + "/x.png"});
    EXPECT_EQ(missing.exit_code, 2);
    EXPECT_NE(missing.err.find("cannot open"), std::string::npos) << missing.err;
}

TEST_F(VsetGrid, BadOptionsPrintUsageAndExit64) {
    for (const std::vector<std::string>& args : std::vector<std::vector<std::string>>{
             {},                                           // no --png
             {"--png"},                                    // no value
             {"--png", dir_ + "/x.jpg"},                   // not a PNG
             {"--png", dir_ + "/x.png", "--dpi", "0"},     // no size
             {"--png", dir_ + "/x.png", "--dpi", "ten"},   // not a number
             {"--png", dir_ + "/x.png", "--dpi", "5000"},  // 1.4 gigapixels of default board
             {"--png", dir_ + "/x.png", "--colour"},       // no such option
         }) {
        std::vector<std::string> argv{tool()};
        argv.insert(argv.end(), args.begin(), args.end());
        const auto r = run(argv);
        EXPECT_EQ(r.exit_code, 64) << ::testing::PrintToString(args) << "\n" << r.err;
        EXPECT_NE(r.err.find("usage: vset-grid"), std::string::npos) << r.err;
    }
    const auto unwritable = run({tool(), "--dpi", "2.54", "--png", dir_ + "/no/such/dir/x.png"});
    EXPECT_EQ(unwritable.exit_code, 1) << unwritable.err;
}

}  // namespace
}  // namespace vset
