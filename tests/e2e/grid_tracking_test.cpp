// Pattern-grid tracking end to end: the daemon's simulated camera shows the studio's [grid] board
// on the backing behind the talent, the "grid" source measures every field from the video
// itself, and that source drives the camera. The field log's camera is compared with the ground
// truth of the move at each field's capture instant, and each field must have had its own grid
// measurement before it was rendered ("exact": a sample at the field's own instant).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include <opencv2/aruco.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/time.hpp"
#include "process.hpp"
#include "sim/camera_script.hpp"
#include "tracking/camera.hpp"
#include "tracking/grid_board.hpp"

namespace vset {
namespace {

using testing::binary;

struct Logged {
    std::int64_t capture_ns = 0;
    std::string tracking;
    double pan = 0, tilt = 0, roll = 0, x = 0, y = 0, z = 0, hfov = 0;
};

std::vector<Logged> read_log(const std::string& path) {
    std::vector<Logged> out;
    std::ifstream in(path);
    std::string line;
    while (std::getline(in, line)) {
        const auto j = nlohmann::json::parse(line);
        out.push_back({j.at("capture_ns").get<std::int64_t>(), j.at("tracking").get<std::string>(),
                       j.at("pan_deg").get<double>(), j.at("tilt_deg").get<double>(), j.at("roll_deg").get<double>(),
                       j.at("x_m").get<double>(), j.at("y_m").get<double>(), j.at("z_m").get<double>(),
                       j.at("hfov_deg").get<double>()});
    }
    return out;
}

TEST(GridTrackingE2E, TheGridInTheVideoDrivesTheCameraFieldByField) {
    const std::string dir = testing::make_temp_dir("grid-e2e");
    const std::string cfg = dir + "/grid.toml";
    // An oblique look at the board (a single plane tells the zoom only when seen at an angle), the
    // talent to the right in front of it. 720p50 with a frame store of 3 fields: the simulated
    // camera renders on the daemon's own two cores, and the measurement must still be there before
    // each field is rendered.
    testing::write_file(cfg, R"([sim.move]
period_s = 6.0
[[sim.move.key]]
t_s = 0.0
pan_deg = 18.0
tilt_deg = 5.0
x_m = -1.2
y_m = 2.8
z_m = 1.5
hfov_deg = 40.0
[[sim.move.key]]
t_s = 3.0
pan_deg = 26.0
tilt_deg = 8.0
roll_deg = 0.5
x_m = -1.0
y_m = 3.0
z_m = 1.6
hfov_deg = 34.0
[video]
format = "720p50"
[timing]
video_delay_fields = 3
camera_source = "grid"
max_lag_fields = 30
[fusion]
method = "single"  # the tracker's own measurements, field by field
[grid]
[input]
type = "sim"
[input.scene]
talent_position = [0.8, 5.0, 0.0]
[[source]]
name = "grid"
type = "grid"
[render.background]
map_step = 16
[render.keyer]
backing = [0.06, 0.42, 0.09]
gain = 1.2
black_clip = 0.02
[run]
field_log = ")" + dir + R"(/fields.jsonl"
health_log_s = 1.0
)");
    const auto result = testing::run({binary("daemon/vsetd"), "--config", cfg, "--duration", "3"}, 60);
    ASSERT_EQ(result.exit_code, 0) << result.err;
    EXPECT_NE(result.err.find("grid"), std::string::npos) << result.err;

    const auto log = read_log(dir + "/fields.jsonl");
    ASSERT_GE(log.size(), 100u);  // 3 s at 50 fields/s
    sim::Keyframe a, b;
    a.pan_deg = 18.0, a.tilt_deg = 5.0, a.x_m = -1.2, a.y_m = 2.8, a.z_m = 1.5, a.hfov_deg = 40.0;
    b.t_s = 3.0, b.pan_deg = 26.0, b.tilt_deg = 8.0, b.roll_deg = 0.5, b.x_m = -1.0, b.y_m = 3.0, b.z_m = 1.6;
    b.hfov_deg = 34.0;
    const sim::CameraScript move({a, b}, 6.0);
    std::size_t exact = 0;
    double worst_angle = 0, worst_pos = 0, worst_hfov = 0;
    for (const Logged& f : log) {
        if (f.tracking != "exact") {
            continue;
        }
        ++exact;
        const tracking::CameraState gt = move.at(MonoInstant{f.capture_ns});
        const glm::dquat measured = tracking::orientation_from_ptr(
            {tracking::deg_to_rad(f.pan), tracking::deg_to_rad(f.tilt), tracking::deg_to_rad(f.roll)});
        const double dot = std::abs(glm::dot(measured, gt.pose.orientation));
        const double angle = tracking::rad_to_deg(2.0 * std::acos(std::min(1.0, dot)));
        worst_angle = std::max(worst_angle, angle);
        worst_pos = std::max(worst_pos, glm::length(glm::dvec3(f.x, f.y, f.z) - gt.pose.position));
        worst_hfov = std::max(worst_hfov, std::abs(f.hfov - tracking::rad_to_deg(gt.hfov)));
    }
    // Fields with their own measurement in time: 140-147 of 149 on a quiet machine. The rest held
    // or interpolated the neighbours. The simulated camera, the tracker and the field loop need
    // about 1.6 of the two cores, and the field loop comes first, so a busy core elsewhere (one
    // spinning process: about 30 of 149) starves the tracker. The bound asks for a tenth, which a
    // tracker that never delivers in time fails; timeliness itself is a benchmark's business.
    EXPECT_GE(exact, log.size() / 10) << result.err;
    EXPECT_LT(worst_angle, 0.05);
    EXPECT_LT(worst_pos, 0.015);
    EXPECT_LT(worst_hfov, 0.1);
    std::printf("grid e2e: %zu of %zu fields exact; worst error %.4f deg, %.1f mm, hfov %.4f deg\n", exact, log.size(),
                worst_angle, worst_pos * 1000.0, worst_hfov);
}

// `vset-sim frame` shows the studio's board where the ground truth puts it: OpenCV's own ArUco
// detector, run on the PNG, finds the board's markers with their corners at the projections of
// the markers' world corners through the ground-truth camera.
TEST(GridTrackingE2E, VsetSimFrameShowsTheBoardWhereTheTruthPutsIt) {
    const std::string dir = testing::make_temp_dir("grid-frame");
    const std::string cfg = dir + "/frame.toml";
    testing::write_file(cfg,
                        "[video]\nformat = \"720p59.94\"\n[grid]\n[input.scene]\nnoise_sigma = 0.5\n"
                        // The talent behind the camera: every marker in view is whole.
                        "talent_position = [0.0, -5.0, 0.0]\n");
    const std::int64_t t_ns = 1'000'000'000;  // the opening pan of the default move
    const auto r = testing::run(
        {binary("sim/vset-sim"), "frame", "--at-ns", std::to_string(t_ns), "--png", dir + "/f.png", "--config", cfg},
        60);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const auto truth_json = nlohmann::json::parse(r.out);
    EXPECT_EQ(truth_json.at("t_ns").get<std::int64_t>(), t_ns);
    const cv::Mat bgr = cv::imread(dir + "/f.png");
    ASSERT_EQ(bgr.cols, 1280);
    ASSERT_EQ(bgr.rows, 720);
    cv::Mat grey;
    cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);

    const tracking::GridBoard board{tracking::GridBoardSettings{}};
    std::vector<std::vector<cv::Point2f>> corners;
    std::vector<int> ids;
    cv::aruco::detectMarkers(grey, board.dictionary(), corners, ids);
    ASSERT_GE(ids.size(), 20u);
    for (int id : ids) {
        const auto& board_ids = board.charuco()->ids;
        EXPECT_NE(std::find(board_ids.begin(), board_ids.end(), id), board_ids.end()) << "marker " << id;
    }
    // The chessboard corners the markers name, refined by OpenCV (its ChArUco corners come back
    // with pixel centres at +0.5, camera.hpp's convention: opencv_contrib#3024).
    std::vector<cv::Point2f> charuco;
    std::vector<int> charuco_ids;
    cv::aruco::interpolateCornersCharuco(corners, ids, grey, board.charuco(), charuco, charuco_ids);
    const tracking::CameraState truth = sim::CameraScript::default_move().at(MonoInstant{t_ns});
    const tracking::Intrinsics k = tracking::Intrinsics::from_hfov(truth.hfov, 1280, 720);
    std::size_t checked = 0;
    for (std::size_t i = 0; i < charuco_ids.size(); ++i) {
        const auto uv = tracking::project_point(k, truth.pose, board.corner_world(charuco_ids[i]));
        ASSERT_TRUE(uv.has_value());
        EXPECT_NEAR(charuco[i].x, uv->x, 0.3) << "corner " << charuco_ids[i];
        EXPECT_NEAR(charuco[i].y, uv->y, 0.3) << "corner " << charuco_ids[i];
        ++checked;
    }
    EXPECT_GE(checked, 80u);
}

}  // namespace
}  // namespace vset
