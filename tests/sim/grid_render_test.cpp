// The tracking grid as the simulated camera renders it, judged against ground truth: the
// board's own geometry and pattern (GridBoard), hand-worked projections, cv::projectPoints with
// the lens distortion, and OpenCV's ArUco detector (what a real printed ChArUco board gives).
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <memory>
#include <numbers>
#include <set>
#include <vector>

#include <opencv2/aruco/charuco.hpp>
#include <opencv2/calib3d.hpp>

#include "config/reader.hpp"
#include "core/colour.hpp"
#include "core/row_codec.hpp"
#include "sim/camera_script.hpp"
#include "sim/synthetic_camera.hpp"
#include "tracking/grid_board.hpp"

namespace vset::sim {
namespace {

using tracking::CameraState;
using tracking::deg_to_rad;
using tracking::GridBoard;
using tracking::GridBoardSettings;

const VideoFormat& format(const std::string& name) {
    static std::map<std::string, VideoFormat> formats;  // node-based: references stay valid
    auto it = formats.find(name);
    if (it == formats.end()) {
        it = formats.emplace(name, find_format(name).value()).first;
    }
    return it->second;
}

CameraState camera(glm::dvec3 position, double pan_deg, double tilt_deg, double roll_deg, double hfov_deg) {
    CameraState c;
    c.pose.position = position;
    c.pose.orientation =
        tracking::orientation_from_ptr({deg_to_rad(pan_deg), deg_to_rad(tilt_deg), deg_to_rad(roll_deg)});
    c.hfov = deg_to_rad(hfov_deg);
    return c;
}

std::shared_ptr<const GridBoard> default_board() {
    static const auto board = std::make_shared<const GridBoard>(GridBoardSettings{});
    return board;
}

// No noise, even light, the talent far to the side: nothing but the board and the backing.
SceneSettings board_only() {
    SceneSettings s;
    s.noise_sigma = 0.0;
    s.unevenness = 0.0;
    s.talent_position = {60.0, 3.5, 0.0};
    s.grid = default_board();
    return s;
}

tracking::Intrinsics intrinsics(const VideoFormat& f, const CameraState& c) {
    return tracking::Intrinsics::from_hfov(c.hfov, f.width, f.height, f.pixel_aspect.value());
}

// Frame row of field row `row`.
double frame_v(const VideoFormat& f, int row, int parity) {
    return VideoFormat::frame_row(row, parity, f.interlaced()) + 0.5;
}

// The field decoded to linear R, G, B planes (CV_32FC1) with RowCodec.
struct Planes {
    cv::Mat r, g, b;
};
Planes decode(const VideoFormat& f, const Image422& img) {
    const RowCodec codec(f.matrix);
    Planes p{cv::Mat(img.height(), img.width(), CV_32FC1), cv::Mat(img.height(), img.width(), CV_32FC1),
             cv::Mat(img.height(), img.width(), CV_32FC1)};
    for (int r = 0; r < img.height(); ++r) {
        codec.decode(img.y.ptr<std::uint8_t>(r), img.cb.ptr<std::uint8_t>(r), img.cr.ptr<std::uint8_t>(r), img.width(),
                     p.r.ptr<float>(r), p.g.ptr<float>(r), p.b.ptr<float>(r));
    }
    return p;
}

// Position on the ink -> paper axis (0 ink, 1 paper) of every pixel, for an evenly lit board.
cv::Mat tone(const Planes& p, const GridBoard& board) {
    const Rgb ink = board.settings().ink, paper = board.settings().paper;
    const float dr = paper.r - ink.r, dg = paper.g - ink.g, db = paper.b - ink.b;
    const float inv = 1.f / (dr * dr + dg * dg + db * db);
    cv::Mat t(p.g.size(), CV_32FC1);
    for (int r = 0; r < t.rows; ++r) {
        for (int c = 0; c < t.cols; ++c) {
            t.at<float>(r, c) = ((p.r.at<float>(r, c) - ink.r) * dr + (p.g.at<float>(r, c) - ink.g) * dg +
                                 (p.b.at<float>(r, c) - ink.b) * db) *
                                inv;
        }
    }
    return t;
}

cv::Mat to_8bit(const cv::Mat& t) {
    cv::Mat out;
    t.convertTo(out, CV_8UC1, 255.0);
    return out;
}

// The tone (0 ink .. 1 paper) of a pixel from its luma alone, for profiles across edges: luma is
// per pixel, while chroma is shared by pixel pairs and filtered. Inverts Y'(mix of ink and paper).
class LumaTone {
public:
    LumaTone(const GridBoard& board, Matrix m) {
        const Rgb ink = board.settings().ink, paper = board.settings().paper;
        const LumaCoefficients k = luma_coefficients(m);
        auto code = [&](double f) {
            auto mix = [&](float a, float b) { return static_cast<float>(std::clamp(a + f * (b - a), 0.0, 1.0)); };
            const double y = k.kr * oetf_709(mix(ink.r, paper.r)) +
                             (1.0 - k.kr - k.kb) * oetf_709(mix(ink.g, paper.g)) + k.kb * oetf_709(mix(ink.b, paper.b));
            return 16.0 + 219.0 * y;
        };
        for (int c = 0; c < 256; ++c) {
            double lo = -1.0, hi = 2.0;
            for (int i = 0; i < 60; ++i) {
                const double mid = 0.5 * (lo + hi);
                (code(mid) < c ? lo : hi) = mid;
            }
            table_[static_cast<std::size_t>(c)] = 0.5 * (lo + hi);
        }
    }
    double operator()(std::uint8_t y) const { return table_[y]; }

private:
    std::array<double, 256> table_{};
};

// Where the ray of frame position (u, v) meets the board, in board coordinates.
std::optional<glm::dvec2> board_point(const GridBoard& board, const VideoFormat& f, const CameraState& c, double u,
                                      double v) {
    return board.intersect(c.pose.position, tracking::ray_direction(intrinsics(f, c), c.pose.orientation, u, v));
}

// OpenCV camera-axes position (x right, y down, z forward) of a world point.
cv::Point3d opencv_camera_point(const CameraState& c, const glm::dvec3& world) {
    const glm::dvec3 p = glm::conjugate(c.pose.orientation) * (world - c.pose.position);
    return {p.x, -p.z, p.y};
}

TEST(GridRender, InkAndPaperWhereTheBoardProjects) {
    const VideoFormat& f = format("1080i59.94");
    SceneSettings scene = board_only();
    scene.unevenness = 0.12;                   // the board is lit like the backing
    scene.backing = Rgb{0.05f, 0.30f, 0.07f};  // unlike ink, to tell the board from the wall
    scene.talent_position = {0.0, 3.5, 0.0};
    SyntheticCamera cam(f, scene);
    const CameraState c = camera({0.4, 0.0, 1.6}, 12.0, 6.0, 2.0, 40.0);
    Image422 img;
    cv::Mat alpha;
    cam.render(c, 1, 0, img, &alpha);
    const Planes p = decode(f, img);
    const GridBoard& board = *default_board();
    const Rgb ink = board.settings().ink, paper = board.settings().paper;
    int on_ink = 0, on_paper = 0, on_wall = 0;
    for (int row = 4; row < img.height() - 4; row += 7) {
        for (int col = 6; col < img.width() - 6; col += 5) {
            const double u = col + 0.5, v = frame_v(f, row, 1);
            const auto b = board_point(board, f, c, u, v);
            ASSERT_TRUE(b.has_value());
            // Only pixels well inside one tone (4 px across for the chroma filter, 1.5 frame rows
            // down) and off the talent.
            bool uniform = alpha.at<float>(row, col) == 0.f && alpha.at<float>(row, col - 4) == 0.f &&
                           alpha.at<float>(row, col + 4) == 0.f;
            const bool on_board = board.contains(b->x, b->y);
            const float tone_here = board.paper_at(b->x, b->y);
            for (double du : {-4.0, -2.0, 0.0, 2.0, 4.0}) {
                for (double dv : {-1.5, 0.0, 1.5}) {
                    const auto q = board_point(board, f, c, u + du, v + dv);
                    uniform = uniform && q && board.contains(q->x, q->y) == on_board &&
                              board.paper_at(q->x, q->y) == tone_here;
                }
            }
            if (!uniform) {
                continue;
            }
            const double light =
                cam.backing_illumination(tracking::ray_direction(intrinsics(f, c), c.pose.orientation, u, v));
            const Rgb base = !on_board ? scene.backing : tone_here > 0.5f ? paper : ink;
            const Rgb want{static_cast<float>(base.r * light), static_cast<float>(base.g * light),
                           static_cast<float>(base.b * light)};
            const Rgb got{p.r.at<float>(row, col), p.g.at<float>(row, col), p.b.at<float>(row, col)};
            ASSERT_NEAR(got.r, want.r, 0.012f) << "row " << row << " col " << col;
            ASSERT_NEAR(got.g, want.g, 0.012f) << "row " << row << " col " << col;
            ASSERT_NEAR(got.b, want.b, 0.012f) << "row " << row << " col " << col;
            (!on_board ? on_wall : tone_here > 0.5f ? on_paper : on_ink) += 1;
        }
    }
    EXPECT_GT(on_ink, 1000);
    EXPECT_GT(on_paper, 1000);
    EXPECT_GT(on_wall, 200);  // the view reaches past the board's right edge
}

// The exact area split at an edge: vertical square edges, slightly rolled so that they cross the
// rows at every sub-pixel offset; each edge pixel's tone is the share of the pixel on paper.
TEST(GridRender, EdgePixelsHoldTheAreaOnEachSide) {
    const VideoFormat& f = format("720p50");
    SyntheticCamera cam(f, board_only());
    const CameraState c = camera({0.0, 0.0, 2.0}, 0.0, 0.0, 1.5, 30.0);
    Image422 img;
    cam.render(c, 0, 0, img);
    const GridBoard& board = *default_board();
    const LumaTone tone(board, f.matrix);
    const double sq = board.settings().square_m;
    int checked = 0;
    double worst = 0.0;
    for (int row = 0; row < img.height(); ++row) {
        const double v = row + 0.5;
        auto at = [&](double u) { return board_point(board, f, c, u, v).value(); };
        for (int k = 8; k <= 22; ++k) {
            const double edge_x = k * sq;  // the line between squares k - 1 and k
            double lo = 0.0, hi = f.width;
            if (!(at(lo).x < edge_x && at(hi).x > edge_x)) {
                continue;
            }
            for (int i = 0; i < 60; ++i) {
                const double mid = 0.5 * (lo + hi);
                (at(mid).x < edge_x ? lo : hi) = mid;
            }
            const double u_edge = 0.5 * (lo + hi);
            const int col = static_cast<int>(std::floor(u_edge));
            // Rows in the top margin band of the paper square (2 px off the band's edges), where the
            // edge has ink on one side and paper on the other for a long way.
            const double y = at(u_edge).y;
            const double in_square = y - std::floor(y / sq) * sq;
            if (in_square < 0.006 || in_square > 0.019 || col < 3 || col + 3 >= f.width) {
                continue;
            }
            const bool paper_right = board.paper_at(edge_x + 0.01, y) == 1.f;
            ASSERT_EQ(board.paper_at(edge_x - 0.01, y), paper_right ? 0.f : 1.f);
            // Rolled by 1.5 degrees the edge moves 0.026 px across a pixel row, and the share of the
            // pixel right of it is (col + 1 - u_edge) exactly (a trapezoid about its middle).
            const double right = col + 1 - u_edge;
            const double want = paper_right ? right : 1.0 - right;
            const double got = tone(img.y.at<std::uint8_t>(row, col));
            EXPECT_NEAR(got, want, 0.05) << "row " << row << ", edge at u = " << u_edge;
            EXPECT_NEAR(tone(img.y.at<std::uint8_t>(row, col - 2)), paper_right ? 0.0 : 1.0, 0.03);
            EXPECT_NEAR(tone(img.y.at<std::uint8_t>(row, col + 2)), paper_right ? 1.0 : 0.0, 0.03);
            worst = std::max(worst, std::abs(got - want));
            ++checked;
        }
    }
    EXPECT_GT(checked, 100);
    RecordProperty("worst_area_error", std::to_string(worst));
}

// Around chessboard corners (where a line across and a line down cross one pixel) and marker
// cells, in an oblique rolled view: the rendered tone against brute force, 16 x 16 rays per pixel
// through GridBoard::intersect and paper_at.
TEST(GridRender, PatternMatchesBruteForceSupersamplingAroundCorners) {
    const VideoFormat& f = format("720p50");
    SceneSettings scene = board_only();
    scene.backing = default_board()->settings().ink;
    SyntheticCamera cam(f, scene);
    const CameraState c = camera({0.5, 2.5, 1.4}, -20.0, 8.0, 7.0, 45.0);
    Image422 img;
    cam.render(c, 0, 0, img);
    const GridBoard& board = *default_board();
    const LumaTone tone(board, f.matrix);
    const auto k = intrinsics(f, c);
    constexpr int kSub = 16, kHalf = 16;
    double worst = 0.0, sum = 0.0;
    int pixels = 0, corners = 0;
    for (int id = 0; id < board.corner_count() && corners < 4; id += 37) {
        const auto uv = tracking::project_point(k, c.pose, board.corner_world(id));
        if (!uv || uv->x < kHalf + 1 || uv->y < kHalf + 1 || uv->x > f.width - kHalf - 1 ||
            uv->y > f.height - kHalf - 1) {
            continue;
        }
        ++corners;
        const int c0 = static_cast<int>(uv->x) - kHalf, r0 = static_cast<int>(uv->y) - kHalf;
        for (int row = r0; row < r0 + 2 * kHalf; ++row) {
            for (int col = c0; col < c0 + 2 * kHalf; ++col) {
                double share = 0.0;
                for (int a = 0; a < kSub; ++a) {
                    for (int b = 0; b < kSub; ++b) {
                        const auto q = board_point(board, f, c, col + (a + 0.5) / kSub, row + (b + 0.5) / kSub);
                        share += q ? board.paper_at(q->x, q->y) : 0.f;
                    }
                }
                share /= kSub * kSub;
                const double e = std::abs(tone(img.y.at<std::uint8_t>(row, col)) - share);
                worst = std::max(worst, e);
                sum += e;
                ++pixels;
            }
        }
    }
    ASSERT_EQ(corners, 4);
    // The reference itself steps by 1/16 across an edge and the 8-bit code by ~1/18 of the tones.
    EXPECT_LT(worst, 0.09);
    EXPECT_LT(sum / pixels, 0.02);
}

TEST(GridRender, TalentOccludesTheGrid) {
    const VideoFormat& f = format("1080i50");
    const CameraState c = camera({0.0, 0.0, 1.3}, 0.0, 4.0, 0.0, 45.0);
    SceneSettings scene;          // default talent, noise on
    scene.talent_height_m = 4.0;  // a giant in front of the wall: most of the view
    scene.talent_position = {0.0, 3.0, -0.5};
    SceneSettings with_grid = scene;
    with_grid.grid = default_board();
    SyntheticCamera plain(f, scene), gridded(f, with_grid);
    Image422 a, b;
    cv::Mat alpha, alpha_grid;
    plain.render(c, 0, 5, a, &alpha);
    gridded.render(c, 0, 5, b, &alpha_grid);
    // The ground-truth matte does not change with the backing.
    EXPECT_EQ(cv::norm(alpha, alpha_grid, cv::NORM_INF), 0.0);
    int opaque = 0, opaque_same = 0, clear = 0, clear_differ = 0;
    for (int r = 0; r < alpha.rows; ++r) {
        for (int col = 0; col < alpha.cols; ++col) {
            const float al = alpha.at<float>(r, col);
            const bool same = a.y.at<std::uint8_t>(r, col) == b.y.at<std::uint8_t>(r, col);
            if (al == 1.f) {
                ++opaque;
                opaque_same += same ? 1 : 0;
            } else if (al == 0.f) {
                ++clear;
                clear_differ += same ? 0 : 1;
            }
        }
    }
    // Where the talent is opaque the grid is hidden: luma byte for byte that of the plain backing.
    EXPECT_GT(opaque, alpha.rows * alpha.cols / 3);
    EXPECT_EQ(opaque_same, opaque);
    // Where it is not, the pattern shows (ink is the backing's colour; paper differs).
    EXPECT_GT(clear_differ, clear / 10);
    // The chest (the anchor) is the shirt, the grid or not.
    const auto uv = tracking::project_point(intrinsics(f, c), c.pose, gridded.talent_anchor());
    ASSERT_TRUE(uv.has_value());
    const int row = static_cast<int>(std::lround((uv->y - 0.5) / 2.0)), col = static_cast<int>(uv->x) & ~1;
    const Planes p = decode(f, b);
    EXPECT_NEAR(p.r.at<float>(row, col), TalentColours::shirt.r, 0.02f);
    EXPECT_NEAR(p.g.at<float>(row, col), TalentColours::shirt.g, 0.02f);
}

// Markers OpenCV's detector finds in a sharp rendered view: the right ids, where the board's
// marker corners project; and the ChArUco corners it interpolates and refines, where the board's
// corners project. The independent check that the render looks like a printed ChArUco board.
TEST(GridRender, OpenCvDetectsTheMarkersAndCorners) {
    const VideoFormat& f = format("1080p50");
    SceneSettings scene = board_only();
    scene.noise_sigma = 1.2;
    SyntheticCamera cam(f, scene);
    // 3 m from the board, slightly turned and tilted: the sharp 1080 view.
    const CameraState c = camera({0.3, 3.5, 1.9}, -8.0, 5.0, 1.0, 40.0);
    Image422 img;
    cam.render(c, 0, 3, img);
    const GridBoard& board = *default_board();
    const cv::Mat grey = to_8bit(tone(decode(f, img), board));
    std::vector<std::vector<cv::Point2f>> corners;
    std::vector<int> ids;
    auto params = cv::aruco::DetectorParameters::create();
    params->cornerRefinementMethod = cv::aruco::CORNER_REFINE_SUBPIX;
    cv::aruco::detectMarkers(grey, board.dictionary(), corners, ids, params);
    const auto k = intrinsics(f, c);

    // Markers wholly in view (with a margin), from the ground-truth projection.
    std::set<int> expected;
    const auto& object = board.charuco()->objPoints;
    const auto& board_ids = board.charuco()->ids;
    std::vector<std::vector<cv::Point2d>> projected(object.size());
    for (std::size_t m = 0; m < object.size(); ++m) {
        bool inside = true;
        for (const auto& corner : object[m]) {
            const auto uv = tracking::project_point(k, c.pose, board.board_to_world(corner.x, corner.y));
            inside = inside && uv && uv->x > 10 && uv->y > 10 && uv->x < f.width - 10 && uv->y < f.height - 10;
            // OpenCV's pixel centres are at integers; ours at +0.5.
            projected[m].push_back(uv ? cv::Point2d(uv->x - 0.5, uv->y - 0.5) : cv::Point2d(-1e9, -1e9));
        }
        if (inside) {
            expected.insert(board_ids[m]);
        }
    }
    ASSERT_GT(expected.size(), 20u);
    int found_expected = 0;
    double worst_px = 0.0;
    for (std::size_t i = 0; i < ids.size(); ++i) {
        const auto it = std::find(board_ids.begin(), board_ids.end(), ids[i]);
        ASSERT_NE(it, board_ids.end()) << "id " << ids[i] << " is not on the board";
        const auto m = static_cast<std::size_t>(it - board_ids.begin());
        // The detector's corner order is the board's (top left first, clockwise).
        for (int j = 0; j < 4 && expected.count(ids[i]); ++j) {
            const cv::Point2d d =
                cv::Point2d(corners[i][static_cast<std::size_t>(j)]) - projected[m][static_cast<std::size_t>(j)];
            worst_px = std::max(worst_px, std::hypot(d.x, d.y));
        }
        found_expected += expected.count(ids[i]) ? 1 : 0;
    }
    EXPECT_GE(found_expected, static_cast<int>(0.95 * static_cast<double>(expected.size())));
    EXPECT_LT(worst_px, 0.5);  // the outer corners of markers refine less well than saddle points

    // ChArUco corners, refined to sub-pixel by OpenCV, against their true projections.
    std::vector<cv::Point2f> charuco;
    std::vector<int> charuco_ids;
    cv::aruco::interpolateCornersCharuco(corners, ids, grey, board.charuco(), charuco, charuco_ids);
    ASSERT_GT(charuco.size(), 30u);
    double sum2 = 0.0, worst = 0.0;
    for (std::size_t i = 0; i < charuco.size(); ++i) {
        const auto uv = tracking::project_point(k, c.pose, board.corner_world(charuco_ids[i]));
        ASSERT_TRUE(uv.has_value());
        // interpolateCornersCharuco (OpenCV 4.6) reports corners with pixel centres at +0.5, like
        // our frame coordinates (opencv_contrib#3024), unlike detectMarkers and cornerSubPix.
        const double e = std::hypot(charuco[i].x - uv->x, charuco[i].y - uv->y);
        sum2 += e * e;
        worst = std::max(worst, e);
    }
    const double rms = std::sqrt(sum2 / static_cast<double>(charuco.size()));
    EXPECT_LT(rms, 0.15) << "RMS of " << charuco.size() << " corners";  // cornerSubPix in sensor noise
    EXPECT_LT(worst, 0.35);
    RecordProperty("charuco_rms_px", std::to_string(rms));
    RecordProperty("charuco_worst_px", std::to_string(worst));
    RecordProperty("marker_corner_worst_px", std::to_string(worst_px));
}

// With lens distortion a board corner lands where cv::projectPoints with the same coefficients
// puts it, far from where the pinhole would.
TEST(GridRender, DistortedCornersLandWhereProjectPointsPredicts) {
    const VideoFormat& f = format("720p50");
    SceneSettings scene = board_only();
    scene.distortion_k1 = -0.18;  // barrel, as a wide zoom
    scene.distortion_k2 = 0.04;
    SyntheticCamera cam(f, scene);
    const CameraState c = camera({0.0, 1.5, 1.7}, 0.0, 0.0, 0.0, 60.0);
    Image422 img;
    cam.render(c, 0, 0, img);
    const GridBoard& board = *default_board();
    const cv::Mat grey = to_8bit(tone(decode(f, img), board));
    std::vector<std::vector<cv::Point2f>> corners;
    std::vector<int> ids;
    cv::aruco::detectMarkers(grey, board.dictionary(), corners, ids);
    ASSERT_GT(ids.size(), 30u);
    std::vector<cv::Point2f> charuco;
    std::vector<int> charuco_ids;
    cv::aruco::interpolateCornersCharuco(corners, ids, grey, board.charuco(), charuco, charuco_ids);
    ASSERT_GT(charuco.size(), 60u);

    const auto k = intrinsics(f, c);
    // Frame coordinates (pixel centres at +0.5), as interpolateCornersCharuco reports them.
    const cv::Matx33d kk(k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0);
    std::vector<cv::Point3d> object;
    for (int id : charuco_ids) {
        object.push_back(opencv_camera_point(c, board.corner_world(id)));
    }
    std::vector<cv::Point2d> distorted, pinhole;
    cv::projectPoints(object, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), kk,
                      cv::Vec4d(scene.distortion_k1, scene.distortion_k2, 0, 0), distorted);
    cv::projectPoints(object, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), kk, cv::noArray(), pinhole);
    double sum2 = 0.0, worst = 0.0, largest_shift = 0.0;
    for (std::size_t i = 0; i < charuco.size(); ++i) {
        const double e = std::hypot(charuco[i].x - distorted[i].x, charuco[i].y - distorted[i].y);
        sum2 += e * e;
        worst = std::max(worst, e);
        largest_shift =
            std::max(largest_shift, std::hypot(distorted[i].x - pinhole[i].x, distorted[i].y - pinhole[i].y));
    }
    const double rms = std::sqrt(sum2 / static_cast<double>(charuco.size()));
    EXPECT_LT(rms, 0.15) << charuco.size() << " corners";
    RecordProperty("distorted_charuco_rms_px", std::to_string(rms));
    RecordProperty("distorted_charuco_worst_px", std::to_string(worst));
    RecordProperty("largest_distortion_px", std::to_string(largest_shift));
    EXPECT_LT(worst, 0.4);
    EXPECT_GT(largest_shift, 15.0);  // the distortion is real at the corners seen
}

// A board with wide paper margins (50 mm) around small markers, for edge profiles.
std::shared_ptr<const GridBoard> wide_margin_board() {
    static const auto board = [] {
        GridBoardSettings s;
        s.marker_m = 0.1;
        return std::make_shared<const GridBoard>(s);
    }();
    return board;
}

// A near-vertical ink | paper edge near the frame's centre on the wide-margin board: the left
// edge of a paper square, along the middle 80 mm of its height (ink to the left for a whole square,
// 50 mm of paper margin to the right). Per field row it spans, the frame u where it crosses the
// row's centre. With a little roll the crossings take every sub-pixel phase, which decorrelates the
// 8-bit rounding of the rows.
struct EdgeRows {
    int row0 = 0;
    std::vector<double> u;  // per field row from row0
};
EdgeRows ink_paper_edge(const VideoFormat& f, const CameraState& c, int parity) {
    const GridBoard& board = *wide_margin_board();
    const double sq = board.settings().square_m;
    const auto centre = board_point(board, f, c, 0.5 * f.width, 0.5 * f.height).value();
    int sx = static_cast<int>(std::lround(centre.x / sq));
    const int sy = static_cast<int>(centre.y / sq);
    if ((sx + sy) % 2 == 0) {
        ++sx;  // square (sx, sy) must be paper: (sx + sy) odd
    }
    const double edge_x = sx * sq;
    EdgeRows out;
    out.row0 = -1;
    for (int row = 0; row < f.field_height(); ++row) {
        const double v = frame_v(f, row, parity);
        double lo = 0.0, hi = f.width;
        auto at = [&](double u) { return board_point(board, f, c, u, v).value(); };
        if (!(at(lo).x < edge_x && at(hi).x > edge_x)) {
            continue;
        }
        for (int i = 0; i < 60; ++i) {
            const double mid = 0.5 * (lo + hi);
            (at(mid).x < edge_x ? lo : hi) = mid;
        }
        const double y = at(lo).y - sy * sq;
        if (y < 0.06 || y > 0.14) {
            continue;
        }
        if (out.row0 < 0) {
            out.row0 = row;
        }
        out.u.push_back(0.5 * (lo + hi));
    }
    return out;
}

// The tone across the edge in every row it spans: (pixel centre u - the row's edge u, tone).
std::vector<std::pair<double, double>> edge_profile(const Image422& img, const LumaTone& tone, const EdgeRows& e,
                                                    int reach) {
    std::vector<std::pair<double, double>> out;
    for (std::size_t r = 0; r < e.u.size(); ++r) {
        const int row = e.row0 + static_cast<int>(r);
        for (int col = static_cast<int>(e.u[r]) - reach; col <= static_cast<int>(e.u[r]) + reach; ++col) {
            out.emplace_back(col + 0.5 - e.u[r], tone(img.y.at<std::uint8_t>(row, col)));
        }
    }
    return out;
}

// Least-squares fit of a two-parameter edge model t(u; p0, p1) to a profile (Gauss-Newton with
// numerical derivatives), from a starting guess.
template <typename Model>
std::array<double, 2> fit_edge(const std::vector<std::pair<double, double>>& profile, Model model,
                               std::array<double, 2> p) {
    for (int iteration = 0; iteration < 30; ++iteration) {
        double jtj[2][2] = {}, jtr[2] = {};
        for (const auto& [u, t] : profile) {
            const double r = t - model(u, p[0], p[1]);
            double d[2];
            for (int k = 0; k < 2; ++k) {
                auto q = p;
                const double h = 1e-4;
                q[static_cast<std::size_t>(k)] += h;
                d[k] = (model(u, q[0], q[1]) - model(u, p[0], p[1])) / h;
            }
            for (int a = 0; a < 2; ++a) {
                jtr[a] += d[a] * r;
                for (int b = 0; b < 2; ++b) {
                    jtj[a][b] += d[a] * d[b];
                }
            }
        }
        const double det = jtj[0][0] * jtj[1][1] - jtj[0][1] * jtj[1][0];
        if (!(std::abs(jtj[1][1]) > 1e-12) && jtj[0][0] > 1e-12) {
            p[0] += jtr[0] / jtj[0][0];  // the model ignores p1: fit p0 alone
            continue;
        }
        if (!(std::abs(det) > 1e-18)) {
            break;
        }
        p[0] += (jtj[1][1] * jtr[0] - jtj[0][1] * jtr[1]) / det;
        p[1] += (jtj[0][0] * jtr[1] - jtj[1][0] * jtr[0]) / det;
    }
    return p;
}

// A box-filtered step (the share of the pixel centred at u right of an edge at e), smeared over
// `samples` positions spread evenly across `travel` pixels centred on e.
double smeared_step(double u, double e, double travel, int samples) {
    double sum = 0.0;
    for (int i = 0; i < samples; ++i) {
        sum += std::clamp(u + 0.5 - (e + travel * ((i + 0.5) / samples - 0.5)), 0.0, 1.0);
    }
    return sum / samples;
}

// A step at e blurred by a Gaussian of sd s, over the pixel's box centred at u: the difference of
// the antiderivative G(x) = x Phi(x / s) + s phi(x / s) of the blurred step across the box.
double box_gauss_step(double u, double e, double s) {
    s = std::abs(s);
    auto antiderivative = [s](double x) {
        if (s < 1e-9) {
            return std::max(x, 0.0);
        }
        const double z = x / s;
        return x * 0.5 * std::erfc(-z / std::sqrt(2.0)) +
               s * std::exp(-0.5 * z * z) / std::sqrt(2.0 * std::numbers::pi);
    };
    return antiderivative(u + 0.5 - e) - antiderivative(u - 0.5 - e);
}

TEST(GridRender, DefocusWidensTheEdgeAsAGaussian) {
    const VideoFormat& f = format("720p50");
    const CameraState c = camera({0.0, 0.0, 1.8}, 0.0, 0.0, 1.5, 20.0);
    const GridBoard& board = *wide_margin_board();
    const LumaTone tone(board, f.matrix);
    const EdgeRows edge = ink_paper_edge(f, c, 0);
    ASSERT_GE(edge.u.size(), 30u);
    auto profile = [&](double sigma) {
        SceneSettings s = board_only();
        s.grid = wide_margin_board();
        s.defocus_px = sigma;
        SyntheticCamera cam(f, s);
        Image422 img;
        cam.render(c, 0, 0, img);
        return edge_profile(img, tone, edge, 16);
    };
    // Sharp: the box-filtered step, at the projected edge, and nothing wider.
    const auto sharp_profile = profile(0.0);
    const auto sharp =
        fit_edge(sharp_profile, [](double u, double e, double) { return smeared_step(u, e, 0.0, 1); }, {0.3, 0.0});
    EXPECT_NEAR(sharp[0], 0.0, 0.02);
    // ... which fits to within the 8-bit rounding (a wider edge would leave residuals of ~0.1).
    double sum2 = 0.0;
    for (const auto& [u, t] : sharp_profile) {
        sum2 += (t - smeared_step(u, sharp[0], 0.0, 1)) * (t - smeared_step(u, sharp[0], 0.0, 1));
    }
    EXPECT_LT(std::sqrt(sum2 / static_cast<double>(sharp_profile.size())), 0.02);
    for (double sigma : {1.0, 2.0, 3.0}) {
        // A Gaussian of sigma over the pixel's box, centred on the edge (blur does not move it).
        const auto blurred = fit_edge(profile(sigma), box_gauss_step, {0.0, 0.8 * sigma});
        EXPECT_NEAR(std::abs(blurred[1]), sigma, 0.03 * sigma) << "sigma " << sigma;
        EXPECT_NEAR(blurred[0], 0.0, 0.03) << "sigma " << sigma;
    }
}

// A script panning at exactly 10 degrees per second through t = 1 .. 3 s (the keys' tangents
// there all equal the secants, so the monotone spline is a straight line).
CameraScript steady_pan() {
    std::vector<Keyframe> keys;
    for (int i = 0; i <= 4; ++i) {
        Keyframe k;
        k.t_s = i;
        k.pan_deg = 10.0 * i - 20.0;
        k.x_m = 0.0;
        k.y_m = 0.0;
        k.z_m = 1.8;
        k.hfov_deg = 20.0;
        k.roll_deg = 1.5;  // edges cross the rows at every sub-pixel phase
        keys.push_back(k);
    }
    return CameraScript(keys, 6.0);
}

TEST(GridRender, MotionBlurSmearsTheEdgeOverTheOpenShutter) {
    const VideoFormat& f = format("720p50");
    const CameraScript script = steady_pan();
    const MonoInstant capture{2'000'000'000};  // pan 0 deg, turning right at 10 deg/s
    const CameraState c = script.at(capture);
    const GridBoard& board = *wide_margin_board();
    const LumaTone tone(board, f.matrix);
    const EdgeRows edge = ink_paper_edge(f, c, 0);
    ASSERT_GE(edge.u.size(), 30u);
    auto profile = [&](double shutter, int samples) {
        SceneSettings s = board_only();
        s.grid = wide_margin_board();
        s.shutter = shutter;
        s.shutter_samples = samples;
        SyntheticCamera cam(f, s);
        VideoField field;
        cam.render_field(script, 100, capture, field);
        return edge_profile(field.image, tone, edge, 16);
    };
    // The image of the edge moves by fx (1 + x^2) per radian of pan (x: its normalised position);
    // half of a 20 ms field at 10 deg/s is 0.1 deg. Panning right moves the image left.
    const auto k = intrinsics(f, c);
    const double x = (edge.u[edge.u.size() / 2] - k.cx) / k.fx;
    const double travel = k.fx * (1.0 + x * x) * deg_to_rad(10.0) * 0.5 * 0.02;
    ASSERT_GT(travel, 5.0);
    for (int samples : {8, 16}) {
        // `samples` sharp steps spread evenly over the travel, centred on the capture instant's edge.
        const auto fit =
            fit_edge(profile(0.5, samples),
                     [samples](double u, double e, double t) { return smeared_step(u, e, std::abs(t), samples); },
                     {0.0, 0.8 * travel});
        EXPECT_NEAR(std::abs(fit[1]), travel, 0.03 * travel) << samples << " samples";
        EXPECT_NEAR(fit[0], 0.0, 0.03) << samples << " samples";
    }
}

TEST(GridRender, EffectsAbsentOrZeroGiveTheSameBytes) {
    const VideoFormat& f = format("1080i59.94");
    auto scene_from = [](const std::string& text) {
        auto doc = config::Document::parse_string(text, "scene.toml");
        auto root = doc->root();
        auto t = root.table("scene");
        return scene_settings_from(*t);
    };
    const SceneSettings plain = scene_from("[scene]\n");
    const SceneSettings zero =
        scene_from("[scene]\ndistortion = [0.0, 0.0]\ndefocus_px = 0\nshutter = 0.0\nshutter_samples = 8\n");
    const CameraScript script = CameraScript::default_move();
    const MonoInstant capture{3'300'000'000};
    auto field_bytes = [&](SceneSettings s, bool grid) {
        s.grid = grid ? default_board() : nullptr;
        SyntheticCamera cam(f, s);
        VideoField field;
        cam.render_field(script, 198, capture, field);
        return field;
    };
    auto same = [](const VideoField& a, const VideoField& b) {
        return cv::norm(a.image.y, b.image.y, cv::NORM_INF) == 0.0 &&
               cv::norm(a.image.cb, b.image.cb, cv::NORM_INF) == 0.0 &&
               cv::norm(a.image.cr, b.image.cr, cv::NORM_INF) == 0.0;
    };
    EXPECT_TRUE(same(field_bytes(plain, false), field_bytes(zero, false)));
    EXPECT_TRUE(same(field_bytes(plain, true), field_bytes(zero, true)));
    // A shutter without a grid changes nothing (the talent stays sharp; the plain backing is smooth).
    SceneSettings open = plain;
    open.shutter = 0.8;
    EXPECT_TRUE(same(field_bytes(plain, false), field_bytes(open, false)));
    // render_field at shutter 0 is render() of the camera at the capture instant.
    SceneSettings s = plain;
    s.grid = default_board();
    SyntheticCamera cam(f, s);
    VideoField field;
    cam.render_field(script, 198, capture, field);
    Image422 img;
    cam.render(script.at(capture), field.parity, 198, img);
    EXPECT_EQ(cv::norm(field.image.y, img.y, cv::NORM_INF), 0.0);
    // With the grid, a board out of view renders the plain backing byte for byte.
    GridBoardSettings behind;
    behind.origin = {-3.0, -20.0, 3.2};  // on a wall behind the camera
    s.grid = std::make_shared<const GridBoard>(behind);
    SyntheticCamera hidden(f, s);
    VideoField hidden_field;
    hidden.render_field(script, 198, capture, hidden_field);
    EXPECT_TRUE(same(field_bytes(plain, false), hidden_field));
    // And a visible board does change the picture.
    EXPECT_FALSE(same(field_bytes(plain, false), field_bytes(plain, true)));
}

TEST(GridRender, ViewsAlongAndAwayFromTheBoardStayFinite) {
    const VideoFormat& f = format("720p50");
    SceneSettings s = board_only();
    s.distortion_k1 = -0.3;  // folds inside the frame of a 90 degree view
    for (const CameraState& c : {camera({0.0, 6.5, 1.6}, 90.0, 0.0, 0.0, 60.0),      // in the board's plane
                                 camera({0.0, 6.0, 1.6}, 85.0, 0.0, 0.0, 90.0),      // grazing, wide
                                 camera({0.0, 0.0, 1.6}, 180.0, 0.0, 0.0, 40.0),     // looking away
                                 camera({0.0, 9.0, 1.6}, 180.0, 0.0, 0.0, 40.0)}) {  // from behind the wall
        for (double k1 : {0.0, -0.3}) {
            s.distortion_k1 = k1;
            SyntheticCamera cam(f, s);
            Image422 img;
            cv::Mat alpha;
            cam.render(c, 0, 0, img, &alpha);
            const cv::Mat t = tone(decode(f, img), *default_board());
            double lo = 0.0, hi = 0.0;
            cv::minMaxLoc(t, &lo, &hi, nullptr, nullptr, alpha == 0.f);  // off the talent
            EXPECT_TRUE(std::isfinite(lo) && std::isfinite(hi));
            EXPECT_GT(lo, -0.2);  // nothing darker than ink, nothing lighter than paper
            EXPECT_LT(hi, 1.2);
        }
    }
}

TEST(GridRender, SceneKeysAreReadAndChecked) {
    auto read = [](const std::string& body) {
        auto doc = config::Document::parse_string("[scene]\n" + body, "scene.toml");
        auto root = doc->root();
        auto t = root.table("scene");
        return scene_settings_from(*t);
    };
    const SceneSettings s =
        read("distortion = [-0.12, 0.02]\ndefocus_px = 1.5\nshutter = 0.5\nshutter_samples = 12\ngrid_samples = 36\n");
    EXPECT_DOUBLE_EQ(s.distortion_k1, -0.12);
    EXPECT_DOUBLE_EQ(s.distortion_k2, 0.02);
    EXPECT_DOUBLE_EQ(s.defocus_px, 1.5);
    EXPECT_DOUBLE_EQ(s.shutter, 0.5);
    EXPECT_EQ(s.shutter_samples, 12);
    EXPECT_EQ(s.grid_samples, 36);
    EXPECT_EQ(s.grid, nullptr);  // never from the scene table
    auto error_key = [&](const std::string& body) {
        try {
            (void)read(body);
        } catch (const config::ConfigError& e) {
            return e.key;
        }
        return std::string("(no error)");
    };
    EXPECT_EQ(error_key("distortion = [0.1]\n"), "scene.distortion");
    EXPECT_EQ(error_key("distortion = [0.1, 2.0]\n"), "scene.distortion");
    EXPECT_EQ(error_key("defocus_px = -1\n"), "scene.defocus_px");
    EXPECT_EQ(error_key("defocus_px = 25\n"), "scene.defocus_px");
    EXPECT_EQ(error_key("shutter = 1.5\n"), "scene.shutter");
    EXPECT_EQ(error_key("shutter_samples = 0\n"), "scene.shutter_samples");
    EXPECT_EQ(error_key("grid_samples = 10\n"), "scene.grid_samples");
    EXPECT_EQ(error_key("grid = true\n"), "scene.grid");
}

}  // namespace
}  // namespace vset::sim
