// The whole studio, end to end: vset-sim sends FreeD over UDP from the ground-truth move, vsetd
// tracks, renders, keys and composites, and writes program and matte Y4M files plus a per-field
// log. The test then compares what the daemon made with what it should have made:
//   (a) the set appears where the ground-truth camera puts it, within one pixel;
//   (b) the keyed talent's alpha matches the simulator's ground-truth alpha within stated bounds;
//   (c) every field was delivered, in order, at its exact instant.
#include <unistd.h>

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "core/image.hpp"
#include "core/time.hpp"
#include "core/video_format.hpp"
#include "process.hpp"
#include "render/panorama.hpp"
#include "sim/camera_script.hpp"
#include "sim/synthetic_camera.hpp"
#include "tracking/camera.hpp"
#include "y4m_reader.hpp"

namespace vset {
namespace {

using testing::binary;

struct FieldRecord {
    std::int64_t field = 0;
    int parity = 0;
    std::int64_t capture_ns = 0;
    std::string tracking;
    bool video = false;
};

std::vector<FieldRecord> read_field_log(const std::string& path) {
    std::vector<FieldRecord> out;
    std::ifstream in(path);
    std::string line;
    while (std::getline(in, line)) {
        const auto j = nlohmann::json::parse(line);
        out.push_back({j.at("field").get<std::int64_t>(), j.at("parity").get<int>(),
                       j.at("capture_ns").get<std::int64_t>(), j.at("tracking").get<std::string>(),
                       j.at("video").get<bool>()});
    }
    return out;
}

// Which Y4M frame holds each logged field: the sinks write one frame per frame number
// (field index / 2) that received a field, in order, so a skip in the loop (which check (c)
// reports) does not misalign the pictures checks (a) and (b) compare with the truth.
std::vector<std::size_t> frame_of_fields(const std::vector<FieldRecord>& log) {
    std::vector<std::size_t> out;
    std::size_t frame = 0;
    for (std::size_t i = 0; i < log.size(); ++i) {
        if (i > 0 && log[i].field / 2 != log[i - 1].field / 2) {
            ++frame;
        }
        out.push_back(frame);
    }
    return out;
}

// The field rows of a woven frame plane.
cv::Mat field_rows(const cv::Mat& frame, int parity) {
    cv::Mat f(frame.rows / 2, frame.cols, frame.type());
    for (int r = 0; r < f.rows; ++r) {
        frame.row(2 * r + parity).copyTo(f.row(r));
    }
    return f;
}

// One run of the studio; gtest_discover_tests starts each TEST in its own process, so the checks
// share one TEST rather than running the studio once per check.
// The phase of the move the run should cover: the camera move loops every 18 s on
// CLOCK_MONOTONIC, and in some stretches of it no calibration marker is in view (or the talent
// covers them), which would leave the marker check nothing to judge. So the run's [sim.move]
// epoch is chosen to start it where the ground truth shows the most markers over the run.
std::int64_t epoch_for_a_run_starting_at(std::int64_t start_ns, double run_s) {
    const VideoFormat fmt = *find_format("1080i59.94");
    const auto markers = render::builtin_markers();
    const sim::CameraScript move = sim::CameraScript::default_move();
    std::int64_t best_phase_ns = 0;
    std::size_t best = 0;
    for (std::int64_t phase_ns = 0; phase_ns < move.period_ns(); phase_ns += 250'000'000) {
        std::size_t seen = 0;
        for (double t = 0.0; t < run_s; t += 0.05) {
            const tracking::CameraState gt = move.at(MonoInstant{phase_ns + static_cast<std::int64_t>(t * 1e9)});
            const tracking::Intrinsics k = tracking::Intrinsics::from_hfov(gt.hfov, fmt.width, fmt.height);
            for (const auto& m : markers) {
                const auto uv = tracking::project_direction(k, gt.pose.orientation, m);
                // In frame and away from the middle third, where the talent stands.
                if (uv && uv->x > 60 && uv->x < fmt.width - 60 && uv->y > 60 && uv->y < fmt.height - 60 &&
                    std::abs(uv->x - fmt.width / 2.0) > fmt.width / 6.0) {
                    ++seen;
                }
            }
        }
        if (seen > best) {
            best = seen;
            best_phase_ns = phase_ns;
        }
    }
    return start_ns - best_phase_ns;
}

struct StudioRun {
    void start() {
        // Two uncompressed 1080i streams (about 180 MB/s): keep them in memory, not on disk I/O.
        dir_ = testing::make_temp_dir("studio", access("/dev/shm", W_OK) == 0 ? "/dev/shm" : "/tmp");
        const int port = testing::free_udp_port();
        const std::string cfg = dir_ + "/studio.toml";
        // The daemon's first field comes about a second after it starts (warm-up, the video delay).
        epoch_ns_ = epoch_for_a_run_starting_at((now_monotonic() + Duration::from_seconds(1.0)).ns, 2.5);
        testing::write_file(cfg, "[sim.move]\nepoch_ns = " + std::to_string(epoch_ns_) + "\n" + R"([video]
format = "1080i59.94"
[timing]
video_delay_fields = 2
interpolation = "linear"
max_lag_fields = 30
[input]
type = "sim"
[[source]]
name = "head"
type = "freed-udp"
port = )" + std::to_string(port) + R"(
latency_ms = 2.0
sample_rate = "59.94"
[render.background]
map_step = 8
[render.keyer]
backing = [0.06, 0.42, 0.09]
gain = 1.2
black_clip = 0.02
[[sink]]
name = "program"
type = "y4m"
path = ")" + dir_ + R"(/program.y4m"
[[sink]]
name = "matte"
type = "y4m"
content = "matte"
path = ")" + dir_ + R"(/matte.y4m"
[run]
field_log = ")" + dir_ + R"(/fields.jsonl"
)");
        // The simulated head is hardware outside the daemon: as root, give it the real-time
        // priority such a device's own processor would have, so its send times stay true
        // while the daemon loads both cores.
        std::vector<std::string> sim = {
            binary("sim/vset-sim"), "--config", cfg,          "--freed", "127.0.0.1:" + std::to_string(port),
            "--latency-ms",         "2",        "--duration", "30"};
        if (geteuid() == 0 && access("/usr/bin/chrt", X_OK) == 0) {
            sim.insert(sim.begin(), {"/usr/bin/chrt", "-f", "10"});
        }
        sender_ = new testing::Process(sim);
        result_ = testing::run({binary("daemon/vsetd"), "--config", cfg, "--duration", "2.5"}, 60);
        sender_->send_signal(SIGTERM);
        sender_result_ = sender_->wait(10);
        delete sender_;
    }

    std::string dir_;
    std::int64_t epoch_ns_ = 0;  // the move's epoch for this run: the truth to compare with
    testing::Process* sender_ = nullptr;
    testing::ProcessResult result_;
    testing::ProcessResult sender_result_;
};

void daemon_ran_and_printed_its_summary(const StudioRun& run) {
    const auto& result_ = run.result_;
    const auto& sender_result_ = run.sender_result_;
    ASSERT_EQ(result_.exit_code, 0) << result_.err;
    EXPECT_NE(result_.out.find("fields delivered"), std::string::npos) << result_.out;
    EXPECT_NE(result_.out.find("per-field cost: median"), std::string::npos);
    EXPECT_NE(sender_result_.out.find("sent"), std::string::npos) << sender_result_.out << sender_result_.err;
}

// (c) every field delivered, in order, at the instant of its index on the exact field clock.
void every_field_delivered_in_order_at_its_exact_instant(const StudioRun& run) {
    const auto& dir_ = run.dir_;
    const auto& result_ = run.result_;
    const auto log = read_field_log(dir_ + "/fields.jsonl");
    const VideoFormat fmt = *find_format("1080i59.94");
    const TickClock clock(fmt.field_rate());
    ASSERT_GE(log.size(), 140u);  // 2.5 s at 59.94 fields/s, whole frames
    EXPECT_EQ(log.size() % 2, 0u);
    EXPECT_EQ(log.front().field % 2, 0);  // starts on the first field of a frame
    for (std::size_t i = 0; i < log.size(); ++i) {
        EXPECT_EQ(log[i].field, log.front().field + static_cast<std::int64_t>(i)) << "gap or reorder at " << i;
        EXPECT_EQ(log[i].parity, fmt.parity_of_field(log[i].field));
        EXPECT_EQ(log[i].capture_ns, clock.instant_ns(log[i].field));
    }
    EXPECT_NE(result_.out.find("0 skipped"), std::string::npos) << result_.out;
    const auto program = testing::read_y4m(dir_ + "/program.y4m");
    EXPECT_EQ(program.y.size() * 2, log.size());
    EXPECT_EQ(program.interlace, "t");
    EXPECT_EQ(program.rate, "30000:1001");
    // Tracking came from the FreeD head for (nearly) every field, fused at the field's instant
    // with samples on both sides of it; none ran on an empty history or a prediction.
    const auto tracked =
        std::count_if(log.begin(), log.end(), [](const FieldRecord& r) { return r.tracking == "fused"; });
    EXPECT_GE(tracked, static_cast<long>(log.size()) - 2);
}

// (a) the panorama's calibration markers appear where the ground-truth camera projects them.
void set_appears_where_the_ground_truth_puts_it(const StudioRun& run) {
    const auto& dir_ = run.dir_;
    const auto log = read_field_log(dir_ + "/fields.jsonl");
    const auto program = testing::read_y4m(dir_ + "/program.y4m");
    const VideoFormat fmt = *find_format("1080i59.94");
    const sim::CameraScript truth = sim::CameraScript::default_move(run.epoch_ns_);
    sim::SyntheticCamera camera(fmt);
    Image422 scratch;
    cv::Mat alpha;
    const auto markers = render::builtin_markers();
    std::vector<double> errors;
    const auto frame_of = frame_of_fields(log);
    ASSERT_EQ(program.y.size(), frame_of.back() + 1);
    for (std::size_t i = 0; i < log.size(); ++i) {
        const FieldRecord& rec = log[i];
        const tracking::CameraState gt = truth.at(MonoInstant{rec.capture_ns});
        const tracking::Intrinsics k = tracking::Intrinsics::from_hfov(gt.hfov, fmt.width, fmt.height);
        const cv::Mat luma = field_rows(program.y[frame_of[i]], rec.parity);
        camera.render(gt, rec.parity, static_cast<std::uint64_t>(rec.field), scratch, &alpha);
        // Window: +-0.35 degree around the marker (its blob has sigma 0.1 degree, its dark patch +-1).
        const double px_per_rad = k.fx / std::cos(0.0);
        const int half_u = static_cast<int>(std::ceil(tracking::deg_to_rad(0.35) * px_per_rad));
        const int half_v = half_u / 2 + 1;  // field rows are two frame lines apart
        for (const auto& m : markers) {
            const auto uv = tracking::project_direction(k, gt.pose.orientation, m);
            if (!uv)
                continue;
            const double u = uv->x;
            const double v = uv->y;
            const double row_c = (v - 0.5 - rec.parity) / 2.0;  // field row of the marker centre
            const int cu = static_cast<int>(std::lround(u - 0.5));
            const int cr = static_cast<int>(std::lround(row_c));
            if (cu - half_u < 0 || cu + half_u >= luma.cols || cr - half_v < 0 || cr + half_v >= luma.rows)
                continue;
            const cv::Rect win(cu - half_u, cr - half_v, 2 * half_u + 1, 2 * half_v + 1);
            double amax = 0;
            cv::minMaxLoc(alpha(win), nullptr, &amax);
            if (amax > 0.0)
                continue;  // the talent covers part of it
            double base = 0;
            cv::minMaxLoc(luma(win), &base, nullptr);
            double sw = 0, su = 0, sv = 0;
            for (int r = win.y; r < win.y + win.height; ++r) {
                for (int c = win.x; c < win.x + win.width; ++c) {
                    const double w = std::max(0.0, luma.at<std::uint8_t>(r, c) - base - 2.0);
                    sw += w;
                    su += w * (c + 0.5);
                    sv += w * (2.0 * r + rec.parity + 0.5);  // back to frame coordinates
                }
            }
            if (sw <= 0)
                continue;
            errors.push_back(std::hypot(su / sw - u, sv / sw - v));
        }
    }
    ASSERT_GE(errors.size(), 60u) << "too few markers seen to judge";
    std::sort(errors.begin(), errors.end());
    const double median = errors[errors.size() / 2];
    const double worst = errors.back();
    std::printf("marker error over %zu sightings: median %.3f px, max %.3f px\n", errors.size(), median, worst);
    EXPECT_LT(worst, 1.0);
    EXPECT_LT(median, 0.25);
}

// (b) the keyed alpha against the simulator's ground truth for the same fields.
void keyed_alpha_matches_the_ground_truth(const StudioRun& run) {
    const auto& dir_ = run.dir_;
    const auto log = read_field_log(dir_ + "/fields.jsonl");
    const auto matte = testing::read_y4m(dir_ + "/matte.y4m");
    const VideoFormat fmt = *find_format("1080i59.94");
    const sim::CameraScript truth = sim::CameraScript::default_move(run.epoch_ns_);
    sim::SyntheticCamera camera(fmt);
    Image422 scratch;
    cv::Mat alpha;
    ASSERT_EQ(matte.colour, "mono");
    const auto frame_of = frame_of_fields(log);
    ASSERT_EQ(matte.y.size(), frame_of.back() + 1);
    double sum_all = 0, n_all = 0, sum_edge = 0, n_edge = 0, sum_solid = 0, n_solid = 0;
    std::size_t fields = 0;
    for (std::size_t i = 0; i < log.size(); ++i) {
        const FieldRecord& rec = log[i];
        if (!rec.video)
            continue;  // the loop reused an older field: its truth is another instant
        ++fields;
        camera.render(truth.at(MonoInstant{rec.capture_ns}), rec.parity, static_cast<std::uint64_t>(rec.field), scratch,
                      &alpha);
        const cv::Mat keyed = field_rows(matte.y[frame_of[i]], rec.parity);
        for (int r = 0; r < keyed.rows; ++r) {
            const float* a = alpha.ptr<float>(r);
            const std::uint8_t* k = keyed.ptr<std::uint8_t>(r);
            for (int c = 0; c < keyed.cols; ++c) {
                const double err = std::abs(k[c] / 255.0 - a[c]);
                sum_all += err;
                ++n_all;
                if (a[c] > 0.0f && a[c] < 1.0f) {
                    sum_edge += err;
                    ++n_edge;
                } else {
                    sum_solid += err;
                    ++n_solid;
                }
            }
        }
    }
    // About 170 on a quiet machine; a busy core elsewhere makes the loop reuse more fields (about
    // 50 with one spinning process). Thirty fields are 31 M pixels, plenty for the means below.
    ASSERT_GE(fields, 30u);
    const double mae = sum_all / n_all;
    const double mae_edge = n_edge ? sum_edge / n_edge : 0.0;
    const double mae_solid = sum_solid / n_solid;
    std::printf(
        "alpha error over %zu fields: mean %.5f, fully transparent/opaque pixels %.5f, edge pixels %.4f (%.0f)\n",
        fields, mae, mae_solid, mae_edge, n_edge);
    // The stated bounds (measured about 0.013, 0.0005 and 0.19, with margin). The screen and the
    // solid talent key almost exactly. Fractional pixels (hair fringe, the sheer scarf, soft
    // edges) carry the linear keyer's known trade-off: gain 1.2, which clears the darker corners
    // of the +-12 % unevenly lit screen, lowers every fractional alpha by the same factor.
    EXPECT_LT(mae, 0.02);
    EXPECT_LT(mae_solid, 0.002);
    EXPECT_LT(mae_edge, 0.25);
}

TEST(Studio, DaemonAgainstSimulatorMatchesGroundTruth) {
    StudioRun run;
    run.start();
    {
        SCOPED_TRACE("summary");
        daemon_ran_and_printed_its_summary(run);
    }
    if (run.result_.exit_code != 0) {
        std::filesystem::remove_all(run.dir_);
        return;
    }
    {
        SCOPED_TRACE("(c) every field delivered in order at its exact instant");
        every_field_delivered_in_order_at_its_exact_instant(run);
    }
    {
        SCOPED_TRACE("(a) the set appears where the ground-truth pose puts it");
        set_appears_where_the_ground_truth_puts_it(run);
    }
    {
        SCOPED_TRACE("(b) the keyed alpha matches the ground truth");
        keyed_alpha_matches_the_ground_truth(run);
    }
    // Half a gigabyte of video: kept only when asked for (VSET_KEEP_TEST_OUTPUT=1).
    if (std::getenv("VSET_KEEP_TEST_OUTPUT") == nullptr) {
        std::filesystem::remove_all(run.dir_);
    } else {
        std::printf("studio output kept in %s\n", run.dir_.c_str());
    }
}

}  // namespace
}  // namespace vset
