// The grid source against the simulated camera: the camera rendered from the ground truth shows
// the [grid] board behind the talent; the source watches the live video, measures every field
// and publishes samples stamped with each field's own capture instant.
#include "drivers/grid_source.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "core/time.hpp"
#include "core/video_format.hpp"
#include "sim/camera_script.hpp"
#include "sim/sim_camera_input.hpp"
#include "tests/support/studio_keyer.hpp"
#include "tests/support/wait_until.hpp"

namespace vset {
namespace {

using drivers::GridSource;
using drivers::GridSourceSettings;

// A camera standing still: one key, looping on itself.
sim::CameraScript still(double pan, double tilt, double x, double y, double z, double hfov) {
    sim::Keyframe k;
    k.pan_deg = pan, k.tilt_deg = tilt, k.x_m = x, k.y_m = y, k.z_m = z, k.hfov_deg = hfov;
    return sim::CameraScript({k}, 10.0);
}

using test_support::studio_keyer_matte;

// The measurement agrees with the truth within 5 sigma of the covariance the source reports (plus a
// floor), and is never wild whatever the covariance says.
void expect_within_reported_uncertainty(const tracking::TrackingSample& s, const tracking::CameraState& truth,
                                        bool hfov_estimated) {
    ASSERT_TRUE(s.covariance.has_value());
    const auto& c = *s.covariance;
    for (int i = 0; i < 6; ++i) {
        EXPECT_GT(c[static_cast<std::size_t>(7 * i)], 0.0) << i;
    }
    const double sigma_angle = std::sqrt(c[0] + c[7] + c[14]);
    const double sigma_pos = std::sqrt(c[21] + c[28] + c[35]);
    const double angle = 2.0 * std::acos(std::min(1.0, std::abs(glm::dot(s.pose.orientation, truth.pose.orientation))));
    const double pos = glm::length(s.pose.position - truth.pose.position);
    EXPECT_LT(angle, 5.0 * sigma_angle + tracking::deg_to_rad(0.005));
    EXPECT_LT(pos, 5.0 * sigma_pos + 0.002);
    EXPECT_LT(tracking::rad_to_deg(angle), 0.1);
    EXPECT_LT(pos, 0.02);
    if (hfov_estimated) {
        EXPECT_GT(s.hfov_sigma, 0.0);
        const double dfov = std::abs(s.hfov - truth.hfov);
        EXPECT_LT(dfov, 5.0 * s.hfov_sigma + tracking::deg_to_rad(0.005));
        EXPECT_LT(tracking::rad_to_deg(dfov), 0.1);
    }
}

struct Rig {
    Rig(const sim::CameraScript& script, GridSourceSettings settings = {})
        : format(*find_format("720p59.94")),
          board(std::make_shared<const tracking::GridBoard>(tracking::GridBoardSettings{})),
          input("cam", script, scene_with(board), 6),
          source("grid", settings) {
        source.attach(&input, format, board, studio_keyer_matte());
        input.start(format);
        source.start();
    }
    ~Rig() {
        source.stop();
        input.stop();
    }
    static sim::SceneSettings scene_with(std::shared_ptr<const tracking::GridBoard> b) {
        sim::SceneSettings s;
        s.grid = std::move(b);
        // The talent 1.5 m in front of the board, to the right of the views: part of the grid is
        // behind it, and the keyer's matte must keep those points out.
        s.talent_position = glm::dvec3(0.8, 5.0, 0.0);
        return s;
    }
    // Drains until `n` samples arrived (5 s deadline).
    std::vector<tracking::TrackingSample> collect(std::size_t n) {
        std::vector<tracking::TrackingSample> all;
        test_support::wait_until([&] {
            source.drain(all);
            return all.size() >= n;
        });
        return all;
    }

    VideoFormat format;
    std::shared_ptr<const tracking::GridBoard> board;
    sim::SimCameraInput input;
    GridSource source;
};

TEST(GridSourceSim, MeasuresEveryFieldAtItsCaptureInstantCloseToTheTruth) {
    // 3.5 m from the board (y = 6.5), seen obliquely (a single view of a plane tells the focal
    // length only when the plane is tilted against the image), the talent in the right of view.
    const sim::CameraScript script = still(18.0, 6.0, -1.2, 3.0, 1.5, 40.0);
    Rig rig(script);
    const auto samples = rig.collect(12);
    ASSERT_GE(samples.size(), 12u);
    const TickClock clock(rig.format.field_rate());
    const tracking::CameraState truth = script.at(MonoInstant{0});
    int measured = 0;
    for (const auto& s : samples) {
        // Exactly a field instant: the grid is synchronous with the video.
        const std::int64_t n = clock.last_tick_at_or_before(s.t.ns);
        EXPECT_EQ(clock.instant_ns(n), s.t.ns);
        EXPECT_GE(s.received.ns, s.t.ns);
        if (s.lost) {
            ADD_FAILURE() << "lost: " << s.lost;
            continue;
        }
        ++measured;
        expect_within_reported_uncertainty(s, truth, true);
    }
    EXPECT_GE(measured, 12);
    const drivers::SourceHealth h = rig.source.health();
    EXPECT_EQ(h.state, "tracking");
    EXPECT_GE(h.frames_received, 12u);
    EXPECT_GE(h.samples_accepted, 12u);
}

TEST(GridSourceSim, LookingAwayFromTheBoardPublishesLostWithTheReason) {
    // Looking up at the ceiling: no grid anywhere in the picture.
    Rig rig(still(0.0, 80.0, 0.0, 3.0, 1.5, 40.0));
    const auto samples = rig.collect(6);
    ASSERT_GE(samples.size(), 6u);
    for (const auto& s : samples) {
        ASSERT_NE(s.lost, nullptr);
        EXPECT_STREQ(s.lost, "no grid in view");
        EXPECT_FALSE(s.covariance.has_value());
    }
    const drivers::SourceHealth h = rig.source.health();
    EXPECT_EQ(h.state, "lost: no grid in view");
    EXPECT_GE(h.events.at("lost: no grid in view"), 6u);
    EXPECT_EQ(h.samples_accepted, 0u);
}

TEST(GridSourceSim, AFixedLensIsUsedNotEstimated) {
    // Nearly square on to the board, where the focal length cannot be told from the grid: with
    // the lens's own field of view the pose is as accurate as ever.
    const sim::CameraScript script = still(-3.0, 1.0, -0.5, 3.0, 1.6, 30.0);
    GridSourceSettings settings;
    settings.lens.hfov = tracking::deg_to_rad(30.0);
    Rig rig(script, settings);
    const tracking::CameraState truth = script.at(MonoInstant{0});
    const auto samples = rig.collect(4);
    ASSERT_GE(samples.size(), 4u);
    for (const auto& s : samples) {
        ASSERT_EQ(s.lost, nullptr) << s.lost;
        EXPECT_DOUBLE_EQ(s.hfov, tracking::deg_to_rad(30.0));
        EXPECT_EQ(s.hfov_sigma, 0.0);
        expect_within_reported_uncertainty(s, truth, false);
    }
}

}  // namespace
}  // namespace vset
