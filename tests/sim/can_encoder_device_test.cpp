// The simulated CANopen encoders behind a simulated slcan adapter, against the daemon's
// canopen-slcan source over a real pty: round trips against the CameraScript ground truth, and
// fault injection with recovery. SocketCAN variants run where the kernel has a vcan interface.
#include "sim/can_encoder_device.hpp"

#include <chrono>
#include <cmath>
#include <filesystem>
#include <string>
#include <thread>
#include <vector>

#include <unistd.h>

#include <gtest/gtest.h>

#include "config/reader.hpp"
#include "core/time.hpp"
#include "drivers/can_encoder_source.hpp"
#include "drivers/freed_sample.hpp"
#include "drivers/serial_port.hpp"
#include "drivers/socketcan.hpp"
#include "sim/camera_script.hpp"
#include "sim/sim_device.hpp"
#include "tests/support/wait_until.hpp"
#include "tracking/camera.hpp"

namespace vset::sim {
namespace {

using drivers::EncoderAxis;
using drivers::EncoderNode;
using tracking::TrackingSample;

using test_support::wait_until;

std::uint64_t rejected(const drivers::SourceHealth& h, const std::string& reason) {
    const auto it = h.rejected.find(reason);
    return it == h.rejected.end() ? 0 : it->second;
}

std::uint64_t event(const drivers::SourceHealth& h, const std::string& what) {
    const auto it = h.events.find(what);
    return it == h.events.end() ? 0 : it->second;
}

EncoderNode encoder(EncoderAxis axis, std::uint8_t id, double per_unit, std::uint64_t range = 0) {
    EncoderNode n;
    n.axis = axis;
    n.id = id;
    n.counts_per_unit = per_unit;
    n.total_range = range;
    n.cob_id = 0x180 + id;
    return n;
}

// The studio's encoders, as both ends know them: a multi-turn pan with a sign flip and an
// offset, a single-turn tilt, a height column, a 16-bit zoom.
std::vector<EncoderNode> studio_encoders() {
    EncoderNode pan = encoder(EncoderAxis::pan, 1, 16384, 16384 * 256);
    pan.sign = -1;
    pan.offset = 30.0;
    EncoderNode tilt = encoder(EncoderAxis::tilt, 2, 16384, 16384);
    EncoderNode height = encoder(EncoderAxis::height, 3, 10000);
    EncoderNode zoom = encoder(EncoderAxis::zoom, 4, 1, 65536);
    zoom.position.bytes = 2;
    return {pan, tilt, height, zoom};
}

CanEncoderDeviceSettings device_settings(std::uint16_t power_on_cycle_ms = 20) {
    CanEncoderDeviceSettings s;
    for (EncoderNode e : studio_encoders()) {
        e.cyclic_timer_ms = power_on_cycle_ms;
        SimEncoderNode n;
        n.encoder = e;
        s.nodes.push_back(n);
    }
    return s;
}

drivers::SlcanEncoderSettings source_settings(const std::string& path) {
    drivers::SlcanEncoderSettings s;
    s.port.path = path;
    s.port.baud = 115200;
    s.port.parity = drivers::Parity::none;
    for (EncoderNode e : studio_encoders()) {
        e.cyclic_timer_ms = 10;  // written to each node's 0x6200 at start
        s.nodes.push_back(e);
    }
    s.lens = drivers::default_freed_lens();
    return s;
}

std::uint32_t all_nodes(const CanEncoderDevice& d) {
    return (1u << d.settings().nodes.size()) - 1;
}

std::vector<SentSet> complete_sets(const CanEncoderDevice& d) {
    std::vector<SentSet> out;
    for (const SentSet& s : d.sent()) {
        if (s.nodes == all_nodes(d)) {
            out.push_back(s);
        }
    }
    return out;
}

double angle_diff(double a, double b) {
    double d = std::fmod(a - b, 360.0);
    if (d > 180.0) {
        d -= 360.0;
    } else if (d < -180.0) {
        d += 360.0;
    }
    return d;
}

// Sample i is the ground truth of the i-th complete set, within the encoders' quantisation:
// half a count (360 / 16384 / 2 degrees, 0.05 mm, half a zoom count).
void expect_ground_truth(const CanEncoderDevice& dev, const std::vector<TrackingSample>& got) {
    const std::vector<SentSet> sets = complete_sets(dev);
    ASSERT_LE(got.size(), sets.size());
    const double half_count_deg = 360.0 / 16384 / 2 + 1e-9;
    for (std::size_t i = 0; i < got.size(); ++i) {
        const MonoInstant t = sets[i].t;
        const tracking::PanTiltRoll ptr = tracking::ptr_from_orientation(got[i].pose.orientation);
        EXPECT_LE(std::abs(angle_diff(tracking::rad_to_deg(ptr.pan), dev.truth(0, t))), half_count_deg) << i;
        EXPECT_LE(std::abs(angle_diff(tracking::rad_to_deg(ptr.tilt), dev.truth(1, t))), half_count_deg) << i;
        EXPECT_NEAR(got[i].pose.position.z, dev.truth(2, t), 0.5 / 10000 + 1e-12) << i;
        EXPECT_NEAR(got[i].zoom_raw, dev.truth(3, t), 0.5 + 1e-9) << i;
        // The script's own values, to be sure truth() is the move and not something else.
        const Keyframe k = dev.script().sample_at(t);
        EXPECT_NEAR(angle_diff(tracking::rad_to_deg(ptr.pan), k.pan_deg), 0.0, half_count_deg) << i;
        EXPECT_NEAR(tracking::rad_to_deg(got[i].hfov), k.hfov_deg, 0.01) << i;
    }
}

TEST(CanEncoderDevice, SlcanRoundTripIsTheGroundTruth) {
    CanEncoderDevice dev(CameraScript::default_move(), device_settings());
    dev.start();
    drivers::SlcanEncoderSource src("head", source_settings(dev.slave_path()));
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 30;
    })) << got.size()
        << " samples; " << dev.summary();
    src.stop();
    src.drain(got);
    // The source wrote 0x6200 = 10 ms to every node by SDO, then started them.
    for (std::size_t i = 0; i < 4; ++i) {
        EXPECT_EQ(dev.node_cycle_ms(i), 10) << i;
        EXPECT_TRUE(dev.node_operational(i)) << i;
    }
    const CanEncoderDeviceCounters c = dev.counters();
    EXPECT_GE(c.sdo_requests, 4u);
    EXPECT_GE(c.nmt_commands, 4u);
    EXPECT_EQ(c.bad_commands, 1u);  // the C sent to the closed adapter
    expect_ground_truth(dev, got);
    const drivers::SourceHealth h = src.health();
    EXPECT_TRUE(h.rejected.empty()) << h.rejected.begin()->first;
    EXPECT_EQ(event(h, "stale axes"), 0u);
    EXPECT_EQ(event(h, "SDO timeouts"), 0u);
    // One start per node, and one more per boot-up message the source saw (the nodes' power-on
    // boot-ups reach it when its adapter opened before the simulated bus's first tick).
    EXPECT_EQ(event(h, "NMT starts sent"), 4u + event(h, "node boot-ups"));
    EXPECT_LE(event(h, "node boot-ups"), 4u);
}

TEST(CanEncoderDevice, AdapterTimestampsAndStartAll) {
    CanEncoderDevice dev(CameraScript::default_move(), device_settings(10));
    dev.start();
    drivers::SlcanEncoderSettings s = source_settings(dev.slave_path());
    s.timestamps = true;
    s.nmt_start = drivers::NmtStartMode::all;
    for (EncoderNode& n : s.nodes) {
        n.cyclic_timer_ms = 0;  // leave the power-on cycle alone
    }
    drivers::SlcanEncoderSource src("head", s);
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 20;
    })) << dev.summary();
    src.stop();
    src.drain(got);
    EXPECT_EQ(dev.counters().sdo_requests, 0u);
    // One broadcast start, and one per boot-up the source saw (see above).
    EXPECT_EQ(dev.counters().nmt_commands, 1u + event(src.health(), "node boot-ups"));
    expect_ground_truth(dev, got);
    EXPECT_TRUE(src.health().rejected.empty());
}

TEST(CanEncoderDevice, SyncTransmissionRoundTrip) {
    CanEncoderDeviceSettings ds = device_settings();
    for (SimEncoderNode& n : ds.nodes) {
        n.sync_transmission = true;
    }
    CanEncoderDevice dev(CameraScript::default_move(), ds);
    dev.start();
    drivers::SlcanEncoderSettings s = source_settings(dev.slave_path());
    s.sync = drivers::SyncMode::sync;
    // A period far above the pty's round trip, so every answer lands in its own SYNC round and
    // sample i is the i-th complete set.
    s.send_sync = Duration::from_ms(40.0);
    drivers::SlcanEncoderSource src("head", s);
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 15;
    })) << dev.summary();
    src.stop();
    src.drain(got);
    expect_ground_truth(dev, got);
    EXPECT_EQ(event(src.health(), "stale axes"), 0u);
}

TEST(CanEncoderDevice, GarbageAndCorruptLinesAreCountedAndSamplesFlow) {
    CanEncoderDeviceSettings ds = device_settings(10);
    ds.garbage_probability = 0.3;
    ds.corrupt_probability = 0.05;
    ds.seed = 7;
    CanEncoderDevice dev(CameraScript::default_move(), ds);
    dev.start();
    drivers::SlcanEncoderSource src("head", source_settings(dev.slave_path()));
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 100 && dev.counters().corrupted_lines >= 3 && dev.counters().garbage_bytes >= 10;
    })) << dev.summary();
    dev.stop();  // nothing more is written; what was written is read
    const auto line_rejections = [&] {
        const drivers::SourceHealth h = src.health();
        return rejected(h, "bad hex") + rejected(h, "wrong length") + rejected(h, "malformed slcan line") +
               rejected(h, "bad id") + rejected(h, "bad timestamp");
    };
    // Every corrupted line is rejected once (garbage in front of one makes it "malformed");
    // every garbage byte in front of an intact line is counted.
    ASSERT_TRUE(wait_until([&] { return line_rejections() == dev.counters().corrupted_lines; }))
        << line_rejections() << " vs " << dev.summary();
    const drivers::SourceHealth h = src.health();
    EXPECT_GT(rejected(h, "garbage bytes"), 0u);
    EXPECT_LE(rejected(h, "garbage bytes"), dev.counters().garbage_bytes);
    EXPECT_EQ(rejected(h, "unknown COB-ID"), 0u);
    EXPECT_EQ(h.state, "running");
    src.stop();
}

TEST(CanEncoderDevice, AdapterUnplugAndReplugRecover) {
    const std::string link =
        (std::filesystem::temp_directory_path() / ("vset-sim-slcan-" + std::to_string(::getpid()))).string();
    CanEncoderDeviceSettings ds = device_settings(10);
    ds.link = link;
    CanEncoderDevice dev(CameraScript::default_move(), ds);
    dev.start();
    drivers::SlcanEncoderSource src("head", source_settings(link));
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 10;
    }));
    dev.unplug();
    ASSERT_TRUE(wait_until([&] { return src.health().state == "waiting for device"; }));
    EXPECT_FALSE(std::filesystem::exists(link));
    src.drain(got);  // never blocks
    const std::size_t before = got.size();
    dev.replug();
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= before + 10;
    })) << dev.summary();
    const drivers::SourceHealth h = src.health();
    EXPECT_EQ(h.state, "running");
    EXPECT_EQ(event(h, "device lost"), 1u);
    EXPECT_EQ(event(h, "reconnects"), 1u);
    EXPECT_TRUE(dev.adapter_open());
    for (std::size_t i = 0; i < 4; ++i) {
        EXPECT_TRUE(dev.node_operational(i)) << "the nodes kept running while the adapter was away";
    }
    src.stop();
    std::filesystem::remove(link);
}

TEST(CanEncoderDevice, ARepluggedNodeIsConfiguredAndStartedAgain) {
    CanEncoderDevice dev(CameraScript::default_move(), device_settings(20));
    dev.start();
    drivers::SlcanEncoderSource src("head", source_settings(dev.slave_path()));
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 10;
    }));
    const std::uint64_t boot_ups = event(src.health(), "node boot-ups");  // power-on ones, if seen
    dev.unplug_node(1);                                                   // tilt off the bus
    ASSERT_TRUE(wait_until([&] { return event(src.health(), "stale axes") >= 5; })) << "samples go on with tilt held";
    EXPECT_EQ(event(src.health(), "node boot-ups"), boot_ups);
    dev.replug_node(1);  // back pre-operational with its power-on cycle, and a boot-up message
    ASSERT_TRUE(wait_until([&] { return dev.node_operational(1) && dev.node_cycle_ms(1) == 10; })) << dev.summary();
    EXPECT_EQ(event(src.health(), "node boot-ups"), boot_ups + 1);
    const std::uint64_t stale = event(src.health(), "stale axes");
    got.clear();
    src.drain(got);
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 20;
    }));
    // Complete sets again: the stale count grows no more than a couple of transitional samples.
    EXPECT_LE(event(src.health(), "stale axes"), stale + 4);
}

TEST(CanEncoderDevice, SilenceThenRecovery) {
    CanEncoderDevice dev(CameraScript::default_move(), device_settings(10));
    dev.start();
    drivers::SlcanEncoderSource src("head", source_settings(dev.slave_path()));
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 10;
    }));
    dev.set_silent(true);
    const std::uint64_t dropped = dev.counters().dropped;
    ASSERT_TRUE(wait_until([&] { return dev.counters().dropped >= dropped + 20; }));
    src.drain(got);
    const std::size_t before = got.size();
    std::this_thread::sleep_for(std::chrono::milliseconds(30));
    src.drain(got);
    EXPECT_LE(got.size(), before + 1) << "nothing arrives while the adapter is silent";
    dev.set_silent(false);
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= before + 10;
    }));
    EXPECT_EQ(src.health().state, "running");
}

TEST(CanEncoderDevice, BusOffIsDetectedAndTheAdapterRestarted) {
    CanEncoderDevice dev(CameraScript::default_move(), device_settings(10));
    dev.start();
    drivers::SlcanEncoderSettings s = source_settings(dev.slave_path());
    s.status_poll = Duration::from_ms(100.0);
    drivers::SlcanEncoderSource src("head", s);
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 10;
    }));
    EXPECT_EQ(event(src.health(), "bus errors"), 0u);
    dev.bus_off();
    // The status poll sees bus error + error passive; C, S6, O clear the bus-off.
    ASSERT_TRUE(wait_until([&] { return event(src.health(), "adapter restarts") >= 1 && !dev.in_bus_off(); }))
        << dev.summary();
    EXPECT_GE(event(src.health(), "bus errors"), 1u);
    EXPECT_GE(event(src.health(), "error passive"), 1u);
    src.drain(got);
    const std::size_t before = got.size();
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= before + 10;
    }));
}

TEST(CanEncoderDevice, WrongBitrateGivesNoFramesAndBusErrors) {
    CanEncoderDevice dev(CameraScript::default_move(), device_settings(10));
    dev.start();
    drivers::SlcanEncoderSettings s = source_settings(dev.slave_path());
    s.bitrate = 250000;  // the bus runs at 500 kbit/s
    s.status_poll = Duration::from_ms(50.0);
    drivers::SlcanEncoderSource src("head", s);
    src.start();
    ASSERT_TRUE(wait_until([&] { return event(src.health(), "bus errors") >= 1; }));
    std::vector<TrackingSample> got;
    src.drain(got);
    EXPECT_TRUE(got.empty());
    EXPECT_EQ(src.health().frames_received, 0u);
    EXPECT_EQ(src.health().state, "waiting for data");
}

// The adapter side of the Lawicel protocol, byte for byte.
TEST(CanEncoderDevice, AdapterAnswersLikeALawicelDevice) {
    CanEncoderDevice dev(CameraScript::default_move(), device_settings(10));
    dev.start();
    drivers::SerialSettings ss;
    ss.path = dev.slave_path();
    ss.baud = 115200;
    ss.parity = drivers::Parity::none;
    drivers::SerialPort port(ss);
    std::string in;
    const auto send = [&](std::string_view cmd) {
        ASSERT_TRUE(
            port.write(std::span<const std::uint8_t>(reinterpret_cast<const std::uint8_t*>(cmd.data()), cmd.size())));
    };
    const auto read_until = [&](const std::string& want) {
        return wait_until([&] {
            std::uint8_t buf[512];
            std::size_t n = 0;
            if (port.read(buf, n, 5) == drivers::SerialRead::data) {
                in.append(reinterpret_cast<const char*>(buf), n);
            }
            return in.find(want) != std::string::npos;
        });
    };
    send("O\r");  // no bit rate yet
    ASSERT_TRUE(read_until("\a"));
    in.clear();
    send("S6\rZ1\rV\rN\rO\rS4\rF\r");  // S6 OK, Z1 OK, version, serial, open OK, S4 refused while open, status
    ASSERT_TRUE(read_until("F00\r")) << in;
    EXPECT_EQ(in.substr(0, in.find("F00\r") + 4), "\r\rV1013\rNSIM1\r\r\aF00\r");
    in.clear();
    // A transmit is acknowledged with z; NMT start makes node 1 send TPDOs, with 4-digit stamps.
    send("t00020101\r");
    ASSERT_TRUE(read_until("t1814")) << in;
    // The acknowledgement is a line of its own before the first TPDO; the nodes' own frames
    // (heartbeats, t7..) may come before or after it, the channel being open.
    {
        bool acknowledged = false;
        std::size_t from = 0;
        const std::size_t tpdo = in.find("t1814");
        for (std::size_t end = in.find('\r'); end != std::string::npos && end < tpdo; end = in.find('\r', from)) {
            const std::string reply = in.substr(from, end - from);
            acknowledged = acknowledged || reply == "z";
            EXPECT_TRUE(reply == "z" || reply.rfind('t', 0) == 0) << reply;  // the answer or a frame
            from = end + 1;
        }
        EXPECT_TRUE(acknowledged) << in;
    }
    ASSERT_TRUE(read_until("\r"));
    const std::size_t at = in.find("t1814");
    ASSERT_TRUE(read_until("\r"));
    ASSERT_TRUE(wait_until([&] {
        std::uint8_t buf[512];
        std::size_t n = 0;
        if (port.read(buf, n, 5) == drivers::SerialRead::data) {
            in.append(reinterpret_cast<const char*>(buf), n);
        }
        return in.find('\r', at) != std::string::npos;
    }));
    const std::string line = in.substr(at, in.find('\r', at) - at);
    ASSERT_EQ(line.size(), 1 + 3 + 1 + 8 + 4u) << line;  // t181 4 <8 digits> <4 digits>
    EXPECT_TRUE(dev.node_operational(0));
    EXPECT_FALSE(dev.node_operational(1));
    // SDO upload of 0x6001 from node 2 (pre-operational answers SDO): 16384 = 00 40 00 00.
    in.clear();
    send(
        "t6028"
        "4001600000000000\r");
    ASSERT_TRUE(
        read_until("t5828"
                   "43016000"
                   "00400000"))
        << in;
    // An unknown object is aborted with 0x06020000.
    send(
        "t6028"
        "4034120000000000\r");
    ASSERT_TRUE(
        read_until("t5828"
                   "80341200"
                   "00000206"))
        << in;
    send("C\rC\r");  // the second C: already closed
    ASSERT_TRUE(read_until("\r\a")) << in;
    EXPECT_GE(dev.counters().bad_commands, 3u);
}

TEST(CanEncoderDevice, ConfigAndTable) {
    auto doc = config::Document::parse_string(
        "[[sim.canopen]]\nlink = \"/tmp/vset-canopen-test\"\nbus_bitrate = 250000\nlatency_ms = 2\nseed = 3\n"
        "garbage_probability = 0.1\ncorrupt_probability = 0.2\nheartbeat_ms = 500\n"
        "[[sim.canopen.node]]\naxis = \"pan\"\nid = 1\ncounts_per_rev = 4096\ntotal_range = 1048576\n"
        "cyclic_timer_ms = 5\nnoise_counts = 1.5\n"
        "[[sim.canopen.node]]\naxis = \"focus\"\nid = 9\ntransmission = \"sync\"\n",
        "sim.toml");
    auto root = doc->root();
    auto sim = root.table("sim");
    ASSERT_TRUE(sim);
    auto t = sim->tables("canopen");
    ASSERT_EQ(t.size(), 1u);
    const CanEncoderDeviceSettings s = can_encoder_device_settings_from(t[0]);
    EXPECT_EQ(s.transport, CanTransport::slcan);
    EXPECT_EQ(s.link, "/tmp/vset-canopen-test");
    EXPECT_EQ(s.bus_bitrate, 250000);
    EXPECT_EQ(s.latency_ms, 2.0);
    EXPECT_EQ(s.seed, 3u);
    EXPECT_EQ(s.heartbeat_ms, 500);
    ASSERT_EQ(s.nodes.size(), 2u);
    EXPECT_EQ(s.nodes[0].encoder.cyclic_timer_ms, 5);
    EXPECT_EQ(s.nodes[0].encoder.range(), 1048576u);
    EXPECT_EQ(s.nodes[0].noise_counts, 1.5);
    EXPECT_FALSE(s.nodes[0].sync_transmission);
    EXPECT_EQ(s.nodes[1].encoder.cyclic_timer_ms, 10);  // the default power-on cycle
    EXPECT_TRUE(s.nodes[1].sync_transmission);
    ASSERT_NE(find_sim_device("canopen"), nullptr);

    const auto bad = [](const std::string& body, int line, const std::string& key) {
        auto d = config::Document::parse_string("[[sim.canopen]]\n" + body, "bad.toml");
        auto r = d->root();
        auto tt = r.table("sim")->tables("canopen");
        try {
            (void)can_encoder_device_settings_from(tt[0]);
            ADD_FAILURE() << body;
        } catch (const config::ConfigError& e) {
            EXPECT_EQ(e.line, line) << e.what();
            EXPECT_EQ(e.key, key) << e.what();
        }
    };
    const std::string node = "[[sim.canopen.node]]\naxis = \"pan\"\nid = 1\ncounts_per_rev = 4096\n";
    bad(node, 1, "sim.canopen[0].link");
    bad("link = \"relative\"\n" + node, 2, "sim.canopen[0].link");
    bad("link = \"/tmp/x\"\n", 1, "sim.canopen[0].node");
    bad("link = \"/tmp/x\"\nbus_bitrate = 300000\n" + node, 3, "sim.canopen[0].bus_bitrate");
    bad("link = \"/tmp/x\"\ninterface = \"vcan0\"\n" + node, 3, "sim.canopen[0].interface");
    bad("transport = \"socketcan\"\nlink = \"/tmp/x\"\n" + node, 3, "sim.canopen[0].link");
    bad("link = \"/tmp/x\"\n" + node + "transmission = \"rtr\"\n", 7, "sim.canopen[0].node[0].transmission");
    bad("link = \"/tmp/x\"\n" + node + "read_scaling = true\n", 7, "sim.canopen[0].node[0].read_scaling");
    bad("link = \"/tmp/x\"\n" + node + node, 9, "sim.canopen[0].node[1].id");
}

TEST(CanEncoderDevice, FactoryMakesAnUnstartedDevice) {
    const std::string link =
        (std::filesystem::temp_directory_path() / ("vset-sim-canopen-" + std::to_string(::getpid()))).string();
    auto doc = config::Document::parse_string("[[sim.canopen]]\nlink = \"" + link +
                                                  "\"\n[[sim.canopen.node]]\naxis = \"pan\"\nid = 1\n"
                                                  "counts_per_rev = 4096\n",
                                              "sim.toml");
    auto root = doc->root();
    auto t = root.table("sim")->tables("canopen");
    auto dev = find_sim_device("canopen")->make(CameraScript::default_move(), t[0]);
    ASSERT_NE(dev, nullptr);
    EXPECT_NE(dev->describe().find("pan node 1"), std::string::npos) << dev->describe();
    EXPECT_NE(dev->describe().find(link), std::string::npos) << dev->describe();
    EXPECT_TRUE(std::filesystem::is_symlink(link));
    dev->start();
    dev->stop();
    EXPECT_NE(dev->summary().find("sent 0 TPDOs"), std::string::npos) << dev->summary();
    dev.reset();
    EXPECT_FALSE(std::filesystem::exists(link));
}

// ---- SocketCAN (vcan) ----

std::string vcan_interface() {
    if (!drivers::SocketCan::kernel_supports_can()) {
        return "";
    }
    for (const char* name : {"vcan0", "vcan1"}) {
        if (drivers::SocketCan::interface_exists(name)) {
            return name;
        }
    }
    return "";
}

TEST(CanEncoderDevice, SocketCanNeedsKernelCan) {
    CanEncoderDeviceSettings ds = device_settings(10);
    ds.transport = CanTransport::socketcan;
    ds.interface = "vsetnone0";
    try {
        CanEncoderDevice dev(CameraScript::default_move(), ds);
        ADD_FAILURE() << "opened a CAN interface that does not exist";
    } catch (const std::runtime_error& e) {
        EXPECT_NE(std::string(e.what()).find("vsetnone0"), std::string::npos) << e.what();
    }
}

TEST(CanEncoderDevice, SocketCanRoundTripIsTheGroundTruth) {
    const std::string iface = vcan_interface();
    if (iface.empty()) {
        GTEST_SKIP() << (drivers::SocketCan::kernel_supports_can() ? "no vcan interface (ip link add vcan0 type vcan)"
                                                                   : "this kernel has no CAN (PF_CAN) support");
    }
    CanEncoderDeviceSettings ds = device_settings();
    ds.transport = CanTransport::socketcan;
    ds.interface = iface;
    CanEncoderDevice dev(CameraScript::default_move(), ds);
    dev.start();
    drivers::SocketCanEncoderSettings s;
    s.interface = iface;
    for (EncoderNode e : studio_encoders()) {
        e.cyclic_timer_ms = 10;
        s.nodes.push_back(e);
    }
    s.lens = drivers::default_freed_lens();
    drivers::SocketCanEncoderSource src("head", s);
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 30;
    })) << dev.summary();
    src.stop();
    src.drain(got);
    expect_ground_truth(dev, got);
    for (const auto& [reason, count] : src.health().rejected) {
        std::string events;
        for (const auto& [what, n] : src.health().events) {
            events += " " + what + "=" + std::to_string(n);
        }
        ADD_FAILURE() << "rejected " << count << " frames: " << reason << "; events:" << events;
    }
    EXPECT_EQ(event(src.health(), "timestamp fallbacks"), 0u);
    // Node replug over the real kernel bus: boot-up, SDO and NMT again.
    src.start();
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return src.health().state == "running";
    }));
    dev.unplug_node(1);
    dev.replug_node(1);
    ASSERT_TRUE(wait_until([&] { return dev.node_operational(1) && dev.node_cycle_ms(1) == 10; }));
    EXPECT_GE(event(src.health(), "node boot-ups"), 1u);
}

}  // namespace
}  // namespace vset::sim
