// The simulated serial FreeD head against the daemon's FreedSerialSource, over a real pty.
#include "sim/freed_serial_device.hpp"

#include <chrono>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "core/time.hpp"
#include "drivers/freed_serial.hpp"
#include "drivers/freed_udp.hpp"
#include "sim/camera_script.hpp"
#include "sim/freed_sender.hpp"
#include "tests/support/wait_until.hpp"
#include "tracking/camera.hpp"

namespace vset::sim {
namespace {

using drivers::FreedSerialSource;
using tracking::TrackingSample;

using test_support::wait_until;

drivers::FreedSerialSettings source_on(const std::string& path) {
    drivers::FreedSerialSettings s;
    s.port.path = path;
    s.lens = drivers::default_freed_lens();
    return s;
}

FreedSenderSettings sender_settings() {
    FreedSenderSettings s;
    s.noise_angle_deg = 0.1;  // values that are not on the wire grid: quantisation is visible
    s.noise_position_mm = 0.3;
    return s;
}

// Each received sample equals the ground truth of the frame sent in the same position, within
// one FreeD wire unit (1/32768 degree, 1/64 mm).
void expect_ground_truth(const FreedSender& sender, const std::vector<std::int64_t>& sent,
                         const std::vector<TrackingSample>& got) {
    ASSERT_LE(got.size(), sent.size());
    for (std::size_t i = 0; i < got.size(); ++i) {
        const drivers::freed::D1 truth = sender.sample(sent[i]).message;
        const tracking::PanTiltRoll ptr = tracking::ptr_from_orientation(got[i].pose.orientation);
        EXPECT_NEAR(tracking::rad_to_deg(ptr.pan), truth.pan_deg, 1.0 / 32768) << "sample " << i;
        EXPECT_NEAR(tracking::rad_to_deg(ptr.tilt), truth.tilt_deg, 1.0 / 32768) << "sample " << i;
        EXPECT_NEAR(tracking::rad_to_deg(ptr.roll), truth.roll_deg, 1.0 / 32768) << "sample " << i;
        EXPECT_NEAR(got[i].pose.position.x * 1e3, truth.x_mm, 1.0 / 64) << "sample " << i;
        EXPECT_NEAR(got[i].pose.position.y * 1e3, truth.y_mm, 1.0 / 64) << "sample " << i;
        EXPECT_NEAR(got[i].pose.position.z * 1e3, truth.z_mm, 1.0 / 64) << "sample " << i;
        EXPECT_EQ(got[i].zoom_raw, static_cast<double>(truth.zoom)) << "sample " << i;
    }
}

TEST(FreedSerialDevice, StreamModeDeliversTheGroundTruth) {
    FreedSender sender(CameraScript::default_move(), sender_settings());
    FreedSerialDeviceOptions o;
    o.rate = Rational{100, 1};
    FreedSerialDevice head(sender, o);
    head.start();
    FreedSerialSource src("serial", source_on(head.slave_path()));
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 20;
    })) << got.size();
    EXPECT_TRUE(head.streaming());
    EXPECT_GE(head.counters().commands, 1u);
    const auto sent = head.sent();
    ASSERT_EQ(sent.front(), 0);
    expect_ground_truth(sender, sent, got);
    EXPECT_TRUE(src.health().rejected.empty());
    src.stop();  // sends D0 stop
    ASSERT_TRUE(wait_until([&] { return !head.streaming(); }));
}

TEST(FreedSerialDevice, PollModeAnswersEachPoll) {
    FreedSender sender(CameraScript::default_move(), sender_settings());
    FreedSerialDevice head(sender, {});
    head.start();
    drivers::FreedSerialSettings s = source_on(head.slave_path());
    s.mode = drivers::FreedSerialMode::poll;
    s.poll_interval = Duration::from_ms(5.0);
    s.camera_id = 1;
    FreedSerialSource src("serial", s);
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 10;
    }));
    EXPECT_FALSE(head.streaming());
    expect_ground_truth(sender, head.sent(), got);
    EXPECT_TRUE(src.health().rejected.empty());
}

TEST(FreedSerialDevice, GarbageBetweenFramesLosesNoFrame) {
    FreedSender sender(CameraScript::default_move(), sender_settings());
    FreedSerialDeviceOptions o;
    o.rate = Rational{100, 1};
    o.garbage_bytes = 7;
    FreedSerialDevice head(sender, o);
    head.start();
    FreedSerialSource src("serial", source_on(head.slave_path()));
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 20;
    }));
    src.stop();
    src.drain(got);
    const auto sent = head.sent();
    // What arrived is, in order, exactly the frames sent (the pty loses nothing); the head may
    // have sent a few more after the source stopped reading.
    ASSERT_GE(got.size(), 20u);
    expect_ground_truth(sender, sent, got);
    const auto h = src.health();
    EXPECT_EQ(h.rejected.count("bad checksum"), 0u);
    // 7 before each frame read, plus at most one frame's worth read without its frame at stop.
    EXPECT_GE(h.rejected.at("garbage bytes"), 7u * got.size());
    EXPECT_LE(h.rejected.at("garbage bytes"), 7u * (got.size() + 1));
}

TEST(FreedSerialDevice, UnplugIsReportedWithoutBlockingTheFieldLoop) {
    FreedSender sender(CameraScript::default_move(), sender_settings());
    FreedSerialDeviceOptions o;
    o.rate = Rational{100, 1};
    FreedSerialDevice head(sender, o);
    head.start();
    FreedSerialSource src("serial", source_on(head.slave_path()));
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return !got.empty();
    }));
    head.unplug();
    EXPECT_FALSE(head.plugged());
    ASSERT_TRUE(wait_until([&] { return src.health().state == "waiting for device"; }));
    EXPECT_EQ(src.health().events.at("device lost"), 1u);
    // The field loop keeps calling drain() and health(); they return with nothing new.
    const std::size_t before = got.size();
    src.drain(got);
    src.drain(got);
    EXPECT_EQ(got.size(), before);
    src.stop();
    EXPECT_EQ(src.health().state, "stopped");
}

}  // namespace
}  // namespace vset::sim
