#include "tracking/grid_board.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <stdexcept>

#include <glm/geometric.hpp>

#include "config/reader.hpp"
#include "tracking/camera.hpp"

namespace vset::tracking {
namespace {

void expect_vec_near(const glm::dvec3& got, const glm::dvec3& want, double tol, const std::string& what) {
    EXPECT_NEAR(got.x, want.x, tol) << what;
    EXPECT_NEAR(got.y, want.y, tol) << what;
    EXPECT_NEAR(got.z, want.z, tol) << what;
}

// A small board (8 x 6 squares of 40 mm, 4x4 markers) for the pixel checks.
GridBoardSettings small_board() {
    GridBoardSettings s;
    s.squares_x = 8;
    s.squares_y = 6;
    s.square_m = 0.04;
    s.marker_m = 0.03;
    s.dictionary = "4x4_50";
    return s;
}

// paper_at against OpenCV's own drawing of the same ChArUco board, pixel by pixel (at pixel
// centres), everywhere except within one pixel of a change of tone, where OpenCV's rounding of
// cell edges to whole pixels decides.
void expect_matches_opencv_draw(const GridBoardSettings& settings, int px_per_square) {
    const GridBoard board(settings);
    const int w = settings.squares_x * px_per_square, h = settings.squares_y * px_per_square;
    cv::Mat drawn;
    board.charuco()->draw(cv::Size(w, h), drawn, 0, 1);
    ASSERT_EQ(drawn.size(), cv::Size(w, h));
    const double m_per_px = settings.square_m / px_per_square;
    cv::Mat mine(h, w, CV_8UC1);
    for (int r = 0; r < h; ++r) {
        for (int c = 0; c < w; ++c) {
            mine.at<std::uint8_t>(r, c) = board.paper_at((c + 0.5) * m_per_px, (r + 0.5) * m_per_px) > 0.5f ? 255 : 0;
        }
    }
    int compared = 0, differ = 0;
    for (int r = 1; r + 1 < h; ++r) {
        for (int c = 1; c + 1 < w; ++c) {
            const std::uint8_t v = mine.at<std::uint8_t>(r, c);
            bool near_edge = false;
            for (int dr = -1; dr <= 1; ++dr) {
                for (int dc = -1; dc <= 1; ++dc) {
                    near_edge = near_edge || mine.at<std::uint8_t>(r + dr, c + dc) != v;
                }
            }
            if (near_edge) {
                continue;
            }
            ++compared;
            differ += (drawn.at<std::uint8_t>(r, c) > 127) != (v > 127) ? 1 : 0;
        }
    }
    EXPECT_GT(compared, w * h / 2);
    EXPECT_EQ(differ, 0) << "of " << compared << " pixels away from edges";
}

TEST(GridBoard, PaperAtAgreesWithOpenCvDraw) {
    expect_matches_opencv_draw(small_board(), 60);
    // The default board (5x5 markers of 7 cells, 30 x 15 squares), 42 px per 0.2 m square.
    expect_matches_opencv_draw(GridBoardSettings{}, 42);
}

TEST(GridBoard, OutsideTheBoardIsInk) {
    const GridBoard board(small_board());
    EXPECT_EQ(board.paper_at(-0.001, 0.1), 0.f);
    EXPECT_EQ(board.paper_at(0.1, board.height_m() + 0.001), 0.f);
    EXPECT_FALSE(board.contains(board.width_m(), 0.1));
    EXPECT_TRUE(board.contains(0.0, 0.0));
    // Square (0, 0) is ink; square (1, 0) is paper with a marker: its margin is paper.
    EXPECT_EQ(board.paper_at(0.02, 0.02), 0.f);
    EXPECT_EQ(board.paper_at(0.04 + 0.002, 0.02), 1.f);
    // ... and the marker's one-cell border is ink (cell = 0.03 / 6 = 5 mm, margin 5 mm).
    EXPECT_EQ(board.paper_at(0.04 + 0.005 + 0.0025, 0.02), 0.f);
    const Rgb ink = board.colour_at(0.02, 0.02), paper = board.colour_at(0.042, 0.02);
    EXPECT_FLOAT_EQ(ink.g, board.settings().ink.g);
    EXPECT_FLOAT_EQ(paper.g, board.settings().paper.g);
}

TEST(GridBoard, CornersAndPlacementInTheWorld) {
    const GridBoard board(GridBoardSettings{});  // origin (-3, 6.5, 3.2), right +X, down -Z
    EXPECT_EQ(board.marker_count(), 30 * 15 / 2);
    EXPECT_EQ(board.corner_count(), 29 * 14);
    EXPECT_DOUBLE_EQ(board.width_m(), 6.0);
    EXPECT_DOUBLE_EQ(board.height_m(), 3.0);
    // Corner ids run row by row from the top left inner corner.
    EXPECT_NEAR(board.corner_board(0).x, 0.2, 1e-6);
    EXPECT_NEAR(board.corner_board(0).y, 0.2, 1e-6);
    expect_vec_near(board.corner_world(0), {-2.8, 6.5, 3.0}, 1e-6, "corner 0");
    expect_vec_near(board.corner_world(29), {-2.8, 6.5, 2.8}, 1e-6, "corner 29: second row");
    expect_vec_near(board.corner_world(28), {2.8, 6.5, 3.0}, 1e-6, "corner 28: end of the first row");
    expect_vec_near(board.board_to_world(6.0, 3.0), {3.0, 6.5, 0.2}, 1e-12, "bottom right");
    // right x down = (1, 0, 0) x (0, 0, -1) = (0, 1, 0): into the wall, away from the studio.
    expect_vec_near(board.normal(), {0.0, 1.0, 0.0}, 1e-12, "normal");
}

TEST(GridBoard, TiltedPlacement) {
    // Leaning back by 20 degrees; right given unnormalised.
    GridBoardSettings s;
    const double a = deg_to_rad(20.0);
    s.origin = {0.0, 5.0, 3.0};
    s.right = {2.0, 0.0, 0.0};
    s.down = {0.0, std::sin(a), -std::cos(a)};
    const GridBoard board(s);
    expect_vec_near(board.board_to_world(0.4, 1.0), {0.4, 5.0 + std::sin(a), 3.0 - std::cos(a)}, 1e-12, "point");
    // normal = right x down = (1, 0, 0) x (0, sin a, -cos a) = (0, cos a, sin a).
    expect_vec_near(board.normal(), {0.0, std::cos(a), std::sin(a)}, 1e-12, "normal");
    // A ray from a camera through that point meets the board there, at s = 1 for the unnormalised
    // direction P - C.
    const glm::dvec3 camera(1.0, 0.0, 2.0);
    const glm::dvec3 target = board.board_to_world(0.4, 1.0);
    double s_hit = 0.0;
    const auto hit = board.intersect(camera, target - camera, &s_hit);
    ASSERT_TRUE(hit.has_value());
    EXPECT_NEAR(hit->x, 0.4, 1e-12);
    EXPECT_NEAR(hit->y, 1.0, 1e-12);
    EXPECT_NEAR(s_hit, 1.0, 1e-12);
}

TEST(GridBoard, IntersectHandWorkedRays) {
    const GridBoard board(GridBoardSettings{});
    double s = 0.0;
    // Straight ahead from (0, 0, 1.5): world (0, 6.5, 1.5) is board (3, 1.7), 6.5 m away.
    auto hit = board.intersect({0.0, 0.0, 1.5}, {0.0, 1.0, 0.0}, &s);
    ASSERT_TRUE(hit.has_value());
    EXPECT_NEAR(hit->x, 3.0, 1e-12);
    EXPECT_NEAR(hit->y, 1.7, 1e-12);
    EXPECT_NEAR(s, 6.5, 1e-12);
    // Oblique: (0.3, 1, 0.1) * 6.5 = (1.95, 6.5, 0.65) -> world (1.95, 6.5, 2.15), board (4.95, 1.05).
    hit = board.intersect({0.0, 0.0, 1.5}, {0.3, 1.0, 0.1}, &s);
    ASSERT_TRUE(hit.has_value());
    EXPECT_NEAR(hit->x, 4.95, 1e-12);
    EXPECT_NEAR(hit->y, 1.05, 1e-12);
    EXPECT_NEAR(s, 6.5, 1e-12);
    EXPECT_TRUE(board.contains(hit->x, hit->y));
    // Outside the board, but still a hit on the plane.
    hit = board.intersect({0.0, 0.0, 1.5}, {1.0, 1.0, 0.0});
    ASSERT_TRUE(hit.has_value());
    EXPECT_NEAR(hit->x, 9.5, 1e-12);
    EXPECT_FALSE(board.contains(hit->x, hit->y));
    // Parallel to the plane: no hit, and s untouched.
    s = -7.0;
    EXPECT_FALSE(board.intersect({0.0, 0.0, 1.5}, {1.0, 0.0, 0.2}, &s).has_value());
    EXPECT_EQ(s, -7.0);
    // The plane behind the ray's origin: no hit.
    EXPECT_FALSE(board.intersect({0.0, 0.0, 1.5}, {0.0, -1.0, 0.0}).has_value());
    EXPECT_FALSE(board.intersect({0.0, 8.0, 1.5}, {0.0, 1.0, 0.0}).has_value());
    // From behind the wall looking at it: the plane is in front, so it is a hit (the plane has no side).
    hit = board.intersect({0.0, 8.0, 1.5}, {0.0, -1.0, 0.0}, &s);
    ASSERT_TRUE(hit.has_value());
    EXPECT_NEAR(s, 1.5, 1e-12);
}

// Parses `text` as a config and reads its [grid]; returns the located error, or fails.
config::ConfigError grid_error(const std::string& text) {
    auto doc = config::Document::parse_string(text, "grid.toml");
    auto root = doc->root();
    auto grid = root.table("grid");
    EXPECT_TRUE(grid.has_value());
    try {
        (void)grid_board_settings_from(*grid);
    } catch (const config::ConfigError& e) {
        return e;
    }
    ADD_FAILURE() << "no error for:\n" << text;
    return config::ConfigError("", 0, 0, "", "");
}

TEST(GridBoardConfig, ReadsEveryKey) {
    auto doc = config::Document::parse_string(R"([grid]
squares = [10, 7]
square_m = 0.1
marker_m = 0.08
dictionary = "6x6_50"
origin = [1.0, 2.0, 3.0]
right = [0, 1, 0]
down = [0, 0, -2]
ink = [0.05, 0.4, 0.08]
paper = [0.2, 0.6, 0.2]
)",
                                              "grid.toml");
    auto root = doc->root();
    auto t = root.table("grid");
    ASSERT_TRUE(t.has_value());
    const GridBoardSettings s = grid_board_settings_from(*t);
    EXPECT_EQ(s.squares_x, 10);
    EXPECT_EQ(s.squares_y, 7);
    EXPECT_DOUBLE_EQ(s.square_m, 0.1);
    EXPECT_DOUBLE_EQ(s.marker_m, 0.08);
    EXPECT_EQ(s.dictionary, "6x6_50");
    EXPECT_EQ(s.origin, glm::dvec3(1.0, 2.0, 3.0));
    EXPECT_EQ(s.down, glm::dvec3(0.0, 0.0, -2.0));
    EXPECT_FLOAT_EQ(s.paper.g, 0.6f);
    const GridBoard board(s);
    EXPECT_EQ(board.marker_count(), 35);
    EXPECT_EQ(board.dictionary()->markerSize, 6);
}

TEST(GridBoardConfig, ErrorsAreLocated) {
    {
        const auto e = grid_error("[grid]\nsquare_m = 0.2\ndictionary = \"9x9_10\"\n");
        EXPECT_EQ(e.key, "grid.dictionary");
        EXPECT_EQ(e.line, 3);
        EXPECT_NE(std::string(e.what()).find("unknown dictionary"), std::string::npos) << e.what();
    }
    {
        // 30 x 15 squares need 225 markers; 4x4_50 has 50.
        const auto e = grid_error("[grid]\ndictionary = \"4x4_50\"\n");
        EXPECT_EQ(e.key, "grid.dictionary");
        EXPECT_EQ(e.line, 2);
        EXPECT_NE(std::string(e.what()).find("225 markers"), std::string::npos) << e.what();
    }
    {
        const auto e = grid_error("[grid]\nsquare_m = 0.2\nmarker_m = 0.2\n");
        EXPECT_EQ(e.key, "grid.marker_m");
        EXPECT_EQ(e.line, 3);
    }
    {
        const auto e = grid_error("[grid]\nright = [1, 0, 0]\ndown = [0.1, 0, -1]\n");
        EXPECT_EQ(e.key, "grid.down");
        EXPECT_EQ(e.line, 3);
        EXPECT_NE(std::string(e.what()).find("orthogonal"), std::string::npos) << e.what();
    }
    {
        const auto e = grid_error("[grid]\nink = [0.06, 0.42, 0.09]\npaper = [0.065, 0.425, 0.09]\n");
        EXPECT_EQ(e.key, "grid.paper");
        EXPECT_EQ(e.line, 3);
        EXPECT_NE(std::string(e.what()).find("luminance"), std::string::npos) << e.what();
    }
    {
        const auto e = grid_error("[grid]\nsquare_m = 0.2\nsquares_x = 12\n");
        EXPECT_EQ(e.key, "grid.squares_x");
        EXPECT_EQ(e.line, 3);
        EXPECT_NE(std::string(e.what()).find("unknown key"), std::string::npos) << e.what();
    }
    {
        const auto e = grid_error("[grid]\nsquares = [10.5, 6]\n");
        EXPECT_EQ(e.key, "grid.squares");
        EXPECT_EQ(e.line, 2);
    }
    // The constructor rejects what the reader rejects.
    GridBoardSettings s;
    s.dictionary = "4x4_50";
    EXPECT_THROW(GridBoard{s}, std::invalid_argument);
}

TEST(GridBoard, PrintSizeAndTones) {
    // 8 x 6 squares of one inch at 100 dpi: 800 x 600 pixels.
    GridBoardSettings s = small_board();
    s.square_m = 0.0254;
    s.marker_m = 0.02;
    const GridBoard board(s);
    const cv::Mat grey = board.print(100.0, false);
    EXPECT_EQ(grey.type(), CV_8UC1);
    EXPECT_EQ(grey.cols, 800);
    EXPECT_EQ(grey.rows, 600);
    EXPECT_EQ(grey.at<std::uint8_t>(50, 50), 0);         // square (0, 0): ink
    EXPECT_EQ(grey.at<std::uint8_t>(50, 100 + 3), 255);  // the margin of square (1, 0): paper
    const cv::Mat tones = board.print(100.0, true);
    EXPECT_EQ(tones.type(), CV_8UC3);
    EXPECT_EQ(tones.size(), grey.size());
    // sRGB-encoded BGR of the two greens: green dominates, and paper is lighter than ink.
    const cv::Vec3b ink = tones.at<cv::Vec3b>(50, 50), paper = tones.at<cv::Vec3b>(50, 103);
    EXPECT_GT(ink[1], ink[0]);
    EXPECT_GT(ink[1], ink[2]);
    EXPECT_GT(paper[1], ink[1]);
    EXPECT_GT(paper[2], ink[2]);
    // The default 6 x 3 m board at 2.54 dpi (one pixel per 10 mm): 600 x 300.
    const cv::Mat coarse = GridBoard(GridBoardSettings{}).print(2.54, false);
    EXPECT_EQ(coarse.cols, 600);
    EXPECT_EQ(coarse.rows, 300);
    EXPECT_THROW((void)board.print(0.0, false), std::invalid_argument);
    EXPECT_THROW((void)GridBoard(GridBoardSettings{}).print(2540.0, false), std::invalid_argument);  // 18 gigapixels
}

}  // namespace
}  // namespace vset::tracking
