// FlockSource against a pseudo-terminal driven by the test itself (byte-exact control of the
// line), and the Flock's axes against vectors worked out by hand. The simulated Flock
// (sim/flock_device) is exercised in tests/sim.
#include "drivers/flock_source.hpp"

#include <chrono>
#include <cmath>
#include <filesystem>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <fcntl.h>
#include <termios.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include "config/reader.hpp"
#include "core/time.hpp"
#include "drivers/flock_of_birds.hpp"
#include "drivers/source.hpp"
#include "tests/support/source_table.hpp"
#include "tests/support/test_pty.hpp"
#include "tests/support/wait_until.hpp"
#include "tracking/camera.hpp"

namespace vset::drivers {
namespace {

using tracking::TrackingSample;

using test_support::wait_until;

// A pty pair: the source opens slave(), the test writes the Flock's bytes to the master.
using Pty = test_support::TestPty;

using Bytes = std::vector<std::uint8_t>;

// x 9.00439453125 in, y -18 in, z 0.00439453125 in (hand-computed, tests/drivers/flock_of_birds_test);
// azimuth 90, elevation 0, roll 0.
const Bytes kRecordA = {0x81, 0x10, 0x00, 0x60, 0x01, 0x00, 0x00, 0x20, 0x00, 0x00, 0x00, 0x00};
// x 18 in, y 0, z -18 in; azimuth 0, elevation -90 (0x00 0x60 = -16384), roll 0.
const Bytes kRecordB = {0x80, 0x20, 0x00, 0x00, 0x00, 0x60, 0x00, 0x00, 0x00, 0x60, 0x00, 0x00};
// Position 0; q = (0.5, 0.5, 0.5, 0.5) (0x00 0x20 = 16384 each).
const Bytes kQuatRecord = {0x80, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x20, 0x00, 0x20, 0x00, 0x20, 0x00, 0x20};

Bytes cat(std::initializer_list<Bytes> parts) {
    Bytes out;
    for (const auto& p : parts) {
        out.insert(out.end(), p.begin(), p.end());
    }
    return out;
}

Bytes with_address(Bytes r, std::uint8_t a) {
    r.push_back(a);
    return r;
}

std::uint64_t rejected(const SourceHealth& h, const std::string& reason) {
    const auto it = h.rejected.find(reason);
    return it == h.rejected.end() ? 0 : it->second;
}

std::uint64_t event(const SourceHealth& h, const std::string& what) {
    const auto it = h.events.find(what);
    return it == h.events.end() ? 0 : it->second;
}

FlockSettings settings_for(const std::string& path) {
    FlockSettings s;
    s.port.path = path;
    return s;
}

void expect_vec(const glm::dvec3& got, const glm::dvec3& want, double tol, const char* what) {
    EXPECT_NEAR(got.x, want.x, tol) << what;
    EXPECT_NEAR(got.y, want.y, tol) << what;
    EXPECT_NEAR(got.z, want.z, tol) << what;
}

const glm::dvec3 kRight(1, 0, 0), kForward(0, 1, 0), kUp(0, 0, 1);

// ---- Axes: the Flock's transmitter frame (X forward, Y right, Z down) into vset's (X right,
// Y forward, Z up). Expected vectors are worked out by hand.

TEST(FlockAxes, Position) {
    // 10 in forward, 5 in right, 20 in up (z = -20 down): x right 5, y forward 10, z up 20.
    expect_vec(position_from_flock(10.0, 5.0, -20.0), {0.127, 0.254, 0.508}, 1e-12, "position");
    expect_vec(position_from_flock(-36.0, 0.0, 0.0), {0.0, -0.9144, 0.0}, 1e-12, "behind");
}

TEST(FlockAxes, AzimuthTurnsRight) {
    // Azimuth 90 about Z (down): X forward turns to Y right. The camera looks along world +X and
    // its right points to -Y.
    const glm::dquat q = orientation_from_flock_angles(90.0, 0.0, 0.0);
    expect_vec(q * kForward, {1, 0, 0}, 1e-12, "forward");
    expect_vec(q * kRight, {0, -1, 0}, 1e-12, "right");
    expect_vec(q * kUp, {0, 0, 1}, 1e-12, "up");
}

TEST(FlockAxes, ElevationLooksUp) {
    // Elevation 30 about Y (right): X forward turns towards -Z (up).
    const glm::dquat q = orientation_from_flock_angles(0.0, 30.0, 0.0);
    expect_vec(q * kForward, {0, 0.8660254037844386, 0.5}, 1e-12, "forward");
    expect_vec(q * kUp, {0, -0.5, 0.8660254037844386}, 1e-12, "up");
}

TEST(FlockAxes, RollPutsTheRightSideDown) {
    // Roll 90 about X (forward): Y right turns to Z down.
    const glm::dquat q = orientation_from_flock_angles(0.0, 0.0, 90.0);
    expect_vec(q * kRight, {0, 0, -1}, 1e-12, "right");
    expect_vec(q * kUp, {1, 0, 0}, 1e-12, "up");
    expect_vec(q * kForward, {0, 1, 0}, 1e-12, "forward");
}

TEST(FlockAxes, CombinedAnglesAreZYX) {
    // R = Rz(30) Ry(20) Rx(10) in the Flock frame. By hand:
    //   forward R e_x = (ce ca, ce sa, -se) = (0.813798, 0.469846, -0.342020)
    //   right   R e_y = (sr se ca - cr sa, sr se sa + cr ca, sr ce) = (-0.440970, 0.882564, 0.163176)
    // and in vset axes (y, x, -z).
    const glm::dquat q = orientation_from_flock_angles(30.0, 20.0, 10.0);
    expect_vec(q * kForward, {0.469846, 0.813798, 0.342020}, 2e-6, "forward");
    expect_vec(q * kRight, {0.882564, -0.440970, -0.163176}, 2e-6, "right");
    // The same rotation as vset's pan 30, tilt 20, roll 10.
    const tracking::PanTiltRoll ptr = tracking::ptr_from_orientation(q);
    EXPECT_NEAR(tracking::rad_to_deg(ptr.pan), 30.0, 1e-9);
    EXPECT_NEAR(tracking::rad_to_deg(ptr.tilt), 20.0, 1e-9);
    EXPECT_NEAR(tracking::rad_to_deg(ptr.roll), 10.0, 1e-9);
}

TEST(FlockAxes, QuaternionSingleAxes) {
    const double c45 = std::sqrt(0.5);
    // 90 degrees about the Flock's Z (down) = azimuth 90.
    expect_vec(orientation_from_flock_quaternion(c45, 0, 0, c45, QuaternionSense::sensor_to_transmitter) * kForward,
               {1, 0, 0}, 1e-12, "azimuth");
    // 30 degrees about Y = elevation 30: (cos 15, 0, sin 15, 0).
    const double c15 = std::cos(tracking::deg_to_rad(15.0));
    const double s15 = std::sin(tracking::deg_to_rad(15.0));
    expect_vec(orientation_from_flock_quaternion(c15, 0, s15, 0, QuaternionSense::sensor_to_transmitter) * kForward,
               {0, 0.8660254037844386, 0.5}, 1e-12, "elevation");
    // 90 degrees about X = roll 90.
    expect_vec(orientation_from_flock_quaternion(c45, c45, 0, 0, QuaternionSense::sensor_to_transmitter) * kRight,
               {0, 0, -1}, 1e-12, "roll");
    // The other sense is the inverse rotation: azimuth -90.
    expect_vec(orientation_from_flock_quaternion(c45, 0, 0, c45, QuaternionSense::transmitter_to_sensor) * kForward,
               {-1, 0, 0}, 1e-12, "inverse sense");
}

TEST(FlockAxes, QuaternionAndAnglesRecordsAgree) {
    // The textbook Z-Y-X (yaw, pitch, roll) quaternion of azimuth 30, elevation 20, roll 10.
    const double h = tracking::deg_to_rad(0.5);
    const double cy = std::cos(30 * h), sy = std::sin(30 * h);
    const double cp = std::cos(20 * h), sp = std::sin(20 * h);
    const double cr = std::cos(10 * h), sr = std::sin(10 * h);
    flock::Record quat;
    quat.format = flock::RecordFormat::position_quaternion;
    quat.qw = cr * cp * cy + sr * sp * sy;
    quat.qx = sr * cp * cy - cr * sp * sy;
    quat.qy = cr * sp * cy + sr * cp * sy;
    quat.qz = cr * cp * sy - sr * sp * cy;
    quat.x_in = 1.0;
    flock::Record angles;
    angles.azimuth_deg = 30.0;
    angles.elevation_deg = 20.0;
    angles.roll_deg = 10.0;
    angles.x_in = 1.0;
    const tracking::Pose a = pose_from_record(quat, QuaternionSense::sensor_to_transmitter);
    const tracking::Pose b = pose_from_record(angles, QuaternionSense::sensor_to_transmitter);
    EXPECT_NEAR(std::abs(glm::dot(a.orientation, b.orientation)), 1.0, 1e-12);
    expect_vec(a.position, {0.0, 0.0254, 0.0}, 1e-12, "position");
}

// ---- The source on a pty.

TEST(FlockSource, StreamSetupDecodesAndStops) {
    Pty pty;
    FlockSettings s = settings_for(pty.slave());
    s.timing.latency = Duration{4'000'000};
    FlockSource src("bird", s);
    EXPECT_EQ(src.health().state, "stopped");
    src.start();
    Bytes cmds;
    ASSERT_TRUE(wait_until([&] {
        const Bytes b = pty.read_all();
        cmds.insert(cmds.end(), b.begin(), b.end());
        return cmds.size() >= 5;
    }));
    // 'Y' (POSITION/ANGLES), 'P' 35 0 (group mode off), '@' (stream).
    EXPECT_EQ(cmds, (Bytes{0x59, 0x50, 35, 0, 0x40}));
    // A record split across two writes.
    pty.write(std::span<const std::uint8_t>(kRecordA).first(5));
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
    pty.write(cat({Bytes(kRecordA.begin() + 5, kRecordA.end()), kRecordB}));
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 2;
    }));
    const SourceHealth h = src.health();
    EXPECT_EQ(h.state, "running");
    EXPECT_EQ(h.frames_received, 2u);
    EXPECT_TRUE(h.rejected.empty());
    // A: x 9.00439453125 in forward, y -18 in (left), z 0.00439453125 in down.
    expect_vec(got[0].pose.position, {-18.0 * 0.0254, 9.00439453125 * 0.0254, -0.00439453125 * 0.0254}, 1e-12, "A");
    expect_vec(got[0].pose.orientation * kForward, {1, 0, 0}, 1e-12, "A azimuth 90");
    // B: 18 in forward, 18 in up; elevation -90 looks straight down.
    expect_vec(got[1].pose.position, {0.0, 0.4572, 0.4572}, 1e-12, "B");
    expect_vec(got[1].pose.orientation * kForward, {0, 0, -1}, 1e-12, "B elevation -90");
    EXPECT_EQ(got[0].hfov, 0.0);  // a magnetic tracker knows no lens
    for (std::size_t i = 0; i < got.size(); ++i) {
        EXPECT_EQ(got[i].sequence, i);
        EXPECT_EQ((got[i].received - got[i].t).ns, 4'000'000);
    }
    src.stop();
    EXPECT_EQ(src.health().state, "stopped");
    const Bytes tail = pty.read_all();
    ASSERT_FALSE(tail.empty());
    EXPECT_EQ(tail.back(), 0x42);  // 'B' ends the stream
}

TEST(FlockSource, MountPutsTheTransmitterInTheStudio) {
    Pty pty;
    FlockSettings s = settings_for(pty.slave());
    s.mount.base.position = glm::dvec3(1.0, 2.0, 3.0);
    s.mount.base.orientation = tracking::orientation_from_ptr({tracking::deg_to_rad(90.0), 0.0, 0.0});
    FlockSource src("bird", s);
    src.start();
    pty.write(kRecordB);  // 18 in forward and up of the transmitter, looking down
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 1;
    }));
    // The transmitter faces world +X (pan 90): its forward 0.4572 m is world +X.
    expect_vec(got[0].pose.position, {1.4572, 2.0, 3.4572}, 1e-12, "position");
    expect_vec(got[0].pose.orientation * kForward, {0, 0, -1}, 1e-12, "looking down");
}

TEST(FlockSource, TruncatedRecordAndPhasingErrorLoseOnlyThemselves) {
    Pty pty;
    FlockSource src("bird", settings_for(pty.slave()));
    src.start();
    Bytes stray = kRecordA;
    stray[5] |= 0x80;  // a high bit in the middle of a record
    // cut (7) | A | stray: cut at 5, then 7 bytes cut by B | B
    pty.write(cat({Bytes(kRecordB.begin(), kRecordB.begin() + 7), kRecordA, stray, kRecordB}));
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 2 && rejected(src.health(), "phasing errors") == 3;
    }));
    expect_vec(got[0].pose.orientation * kForward, {1, 0, 0}, 1e-12, "A");
    expect_vec(got[1].pose.orientation * kForward, {0, 0, -1}, 1e-12, "B");
    const SourceHealth h = src.health();
    EXPECT_EQ(rejected(h, "phasing errors"), 3u);
    EXPECT_EQ(rejected(h, "discarded bytes"), 7u + 5u + 7u);
    EXPECT_EQ(h.frames_received, 2u);
}

TEST(FlockSource, GarbageAndALostPhasingBitAreDiscarded) {
    Pty pty;
    FlockSource src("bird", settings_for(pty.slave()));
    src.start();
    Bytes lost = kRecordB;
    lost[0] &= 0x7F;
    pty.write(cat({{0x01, 0x02, 0x7F}, kRecordA, lost, kRecordB, {0x11}}));
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 2 && rejected(src.health(), "discarded bytes") == 16;
    }));
    const SourceHealth h = src.health();
    EXPECT_EQ(rejected(h, "discarded bytes"), 3u + 12u + 1u);
    EXPECT_EQ(rejected(h, "phasing errors"), 0u);
    expect_vec(got[1].pose.orientation * kForward, {0, 0, -1}, 1e-12, "B");
}

TEST(FlockSource, GroupModePicksTheCameraBird) {
    Pty pty;
    FlockSettings s = settings_for(pty.slave());
    s.format = flock::RecordFormat::position_quaternion;
    s.birds = {1, 2, 3};
    s.camera_bird = 2;
    FlockSource src("bird", s);
    src.start();
    Bytes cmds;
    ASSERT_TRUE(wait_until([&] {
        const Bytes b = pty.read_all();
        cmds.insert(cmds.end(), b.begin(), b.end());
        return cmds.size() >= 10;
    }));
    // Each bird: 0xF0 + address, ']'; then 'P' 35 1 (group mode on); then '@'.
    EXPECT_EQ(cmds, (Bytes{0xF1, 0x5D, 0xF2, 0x5D, 0xF3, 0x5D, 0x50, 35, 1, 0x40}));
    Bytes other = kQuatRecord;
    other[1] = 0x20;  // bird 1 sits 18 in forward
    pty.write(cat({with_address(other, 1), with_address(kQuatRecord, 2), with_address(other, 3), with_address(other, 9),
                   with_address(kQuatRecord, 0)}));
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 1 && rejected(src.health(), "wrong address") == 2;
    }));
    const SourceHealth h = src.health();
    EXPECT_EQ(event(h, "other birds"), 2u);
    EXPECT_EQ(rejected(h, "wrong address"), 2u);
    EXPECT_EQ(h.frames_received, 5u);
    EXPECT_EQ(h.samples_accepted, 1u);
    expect_vec(got[0].pose.position, {0, 0, 0}, 1e-12, "bird 2");
    // q = (0.5, 0.5, 0.5, 0.5): 120 degrees about (1, 1, 1)/sqrt 3 in the Flock frame, which maps
    // X forward to Y right: the camera looks along vset +X.
    expect_vec(got[0].pose.orientation * kForward, {1, 0, 0}, 1e-12, "bird 2 orientation");
    src.stop();
}

TEST(FlockSource, GroupModeRecordOfTheWrongSizeIsAPhasingError) {
    // A Flock left in single-bird mode while the source expects group mode: 12-byte records in a
    // 13-byte frame; every record is cut short by the next one's phasing bit.
    Pty pty;
    FlockSettings s = settings_for(pty.slave());
    s.birds = {1};
    s.camera_bird = 1;
    FlockSource src("bird", s);
    src.start();
    pty.write(cat({kRecordA, kRecordA, kRecordA}));
    ASSERT_TRUE(wait_until([&] { return rejected(src.health(), "phasing errors") == 2; }));
    EXPECT_EQ(src.health().samples_accepted, 0u);
}

TEST(FlockSource, BadQuaternionIsRejected) {
    Pty pty;
    FlockSettings s = settings_for(pty.slave());
    s.format = flock::RecordFormat::position_quaternion;
    FlockSource src("bird", s);
    src.start();
    Bytes bad = kQuatRecord;
    bad[13] = 0x00;  // q = (0.5, 0.5, 0.5, 0): |q| = 0.866
    pty.write(cat({bad, kQuatRecord}));
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 1 && rejected(src.health(), "bad quaternion") == 1;
    }));
    EXPECT_EQ(src.health().frames_received, 2u);
}

TEST(FlockSource, PollModeSendsPointsAndReadsAnswers) {
    Pty pty;
    FlockSettings s = settings_for(pty.slave());
    s.mode = FlockMode::poll;
    s.poll_interval = Duration::from_ms(5.0);
    FlockSource src("bird", s);
    src.start();
    Bytes input;
    ASSERT_TRUE(wait_until([&] {
        const Bytes b = pty.read_all();
        input.insert(input.end(), b.begin(), b.end());
        return input.size() >= 4;
    }));
    EXPECT_EQ(Bytes(input.begin(), input.begin() + 4), (Bytes{0x59, 0x50, 35, 0}));  // no '@'
    input.erase(input.begin(), input.begin() + 4);
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        const Bytes b = pty.read_all();
        input.insert(input.end(), b.begin(), b.end());
        for (const std::uint8_t c : input) {
            EXPECT_EQ(c, 0x42);  // only 'B' while data flows
            pty.write(got.size() % 2 == 0 ? kRecordA : kRecordB);
        }
        input.clear();
        src.drain(got);
        return got.size() >= 6;
    }));
    EXPECT_TRUE(src.health().rejected.empty());
}

TEST(FlockSource, SilentDeviceIsReconfigured) {
    Pty pty;
    FlockSettings s = settings_for(pty.slave());
    s.reconfigure_after = Duration::from_ms(100.0);
    FlockSource src("bird", s);
    src.start();
    const Bytes setup = flock_setup_commands(s);
    Bytes cmds;
    ASSERT_TRUE(wait_until([&] {
        const Bytes b = pty.read_all();
        cmds.insert(cmds.end(), b.begin(), b.end());
        return cmds.size() >= 3 * setup.size();
    }));
    // Nothing but whole copies of the setup.
    for (std::size_t i = 0; i + setup.size() <= cmds.size(); i += setup.size()) {
        EXPECT_EQ(Bytes(cmds.begin() + static_cast<std::ptrdiff_t>(i),
                        cmds.begin() + static_cast<std::ptrdiff_t>(i + setup.size())),
                  setup);
    }
    EXPECT_GE(event(src.health(), "reconfigured"), 2u);
    pty.write(kRecordA);  // and data is still taken
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 1;
    }));
}

TEST(FlockSource, RecordCutOffByUnplugIsCountedAndReplugReconnects) {
    const std::filesystem::path link =
        std::filesystem::temp_directory_path() / ("vset-flock-source-" + std::to_string(::getpid()));
    std::filesystem::remove(link);
    auto first = std::make_unique<Pty>();
    std::filesystem::create_symlink(first->slave(), link);
    FlockSource src("bird", settings_for(link.string()));
    src.start();
    first->write(cat({kRecordA, Bytes(kRecordB.begin(), kRecordB.begin() + 6)}));
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 1;
    }));
    first.reset();  // unplug mid-record
    ASSERT_TRUE(wait_until([&] { return src.health().state == "waiting for device"; }));
    EXPECT_EQ(event(src.health(), "device lost"), 1u);

    Pty second;
    std::filesystem::remove(link);
    std::filesystem::create_symlink(second.slave(), link);
    ASSERT_TRUE(wait_until([&] { return event(src.health(), "reconnects") == 1; }));
    EXPECT_EQ(rejected(src.health(), "truncated records"), 1u);
    // The setup is sent again on the new device.
    Bytes cmds;
    ASSERT_TRUE(wait_until([&] {
        const Bytes b = second.read_all();
        cmds.insert(cmds.end(), b.begin(), b.end());
        return cmds.size() >= 5;
    }));
    EXPECT_EQ(Bytes(cmds.begin(), cmds.begin() + 5), (Bytes{0x59, 0x50, 35, 0, 0x40}));
    second.write(kRecordB);
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 2;
    }));
    EXPECT_EQ(rejected(src.health(), "phasing errors"), 0u);
    src.stop();
    std::filesystem::remove(link);
}

TEST(FlockSource, MissingDeviceWaitsWithoutThrowing) {
    const std::string path = "/nonexistent/vset-flock-" + std::to_string(::getpid());
    FlockSource src("bird", settings_for(path));
    EXPECT_NO_THROW(src.start());
    EXPECT_EQ(src.health().state, "waiting for device");
    EXPECT_NE(src.device_error().find(path), std::string::npos) << src.device_error();
    std::vector<TrackingSample> got;
    src.drain(got);
    EXPECT_TRUE(got.empty());
    src.stop();
    EXPECT_EQ(src.health().state, "stopped");
}

// ---- Config.

using test_support::source_table;

TEST(FlockConfig, DefaultsAndValues) {
    auto doc = config::Document::parse_string(
        "[[source]]\ntype = \"flock-of-birds\"\nname = \"a\"\ndevice = \"/dev/ttyUSB0\"\n", "test.toml");
    config::Table t = source_table(doc);
    const FlockSettings s = flock_settings_from(t);
    EXPECT_EQ(s.port.path, "/dev/ttyUSB0");
    EXPECT_EQ(s.port.baud, 38400);
    EXPECT_EQ(s.port.parity, Parity::none);
    EXPECT_EQ(s.port.data_bits, 8);
    EXPECT_EQ(s.port.stop_bits, 1);
    EXPECT_EQ(s.mode, FlockMode::stream);
    EXPECT_EQ(s.format, flock::RecordFormat::position_angles);
    EXPECT_EQ(s.scale, flock::PositionScale::standard);
    EXPECT_EQ(s.quaternion_sense, QuaternionSense::sensor_to_transmitter);
    EXPECT_FALSE(s.group_mode());
    EXPECT_EQ(s.record_bytes(), 12u);
    EXPECT_EQ(s.reconfigure_after.ns, 1'000'000'000);
    EXPECT_TRUE(s.mount.is_identity());

    auto doc2 = config::Document::parse_string(
        "[[source]]\ntype = \"flock-of-birds\"\nname = \"a\"\ndevice = \"/dev/ttyS0\"\nbaud = 115200\n"
        "stop_bits = 2\nmode = \"poll\"\npoll_interval_ms = 20\nrecord = \"position-quaternion\"\n"
        "quaternion_sense = \"transmitter-to-sensor\"\nscaling = \"extended\"\nbirds = [1, 2, 3]\n"
        "camera_bird = 3\nreconfigure_after_ms = 500\nlatency_ms = 12\nsample_rate = \"1033/10\"\n"
        "[source.mount]\nposition = [0.5, 1.0, 2.5]\n",
        "test.toml");
    config::Table t2 = source_table(doc2);
    const FlockSettings s2 = flock_settings_from(t2);
    EXPECT_EQ(s2.port.baud, 115200);
    EXPECT_EQ(s2.port.stop_bits, 2);
    EXPECT_EQ(s2.mode, FlockMode::poll);
    EXPECT_EQ(s2.poll_interval.ns, 20'000'000);
    EXPECT_EQ(s2.format, flock::RecordFormat::position_quaternion);
    EXPECT_EQ(s2.quaternion_sense, QuaternionSense::transmitter_to_sensor);
    EXPECT_EQ(s2.scale, flock::PositionScale::extended);
    EXPECT_EQ(s2.birds, (std::vector<std::uint8_t>{1, 2, 3}));
    EXPECT_EQ(s2.camera_bird, 3);
    EXPECT_EQ(s2.record_bytes(), 15u);
    EXPECT_EQ(s2.reconfigure_after.ns, 500'000'000);
    EXPECT_EQ(s2.timing.latency.ns, 12'000'000);
    ASSERT_TRUE(s2.timing.sample_rate.has_value());
    EXPECT_EQ(*s2.timing.sample_rate, Rational::make(1033, 10));
    EXPECT_DOUBLE_EQ(s2.mount.base.position.z, 2.5);
    EXPECT_EQ(flock_setup_commands(s2), (Bytes{0xF1, 0x5D, 0xF2, 0x5D, 0xF3, 0x5D, 0x50, 35, 1}));
}

void expect_config_error(const std::string& body, int line, const std::string& key) {
    auto doc = config::Document::parse_string("[[source]]\ntype = \"flock-of-birds\"\n" + body, "bad.toml");
    config::Table t = source_table(doc);
    try {
        (void)flock_settings_from(t);
        ADD_FAILURE() << "no error for:\n" << body;
    } catch (const config::ConfigError& e) {
        EXPECT_EQ(e.file, "bad.toml");
        EXPECT_EQ(e.line, line) << e.what();
        EXPECT_EQ(e.key, key) << e.what();
    }
}

TEST(FlockConfig, ErrorsAreLocated) {
    expect_config_error("name = \"x\"\n", 1, "source[0].device");
    const std::string dev = "device = \"/dev/ttyUSB0\"\n";
    expect_config_error(dev + "baud = 12345\n", 4, "source[0].baud");
    expect_config_error(dev + "mode = \"push\"\n", 4, "source[0].mode");
    expect_config_error(dev + "poll_interval_ms = 0\n", 4, "source[0].poll_interval_ms");
    expect_config_error(dev + "record = \"matrix\"\n", 4, "source[0].record");
    expect_config_error(dev + "scaling = \"72\"\n", 4, "source[0].scaling");
    expect_config_error(dev + "quaternion_sense = \"both\"\n", 4, "source[0].quaternion_sense");
    expect_config_error(dev + "birds = [1, 15]\ncamera_bird = 1\n", 4, "source[0].birds");
    expect_config_error(dev + "birds = [0]\ncamera_bird = 1\n", 4, "source[0].birds");
    expect_config_error(dev + "birds = [1.5]\ncamera_bird = 1\n", 4, "source[0].birds");
    expect_config_error(dev + "birds = [2, 2]\ncamera_bird = 2\n", 4, "source[0].birds");
    expect_config_error(dev + "birds = [1, 2]\n", 1, "source[0].camera_bird");  // required: at the table
    expect_config_error(dev + "birds = [1, 2]\ncamera_bird = 3\n", 5, "source[0].camera_bird");
    expect_config_error(dev + "camera_bird = 1\n", 4, "source[0].camera_bird");  // no group mode
    expect_config_error(dev + "reconfigure_after_ms = 50\n", 4, "source[0].reconfigure_after_ms");
    expect_config_error(dev + "sample_rate = \"fast\"\n", 4, "source[0].sample_rate");
    expect_config_error(dev + "bogus = 1\n", 4, "source[0].bogus");
    expect_config_error(dev + "[source.mount]\nbogus = 1\n", 5, "source[0].mount.bogus");
}

TEST(FlockRegistry, FindsTheDriver) {
    const DriverInfo* d = find_driver("flock-of-birds");
    ASSERT_NE(d, nullptr);
    auto doc = config::Document::parse_string(
        "[[source]]\ntype = \"flock-of-birds\"\nname = \"bird\"\ndevice = \"/dev/ttyUSB7\"\n", "test.toml");
    config::Table t = source_table(doc);
    auto src = d->make("bird", t);
    ASSERT_NE(src, nullptr);
    EXPECT_EQ(src->name(), "bird");
    EXPECT_EQ(src->health().state, "stopped");  // built unstarted: nothing opened
}

}  // namespace
}  // namespace vset::drivers
