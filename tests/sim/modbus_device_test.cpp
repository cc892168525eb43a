// The simulated Modbus head against the daemon's ModbusSource (TCP on loopback, RTU on a real
// pty): samples equal the ground truth within the encoder quantisation plus the camera's motion
// during the round trip; faults are counted and recovered from. mbpoll, an independent Modbus
// client, reads the simulated registers and must see what the map encodes (hand-computed here).
#include "sim/modbus_device.hpp"

#include <unistd.h>

#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "config/reader.hpp"
#include "core/time.hpp"
#include "drivers/modbus_map.hpp"
#include "drivers/modbus_source.hpp"
#include "sim/camera_script.hpp"
#include "sim/sim_device.hpp"
#include "tests/support/wait_until.hpp"
#include "tracking/camera.hpp"

namespace vset::sim {
namespace {

using drivers::ModbusSource;
using tracking::TrackingSample;
namespace mb = drivers::modbus;

using test_support::wait_until;

std::uint64_t count_of(const std::map<std::string, std::uint64_t>& m, const std::string& k) {
    const auto it = m.find(k);
    return it == m.end() ? 0 : it->second;
}

// One register map for both ends, written under [source.<axis>] or [sim.modbus.<axis>]:
//   pan    holding 0..1  32-bit signed high-first, 2^20 counts per turn
//   tilt   holding 2     16-bit signed, 36000 counts per turn (0.01 degree)
//   zoom   holding 3     16-bit unsigned raw counts
//   roll   holding 4     16-bit signed, 36000 counts per turn
//   height input 0..1    32-bit signed low-first, 100000 counts per metre
//   y      input 2..3    32-bit signed high-first, 10000 counts per metre (a track dolly)
std::string map_toml(const std::string& prefix) {
    const auto t = [&prefix](const char* axis) { return "[" + prefix + "." + axis + "]\n"; };
    return t("pan") + "address = 0\nbits = 32\nsigned = true\ncounts_per_rev = 1048576\n" + t("tilt") +
           "address = 2\nsigned = true\ncounts_per_rev = 36000\n" + t("zoom") + "address = 3\n" + t("roll") +
           "address = 4\nsigned = true\ncounts_per_rev = 36000\n" + t("height") +
           "address = 0\nfunction = \"input\"\nbits = 32\nword_order = \"low-first\"\nsigned = true\n"
           "counts_per_metre = 100000\n" +
           t("y") + "address = 2\nfunction = \"input\"\nbits = 32\nsigned = true\ncounts_per_metre = 10000\n";
}

ModbusDeviceSettings device_settings(const std::string& keys) {
    auto doc = config::Document::parse_string("[[sim.modbus]]\n" + keys + map_toml("sim.modbus"), "sim.toml");
    config::Table t = doc->root().table("sim")->tables("modbus").at(0);
    return modbus_device_settings_from(t);
}

drivers::ModbusSettings source_settings(const std::string& keys) {
    auto doc = config::Document::parse_string("[[source]]\n" + keys + map_toml("source"), "src.toml");
    config::Table t = doc->root().tables("source").at(0);
    return t.has("host") ? drivers::modbus_tcp_settings_from(t) : drivers::modbus_rtu_settings_from(t);
}

// A generous response timeout unless a test wants timeouts (a loaded machine must not time out).
drivers::ModbusSettings tcp_source(std::uint16_t port, const std::string& extra = "", int timeout_ms = 500) {
    return source_settings("type = \"modbus-tcp\"\nhost = \"127.0.0.1\"\nport = " + std::to_string(port) +
                           "\npoll_rate_hz = 200\nresponse_timeout_ms = " + std::to_string(timeout_ms) + "\n" + extra);
}

drivers::ModbusSettings rtu_source(const std::string& device, const std::string& extra = "", int timeout_ms = 500) {
    return source_settings("type = \"modbus-rtu\"\ndevice = \"" + device +
                           "\"\npoll_rate_hz = 200\nresponse_timeout_ms = " + std::to_string(timeout_ms) + "\n" +
                           extra);
}

double wrap180(double d) {
    d = std::fmod(d, 360.0);
    if (d > 180.0) {
        d -= 360.0;
    } else if (d <= -180.0) {
        d += 360.0;
    }
    return d;
}

// Each sample against the script at its own instant. The device read its encoders somewhere in
// the round trip [t - h, t + h] (h = received - t - latency: half the round trip), so the error
// bound per channel is half a count plus the channel's largest rate near t times h (x 1.5 for
// the rate changing within h, which is sub-millisecond here). `extra_s` widens h for a device
// that refreshes its registers on a grid.
void expect_ground_truth(const CameraScript& script, const std::vector<TrackingSample>& got, Duration latency,
                         double extra_s = 0.0) {
    ASSERT_FALSE(got.empty());
    const tracking::LensTable lens = ModbusDeviceSettings::default_lens();
    double worst_pan = 0.0;
    for (std::size_t i = 0; i < got.size(); ++i) {
        const TrackingSample& s = got[i];
        const double h = (s.received - s.t - latency).seconds() + extra_s;
        ASSERT_GE(h, 0.0);
        const Keyframe truth = script.sample_at(s.t);
        const Duration dh = Duration::from_seconds(h);
        KeyframeRate r{};
        for (const MonoInstant at : {s.t - dh, s.t, s.t + dh}) {
            const KeyframeRate q = script.rate_at(at);
            r.pan_deg = std::max(r.pan_deg, std::abs(q.pan_deg));
            r.tilt_deg = std::max(r.tilt_deg, std::abs(q.tilt_deg));
            r.roll_deg = std::max(r.roll_deg, std::abs(q.roll_deg));
            r.y_m = std::max(r.y_m, std::abs(q.y_m));
            r.z_m = std::max(r.z_m, std::abs(q.z_m));
            r.hfov_deg = std::max(r.hfov_deg, std::abs(q.hfov_deg));
        }
        const double k = 1.5 * h;
        const tracking::PanTiltRoll a = tracking::ptr_from_orientation(s.pose.orientation);
        const double pan_err = std::abs(wrap180(tracking::rad_to_deg(a.pan) - truth.pan_deg));
        worst_pan = std::max(worst_pan, pan_err);
        EXPECT_LE(pan_err, 0.5 * 360.0 / 1048576 + r.pan_deg * k + 1e-9) << "sample " << i;
        EXPECT_NEAR(tracking::rad_to_deg(a.tilt), truth.tilt_deg, 0.005 + r.tilt_deg * k + 1e-9) << "sample " << i;
        EXPECT_NEAR(tracking::rad_to_deg(a.roll), truth.roll_deg, 0.005 + r.roll_deg * k + 1e-9) << "sample " << i;
        EXPECT_NEAR(s.pose.position.z, truth.z_m, 0.5 / 100000 + r.z_m * k + 1e-12) << "sample " << i;
        EXPECT_NEAR(s.pose.position.y, truth.y_m, 0.5 / 10000 + r.y_m * k + 1e-12) << "sample " << i;
        EXPECT_EQ(s.pose.position.x, 0.0);
        // Zoom: the generic lens has 65536 / 55 counts per degree of field of view.
        const double zoom = lens.zoom_for_hfov(tracking::deg_to_rad(truth.hfov_deg));
        EXPECT_NEAR(s.zoom_raw, zoom, 0.5 + 65536.0 / 55.0 * r.hfov_deg * k + 1e-9) << "sample " << i;
        EXPECT_NEAR(tracking::rad_to_deg(s.hfov), truth.hfov_deg, 0.5 * 55.0 / 65536 + r.hfov_deg * k + 1e-9)
            << "sample " << i;
    }
    ::testing::Test::RecordProperty("worst_pan_error_deg", std::to_string(worst_pan));
}

std::vector<TrackingSample> collect(ModbusSource& src, std::size_t n) {
    std::vector<TrackingSample> got;
    EXPECT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= n;
    })) << got.size()
        << " samples; " << src.device_error();
    return got;
}

TEST(ModbusDevice, TcpRoundTripEqualsGroundTruth) {
    const CameraScript script = CameraScript::default_move();
    ModbusDevice dev(script, device_settings("port = 0\n"));
    dev.start();
    ASSERT_NE(dev.port(), 0);
    ModbusSource src("head", tcp_source(dev.port()));
    src.start();
    const auto got = collect(src, 100);
    src.stop();
    expect_ground_truth(script, got, Duration{0});
    const drivers::SourceHealth h = src.health();
    EXPECT_TRUE(h.rejected.empty());
    const ModbusDeviceCounters c = dev.counters();
    EXPECT_GE(c.answers, 2 * got.size());  // two blocks a poll
    EXPECT_EQ(c.exceptions, 0u);
    EXPECT_EQ(c.saturated, 0u);
    EXPECT_EQ(c.connections, 1u);
    EXPECT_NE(dev.describe().find("Modbus TCP"), std::string::npos);
    EXPECT_NE(dev.summary().find("answered"), std::string::npos);
    dev.stop();
}

TEST(ModbusDevice, RtuRoundTripEqualsGroundTruth) {
    const CameraScript script = CameraScript::default_move();
    ModbusDevice dev(script, device_settings("transport = \"rtu\"\n"));
    dev.start();
    ASSERT_FALSE(dev.slave_path().empty());
    ModbusSource src("head", rtu_source(dev.slave_path()));
    src.start();
    const auto got = collect(src, 100);
    src.stop();
    expect_ground_truth(script, got, Duration{0});
    EXPECT_TRUE(src.health().rejected.empty());
    EXPECT_EQ(dev.counters().bad_input, 0u);
    dev.stop();
}

TEST(ModbusDevice, UpdateGridAndLatencyAreCompensatedByTheSourceLatency) {
    // The device refreshes its registers every 10 ms and they lag the camera by 20 ms: on
    // average the registers show the camera 25 ms ago, which is what the source's latency_ms
    // takes off; the remaining error is at most half an update period either way.
    const CameraScript script = CameraScript::default_move();
    ModbusDevice dev(script, device_settings("port = 0\nupdate_rate_hz = 100\nlatency_ms = 20\n"));
    dev.start();
    ModbusSource src("head", tcp_source(dev.port(), "latency_ms = 25\n"));
    src.start();
    const auto got = collect(src, 100);
    src.stop();
    expect_ground_truth(script, got, Duration::from_ms(25.0), 0.005);
}

TEST(ModbusDevice, ReadingIsAPureFunctionOfSeedAndTick) {
    const CameraScript script = CameraScript::default_move();
    ModbusDevice a(script, device_settings("port = 0\nnoise_angle_deg = 0.1\nnoise_position_mm = 1\nseed = 7\n"));
    ModbusDevice b(script, device_settings("port = 0\nnoise_angle_deg = 0.1\nnoise_position_mm = 1\nseed = 7\n"));
    ModbusDevice c(script, device_settings("port = 0\nnoise_angle_deg = 0.1\nnoise_position_mm = 1\nseed = 8\n"));
    ModbusDevice quiet(script, device_settings("port = 0\n"));
    const MonoInstant t{123'456'789'000};
    for (std::int64_t n = 0; n < 20; ++n) {
        const auto ra = a.reading(t, n);
        const auto rb = b.reading(t, n);
        const auto rc = c.reading(t, n);
        const auto rq = quiet.reading(t, n);
        EXPECT_EQ(ra.described, t);
        for (const mb::Axis ax : {mb::Axis::pan, mb::Axis::tilt, mb::Axis::height, mb::Axis::y}) {
            EXPECT_EQ(ra.values.get(ax), rb.values.get(ax));
            EXPECT_NE(ra.values.get(ax), rc.values.get(ax));
            EXPECT_NE(ra.values.get(ax), rq.values.get(ax));
        }
        EXPECT_EQ(rq.values.get(mb::Axis::pan), script.sample_at(t).pan_deg);
        EXPECT_EQ(rq.values.get(mb::Axis::height), script.sample_at(t).z_m);
    }
    // On an update grid the registers describe the last tick, whatever the request.
    ModbusDevice grid(script, device_settings("port = 0\nupdate_rate_hz = 100\nlatency_ms = 20\n"));
    const auto r = grid.reading(MonoInstant{1'000'037'000'000}, 5);
    EXPECT_EQ(r.described.ns, 1'000'010'000'000);  // 1000.037 s - 20 ms, down to the 10 ms grid
}

TEST(ModbusDevice, TcpFaultsAreCountedAndRecovered) {
    const CameraScript script = CameraScript::default_move();
    ModbusDevice dev(script, device_settings("port = 0\n"));
    dev.start();
    ModbusSource src("head", tcp_source(dev.port(), "", 50));
    src.start();
    std::vector<TrackingSample> got = collect(src, 5);
    const auto fresh = [&] {
        got.clear();
        return wait_until([&] {
            src.drain(got);
            return got.size() >= 3;
        });
    };

    // Silence: timeouts, and after a few a reconnect (a dead peer looks the same).
    dev.set_silent(true);
    ASSERT_TRUE(wait_until([&] { return count_of(src.health().events, "reconnects") >= 1; }));
    EXPECT_GE(count_of(src.health().rejected, "timeout"),
              static_cast<std::uint64_t>(ModbusSource::kTimeoutsBeforeReconnect));
    EXPECT_EQ(src.health().state == "running", false);
    dev.set_silent(false);
    src.drain(got);
    ASSERT_TRUE(fresh());

    // Exception responses.
    dev.set_exception(4);
    ASSERT_TRUE(wait_until([&] { return count_of(src.health().rejected, "exception response") >= 3; }));
    EXPECT_NE(src.device_error().find("Slave device or server failure"), std::string::npos) << src.device_error();
    dev.set_exception(0);
    src.drain(got);
    ASSERT_TRUE(fresh());

    // A dropped connection.
    const std::uint64_t lost = count_of(src.health().rejected, "connection lost");
    dev.drop_connections();
    ASSERT_TRUE(wait_until([&] { return count_of(src.health().rejected, "connection lost") > lost; }));
    ASSERT_TRUE(fresh());

    // Unplugged (no listening socket) and back.
    dev.unplug();
    EXPECT_FALSE(dev.plugged());
    ASSERT_TRUE(wait_until([&] { return count_of(src.health().events, "connect failures") >= 2; }));
    EXPECT_EQ(src.health().state, "connecting");
    dev.replug();
    src.drain(got);
    ASSERT_TRUE(fresh());
    EXPECT_EQ(src.health().state, "running");
    expect_ground_truth(script, got, Duration{0});
    src.stop();
    EXPECT_GE(dev.counters().connections, 3u);
    EXPECT_GT(dev.counters().silenced, 0u);
    EXPECT_GT(dev.counters().exceptions, 0u);
}

TEST(ModbusDevice, TcpOtherUnitGetsAGatewayException) {
    const CameraScript script = CameraScript::default_move();
    ModbusDevice dev(script, device_settings("port = 0\nunit_id = 7\n"));
    dev.start();
    ModbusSource src("head", tcp_source(dev.port()));  // unit 1
    src.start();
    ASSERT_TRUE(wait_until([&] { return count_of(src.health().rejected, "exception response") >= 2; }));
    EXPECT_NE(src.device_error().find("Target device failed to respond"), std::string::npos) << src.device_error();
    src.stop();
    EXPECT_GT(dev.counters().other_unit, 0u);
}

TEST(ModbusDevice, RtuFaultsAreCountedAndRecovered) {
    const std::string link = ::testing::TempDir() + "vset-sim-modbus-" + std::to_string(::getpid());
    const CameraScript script = CameraScript::default_move();
    ModbusDevice dev(script, device_settings("transport = \"rtu\"\nlink = \"" + link + "\"\n"));
    dev.start();
    ModbusSource src("head", rtu_source(link, "", 50));
    src.start();
    std::vector<TrackingSample> got = collect(src, 5);
    const auto fresh = [&] {
        got.clear();
        return wait_until([&] {
            src.drain(got);
            return got.size() >= 3;
        });
    };

    dev.set_corrupt_crc(true);
    ASSERT_TRUE(wait_until([&] { return count_of(src.health().rejected, "bad crc") >= 3; }));
    dev.set_corrupt_crc(false);
    src.drain(got);
    ASSERT_TRUE(fresh());

    dev.set_truncate(true);
    ASSERT_TRUE(wait_until([&] { return count_of(src.health().rejected, "timeout") >= 2; }));
    dev.set_truncate(false);
    src.drain(got);
    ASSERT_TRUE(fresh());

    dev.set_silent(true);
    ASSERT_TRUE(wait_until([&] { return count_of(src.health().rejected, "timeout") >= 6; }));
    EXPECT_EQ(src.health().state, "not answering");
    dev.set_silent(false);
    src.drain(got);
    ASSERT_TRUE(fresh());

    // Garbage ahead of an answer breaks that answer only.
    const auto broken = [&] {
        const auto h = src.health();
        return count_of(h.rejected, "bad response") + count_of(h.rejected, "bad crc") + count_of(h.rejected, "timeout");
    };
    const std::uint64_t broken_before = broken();
    const std::array<std::uint8_t, 5> noise{0x00, 0xFF, 0x13, 0x37, 0x42};
    dev.inject(noise);
    ASSERT_TRUE(wait_until([&] { return broken() > broken_before; }));
    src.drain(got);
    ASSERT_TRUE(fresh());

    // Unplugged: the link disappears; replugged: a new pty behind the same link.
    dev.unplug();
    ASSERT_TRUE(wait_until([&] {
        const auto h = src.health();
        return count_of(h.rejected, "connection lost") >= 1 && count_of(h.events, "connect failures") >= 1;
    }));
    EXPECT_EQ(src.health().state, "waiting for device");
    dev.replug();
    src.drain(got);
    ASSERT_TRUE(fresh());
    EXPECT_GE(count_of(src.health().events, "reconnects"), 1u);
    expect_ground_truth(script, got, Duration{0});
    src.stop();
    const ModbusDeviceCounters c = dev.counters();
    EXPECT_GT(c.corrupted, 0u);
    EXPECT_GT(c.truncated, 0u);
    EXPECT_GT(c.silenced, 0u);
    dev.stop();
}

TEST(ModbusDevice, RtuFaultsByProbabilityAreAPureFunctionOfTheRequest) {
    const CameraScript script = CameraScript::default_move();
    ModbusDevice dev(script, device_settings("transport = \"rtu\"\ndrop_probability = 0.1\n"
                                             "corrupt_probability = 0.1\ngarbage_probability = 0.1\n"
                                             "exception_probability = 0.05\nseed = 3\n"));
    dev.start();
    ModbusSource src("head", rtu_source(dev.slave_path(), "", 30));
    src.start();
    const auto got = collect(src, 60);
    src.stop();
    dev.stop();
    const drivers::SourceHealth h = src.health();
    EXPECT_GT(count_of(h.rejected, "timeout"), 0u);
    EXPECT_GT(count_of(h.rejected, "bad crc") + count_of(h.rejected, "bad response"), 0u);
    const ModbusDeviceCounters c = dev.counters();
    EXPECT_GT(c.silenced, 0u);
    EXPECT_GT(c.corrupted, 0u);
    EXPECT_GT(c.garbage, 0u);
    // Whatever got through is the ground truth.
    expect_ground_truth(script, got, Duration{0});
}

TEST(ModbusDevice, ConfigAndTable) {
    const SimDeviceInfo* info = find_sim_device("modbus");
    ASSERT_NE(info, nullptr);
    auto doc = config::Document::parse_string(
        "[[sim.modbus]]\nport = 0\nunit_id = 3\nnoise_angle_deg = 0.5\n[sim.modbus.pan]\naddress = 10\n"
        "counts_per_rev = 4096\n[sim.modbus.lens]\nzoom = [0, 1000]\nhfov_deg = [40, 4]\n",
        "sim.toml");
    config::Table t = doc->root().table("sim")->tables("modbus").at(0);
    auto dev = info->make(CameraScript::default_move(), t);
    ASSERT_NE(dev, nullptr);
    EXPECT_NE(dev->describe().find("unit 3"), std::string::npos) << dev->describe();
    EXPECT_NE(dev->describe().find("pan"), std::string::npos);

    const auto error = [](const std::string& text) -> std::string {
        try {
            auto d = config::Document::parse_string("[[sim.modbus]]\n" + text, "sim.toml");
            config::Table tt = d->root().table("sim")->tables("modbus").at(0);
            (void)modbus_device_settings_from(tt);
        } catch (const config::ConfigError& e) {
            return e.key + ": " + e.what_expected;
        }
        return "";
    };
    const std::string pan = "[sim.modbus.pan]\naddress = 0\ncounts_per_rev = 4096\n";
    EXPECT_EQ(error(pan), "");
    EXPECT_NE(error("link = \"/tmp/x\"\n" + pan).find("rtu"), std::string::npos);
    EXPECT_NE(error("corrupt_probability = 0.1\n" + pan).find("rtu"), std::string::npos);
    EXPECT_NE(error("transport = \"rtu\"\nport = 5020\n" + pan).find("tcp"), std::string::npos);
    EXPECT_NE(error("transport = \"rtu\"\nunit_id = 0\n" + pan).find("unit_id"), std::string::npos);
    EXPECT_NE(error("transport = \"serial\"\n" + pan).find("transport"), std::string::npos);
    EXPECT_NE(error("drop_probability = 2\n" + pan).find("drop_probability"), std::string::npos);
    EXPECT_NE(error("port = 0\n").find("register map"), std::string::npos);
    EXPECT_NE(error("bogus = 1\n" + pan).find("bogus"), std::string::npos);
}

// ------------------------------------------------------------------------------------------------
// mbpoll: an independent client reads the simulated registers.

bool have_mbpoll() {
    return std::system("command -v mbpoll >/dev/null 2>&1") == 0;
}

// Runs mbpoll once and returns the values of its "[ref]: value" lines (hex display).
std::vector<std::uint16_t> mbpoll_read(const std::string& args, std::string& output) {
    output.clear();
    FILE* p = ::popen(("mbpoll " + args + " 2>&1").c_str(), "r");
    if (p == nullptr) {
        return {};
    }
    char line[512];
    std::vector<std::uint16_t> values;
    while (std::fgets(line, sizeof line, p) != nullptr) {
        output += line;
        unsigned ref = 0;
        unsigned v = 0;
        if (std::sscanf(line, "[%u]: %x", &ref, &v) == 2) {
            values.push_back(static_cast<std::uint16_t>(v));
        }
    }
    ::pclose(p);
    return values;
}

// A camera that holds still: pan 90, tilt -30, roll 0.5 degrees, y -2.5 m, z 1.5 m, hfov 32.5.
CameraScript still_camera() {
    Keyframe k;
    k.pan_deg = 90.0;
    k.tilt_deg = -30.0;
    k.roll_deg = 0.5;
    k.x_m = 0.0;
    k.y_m = -2.5;
    k.z_m = 1.5;
    k.hfov_deg = 32.5;
    Keyframe end = k;
    end.t_s = 10.0;
    return CameraScript({k, end}, 10.0);
}

// By hand: pan 90 deg = 2^18 = 0x0004 0000 (high-first); tilt -30.00 = -3000 = 0xF448; zoom for
// 32.5 deg on 0..65536 -> 60..5 = 32768 = 0x8000; roll 0.50 = 50 = 0x0032. Input registers:
// height 1.5 m = 150000 = 0x0002 49F0, low word first; y -2.5 m = -25000 = 0xFFFF 9E58.
const std::vector<std::uint16_t> kHolding = {0x0004, 0x0000, 0xF448, 0x8000, 0x0032};
const std::vector<std::uint16_t> kInput = {0x49F0, 0x0002, 0xFFFF, 0x9E58};

void expect_map_encoding(const ModbusDevice& dev, const std::vector<std::uint16_t>& holding,
                         const std::vector<std::uint16_t>& input) {
    // And what the map encodes for the same camera, register by register.
    const auto r = dev.reading(now_monotonic(), 0);
    for (const mb::AxisMap& m : dev.settings().map.axes) {
        const auto w = dev.words_for(m, r.values.get(m.axis));
        const auto& regs = m.function == mb::Function::holding ? holding : input;
        for (std::size_t i = 0; i < w.size(); ++i) {
            ASSERT_LT(m.address + i, regs.size());
            EXPECT_EQ(regs[m.address + i], w[i]) << mb::axis_name(m.axis) << " word " << i;
        }
    }
}

TEST(ModbusDeviceMbpoll, TcpRegistersReadByAnIndependentClient) {
    if (!have_mbpoll()) {
        GTEST_SKIP() << "mbpoll is not installed";
    }
    ModbusDevice dev(still_camera(), device_settings("port = 0\n"));
    dev.start();
    const std::string common = "-m tcp -p " + std::to_string(dev.port()) + " -a 1 -0 -1 -o 2 ";
    std::string out;
    const auto holding = mbpoll_read(common + "-r 0 -c 5 -t 4:hex 127.0.0.1", out);
    EXPECT_EQ(holding, kHolding) << out;
    const auto input = mbpoll_read(common + "-r 0 -c 4 -t 3:hex 127.0.0.1", out);
    EXPECT_EQ(input, kInput) << out;
    expect_map_encoding(dev, holding, input);
    // A register the head does not have: mbpoll reports libmodbus's exception.
    (void)mbpoll_read(common + "-r 40 -c 1 -t 4:hex 127.0.0.1", out);
    EXPECT_NE(out.find("Illegal data address"), std::string::npos) << out;
    dev.stop();
}

TEST(ModbusDeviceMbpoll, RtuRegistersReadByAnIndependentClient) {
    if (!have_mbpoll()) {
        GTEST_SKIP() << "mbpoll is not installed";
    }
    ModbusDevice dev(still_camera(), device_settings("transport = \"rtu\"\n"));
    dev.start();
    const std::string common = "-m rtu -b 19200 -P even -a 1 -0 -1 -o 2 ";
    std::string out;
    const auto holding = mbpoll_read(common + "-r 0 -c 5 -t 4:hex " + dev.slave_path(), out);
    EXPECT_EQ(holding, kHolding) << out;
    const auto input = mbpoll_read(common + "-r 0 -c 4 -t 3:hex " + dev.slave_path(), out);
    EXPECT_EQ(input, kInput) << out;
    expect_map_encoding(dev, holding, input);
    dev.stop();
}

}  // namespace
}  // namespace vset::sim
