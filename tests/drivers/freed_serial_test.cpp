// FreedSerialSource against a pseudo-terminal driven by the test itself (byte-exact control of
// the line). The simulated head (sim/freed_serial_device) is exercised in tests/sim.
#include "drivers/freed_serial.hpp"

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include <fcntl.h>
#include <termios.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include "config/reader.hpp"
#include "core/time.hpp"
#include "drivers/freed.hpp"
#include "drivers/freed_udp.hpp"
#include "drivers/source.hpp"
#include "tests/support/source_table.hpp"
#include "tests/support/test_pty.hpp"
#include "tests/support/wait_until.hpp"
#include "tracking/camera.hpp"

namespace vset::drivers {
namespace {

using tracking::TrackingSample;

using test_support::wait_until;

// A pty pair: the source opens slave(), the test writes the head's bytes to the master.
using Pty = test_support::TestPty;

freed::D1 message(std::uint8_t camera, double pan) {
    freed::D1 m;
    m.camera = camera;
    m.pan_deg = pan;
    m.tilt_deg = -12.5;
    m.roll_deg = 0.25;
    m.x_mm = 1000.0;
    m.y_mm = -2500.5;
    m.z_mm = 1500.0;
    m.zoom = 0x8000;
    m.focus = 0x1234;
    return m;
}

double pan_of(const TrackingSample& s) {
    return tracking::rad_to_deg(tracking::ptr_from_orientation(s.pose.orientation).pan);
}

FreedSerialSettings settings_for(const std::string& path) {
    FreedSerialSettings s;
    s.port.path = path;
    s.lens = default_freed_lens();
    return s;
}

std::uint64_t rejected(const SourceHealth& h, const std::string& reason) {
    const auto it = h.rejected.find(reason);
    return it == h.rejected.end() ? 0 : it->second;
}

std::uint64_t event(const SourceHealth& h, const std::string& what) {
    const auto it = h.events.find(what);
    return it == h.events.end() ? 0 : it->second;
}

void append(std::vector<std::uint8_t>& v, std::span<const std::uint8_t> b) {
    v.insert(v.end(), b.begin(), b.end());
}

TEST(FreedD0, EncodesWithChecksum) {
    const auto start = freed_d0::encode(0xFF, freed_d0::kStart);
    EXPECT_EQ(start[0], 0xD0);
    EXPECT_EQ(start[1], 0xFF);
    EXPECT_EQ(start[2], 0x01);
    // (0x40 - (0xD0 + 0xFF + 0x01)) mod 256
    EXPECT_EQ(start[3], static_cast<std::uint8_t>(0x40 - 0xD0 - 0xFF - 0x01));
}

TEST(FreedSerialSource, StreamModeSendsStartAndDecodesFrames) {
    Pty pty;
    FreedSerialSettings s = settings_for(pty.slave());
    s.latency = Duration{5'000'000};
    FreedSerialSource src("serial", s);
    EXPECT_EQ(src.health().state, "stopped");
    const MonoInstant before = now_monotonic();
    src.start();
    EXPECT_EQ(src.health().state, "waiting for data");
    std::vector<std::uint8_t> cmds;
    ASSERT_TRUE(wait_until([&] {
        append(cmds, pty.read_all());
        return cmds.size() >= 4;
    }));
    const auto start_cmd = freed_d0::encode(0xFF, freed_d0::kStart);
    EXPECT_EQ(std::vector<std::uint8_t>(cmds.begin(), cmds.begin() + 4),
              std::vector<std::uint8_t>(start_cmd.begin(), start_cmd.end()));

    // Split writes: a frame completed across two reads is still decoded.
    const auto f0 = freed::encode_d1(message(1, 10.0));
    const auto f1 = freed::encode_d1(message(2, -20.0));
    pty.write(std::span<const std::uint8_t>(f0).first(10));
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
    pty.write(std::span<const std::uint8_t>(f0).subspan(10));
    pty.write(f1);
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 2;
    }));
    const SourceHealth h = src.health();
    EXPECT_EQ(h.state, "running");
    EXPECT_EQ(h.frames_received, 2u);
    EXPECT_EQ(h.samples_accepted, 2u);
    EXPECT_TRUE(h.rejected.empty());
    EXPECT_NEAR(pan_of(got[0]), 10.0, 1e-9);
    EXPECT_NEAR(pan_of(got[1]), -20.0, 1e-9);
    EXPECT_DOUBLE_EQ(got[0].pose.position.y, -2.5005);
    EXPECT_DOUBLE_EQ(got[0].hfov, tracking::deg_to_rad(32.5));
    for (std::size_t i = 0; i < got.size(); ++i) {
        EXPECT_EQ(got[i].sequence, i);
        EXPECT_GE(got[i].received, before);
        EXPECT_EQ((got[i].received - got[i].t).ns, 5'000'000);
    }
    src.stop();
    EXPECT_EQ(src.health().state, "stopped");
    // Stopping a stream sends D0 stop.
    const auto stop_cmd = freed_d0::encode(0xFF, freed_d0::kStop);
    const auto tail = pty.read_all();
    ASSERT_GE(tail.size(), 4u);
    EXPECT_EQ(std::vector<std::uint8_t>(tail.end() - 4, tail.end()),
              std::vector<std::uint8_t>(stop_cmd.begin(), stop_cmd.end()));
}

TEST(FreedSerialSource, GarbageIsCountedAndNoFrameIsLost) {
    Pty pty;
    FreedSerialSource src("serial", settings_for(pty.slave()));
    src.start();
    std::vector<std::uint8_t> line = {0x00, 0x55, 0xAA, 0x13};  // 4 garbage bytes
    append(line, freed::encode_d1(message(1, 1.0)));
    line.insert(line.end(), {0x01, 0x02, 0x03});  // 3
    append(line, freed::encode_d1(message(1, 2.0)));
    append(line, freed::encode_d1(message(1, 3.0)));  // back to back: no garbage
    line.insert(line.end(), {0xFE, 0xFF});            // 2
    append(line, freed::encode_d1(message(1, 4.0)));
    pty.write(line);
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 4;
    }));
    const SourceHealth h = src.health();
    EXPECT_EQ(rejected(h, "garbage bytes"), 9u);
    EXPECT_EQ(rejected(h, "bad checksum"), 0u);
    for (std::size_t i = 0; i < got.size(); ++i) {
        EXPECT_NEAR(pan_of(got[i]), static_cast<double>(i + 1), 1e-9);
    }
}

TEST(FreedSerialSource, BadChecksumIsRejectedAndAStrayD1HidesNoFrame) {
    Pty pty;
    FreedSerialSource src("serial", settings_for(pty.slave()));
    src.start();
    auto bad = freed::encode_d1(message(1, 5.0));
    bad[28] ^= 0x01;
    std::vector<std::uint8_t> line;
    append(line, bad);
    // A stray 0xD1 right before a valid frame: the candidate at the stray byte fails its checksum,
    // the scanner moves on one byte and finds the real frame.
    line.push_back(0xD1);
    append(line, freed::encode_d1(message(1, 6.0)));
    pty.write(line);
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 1 && rejected(src.health(), "bad checksum") >= 2;
    }));
    EXPECT_NEAR(pan_of(got[0]), 6.0, 1e-9);
    const SourceHealth h = src.health();
    EXPECT_EQ(h.samples_accepted, 1u);
    // The bad frame: 1 checksum failure, then its 28 remaining bytes (none 0xD1) are garbage.
    // The stray byte: 1 more checksum failure.
    EXPECT_EQ(rejected(h, "bad checksum"), 2u);
    EXPECT_EQ(rejected(h, "garbage bytes"), 28u);
}

TEST(FreedSerialSource, CameraMismatchIsRejected) {
    Pty pty;
    FreedSerialSettings s = settings_for(pty.slave());
    s.camera_id = 3;
    FreedSerialSource src("serial", s);
    src.start();
    std::vector<std::uint8_t> line;
    append(line, freed::encode_d1(message(4, 1.0)));
    append(line, freed::encode_d1(message(3, 2.0)));
    pty.write(line);
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 1 && rejected(src.health(), "camera id mismatch") == 1;
    }));
    EXPECT_NEAR(pan_of(got[0]), 2.0, 1e-9);
    // D0 addressed to the configured camera.
    const auto cmds = pty.read_all();
    ASSERT_GE(cmds.size(), 4u);
    EXPECT_EQ(cmds[1], 3);
}

TEST(FreedSerialSource, PollModeSendsPollsAndReadsAnswers) {
    Pty pty;
    FreedSerialSettings s = settings_for(pty.slave());
    s.mode = FreedSerialMode::poll;
    s.poll_interval = Duration::from_ms(10.0);
    FreedSerialSource src("serial", s);
    src.start();
    const auto poll_cmd = freed_d0::encode(0xFF, freed_d0::kPoll);
    std::vector<TrackingSample> got;
    int answered = 0;
    std::vector<std::uint8_t> input;
    ASSERT_TRUE(wait_until([&] {
        append(input, pty.read_all());
        // Answer every complete poll like a head.
        while (input.size() >= 4) {
            EXPECT_EQ(std::vector<std::uint8_t>(input.begin(), input.begin() + 4),
                      std::vector<std::uint8_t>(poll_cmd.begin(), poll_cmd.end()));
            input.erase(input.begin(), input.begin() + 4);
            pty.write(freed::encode_d1(message(1, static_cast<double>(answered++))));
        }
        src.drain(got);
        return got.size() >= 5;
    }));
    for (std::size_t i = 0; i < got.size(); ++i) {
        EXPECT_NEAR(pan_of(got[i]), static_cast<double>(i), 1e-9);
    }
}

TEST(FreedSerialSource, MissingDeviceWaitsWithoutThrowing) {
    const std::string path = "/nonexistent/vset-tty-" + std::to_string(::getpid());
    FreedSerialSource src("usb", settings_for(path));
    EXPECT_NO_THROW(src.start());
    const SourceHealth h = src.health();
    EXPECT_EQ(h.state, "waiting for device");
    EXPECT_NE(src.device_error().find(path), std::string::npos) << src.device_error();
    EXPECT_NE(src.device_error().find("No such file or directory"), std::string::npos) << src.device_error();
    std::vector<TrackingSample> got;
    src.drain(got);  // never blocks, nothing to give
    EXPECT_TRUE(got.empty());
    src.stop();
    EXPECT_EQ(src.health().state, "stopped");
}

TEST(FreedSerialSource, UnplugIsReportedAndReplugReconnects) {
    // The source opens a symlink, like /dev/serial/by-id/...; re-plugging re-points it.
    const std::filesystem::path link =
        std::filesystem::temp_directory_path() / ("vset-freed-serial-" + std::to_string(::getpid()));
    std::filesystem::remove(link);
    auto first = std::make_unique<Pty>();
    std::filesystem::create_symlink(first->slave(), link);
    FreedSerialSource src("usb", settings_for(link.string()));
    src.start();
    first->write(freed::encode_d1(message(1, 1.0)));
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 1;
    }));

    first.reset();  // unplug: the master closes, reads fail with EIO
    ASSERT_TRUE(wait_until([&] { return src.health().state == "waiting for device"; }));
    EXPECT_EQ(event(src.health(), "device lost"), 1u);
    src.drain(got);  // the field loop keeps draining without blocking
    EXPECT_EQ(got.size(), 1u);

    Pty second;
    std::filesystem::remove(link);
    std::filesystem::create_symlink(second.slave(), link);
    ASSERT_TRUE(wait_until([&] { return src.health().state == "waiting for data"; }, 5.0));
    EXPECT_EQ(event(src.health(), "reconnects"), 1u);
    EXPECT_TRUE(src.device_error().empty());
    second.write(freed::encode_d1(message(1, 2.0)));
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 2;
    }));
    EXPECT_NEAR(pan_of(got[1]), 2.0, 1e-9);
    src.stop();
    std::filesystem::remove(link);
}

TEST(FreedSerialSource, SecondOpenIsRefusedWhileHeld) {
    Pty pty;
    SerialSettings s;
    s.path = pty.slave();
    SerialPort a(s);
    try {
        SerialPort b(s);
        // Root may bypass TIOCEXCL; nothing to check then.
        EXPECT_EQ(::geteuid(), 0u);
    } catch (const DeviceError& e) {
        EXPECT_NE(std::string(e.what()).find(pty.slave()), std::string::npos) << e.what();
    }
}

using test_support::source_table;

TEST(FreedSerialConfig, DefaultsAndValues) {
    auto doc = config::Document::parse_string(
        "[[source]]\ntype = \"freed-serial\"\nname = \"a\"\n"
        "device = \"/dev/ttyUSB0\"\n",
        "test.toml");
    config::Table t = source_table(doc);
    const FreedSerialSettings s = freed_serial_settings_from(t);
    EXPECT_EQ(s.port.path, "/dev/ttyUSB0");
    EXPECT_EQ(s.port.baud, 38400);
    EXPECT_EQ(s.port.parity, Parity::odd);
    EXPECT_EQ(s.port.data_bits, 8);
    EXPECT_EQ(s.port.stop_bits, 1);
    EXPECT_EQ(s.mode, FreedSerialMode::stream);
    EXPECT_EQ(s.camera_id, freed::kAnyCamera);
    EXPECT_FALSE(s.sample_rate.has_value());

    auto doc2 = config::Document::parse_string(
        "[[source]]\ntype = \"freed-serial\"\nname = \"a\"\ndevice = \"/dev/ttyS0\"\nbaud = 115200\n"
        "parity = \"none\"\ndata_bits = 7\nstop_bits = 2\nmode = \"poll\"\npoll_interval_ms = 20\n"
        "camera_id = 2\nlatency_ms = 3\nsample_rate = \"29.97\"\n[source.lens]\nzoom = [0, 100]\n"
        "hfov_deg = [50, 10]\n",
        "test.toml");
    config::Table t2 = source_table(doc2);
    const FreedSerialSettings s2 = freed_serial_settings_from(t2);
    EXPECT_EQ(s2.port.baud, 115200);
    EXPECT_EQ(s2.port.parity, Parity::none);
    EXPECT_EQ(s2.port.data_bits, 7);
    EXPECT_EQ(s2.port.stop_bits, 2);
    EXPECT_EQ(s2.mode, FreedSerialMode::poll);
    EXPECT_EQ(s2.poll_interval.ns, 20'000'000);
    EXPECT_EQ(s2.camera_id, 2);
    EXPECT_EQ(s2.latency.ns, 3'000'000);
    ASSERT_TRUE(s2.sample_rate.has_value());
    EXPECT_DOUBLE_EQ(s2.lens.hfov_for_zoom(50), tracking::deg_to_rad(30.0));
}

void expect_config_error(const std::string& body, int line, const std::string& key) {
    auto doc = config::Document::parse_string("[[source]]\ntype = \"freed-serial\"\n" + body, "bad.toml");
    config::Table t = source_table(doc);
    try {
        (void)freed_serial_settings_from(t);
        ADD_FAILURE() << "no error for:\n" << body;
    } catch (const config::ConfigError& e) {
        EXPECT_EQ(e.file, "bad.toml");
        EXPECT_EQ(e.line, line) << e.what();
        EXPECT_EQ(e.key, key) << e.what();
    }
}

TEST(FreedSerialConfig, ErrorsAreLocated) {
    expect_config_error("name = \"x\"\n", 1, "source[0].device");
    const std::string dev = "device = \"/dev/ttyUSB0\"\n";
    expect_config_error(dev + "parity = \"mark\"\n", 4, "source[0].parity");
    expect_config_error(dev + "baud = 12345\n", 4, "source[0].baud");
    expect_config_error(dev + "baud = 300\n", 4, "source[0].baud");
    expect_config_error(dev + "baud = \"fast\"\n", 4, "source[0].baud");
    expect_config_error(dev + "data_bits = 6\n", 4, "source[0].data_bits");
    expect_config_error(dev + "stop_bits = 3\n", 4, "source[0].stop_bits");
    expect_config_error(dev + "mode = \"push\"\n", 4, "source[0].mode");
    expect_config_error(dev + "poll_interval_ms = 0\n", 4, "source[0].poll_interval_ms");
    expect_config_error(dev + "camera_id = 256\n", 4, "source[0].camera_id");
    expect_config_error(dev + "sample_rate = \"fast\"\n", 4, "source[0].sample_rate");
    expect_config_error(dev + "bogus = 1\n", 4, "source[0].bogus");
}

TEST(FreedSerialRegistry, FindsTheDriver) {
    const DriverInfo* d = find_driver("freed-serial");
    ASSERT_NE(d, nullptr);
    EXPECT_EQ(d->type, "freed-serial");
    auto doc = config::Document::parse_string(
        "[[source]]\ntype = \"freed-serial\"\nname = \"head\"\ndevice = \"/dev/ttyUSB7\"\n", "test.toml");
    config::Table t = source_table(doc);
    auto src = d->make("head", t);
    ASSERT_NE(src, nullptr);
    EXPECT_EQ(src->name(), "head");
    EXPECT_EQ(src->health().state, "stopped");  // built unstarted: nothing opened
}

}  // namespace
}  // namespace vset::drivers
