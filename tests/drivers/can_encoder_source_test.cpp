// CANopen encoder sources: the axis scaling (vectors worked out by hand), the CANopen master
// (frames written by hand from CiA 301 / CiA 406), the slcan source against a pseudo-terminal
// driven byte by byte by the test, config, and SocketCAN where the kernel has it.
#include "drivers/can_encoder_source.hpp"

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <fcntl.h>
#include <termios.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include "config/reader.hpp"
#include "core/time.hpp"
#include "drivers/cia406.hpp"
#include "drivers/sample_publisher.hpp"
#include "drivers/slcan.hpp"
#include "drivers/socketcan.hpp"
#include "drivers/source.hpp"
#include "tests/support/run_tool.hpp"
#include "tests/support/source_table.hpp"
#include "tests/support/test_pty.hpp"
#include "tests/support/wait_until.hpp"
#include "tracking/camera.hpp"

namespace vset::drivers {
namespace {

using tracking::TrackingSample;

using test_support::wait_until;

std::uint64_t rejected(const SourceHealth& h, const std::string& reason) {
    const auto it = h.rejected.find(reason);
    return it == h.rejected.end() ? 0 : it->second;
}

std::uint64_t event(const SourceHealth& h, const std::string& what) {
    const auto it = h.events.find(what);
    return it == h.events.end() ? 0 : it->second;
}

EncoderNode node(EncoderAxis axis, std::uint8_t id, double counts_per_unit, std::uint64_t range = 0) {
    EncoderNode n;
    n.axis = axis;
    n.id = id;
    n.counts_per_unit = counts_per_unit;
    n.total_range = range;
    n.cob_id = cia406::kTpdo1Base + id;
    return n;
}

double pan_deg(const TrackingSample& s) {
    return tracking::rad_to_deg(tracking::ptr_from_orientation(s.pose.orientation).pan);
}
double tilt_deg(const TrackingSample& s) {
    return tracking::rad_to_deg(tracking::ptr_from_orientation(s.pose.orientation).tilt);
}

CanFrame tpdo(std::uint8_t id, std::uint32_t position) {
    const std::uint8_t b[] = {static_cast<std::uint8_t>(position), static_cast<std::uint8_t>(position >> 8),
                              static_cast<std::uint8_t>(position >> 16), static_cast<std::uint8_t>(position >> 24)};
    return CanFrame::base(0x180 + id, b);
}

CanFrame frame(std::uint32_t id, std::vector<std::uint8_t> bytes) {
    return CanFrame::base(id, bytes);
}

// ---------------------------------------------------------------------------------------------
// Axis scaling

TEST(CanAxis, RotarySingleTurn) {
    const EncoderNode n = node(EncoderAxis::pan, 1, 4096, 4096);
    EXPECT_DOUBLE_EQ(*axis_value(n, 0), 0.0);
    EXPECT_DOUBLE_EQ(*axis_value(n, 1024), 90.0);           // a quarter turn
    EXPECT_DOUBLE_EQ(*axis_value(n, 3072), -90.0);          // 3072 >= 4096/2: -1024 counts
    EXPECT_DOUBLE_EQ(*axis_value(n, 4095), -360.0 / 4096);  // one count left of zero
    EXPECT_DOUBLE_EQ(*axis_value(n, 2048), 180.0);          // -180 wraps to +180: (-180, 180]
    EXPECT_DOUBLE_EQ(*axis_value(n, 2047), 2047 * 360.0 / 4096);
    EXPECT_FALSE(axis_value(n, 4096));  // at or above the total range
    EXPECT_FALSE(axis_value(n, 0xFFFFFFFF));
}

TEST(CanAxis, RotaryMultiTurnWrapsInto180) {
    const EncoderNode n = node(EncoderAxis::pan, 1, 4096, 4096 * 16);
    EXPECT_DOUBLE_EQ(*axis_value(n, 4096 * 3 + 1024), 90.0);  // 3.25 turns: 1170 deg
    EXPECT_DOUBLE_EQ(*axis_value(n, 65535), -360.0 / 4096);   // one count below zero
    EXPECT_DOUBLE_EQ(*axis_value(n, 4096 * 8 + 512), 45.0);   // -8 turns + 45 deg (the signed half)
    EXPECT_DOUBLE_EQ(std::abs(*axis_value(n, 32768)), 0.0);   // -8 turns exactly
    EXPECT_DOUBLE_EQ(*axis_value(n, 4096 + 2048), 180.0);     // 1.5 turns
}

TEST(CanAxis, SignOffsetAndDefaultRange) {
    EncoderNode n = node(EncoderAxis::tilt, 2, 4096, 4096);
    n.sign = -1;
    n.offset = 10.0;
    EXPECT_DOUBLE_EQ(*axis_value(n, 1024), -80.0);
    n.sign = 1;
    EXPECT_DOUBLE_EQ(*axis_value(n, 2000), 2000 * 360.0 / 4096 + 10.0 - 360.0);  // 185.78 wraps to -174.22
    // No total range: the full 32 bits, read as signed.
    const EncoderNode full = node(EncoderAxis::roll, 3, 65536);
    EXPECT_DOUBLE_EQ(*axis_value(full, 0xFFFFFFFF), -360.0 / 65536);
    EXPECT_DOUBLE_EQ(*axis_value(full, 16384), 90.0);
    // A 16-bit position: the range is 65536.
    EncoderNode two = node(EncoderAxis::pan, 4, 65536);
    two.position.bytes = 2;
    EXPECT_EQ(two.range(), 65536u);
    EXPECT_DOUBLE_EQ(*axis_value(two, 65535), -360.0 / 65536);
    EXPECT_FALSE(axis_value(two, 65536));
}

TEST(CanAxis, LinearAndRaw) {
    const EncoderNode h = node(EncoderAxis::height, 4, 10000);  // 0.1 mm per count
    EXPECT_DOUBLE_EQ(*axis_value(h, 15000), 1.5);
    EXPECT_DOUBLE_EQ(*axis_value(h, 0xFFFFFFFF), -0.0001);
    EncoderNode off = h;
    off.offset = 1.2;
    off.sign = -1;
    EXPECT_DOUBLE_EQ(*axis_value(off, 5000), 0.7);
    const EncoderNode z = node(EncoderAxis::zoom, 5, 1);
    EXPECT_DOUBLE_EQ(*axis_value(z, 12345), 12345.0);
    EXPECT_DOUBLE_EQ(*axis_value(z, 0xFFFFFFFF), 4294967295.0);  // raw counts are unsigned
    EncoderNode inv = z;
    inv.sign = -1;
    inv.offset = 65535;
    EXPECT_DOUBLE_EQ(*axis_value(inv, 12345), 53190.0);
}

TEST(CanAxis, CountsAreTheInverse) {
    const EncoderNode pan = node(EncoderAxis::pan, 1, 4096, 4096 * 16);
    EXPECT_EQ(axis_counts(pan, 90.0), 1024u);
    EXPECT_EQ(axis_counts(pan, -90.0), 65536u - 1024u);
    EXPECT_EQ(axis_counts(pan, 0.05), 1u);  // 0.569 counts rounds to 1
    EncoderNode tilt = node(EncoderAxis::tilt, 2, 4096, 4096);
    tilt.sign = -1;
    tilt.offset = 10.0;
    EXPECT_EQ(axis_counts(tilt, -80.0), 1024u);
    const EncoderNode h = node(EncoderAxis::height, 3, 10000);
    EXPECT_EQ(axis_counts(h, 1.5), 15000u);
    EXPECT_EQ(axis_counts(h, -0.0001), 0xFFFFFFFFu);
    const EncoderNode z = node(EncoderAxis::zoom, 4, 1, 65536);
    EXPECT_EQ(axis_counts(z, 12345.4), 12345u);
    EXPECT_EQ(axis_counts(z, -5.0), 0u);  // raw axes clamp
    EXPECT_EQ(axis_counts(z, 1e9), 65535u);
    // Every count of a small encoder reads back as itself.
    const EncoderNode small = node(EncoderAxis::roll, 5, 360, 720);
    for (std::uint32_t c = 0; c < 720; ++c) {
        EXPECT_EQ(axis_counts(small, *axis_value(small, c)) % 360, c % 360) << c;
    }
}

// ---------------------------------------------------------------------------------------------
// The CANopen master

struct Harness {
    explicit Harness(CanEncoderSettings settings)
        : s(std::move(settings)), publisher(s.timing, s.mount), master(s, publisher, [this](const CanFrame& f) {
              sent.push_back(f);
              return true;
          }) {}
    std::vector<TrackingSample> drain() {
        std::vector<TrackingSample> out;
        publisher.drain(out);
        return out;
    }
    SourceHealth health() const {
        SourceHealth h;
        publisher.fill_health(h);
        master.fill_health(h);
        return h;
    }
    CanEncoderSettings s;
    SamplePublisher publisher;
    std::vector<CanFrame> sent;
    CanOpenMaster master;
};

const MonoInstant kT0{1'000'000'000'000};

MonoInstant at_ms(double ms) {
    return kT0 + Duration::from_ms(ms);
}

CanEncoderSettings pan_tilt() {
    CanEncoderSettings s;
    s.nodes.push_back(node(EncoderAxis::pan, 1, 4096, 4096));
    s.nodes.push_back(node(EncoderAxis::tilt, 2, 4096, 4096));
    return s;
}

void expect_frame(const CanFrame& f, std::uint32_t id, std::vector<std::uint8_t> bytes) {
    EXPECT_EQ(f.id, id);
    ASSERT_EQ(f.length, bytes.size()) << std::hex << "id " << id;
    for (std::size_t i = 0; i < bytes.size(); ++i) {
        EXPECT_EQ(f.data[i], bytes[i]) << "id " << std::hex << id << " byte " << i;
    }
}

TEST(CanOpenMaster, StartsEveryNodeOnOpen) {
    Harness h(pan_tilt());
    h.master.on_open(kT0);
    ASSERT_EQ(h.sent.size(), 2u);
    expect_frame(h.sent[0], 0x000, {0x01, 0x01});
    expect_frame(h.sent[1], 0x000, {0x01, 0x02});
    EXPECT_EQ(event(h.health(), "NMT starts sent"), 2u);
}

TEST(CanOpenMaster, StartAllIsOneBroadcast) {
    CanEncoderSettings s = pan_tilt();
    s.nmt_start = NmtStartMode::all;
    Harness h(s);
    h.master.on_open(kT0);
    ASSERT_EQ(h.sent.size(), 1u);
    expect_frame(h.sent[0], 0x000, {0x01, 0x00});
}

TEST(CanOpenMaster, NoStartSendsNothing) {
    CanEncoderSettings s = pan_tilt();
    s.nmt_start = NmtStartMode::none;
    Harness h(s);
    h.master.on_open(kT0);
    (void)h.master.on_idle(at_ms(5000));
    EXPECT_TRUE(h.sent.empty());
    EXPECT_EQ(event(h.health(), "node restarts"), 0u);  // nothing it could do
}

TEST(CanOpenMaster, CyclicTimerIsWrittenBeforeTheStart) {
    CanEncoderSettings s = pan_tilt();
    s.nodes[0].cyclic_timer_ms = 10;
    s.nodes[1].cyclic_timer_ms = 20;
    Harness h(s);
    h.master.on_open(kT0);
    ASSERT_EQ(h.sent.size(), 2u);
    expect_frame(h.sent[0], 0x601, {0x2B, 0x00, 0x62, 0x00, 0x0A, 0x00, 0x00, 0x00});
    expect_frame(h.sent[1], 0x602, {0x2B, 0x00, 0x62, 0x00, 0x14, 0x00, 0x00, 0x00});
    // Node 2 confirms first: it is started; node 1 still waits for its answer.
    h.master.on_frame(frame(0x582, {0x60, 0x00, 0x62, 0x00, 0, 0, 0, 0}), at_ms(1));
    ASSERT_EQ(h.sent.size(), 3u);
    expect_frame(h.sent[2], 0x000, {0x01, 0x02});
    h.master.on_frame(frame(0x581, {0x60, 0x00, 0x62, 0x00, 0, 0, 0, 0}), at_ms(2));
    ASSERT_EQ(h.sent.size(), 4u);
    expect_frame(h.sent[3], 0x000, {0x01, 0x01});
    EXPECT_TRUE(h.health().rejected.empty());
}

TEST(CanOpenMaster, SdoTimeoutRetriesOnceThenStartsAnyway) {
    CanEncoderSettings s;
    s.nodes.push_back(node(EncoderAxis::pan, 7, 4096));
    s.nodes[0].cyclic_timer_ms = 5;
    Harness h(s);
    h.master.on_open(kT0);
    ASSERT_EQ(h.sent.size(), 1u);
    (void)h.master.on_idle(at_ms(100));  // not yet
    EXPECT_EQ(h.sent.size(), 1u);
    (void)h.master.on_idle(at_ms(250));  // 200 ms: sent again
    ASSERT_EQ(h.sent.size(), 2u);
    expect_frame(h.sent[1], 0x607, {0x2B, 0x00, 0x62, 0x00, 0x05, 0x00, 0x00, 0x00});
    (void)h.master.on_idle(at_ms(500));  // no answer again: given up, the node is started
    ASSERT_EQ(h.sent.size(), 3u);
    expect_frame(h.sent[2], 0x000, {0x01, 0x07});
    EXPECT_EQ(event(h.health(), "SDO timeouts"), 1u);
}

TEST(CanOpenMaster, SdoAbortIsCountedAndTheStartFollows) {
    CanEncoderSettings s;
    s.nodes.push_back(node(EncoderAxis::pan, 3, 4096));
    s.nodes[0].cyclic_timer_ms = 5;
    Harness h(s);
    h.master.on_open(kT0);
    h.master.on_frame(frame(0x583, {0x80, 0x00, 0x62, 0x00, 0x00, 0x00, 0x02, 0x06}), at_ms(1));
    ASSERT_EQ(h.sent.size(), 2u);
    expect_frame(h.sent[1], 0x000, {0x01, 0x03});
    EXPECT_EQ(event(h.health(), "SDO aborts"), 1u);
    // A second answer to nothing we asked is rejected, not taken.
    h.master.on_frame(frame(0x583, {0x60, 0x00, 0x62, 0x00, 0, 0, 0, 0}), at_ms(2));
    EXPECT_EQ(rejected(h.health(), "bad SDO response"), 1u);
    h.master.on_frame(frame(0x583, {0x60, 0x00, 0x62}), at_ms(3));  // not 8 bytes
    EXPECT_EQ(rejected(h.health(), "bad SDO response"), 2u);
}

TEST(CanOpenMaster, ScalingReadFromTheDeviceReplacesTheConfig) {
    CanEncoderSettings s;
    s.nodes.push_back(node(EncoderAxis::pan, 5, 1000));  // configured wrong: 1000 per rev
    s.nodes[0].read_scaling = true;
    Harness h(s);
    h.master.on_open(kT0);
    ASSERT_EQ(h.sent.size(), 1u);
    expect_frame(h.sent[0], 0x605, {0x40, 0x01, 0x60, 0x00, 0, 0, 0, 0});
    // 0x6001 = 8192 steps per revolution.
    h.master.on_frame(frame(0x585, {0x43, 0x01, 0x60, 0x00, 0x00, 0x20, 0x00, 0x00}), at_ms(1));
    ASSERT_EQ(h.sent.size(), 2u);
    expect_frame(h.sent[1], 0x605, {0x40, 0x02, 0x60, 0x00, 0, 0, 0, 0});
    // 0x6002 = 8192 * 4 (four turns).
    h.master.on_frame(frame(0x585, {0x43, 0x02, 0x60, 0x00, 0x00, 0x80, 0x00, 0x00}), at_ms(2));
    ASSERT_EQ(h.sent.size(), 3u);
    expect_frame(h.sent[2], 0x000, {0x01, 0x05});
    EXPECT_EQ(event(h.health(), "scaling read from device"), 2u);
    h.master.on_frame(tpdo(5, 2048), at_ms(3));   // 2048 / 8192 of a turn
    h.master.on_frame(tpdo(5, 32767), at_ms(4));  // one count below the 4-turn range: -1 count
    h.master.on_frame(tpdo(5, 32768), at_ms(5));  // beyond the device's range
    const auto got = h.drain();
    ASSERT_EQ(got.size(), 2u);
    EXPECT_NEAR(pan_deg(got[0]), 90.0, 1e-9);
    EXPECT_NEAR(pan_deg(got[1]), -360.0 / 8192, 1e-9);
    EXPECT_EQ(rejected(h.health(), "position beyond total range"), 1u);
}

TEST(CanOpenMaster, PublishesWhenEveryNodeHasReported) {
    Harness h(pan_tilt());
    h.master.on_open(kT0);
    h.master.on_frame(tpdo(1, 1024), at_ms(1));  // pan 90
    EXPECT_TRUE(h.drain().empty());
    h.master.on_frame(tpdo(2, 512), at_ms(2));  // tilt 45: complete
    auto got = h.drain();
    ASSERT_EQ(got.size(), 1u);
    EXPECT_NEAR(pan_deg(got[0]), 90.0, 1e-9);
    EXPECT_NEAR(tilt_deg(got[0]), 45.0, 1e-9);
    EXPECT_EQ(got[0].received, at_ms(2));  // the frame that completed the set
    EXPECT_EQ(got[0].t, at_ms(2));
    // The other order works the same.
    h.master.on_frame(tpdo(2, 4096 - 512), at_ms(11));
    h.master.on_frame(tpdo(1, 0), at_ms(12));
    got = h.drain();
    ASSERT_EQ(got.size(), 1u);
    EXPECT_NEAR(pan_deg(got[0]), 0.0, 1e-9);
    EXPECT_NEAR(tilt_deg(got[0]), -45.0, 1e-9);
    EXPECT_EQ(event(h.health(), "stale axes"), 0u);
}

TEST(CanOpenMaster, NothingBeforeEveryAxisHasAValue) {
    Harness h(pan_tilt());
    h.master.on_open(kT0);
    for (int i = 0; i < 5; ++i) {
        h.master.on_frame(tpdo(1, 100 + i), at_ms(i));  // tilt silent from the start
    }
    EXPECT_TRUE(h.drain().empty());
    h.master.on_frame(tpdo(2, 0), at_ms(10));
    const auto got = h.drain();
    ASSERT_EQ(got.size(), 1u);
    EXPECT_NEAR(pan_deg(got[0]), 104 * 360.0 / 4096, 1e-9);
}

TEST(CanOpenMaster, ASilentNodeIsHeldAndCounted) {
    Harness h(pan_tilt());
    h.master.on_open(kT0);
    h.master.on_frame(tpdo(1, 1024), at_ms(1));
    h.master.on_frame(tpdo(2, 512), at_ms(2));
    ASSERT_EQ(h.drain().size(), 1u);
    // Tilt goes silent: every pan TPDO after the first ends its set with tilt held.
    h.master.on_frame(tpdo(1, 1025), at_ms(11));
    EXPECT_TRUE(h.drain().empty());  // the set may still complete
    h.master.on_frame(tpdo(1, 1026), at_ms(21));
    h.master.on_frame(tpdo(1, 1027), at_ms(31));
    const auto got = h.drain();
    ASSERT_EQ(got.size(), 2u);
    EXPECT_NEAR(pan_deg(got[0]), 1026 * 360.0 / 4096, 1e-9);
    EXPECT_NEAR(tilt_deg(got[0]), 45.0, 1e-9);  // held
    EXPECT_NEAR(pan_deg(got[1]), 1027 * 360.0 / 4096, 1e-9);
    EXPECT_EQ(event(h.health(), "stale axes"), 2u);
}

TEST(CanOpenMaster, SyncRoundsStampTheSyncInstant) {
    CanEncoderSettings s = pan_tilt();
    s.sync = SyncMode::sync;
    s.timing.latency = Duration::from_ms(2.0);
    Harness h(s);
    h.master.on_open(kT0);
    h.master.on_frame(tpdo(1, 1024), at_ms(0.5));  // before any SYNC: held, no round
    h.master.on_frame(cia406::sync(), at_ms(10));
    h.master.on_frame(tpdo(1, 1030), at_ms(10.3));
    EXPECT_TRUE(h.drain().empty());
    h.master.on_frame(tpdo(2, 100), at_ms(10.6));
    auto got = h.drain();
    ASSERT_EQ(got.size(), 1u);
    EXPECT_NEAR(pan_deg(got[0]), 1030 * 360.0 / 4096, 1e-9);
    EXPECT_EQ(got[0].received, at_ms(10.6));
    EXPECT_EQ(got[0].t, at_ms(10) - Duration::from_ms(2.0));  // the SYNC instant minus latency
    // A round that only pan answers is published at the next SYNC, tilt held.
    h.master.on_frame(cia406::sync(), at_ms(20));
    h.master.on_frame(tpdo(1, 1040), at_ms(20.3));
    EXPECT_TRUE(h.drain().empty());
    h.master.on_frame(cia406::sync(), at_ms(30));
    got = h.drain();
    ASSERT_EQ(got.size(), 1u);
    EXPECT_NEAR(pan_deg(got[0]), 1040 * 360.0 / 4096, 1e-9);
    EXPECT_NEAR(tilt_deg(got[0]), 100 * 360.0 / 4096, 1e-9);
    EXPECT_EQ(got[0].t, at_ms(20) - Duration::from_ms(2.0));
    EXPECT_EQ(event(h.health(), "stale axes"), 1u);
    // An empty round publishes nothing.
    h.master.on_frame(cia406::sync(), at_ms(40));
    EXPECT_TRUE(h.drain().empty());
}

TEST(CanOpenMaster, ProducesSyncWhenAsked) {
    CanEncoderSettings s = pan_tilt();
    s.sync = SyncMode::sync;
    s.send_sync = Duration::from_ms(10.0);
    s.nmt_start = NmtStartMode::none;
    Harness h(s);
    h.master.on_open(kT0);
    EXPECT_LE(h.master.on_idle(kT0), at_ms(10));
    ASSERT_EQ(h.sent.size(), 1u);
    expect_frame(h.sent[0], 0x080, {});
    h.master.on_frame(tpdo(1, 1), at_ms(1));
    h.master.on_frame(tpdo(2, 2), at_ms(2));
    const auto got = h.drain();
    ASSERT_EQ(got.size(), 1u);
    EXPECT_EQ(got[0].t, kT0);  // the instant the SYNC was sent
    (void)h.master.on_idle(at_ms(5));
    EXPECT_EQ(h.sent.size(), 1u);
    (void)h.master.on_idle(at_ms(10));
    EXPECT_EQ(h.sent.size(), 2u);
    // Our own SYNC echoed back by someone does not open a second round.
    h.master.on_frame(cia406::sync(), at_ms(10.1));
    EXPECT_TRUE(h.drain().empty());
}

TEST(CanOpenMaster, BootUpReconfiguresTheNode) {
    CanEncoderSettings s = pan_tilt();
    s.nodes[1].cyclic_timer_ms = 10;
    Harness h(s);
    h.master.on_open(kT0);
    h.master.on_frame(frame(0x582, {0x60, 0x00, 0x62, 0x00, 0, 0, 0, 0}), at_ms(1));
    h.sent.clear();
    h.master.on_frame(frame(0x702, {0x00}), at_ms(100));  // node 2 rebooted
    ASSERT_EQ(h.sent.size(), 1u);
    expect_frame(h.sent[0], 0x602, {0x2B, 0x00, 0x62, 0x00, 0x0A, 0x00, 0x00, 0x00});
    h.master.on_frame(frame(0x582, {0x60, 0x00, 0x62, 0x00, 0, 0, 0, 0}), at_ms(101));
    ASSERT_EQ(h.sent.size(), 2u);
    expect_frame(h.sent[1], 0x000, {0x01, 0x02});
    EXPECT_EQ(event(h.health(), "node boot-ups"), 1u);
}

// The node's boot-up crosses the master's first request on the bus (seen on vcan in the kernel
// tier): the request is not sent twice, its one answer is taken, nothing is rejected.
TEST(CanOpenMaster, BootUpCrossingTheRequestDoesNotSendItTwice) {
    CanEncoderSettings s = pan_tilt();
    s.nodes[1].cyclic_timer_ms = 10;
    Harness h(s);
    h.master.on_open(kT0);
    ASSERT_EQ(h.sent.size(), 2u);  // node 2's cyclic timer written, node 1 started
    expect_frame(h.sent[0], 0x602, {0x2B, 0x00, 0x62, 0x00, 0x0A, 0x00, 0x00, 0x00});
    expect_frame(h.sent[1], 0x000, {0x01, 0x01});
    h.master.on_frame(frame(0x702, {0x00}), at_ms(1));  // sent by the node before it saw the request
    EXPECT_EQ(h.sent.size(), 2u);
    h.master.on_frame(frame(0x582, {0x60, 0x00, 0x62, 0x00, 0, 0, 0, 0}), at_ms(2));
    ASSERT_EQ(h.sent.size(), 3u);
    expect_frame(h.sent[2], 0x000, {0x01, 0x02});
    EXPECT_TRUE(h.health().rejected.empty());
    EXPECT_EQ(event(h.health(), "node boot-ups"), 1u);
}

// ... and when the node did lose it in the reboot, the request's timeout sends it again.
TEST(CanOpenMaster, BootUpThatLostTheRequestIsAnsweredAfterTheResend) {
    CanEncoderSettings s = pan_tilt();
    s.nodes[1].cyclic_timer_ms = 10;
    Harness h(s);
    h.master.on_open(kT0);
    h.master.on_frame(frame(0x702, {0x00}), at_ms(1));
    ASSERT_EQ(h.sent.size(), 2u);
    (void)h.master.on_idle(at_ms(250));  // 200 ms without an answer
    ASSERT_EQ(h.sent.size(), 3u);
    expect_frame(h.sent[2], 0x602, {0x2B, 0x00, 0x62, 0x00, 0x0A, 0x00, 0x00, 0x00});
    h.master.on_frame(frame(0x582, {0x60, 0x00, 0x62, 0x00, 0, 0, 0, 0}), at_ms(251));
    ASSERT_EQ(h.sent.size(), 4u);
    expect_frame(h.sent[3], 0x000, {0x01, 0x02});
    EXPECT_TRUE(h.health().rejected.empty());
    EXPECT_EQ(event(h.health(), "SDO timeouts"), 0u);
}

TEST(CanOpenMaster, PreOperationalHeartbeatStartsTheNodeAgain) {
    Harness h(pan_tilt());
    h.master.on_open(kT0);
    h.sent.clear();
    h.master.on_frame(frame(0x701, {0x7F}), at_ms(100));  // too soon after the start: wait
    EXPECT_TRUE(h.sent.empty());
    h.master.on_frame(frame(0x701, {0x05}), at_ms(600));  // operational: fine
    EXPECT_TRUE(h.sent.empty());
    h.master.on_frame(frame(0x701, {0x7F}), at_ms(700));
    ASSERT_EQ(h.sent.size(), 1u);
    expect_frame(h.sent[0], 0x000, {0x01, 0x01});
    h.master.on_frame(frame(0x701, {0x7F, 0x00}), at_ms(800));
    EXPECT_EQ(rejected(h.health(), "bad heartbeat"), 1u);
}

TEST(CanOpenMaster, ASilentNodeIsStartedAgain) {
    CanEncoderSettings s = pan_tilt();
    s.restart_after = Duration::from_ms(1000.0);
    Harness h(s);
    h.master.on_open(kT0);
    h.sent.clear();
    h.master.on_frame(tpdo(1, 0), at_ms(500));
    (void)h.master.on_idle(at_ms(999));
    EXPECT_TRUE(h.sent.empty());
    (void)h.master.on_idle(at_ms(1000));  // node 2: nothing since its start at 0
    ASSERT_EQ(h.sent.size(), 1u);
    expect_frame(h.sent[0], 0x000, {0x01, 0x02});
    (void)h.master.on_idle(at_ms(1499));
    EXPECT_EQ(h.sent.size(), 1u);
    (void)h.master.on_idle(at_ms(1500));  // node 1: 1000 ms after its last TPDO
    ASSERT_EQ(h.sent.size(), 2u);
    expect_frame(h.sent[1], 0x000, {0x01, 0x01});
    EXPECT_EQ(event(h.health(), "node restarts"), 2u);
}

TEST(CanOpenMaster, RejectsByReason) {
    CanEncoderSettings s;
    s.nodes.push_back(node(EncoderAxis::pan, 1, 4096, 4096));
    Harness h(s);
    h.master.on_open(kT0);
    h.master.on_frame(tpdo(9, 5), at_ms(1));                                 // another node's TPDO
    h.master.on_frame(frame(0x181, {0x01, 0x02, 0x03}), at_ms(2));           // 3 of 4 bytes
    h.master.on_frame(tpdo(1, 4096), at_ms(3));                              // beyond the 4096 range
    h.master.on_frame(frame(0x601, {0x40, 0, 0, 0, 0, 0, 0, 0}), at_ms(4));  // another master's SDO
    CanFrame ext = tpdo(1, 5);
    ext.extended = true;
    h.master.on_frame(ext, at_ms(5));
    h.master.on_frame(frame(0x081, {0x10, 0x42, 0x09, 0, 0, 0, 0, 0}), at_ms(6));  // EMCY: an event
    h.master.on_frame(frame(0x000, {0x01, 0x00}), at_ms(7));                       // another master's NMT
    const SourceHealth hh = h.health();
    EXPECT_EQ(rejected(hh, "unknown COB-ID"), 4u);
    EXPECT_EQ(rejected(hh, "TPDO too short"), 1u);
    EXPECT_EQ(rejected(hh, "position beyond total range"), 1u);
    EXPECT_EQ(event(hh, "emergency messages"), 1u);
    EXPECT_TRUE(h.drain().empty());
}

TEST(CanOpenMaster, FillsTheWholeSample) {
    CanEncoderSettings s;
    s.nodes.push_back(node(EncoderAxis::pan, 1, 3600, 3600));
    s.nodes.push_back(node(EncoderAxis::tilt, 2, 3600, 3600));
    s.nodes.push_back(node(EncoderAxis::roll, 3, 3600, 3600));
    s.nodes.push_back(node(EncoderAxis::x, 4, 1000));
    s.nodes.push_back(node(EncoderAxis::y, 5, 1000));
    s.nodes.push_back(node(EncoderAxis::height, 6, 1000));
    s.nodes.push_back(node(EncoderAxis::zoom, 7, 1, 65536));
    s.nodes.push_back(node(EncoderAxis::focus, 8, 1));
    s.lens = tracking::LensTable({0.0, 65536.0}, {tracking::deg_to_rad(60.0), tracking::deg_to_rad(5.0)});
    Harness h(s);
    h.master.on_open(kT0);
    const std::uint32_t raw[] = {300, 3600 - 150, 20, 1500, 0xFFFFFFFF - 499, 1200, 32768, 4242};
    for (std::uint8_t i = 0; i < 8; ++i) {
        h.master.on_frame(tpdo(i + 1, raw[i]), at_ms(i));
    }
    const auto got = h.drain();
    ASSERT_EQ(got.size(), 1u);
    const tracking::PanTiltRoll ptr = tracking::ptr_from_orientation(got[0].pose.orientation);
    EXPECT_NEAR(tracking::rad_to_deg(ptr.pan), 30.0, 1e-9);
    EXPECT_NEAR(tracking::rad_to_deg(ptr.tilt), -15.0, 1e-9);
    EXPECT_NEAR(tracking::rad_to_deg(ptr.roll), 2.0, 1e-9);
    EXPECT_DOUBLE_EQ(got[0].pose.position.x, 1.5);
    EXPECT_DOUBLE_EQ(got[0].pose.position.y, -0.5);
    EXPECT_DOUBLE_EQ(got[0].pose.position.z, 1.2);
    EXPECT_DOUBLE_EQ(got[0].zoom_raw, 32768.0);
    EXPECT_DOUBLE_EQ(got[0].hfov, tracking::deg_to_rad(32.5));
    EXPECT_DOUBLE_EQ(got[0].focus_raw, 4242.0);
}

TEST(SlcanFrameTimes, SpacesFramesOfOneRead) {
    const MonoInstant read{5'000'000'000};
    std::vector<std::optional<std::uint32_t>> st = {1000, 1004, 1010};
    std::vector<MonoInstant> out(3);
    slcan_frame_times(read, st, true, out);
    EXPECT_EQ(out[0], read - Duration::from_ms(10.0));
    EXPECT_EQ(out[1], read - Duration::from_ms(6.0));
    EXPECT_EQ(out[2], read);
    // Across the wrap at 60000: 59998 is 3 ms before 1.
    st = {59998, 1};
    out.resize(2);
    slcan_frame_times(read, st, true, out);
    EXPECT_EQ(out[0], read - Duration::from_ms(3.0));
    EXPECT_EQ(out[1], read);
    // Off, a missing stamp, or an implausible distance: the read time.
    st = {1000, 1010};
    slcan_frame_times(read, st, false, out);
    EXPECT_EQ(out[0], read);
    st = {std::nullopt, 1010};
    slcan_frame_times(read, st, true, out);
    EXPECT_EQ(out[0], read);
    st = {1000, 5000};
    slcan_frame_times(read, st, true, out);
    EXPECT_EQ(out[0], read);
    // A stamp after the last one (the adapter's clock went backwards) is almost a whole wrap
    // away: implausible, so the read time.
    st = {1000, 1008, 1002};
    out.resize(3);
    slcan_frame_times(read, st, true, out);
    EXPECT_EQ(out[0], read - Duration::from_ms(2.0));
    EXPECT_EQ(out[1], read);
    EXPECT_EQ(out[2], read);
    // Never earlier than the frame before.
    st = {1000, 1001, 1010, 1002};
    out.resize(4);
    slcan_frame_times(read, st, true, out);
    EXPECT_EQ(out[0], read - Duration::from_ms(2.0));
    EXPECT_EQ(out[1], read - Duration::from_ms(1.0));
    EXPECT_EQ(out[2], read);
    EXPECT_EQ(out[3], read);
}

// ---------------------------------------------------------------------------------------------
// canopen-slcan against a pty the test drives

// The test plays the slcan adapter on the master side.
class Pty : public test_support::TestPty {
public:
    // What the source wrote, accumulated.
    std::string& input() {
        const std::vector<std::uint8_t> got = read_all();
        in_.append(got.begin(), got.end());
        return in_;
    }
    // Waits until the source wrote `text` (after what was consumed); consumes through it.
    bool expect(const std::string& text) {
        const bool ok = wait_until([&] { return input().find(text) != std::string::npos; });
        if (ok) {
            in_.erase(0, in_.find(text) + text.size());
        }
        return ok;
    }

private:
    std::string in_;
};

SlcanEncoderSettings slcan_on(const std::string& path) {
    SlcanEncoderSettings s;
    s.port.path = path;
    s.port.baud = 115200;
    s.port.parity = Parity::none;
    s.nodes.push_back(node(EncoderAxis::pan, 1, 4096, 4096));
    s.nodes.push_back(node(EncoderAxis::tilt, 2, 4096, 4096));
    s.status_poll = Duration{0};
    return s;
}

TEST(SlcanEncoderSource, OpensTheAdapterAndStartsTheNodes) {
    Pty pty;
    SlcanEncoderSettings s = slcan_on(pty.slave());
    s.timestamps = true;
    s.nodes[0].cyclic_timer_ms = 10;
    SlcanEncoderSource src("head", s);
    EXPECT_EQ(src.health().state, "stopped");
    src.start();
    // C, S6 (500 kbit/s), Z1, O; then the SDO write of 0x6200 = 10 to node 1 and node 2's start.
    ASSERT_TRUE(
        pty.expect("C\rS6\rZ1\rO\rt6018"
                   "2B0062000A000000\rt00020102\r"))
        << pty.input();
    pty.write("\a\r\r\r");  // C refused (it was closed), S6, Z1 and O fine
    pty.write("z\rz\r");    // both transmits done
    pty.write(
        "t5818"
        "6000620000000000"
        "001F\r");  // node 1 confirms the SDO (8 bytes, a timestamp)
    ASSERT_TRUE(pty.expect("t00020101\r")) << pty.input();
    pty.write("z\rt181400040000ABCD\rt1824000200000ABD\r");  // pan 90, tilt 45
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 1;
    }));
    EXPECT_NEAR(pan_deg(got[0]), 90.0, 1e-9);
    EXPECT_NEAR(tilt_deg(got[0]), 45.0, 1e-9);
    const SourceHealth h = src.health();
    EXPECT_EQ(h.state, "running");
    EXPECT_EQ(h.frames_received, 3u);
    EXPECT_TRUE(h.rejected.empty()) << h.rejected.begin()->first;
    EXPECT_EQ(event(h, "NMT starts sent"), 2u);
    src.stop();
    EXPECT_EQ(src.health().state, "stopped");
    ASSERT_TRUE(pty.expect("C\r"));  // the channel is closed on stop
}

TEST(SlcanEncoderSource, BitrateAndListenOnly) {
    Pty pty;
    SlcanEncoderSettings s = slcan_on(pty.slave());
    s.bitrate = 125000;
    s.listen_only = true;
    s.nmt_start = NmtStartMode::none;
    SlcanEncoderSource src("head", s);
    src.start();
    ASSERT_TRUE(pty.expect("C\rS4\rL\r")) << pty.input();
    pty.write("\r\r\rt181400040000\rt182400020000\r");
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 1;
    }));
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    EXPECT_TRUE(pty.input().empty()) << "listen-only must not transmit: " << pty.input();
}

TEST(SlcanEncoderSource, RejectionsByReason) {
    Pty pty;
    SlcanEncoderSource src("head", slcan_on(pty.slave()));
    src.start();
    ASSERT_TRUE(pty.expect("C\rS6\rO\rt00020101\rt00020102\r")) << pty.input();
    pty.write("\a\r\rz\rz\r");  // C refused (closed already: no error), S6, O, two transmits fine
    pty.write(
        "t18G400040000\r"              // bad hex
        "t1819000400000\r"             // wrong length (DLC 9)
        "t18140004\r"                  // wrong length (2 of 4 bytes)
        "x1234\r"                      // malformed
        "t800400000000\r"              // bad id
        "t181400040000EA60\r"          // bad timestamp
        "\x01\x02\x03t181400040000\r"  // 3 garbage bytes, then pan
        "t185400000000\r"              // node 5 is not configured
        "t1813000400\r"                // a 3-byte TPDO
        "\a\a"                         // two adapter errors
        "t182400020000\r");            // tilt: completes the sample
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 1 && rejected(src.health(), "TPDO too short") == 1;
    }));
    EXPECT_NEAR(pan_deg(got[0]), 90.0, 1e-9);
    const SourceHealth h = src.health();
    EXPECT_EQ(rejected(h, "bad hex"), 1u);
    EXPECT_EQ(rejected(h, "wrong length"), 2u);
    EXPECT_EQ(rejected(h, "malformed slcan line"), 1u);
    EXPECT_EQ(rejected(h, "bad id"), 1u);
    EXPECT_EQ(rejected(h, "bad timestamp"), 1u);
    EXPECT_EQ(rejected(h, "garbage bytes"), 3u);
    EXPECT_EQ(rejected(h, "unknown COB-ID"), 1u);
    EXPECT_EQ(rejected(h, "TPDO too short"), 1u);
    EXPECT_EQ(rejected(h, "adapter error (BEL)"), 2u);
    EXPECT_EQ(event(h, "adapter restarts"), 0u);
    // A third error in a row: the adapter is closed, set up and opened again.
    pty.write("\a");
    ASSERT_TRUE(pty.expect("C\rS6\rO\rt00020101\rt00020102\r")) << pty.input();
    EXPECT_EQ(rejected(src.health(), "adapter error (BEL)"), 3u);
    EXPECT_GE(event(src.health(), "adapter restarts"), 1u);
}

TEST(SlcanEncoderSource, BusErrorInTheStatusRestartsTheAdapter) {
    Pty pty;
    SlcanEncoderSettings s = slcan_on(pty.slave());
    s.status_poll = Duration::from_ms(50.0);
    SlcanEncoderSource src("head", s);
    src.start();
    ASSERT_TRUE(pty.expect("C\rS6\rO\rt00020101\rt00020102\r")) << pty.input();
    pty.write("\a\r\rz\rz\r");
    ASSERT_TRUE(pty.expect("F\r")) << pty.input();
    pty.write("F00\r");
    ASSERT_TRUE(pty.expect("F\r")) << pty.input();
    EXPECT_EQ(event(src.health(), "bus errors"), 0u);
    pty.write("FA0\r");  // bus error + error passive
    ASSERT_TRUE(pty.expect("C\rS6\rO\rt00020101\rt00020102\r")) << pty.input();
    const SourceHealth h = src.health();
    EXPECT_EQ(event(h, "bus errors"), 1u);
    EXPECT_EQ(event(h, "error passive"), 1u);
    EXPECT_GE(event(h, "adapter restarts"), 1u);
    EXPECT_EQ(rejected(h, "adapter error (BEL)"), 0u);
}

TEST(SlcanEncoderSource, MissingAdapterWaitsWithoutThrowing) {
    const std::string path = "/nonexistent/vset-slcan-" + std::to_string(::getpid());
    SlcanEncoderSource src("can", slcan_on(path));
    EXPECT_NO_THROW(src.start());
    EXPECT_EQ(src.health().state, "waiting for device");
    EXPECT_NE(src.device_error().find(path), std::string::npos) << src.device_error();
    std::vector<TrackingSample> got;
    src.drain(got);
    EXPECT_TRUE(got.empty());
    src.stop();
    EXPECT_EQ(src.health().state, "stopped");
}

TEST(SlcanEncoderSource, ReplugReopensTheAdapterAndRestartsTheNodes) {
    const std::filesystem::path link =
        std::filesystem::temp_directory_path() / ("vset-slcan-src-" + std::to_string(::getpid()));
    std::filesystem::remove(link);
    auto first = std::make_unique<Pty>();
    std::filesystem::create_symlink(first->slave(), link);
    SlcanEncoderSource src("can", slcan_on(link.string()));
    src.start();
    ASSERT_TRUE(first->expect("O\rt00020101\rt00020102\r"));
    first->write("t181400040000\rt182400020000\r");
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 1;
    }));
    first.reset();
    ASSERT_TRUE(wait_until([&] { return src.health().state == "waiting for device"; }));
    EXPECT_EQ(event(src.health(), "device lost"), 1u);
    Pty second;
    std::filesystem::remove(link);
    std::filesystem::create_symlink(second.slave(), link);
    ASSERT_TRUE(second.expect("C\rS6\rO\rt00020101\rt00020102\r")) << second.input();
    EXPECT_EQ(event(src.health(), "reconnects"), 1u);
    second.write("t181400080000\rt182400020000\r");  // pan 180
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 2;
    }));
    EXPECT_NEAR(std::abs(pan_deg(got[1])), 180.0, 1e-9);
    src.stop();
    std::filesystem::remove(link);
}

// ---------------------------------------------------------------------------------------------
// Config

using test_support::source_table;

const char* kNodes =
    "[[source.node]]\naxis = \"pan\"\nid = 1\ncounts_per_rev = 16384\n"
    "[[source.node]]\naxis = \"tilt\"\nid = 2\ncounts_per_rev = 16384\n";

TEST(CanEncoderConfig, SlcanDefaults) {
    auto doc = config::Document::parse_string(
        std::string("[[source]]\ntype = \"canopen-slcan\"\nname = \"a\"\ndevice = \"/dev/ttyACM0\"\n") + kNodes,
        "test.toml");
    config::Table t = source_table(doc);
    const SlcanEncoderSettings s = slcan_encoder_settings_from(t);
    EXPECT_EQ(s.port.path, "/dev/ttyACM0");
    EXPECT_EQ(s.port.baud, 115200);
    EXPECT_EQ(s.port.parity, Parity::none);
    EXPECT_EQ(s.bitrate, 500000);
    EXPECT_FALSE(s.timestamps);
    EXPECT_FALSE(s.listen_only);
    EXPECT_EQ(s.status_poll.ns, 1'000'000'000);
    EXPECT_EQ(s.nmt_start, NmtStartMode::each);
    EXPECT_EQ(s.sync, SyncMode::all_nodes);
    EXPECT_EQ(s.restart_after.ns, 1'000'000'000);
    ASSERT_EQ(s.nodes.size(), 2u);
    EXPECT_EQ(s.nodes[0].axis, EncoderAxis::pan);
    EXPECT_EQ(s.nodes[0].id, 1);
    EXPECT_EQ(s.nodes[0].cob_id, 0x181u);
    EXPECT_EQ(s.nodes[0].counts_per_unit, 16384.0);
    EXPECT_EQ(s.nodes[0].range(), 0x100000000ULL);
    EXPECT_EQ(s.nodes[0].sign, 1);
    EXPECT_EQ(s.nodes[0].cyclic_timer_ms, 0);
    EXPECT_EQ(s.nodes[0].position.offset, 0);
    EXPECT_EQ(s.nodes[0].position.bytes, 4);
    EXPECT_EQ(s.nodes[1].cob_id, 0x182u);
    EXPECT_TRUE(s.lens.empty());  // no zoom axis
}

TEST(CanEncoderConfig, EveryKey) {
    auto doc = config::Document::parse_string(
        "[[source]]\ntype = \"canopen-slcan\"\nname = \"a\"\ndevice = \"/dev/ttyUSB1\"\nbaud = 230400\n"
        "bitrate = 1000000\ntimestamps = true\nstatus_poll_ms = 0\nnmt_start = \"all\"\ncyclic_timer_ms = 5\n"
        "read_scaling = true\nsync = \"sync\"\nsend_sync_ms = 20\nrestart_after_ms = 0\nlatency_ms = 1.5\n"
        "[source.lens]\nzoom = [0, 1000]\nhfov_deg = [50, 10]\n"
        "[[source.node]]\naxis = \"pan\"\nid = 10\ncounts_per_rev = 4096\ntotal_range = 65536\nsign = -1\n"
        "offset_deg = 12.5\ncob_id = 0x28A\nposition_offset = 2\nposition_bytes = 3\ncyclic_timer_ms = 2\n"
        "read_scaling = false\n"
        "[[source.node]]\naxis = \"height\"\nid = 11\ncounts_per_metre = 2500.5\noffset_m = -0.25\n"
        "[[source.node]]\naxis = \"zoom\"\nid = 12\noffset_counts = 100\n",
        "test.toml");
    config::Table t = source_table(doc);
    const SlcanEncoderSettings s = slcan_encoder_settings_from(t);
    EXPECT_EQ(s.port.baud, 230400);
    EXPECT_EQ(s.bitrate, 1000000);
    EXPECT_TRUE(s.timestamps);
    EXPECT_EQ(s.status_poll.ns, 0);
    EXPECT_EQ(s.nmt_start, NmtStartMode::all);
    EXPECT_EQ(s.sync, SyncMode::sync);
    EXPECT_EQ(s.send_sync.ns, 20'000'000);
    EXPECT_EQ(s.restart_after.ns, 0);
    EXPECT_EQ(s.timing.latency.ns, 1'500'000);
    ASSERT_EQ(s.nodes.size(), 3u);
    const EncoderNode& p = s.nodes[0];
    EXPECT_EQ(p.id, 10);
    EXPECT_EQ(p.total_range, 65536u);
    EXPECT_EQ(p.sign, -1);
    EXPECT_EQ(p.offset, 12.5);
    EXPECT_EQ(p.cob_id, 0x28Au);
    EXPECT_EQ(p.position.offset, 2);
    EXPECT_EQ(p.position.bytes, 3);
    EXPECT_EQ(p.cyclic_timer_ms, 2);
    EXPECT_FALSE(p.read_scaling);
    EXPECT_EQ(s.nodes[1].axis, EncoderAxis::height);
    EXPECT_EQ(s.nodes[1].counts_per_unit, 2500.5);
    EXPECT_EQ(s.nodes[1].offset, -0.25);
    EXPECT_EQ(s.nodes[1].cyclic_timer_ms, 5);  // the source's
    EXPECT_FALSE(s.nodes[1].read_scaling);     // not a rotary axis
    EXPECT_EQ(s.nodes[2].offset, 100.0);
    EXPECT_DOUBLE_EQ(s.lens.hfov_for_zoom(500), tracking::deg_to_rad(30.0));
}

TEST(CanEncoderConfig, SocketCanAndTheDefaultZoomLens) {
    auto doc = config::Document::parse_string(
        "[[source]]\ntype = \"canopen-socketcan\"\ninterface = \"can1\"\n"
        "[[source.node]]\naxis = \"zoom\"\nid = 3\n",
        "test.toml");
    config::Table t = source_table(doc);
    const SocketCanEncoderSettings s = socketcan_encoder_settings_from(t);
    EXPECT_EQ(s.interface, "can1");
    ASSERT_EQ(s.nodes.size(), 1u);
    EXPECT_DOUBLE_EQ(s.lens.hfov_for_zoom(0), tracking::deg_to_rad(60.0));
    EXPECT_DOUBLE_EQ(s.lens.hfov_for_zoom(65536), tracking::deg_to_rad(5.0));
    const std::vector<CanFilter> f = can_filters_for(s);
    ASSERT_EQ(f.size(), 4u);
    EXPECT_EQ(f[0].id, 0x183u);
    EXPECT_EQ(f[1].id, 0x583u);
    EXPECT_EQ(f[2].id, 0x703u);
    EXPECT_EQ(f[3].id, 0x083u);
}

void expect_config_error(const std::string& type, const std::string& body, int line, const std::string& key) {
    auto doc = config::Document::parse_string("[[source]]\ntype = \"" + type + "\"\n" + body, "bad.toml");
    config::Table t = source_table(doc);
    try {
        if (type == "canopen-slcan") {
            (void)slcan_encoder_settings_from(t);
        } else {
            (void)socketcan_encoder_settings_from(t);
        }
        ADD_FAILURE() << "no error for:\n" << body;
    } catch (const config::ConfigError& e) {
        EXPECT_EQ(e.file, "bad.toml");
        EXPECT_EQ(e.line, line) << e.what() << "\n" << body;
        EXPECT_EQ(e.key, key) << e.what() << "\n" << body;
    }
}

TEST(CanEncoderConfig, ErrorsAreLocated) {
    // Lines 1-2 are "[[source]]" and the type.
    const std::string sl = "canopen-slcan";
    const std::string dev = "device = \"/dev/ttyACM0\"\n";                                       // line 3 when first
    const std::string pan = "[[source.node]]\naxis = \"pan\"\nid = 1\ncounts_per_rev = 4096\n";  // 4 lines
    expect_config_error(sl, pan, 1, "source[0].device");
    expect_config_error(sl, dev, 1, "source[0].node");
    expect_config_error(sl, dev + "bitrate = 83333\n" + pan, 4, "source[0].bitrate");
    expect_config_error(sl, dev + "nmt_start = \"some\"\n" + pan, 4, "source[0].nmt_start");
    expect_config_error(sl, dev + "listen_only = true\n" + pan, 1, "source[0].nmt_start");
    expect_config_error(sl, dev + "listen_only = true\nnmt_start = \"none\"\ncyclic_timer_ms = 5\n" + pan, 6,
                        "source[0].cyclic_timer_ms");
    expect_config_error(sl, dev + "send_sync_ms = 10\n" + pan, 4, "source[0].send_sync_ms");
    expect_config_error(sl, dev + "sync = \"never\"\n" + pan, 4, "source[0].sync");
    expect_config_error(sl, dev + "status_poll_ms = -1\n" + pan, 4, "source[0].status_poll_ms");
    expect_config_error(sl, dev + "bogus = 1\n" + pan, 4, "source[0].bogus");
    expect_config_error(sl, dev + "[[source.node]]\naxis = \"spin\"\nid = 1\n", 5, "source[0].node[0].axis");
    expect_config_error(sl, dev + "[[source.node]]\naxis = \"pan\"\nid = 128\ncounts_per_rev = 1\n", 6,
                        "source[0].node[0].id");
    expect_config_error(sl, dev + "[[source.node]]\naxis = \"pan\"\nid = 1\n", 4, "source[0].node[0].counts_per_rev");
    expect_config_error(sl, dev + "[[source.node]]\naxis = \"pan\"\nid = 1\ncounts_per_rev = 1\noffset_m = 1\n", 8,
                        "source[0].node[0].offset_m");
    expect_config_error(sl, dev + "[[source.node]]\naxis = \"zoom\"\nid = 1\ncounts_per_rev = 1\n", 7,
                        "source[0].node[0].counts_per_rev");
    expect_config_error(sl, dev + pan + "sign = 0\n", 8, "source[0].node[0].sign");
    expect_config_error(sl, dev + pan + "sign = 2\n", 8, "source[0].node[0].sign");
    expect_config_error(sl, dev + pan + "position_bytes = 4\nposition_offset = 5\n", 9,
                        "source[0].node[0].position_offset");
    expect_config_error(sl, dev + pan + "position_bytes = 2\ntotal_range = 65537\n", 9,
                        "source[0].node[0].total_range");
    expect_config_error(sl, dev + pan + "cob_id = 0x800\n", 8, "source[0].node[0].cob_id");
    expect_config_error(sl, dev + pan + "extra = 1\n", 8, "source[0].node[0].extra");
    expect_config_error(sl, dev + pan + "[[source.node]]\naxis = \"pan\"\nid = 2\ncounts_per_rev = 4096\n", 9,
                        "source[0].node[1].axis");
    expect_config_error(sl, dev + pan + "[[source.node]]\naxis = \"tilt\"\nid = 1\ncounts_per_rev = 4096\n", 10,
                        "source[0].node[1].id");
    expect_config_error(sl,
                        dev + pan + "[[source.node]]\naxis = \"tilt\"\nid = 2\ncounts_per_rev = 4096\ncob_id = 0x181\n",
                        12, "source[0].node[1].cob_id");
    expect_config_error(sl, dev + "[source.lens]\nzoom = [0, 1]\nhfov_deg = [50, 10]\n" + pan, 4, "source[0].lens");
    expect_config_error("canopen-socketcan", pan, 1, "source[0].interface");
    expect_config_error("canopen-socketcan", "interface = \"a/b\"\n" + pan, 3, "source[0].interface");
}

TEST(CanEncoderRegistry, FindsBothDrivers) {
    for (const char* type : {"canopen-slcan", "canopen-socketcan"}) {
        const DriverInfo* d = find_driver(type);
        ASSERT_NE(d, nullptr) << type;
        auto doc = config::Document::parse_string(std::string("[[source]]\ntype = \"") + type +
                                                      "\"\nname = \"head\"\ndevice = \"/dev/ttyACM9\"\n"
                                                      "interface = \"can9\"\n" +
                                                      kNodes,
                                                  "test.toml");
        config::Table t = source_table(doc);
        if (std::string(type) == "canopen-slcan") {
            (void)t.string("interface", "");
        } else {
            (void)t.string("device", "");
        }
        auto src = d->make("head", t);
        ASSERT_NE(src, nullptr);
        EXPECT_EQ(src->name(), "head");
        EXPECT_EQ(src->health().state, "stopped");  // built unstarted
    }
}

// ---------------------------------------------------------------------------------------------
// SocketCAN

TEST(SocketCanEncoderSource, MissingInterfaceWaitsAndSaysWhy) {
    SocketCanEncoderSettings s;
    s.interface = "vsetnone0";
    s.nodes.push_back(node(EncoderAxis::pan, 1, 4096));
    SocketCanEncoderSource src("can", s);
    EXPECT_NO_THROW(src.start());
    EXPECT_EQ(src.health().state, "waiting for device");
    const std::string why = src.device_error();
    EXPECT_NE(why.find("vsetnone0"), std::string::npos) << why;
    if (SocketCan::kernel_supports_can()) {
        EXPECT_NE(why.find("no such CAN interface"), std::string::npos) << why;
    } else {
        EXPECT_NE(why.find("no CAN support"), std::string::npos) << why;
    }
    std::vector<TrackingSample> got;
    src.drain(got);
    EXPECT_TRUE(got.empty());
    src.stop();
    EXPECT_EQ(src.health().state, "stopped");
}

// The vcan interface the SocketCAN tests use, or empty (then they skip).
std::string vcan_interface() {
    if (!SocketCan::kernel_supports_can()) {
        return "";
    }
    for (const char* name : {"vcan0", "vcan1"}) {
        if (SocketCan::interface_exists(name)) {
            return name;
        }
    }
    return "";
}

#define REQUIRE_VCAN(iface)                                                                                   \
    const std::string iface = vcan_interface();                                                               \
    if (iface.empty()) {                                                                                      \
        GTEST_SKIP() << (SocketCan::kernel_supports_can() ? "no vcan interface (ip link add vcan0 type vcan)" \
                                                          : "this kernel has no CAN (PF_CAN) support");       \
    }

TEST(SocketCan, FramesKernelStampsAndFilters) {
    REQUIRE_VCAN(iface);
    SocketCanOptions rx_opt;
    rx_opt.interface = iface;
    rx_opt.filters = {{0x185, CanFrame::kMaxBaseId, false}};
    SocketCan rx(rx_opt);
    SocketCanOptions tx_opt;
    tx_opt.interface = iface;
    SocketCan tx(tx_opt);
    const std::uint8_t pos[] = {0x45, 0x23, 0x01, 0x00};
    const MonoInstant before = now_monotonic();
    ASSERT_TRUE(tx.write(CanFrame::base(0x186, pos)));  // filtered out
    CanFrame ext = CanFrame::base(0x185, pos);
    ext.extended = true;
    ASSERT_TRUE(tx.write(ext));  // an extended id with the same low bits: filtered out
    ASSERT_TRUE(tx.write(CanFrame::base(0x185, pos)));
    CanRead r;
    CanReadStatus st = CanReadStatus::timeout;
    ASSERT_TRUE(wait_until([&] {
        st = rx.read(r, 10);
        return st != CanReadStatus::timeout;
    }));
    ASSERT_EQ(st, CanReadStatus::frame);
    EXPECT_EQ(r.frame, CanFrame::base(0x185, pos));
    EXPECT_TRUE(r.kernel_timestamp);
    EXPECT_GE(r.received, before);
    EXPECT_LE(r.received, now_monotonic());
    EXPECT_EQ(rx.read(r, 50), CanReadStatus::timeout);  // nothing else passed the filter
}

// Frames in the three shapes a bus carries, as can-utils writes them ("<id>#<data>", candump -L).
struct ToolFrame {
    const char* text;
    CanFrame frame;
};
std::vector<ToolFrame> tool_frames() {
    const std::uint8_t pos[] = {0x45, 0x23, 0x01, 0x00};
    const std::uint8_t three[] = {0xFF, 0x00, 0x7F};
    CanFrame ext = CanFrame::base(0x1ABCDEF0, three);
    ext.extended = true;
    CanFrame rtr;
    rtr.id = 0x705;
    rtr.remote = true;
    rtr.length = 1;
    return {{"185#45230100", CanFrame::base(0x185, pos)}, {"1ABCDEF0#FF007F", ext}, {"705#R1", rtr}};
}

#define REQUIRE_CAN_UTILS()                                                           \
    if (!test_support::have_tool("cansend") || !test_support::have_tool("candump")) { \
        GTEST_SKIP() << "cansend/candump (can-utils) not installed";                  \
    }

// can-utils' cansend puts frames on the bus; the driver reads exactly those frames.
TEST(SocketCan, ReadsWhatCansendSends) {
    REQUIRE_VCAN(iface);
    REQUIRE_CAN_UTILS();
    SocketCanOptions opt;
    opt.interface = iface;
    SocketCan rx(opt);
    for (const ToolFrame& t : tool_frames()) {
        bool ok = false;
        const std::string out = test_support::run("cansend " + iface + " " + t.text + " 2>&1", ok);
        ASSERT_TRUE(ok) << "cansend " << t.text << ": " << out;
        CanRead r;
        CanReadStatus st = CanReadStatus::timeout;
        ASSERT_TRUE(wait_until([&] {
            st = rx.read(r, 10);
            return st != CanReadStatus::timeout;
        })) << t.text;
        ASSERT_EQ(st, CanReadStatus::frame) << t.text;
        EXPECT_EQ(r.frame, t.frame) << t.text;
    }
}

// can-utils' candump sees the driver's frames as the frames it wrote.
TEST(SocketCan, CandumpSeesWhatItWrites) {
    REQUIRE_VCAN(iface);
    REQUIRE_CAN_UTILS();
    const auto log = std::filesystem::temp_directory_path() / ("vset-candump-" + std::to_string(::getpid()));
    // In the background, three frames at most: the test repeats its frames until candump has them.
    ASSERT_EQ(std::system(("timeout 30 candump -L -n 3 " + iface + " >" + log.string() + " 2>&1 &").c_str()), 0);
    SocketCanOptions opt;
    opt.interface = iface;
    SocketCan tx(opt);
    const std::vector<ToolFrame> frames = tool_frames();
    std::vector<std::string> lines;
    const bool got = wait_until(
        [&] {
            for (const ToolFrame& t : frames) {
                tx.write(t.frame);
            }
            std::this_thread::sleep_for(std::chrono::milliseconds(20));
            std::ifstream in(log);
            lines.clear();
            for (std::string l; std::getline(in, l);) {
                lines.push_back(l);
            }
            return lines.size() >= 3;
        },
        20.0);
    std::filesystem::remove(log);
    ASSERT_TRUE(got) << "candump wrote " << lines.size() << " lines";
    // Three consecutive frames of the repeated batch: each of ours once, "(<time>) <iface> <frame>".
    std::set<std::string> seen;
    for (const std::string& l : lines) {
        std::istringstream in(l);
        std::string stamp, dev, text;
        in >> stamp >> dev >> text;
        EXPECT_EQ(dev, iface) << l;
        seen.insert(text);
    }
    std::set<std::string> want;
    for (const ToolFrame& t : frames) {
        want.insert(t.text);
    }
    EXPECT_EQ(seen, want);
}

TEST(SocketCanEncoderSource, StartsNodesAndDecodesOverVcan) {
    REQUIRE_VCAN(iface);
    SocketCanOptions bus_opt;
    bus_opt.interface = iface;
    SocketCan bus(bus_opt);  // the test plays the encoders
    SocketCanEncoderSettings s;
    s.interface = iface;
    s.nodes.push_back(node(EncoderAxis::pan, 1, 4096, 4096));
    s.nodes.push_back(node(EncoderAxis::tilt, 2, 4096, 4096));
    SocketCanEncoderSource src("can", s);
    src.start();
    std::vector<CanFrame> seen;
    ASSERT_TRUE(wait_until([&] {
        CanRead r;
        if (bus.read(r, 10) == CanReadStatus::frame) {
            seen.push_back(r.frame);
        }
        return seen.size() >= 2;
    }));
    EXPECT_EQ(seen[0], cia406::nmt(cia406::NmtCommand::start, 1));
    EXPECT_EQ(seen[1], cia406::nmt(cia406::NmtCommand::start, 2));
    ASSERT_TRUE(bus.write(tpdo(1, 1024)));
    ASSERT_TRUE(bus.write(tpdo(3, 1)));  // not a configured node: the kernel filter drops it
    ASSERT_TRUE(bus.write(tpdo(2, 512)));
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 1;
    }));
    EXPECT_NEAR(pan_deg(got[0]), 90.0, 1e-9);
    EXPECT_NEAR(tilt_deg(got[0]), 45.0, 1e-9);
    const SourceHealth h = src.health();
    EXPECT_EQ(h.state, "running");
    EXPECT_EQ(h.frames_received, 2u);
    EXPECT_TRUE(h.rejected.empty());
    EXPECT_EQ(event(h, "timestamp fallbacks"), 0u);
}

}  // namespace
}  // namespace vset::drivers
