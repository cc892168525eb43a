// The OpenTrackIO source (drivers/opentrackio_source.hpp): unicast and multicast on loopback,
// every rejection over the wire, the static block, PTP timestamps, and its config.
#include "drivers/opentrackio_source.hpp"

#include <arpa/inet.h>
#include <net/if.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "config/reader.hpp"
#include "core/time.hpp"
#include "drivers/opentrackio.hpp"
#include "drivers/udp_socket.hpp"
#include "tests/support/source_table.hpp"
#include "tests/support/wait_until.hpp"
#include "tracking/camera.hpp"

namespace vset::drivers {
namespace {

namespace otio = opentrackio;
using Bytes = std::vector<std::uint8_t>;
using tracking::TrackingSample;

using test_support::wait_until;

std::uint64_t count(const std::map<std::string, std::uint64_t>& m, const std::string& key) {
    const auto it = m.find(key);
    return it == m.end() ? 0 : it->second;
}

otio::Sample camera(double pan_deg, std::optional<double> focal_mm = 18.0) {
    otio::Sample s;
    otio::Transform t;
    t.id = "Camera";
    t.x = 1.25;
    t.y = -3.5;
    t.z = 1.75;
    t.pan_deg = pan_deg;
    t.tilt_deg = -12.5;
    t.roll_deg = 0.75;
    s.transforms = {t};
    otio::Lens l;
    l.pinhole_focal_length_mm = focal_mm;
    l.focus_distance_m = 4.5;
    l.f_stop = 2.8;
    l.encoders.zoom = 0.625;
    l.encoders.focus = 0.25;
    s.lens = l;
    return s;
}

otio::Static sensor(double width_mm) {
    otio::Static st;
    st.sensor_width_mm = width_mm;
    st.sensor_height_mm = width_mm * 9.0 / 16.0;
    return st;
}

Bytes datagram(const otio::Sample& s, std::uint16_t seq, otio::Encoding e = otio::Encoding::json) {
    return otio::encode_datagram(static_cast<std::uint8_t>(e), seq, 0, true, otio::encode_payload(s, e));
}

Bytes raw_json(const std::string& text, std::uint16_t seq) {
    return otio::encode_datagram(1, seq, 0, true, Bytes(text.begin(), text.end()));
}

OpenTrackioSettings loopback() {
    OpenTrackioSettings s;
    s.bind = "127.0.0.1";
    s.port = 0;
    return s;
}

// Waits for `n` samples in total and returns them all.
std::vector<TrackingSample> drain_until(OpenTrackioSource& src, std::size_t n) {
    std::vector<TrackingSample> got;
    wait_until([&] {
        src.drain(got);
        return got.size() >= n;
    });
    return got;
}

void expect_camera(const TrackingSample& s, double pan_deg) {
    EXPECT_DOUBLE_EQ(s.pose.position.x, 1.25);
    EXPECT_DOUBLE_EQ(s.pose.position.y, -3.5);
    EXPECT_DOUBLE_EQ(s.pose.position.z, 1.75);
    const tracking::PanTiltRoll a = tracking::ptr_from_orientation(s.pose.orientation);
    EXPECT_NEAR(tracking::rad_to_deg(a.pan), pan_deg, 1e-9);
    EXPECT_NEAR(tracking::rad_to_deg(a.tilt), -12.5, 1e-9);
    EXPECT_NEAR(tracking::rad_to_deg(a.roll), 0.75, 1e-9);
    EXPECT_DOUBLE_EQ(s.focus_m, 4.5);
    EXPECT_DOUBLE_EQ(s.iris_fstop, 2.8);
    EXPECT_DOUBLE_EQ(s.zoom_raw, 0.625);
    EXPECT_DOUBLE_EQ(s.focus_raw, 0.25);
}

TEST(OpenTrackioSource, AcceptsJsonAndCborSamplesInVsetUnits) {
    OpenTrackioSettings s = loopback();
    s.timing.latency = Duration::from_ms(12.5);
    s.sensor_width_mm = 36.0;
    OpenTrackioSource src("otio", s);
    EXPECT_EQ(src.health().state, "stopped");
    src.start();
    ASSERT_NE(src.bound_port(), 0);
    EXPECT_EQ(src.health().state, "waiting for data");
    UdpSender tx("127.0.0.1", src.bound_port());
    const MonoInstant before = now_monotonic();
    ASSERT_TRUE(tx.send(datagram(camera(30.0), 1)));
    ASSERT_TRUE(tx.send(datagram(camera(-45.0), 2, otio::Encoding::cbor)));
    const std::vector<TrackingSample> got = drain_until(src, 2);
    ASSERT_EQ(got.size(), 2u);
    expect_camera(got[0], 30.0);
    expect_camera(got[1], -45.0);
    for (const TrackingSample& t : got) {
        // 18 mm on the configured 36 mm sensor: 90 degrees.
        EXPECT_NEAR(tracking::rad_to_deg(t.hfov), 90.0, 1e-12);
        // Arrival timestamps: the kernel receive stamp minus the latency.
        EXPECT_GE(t.received, before);
        EXPECT_EQ((t.received - t.t).ns, 12'500'000);
    }
    EXPECT_EQ(got[1].sequence, got[0].sequence + 1);
    const SourceHealth h = src.health();
    EXPECT_EQ(h.frames_received, 2u);
    EXPECT_EQ(h.samples_accepted, 2u);
    EXPECT_TRUE(h.rejected.empty());
    EXPECT_EQ(h.state, "running");
    src.stop();
    EXPECT_EQ(src.health().state, "stopped");
}

TEST(OpenTrackioSource, RejectsEveryKindOfBadDatagramByReason) {
    OpenTrackioSettings s = loopback();
    s.source_number = 3;  // (no multicast: the settings are set directly)
    OpenTrackioSource src("otio", s);
    src.start();
    UdpSender tx("127.0.0.1", src.bound_port());

    const Bytes good = datagram(camera(10.0), 100);
    std::vector<Bytes> bad;
    bad.push_back(Bytes(good.begin(), good.begin() + 10));  // short header
    Bytes id = good;
    id[1] = 'X';
    bad.push_back(id);  // bad identifier
    Bytes len = good;
    len.pop_back();
    bad.push_back(len);  // length mismatch
    Bytes sum = good;
    sum[20] ^= 0x01;
    bad.push_back(sum);                                                         // bad checksum
    bad.push_back(otio::encode_datagram(0x03, 101, 0, true, Bytes{'{', '}'}));  // unsupported encoding
    bad.push_back(otio::encode_datagram(0x80, 102, 0, true, Bytes{'{', '}'}));  // vendor-specific
    bad.push_back(good);                                                        // accepted (the first copy)
    bad.push_back(good);                                                        // duplicate
    bad.push_back(raw_json("{\"transforms\": [", 103));                         // malformed payload
    bad.push_back(otio::encode_datagram(2, 104, 0, true, Bytes{0xff}));         // malformed payload (CBOR)
    bad.push_back(raw_json("{\"timing\": {\"sequenceNumber\": 1}}", 105));      // no transform
    otio::Sample other = camera(10.0);
    other.source_number = 4;
    bad.push_back(datagram(other, 106));  // source number mismatch
    const Bytes payload = otio::encode_payload(camera(20.0), otio::Encoding::json);
    const auto segs = otio::encode_segments(1, 107, payload, 64);
    ASSERT_GE(segs.size(), 3u);
    bad.push_back(segs[0]);  // stored, then abandoned by 108: incomplete payload
    otio::Sample mine = camera(15.0);
    mine.source_number = 3;
    bad.push_back(datagram(mine, 108));  // accepted; abandons 107
    bad.push_back(segs[1]);              // stale segment (107 was given up)
    const auto segs2 = otio::encode_segments(1, 109, payload, 64);
    bad.push_back(segs2[0]);
    bad.push_back(otio::encode_datagram(1, 109, 10, false, Bytes(64, 'y')));     // overlapping segment
    bad.push_back(otio::encode_datagram(1, 109, 0, false, {}));                  // bad segment (empty)
    bad.push_back(otio::encode_datagram(1, 109, 0x7FFFFFFF, true, Bytes{'x'}));  // payload too large
    Bytes big = otio::encode_datagram(1, 110, 0, true, Bytes(otio::kMaxSegmentPayload, ' '));
    big.resize(big.size() + 10, ' ');
    bad.push_back(big);  // datagram too large (for the receive buffer)
    const Bytes last = datagram(camera(25.0), 111);
    bad.push_back(last);
    for (const Bytes& b : bad) {
        ASSERT_TRUE(tx.send(b)) << std::strerror(tx.last_error());
    }
    // The three good ones, in order: everything sent before the last has been looked at.
    const std::vector<TrackingSample> got = drain_until(src, 3);
    ASSERT_EQ(got.size(), 3u);
    expect_camera(got[2], 25.0);
    const SourceHealth h = src.health();
    EXPECT_EQ(h.frames_received, bad.size());
    EXPECT_EQ(h.samples_accepted, 3u);
    EXPECT_EQ(count(h.rejected, "short header"), 1u);
    EXPECT_EQ(count(h.rejected, "bad identifier"), 1u);
    EXPECT_EQ(count(h.rejected, "length mismatch"), 1u);
    EXPECT_EQ(count(h.rejected, "bad checksum"), 1u);
    EXPECT_EQ(count(h.rejected, "unsupported encoding"), 1u);
    EXPECT_EQ(count(h.rejected, "vendor-specific encoding"), 1u);
    EXPECT_EQ(count(h.rejected, "duplicate"), 1u);
    EXPECT_EQ(count(h.rejected, "malformed payload"), 2u);
    EXPECT_EQ(count(h.rejected, "no transform"), 1u);
    EXPECT_EQ(count(h.rejected, "source number mismatch"), 1u);
    // 107 abandoned by 108, and 109 given up with its too-large segment.
    EXPECT_EQ(count(h.rejected, "incomplete payload"), 2u);
    EXPECT_EQ(count(h.rejected, "stale segment"), 1u);
    EXPECT_EQ(count(h.rejected, "overlapping segment"), 1u);
    EXPECT_EQ(count(h.rejected, "bad segment"), 1u);
    EXPECT_EQ(count(h.rejected, "payload too large"), 1u);
    EXPECT_EQ(count(h.rejected, "datagram too large"), 1u);
    std::uint64_t total = 0;
    for (const auto& [reason, n] : h.rejected) {
        total += n;
    }
    // Every datagram is accounted for: accepted (3), stored as a segment (107 and 109 segment 0),
    // or rejected once; the two "incomplete payload" count payloads, not datagrams.
    EXPECT_EQ(total - 2 + 3 + 2, bad.size());
    src.stop();
}

TEST(OpenTrackioSource, SegmentsInAnyOrderMakeOneSample) {
    OpenTrackioSource src("otio", loopback());
    src.start();
    UdpSender tx("127.0.0.1", src.bound_port());
    otio::Sample s = camera(33.0);
    s.static_data = sensor(36.0);
    const auto segs = otio::encode_segments(1, 65535, otio::encode_payload(s, otio::Encoding::json), 100);
    ASSERT_GE(segs.size(), 3u);
    for (auto it = segs.rbegin(); it != segs.rend(); ++it) {
        ASSERT_TRUE(tx.send(*it));
    }
    // Then sequence 0 (after the wrap), with a duplicated middle segment.
    const auto next = otio::encode_segments(2, 0, otio::encode_payload(camera(34.0), otio::Encoding::cbor), 60);
    ASSERT_GE(next.size(), 3u);
    ASSERT_TRUE(tx.send(next[1]));
    ASSERT_TRUE(tx.send(next[1]));
    ASSERT_TRUE(tx.send(next[0]));
    for (std::size_t i = 2; i < next.size(); ++i) {
        ASSERT_TRUE(tx.send(next[i]));
    }
    const std::vector<TrackingSample> got = drain_until(src, 2);
    ASSERT_EQ(got.size(), 2u);
    expect_camera(got[0], 33.0);
    expect_camera(got[1], 34.0);
    EXPECT_NEAR(tracking::rad_to_deg(got[1].hfov), 90.0, 1e-12);  // the static block of the first
    const SourceHealth h = src.health();
    EXPECT_EQ(count(h.events, "segmented samples"), 2u);
    EXPECT_EQ(count(h.rejected, "duplicate"), 1u);
    EXPECT_EQ(h.rejected.size(), 1u);
}

TEST(OpenTrackioSource, StaticBlockGivesTheSensorWidthForTheFieldOfView) {
    OpenTrackioSource src("otio", loopback());
    // Fed directly (not started): the same pipeline as the I/O thread.
    const MonoInstant t0 = now_monotonic();
    src.handle_datagram(datagram(camera(1.0, 18.0), 1), t0);  // no sensor width known yet
    otio::Sample stat;
    stat.static_data = sensor(36.0);
    src.handle_datagram(datagram(stat, 2), t0);  // static only
    src.handle_datagram(datagram(camera(2.0, 18.0), 3), t0);
    otio::Sample both = camera(3.0, 9.0);
    both.static_data = sensor(9.0);  // static and sample in one message: the new width applies
    src.handle_datagram(datagram(both, 4), t0);
    src.handle_datagram(datagram(camera(4.0, std::nullopt), 5), t0);  // no focal length
    std::vector<TrackingSample> got;
    src.drain(got);
    ASSERT_EQ(got.size(), 4u);
    EXPECT_EQ(got[0].hfov, 0.0);  // not reported
    EXPECT_NEAR(tracking::rad_to_deg(got[1].hfov), 90.0, 1e-12);
    EXPECT_NEAR(got[2].hfov, 2.0 * std::atan(9.0 / 18.0), 1e-15);
    EXPECT_EQ(got[3].hfov, 0.0);
    const SourceHealth h = src.health();
    EXPECT_EQ(count(h.events, "hfov unknown"), 1u);
    EXPECT_EQ(count(h.events, "static only"), 1u);
    EXPECT_EQ(count(h.events, "static blocks"), 2u);
    EXPECT_TRUE(h.rejected.empty());
}

TEST(OpenTrackioSource, ConfiguredSensorWidthUntilTheStaticBlock) {
    OpenTrackioSettings s = loopback();
    s.sensor_width_mm = 18.0;
    OpenTrackioSource src("otio", s);
    const MonoInstant t0 = now_monotonic();
    src.handle_datagram(datagram(camera(1.0, 9.0), 1), t0);
    otio::Sample st = camera(2.0, 9.0);
    st.static_data = sensor(36.0);
    src.handle_datagram(datagram(st, 2), t0);
    std::vector<TrackingSample> got;
    src.drain(got);
    ASSERT_EQ(got.size(), 2u);
    EXPECT_NEAR(tracking::rad_to_deg(got[0].hfov), 90.0, 1e-12);
    EXPECT_NEAR(got[1].hfov, 2.0 * std::atan(2.0), 1e-15);
}

TEST(OpenTrackioSource, PtpTimestampsAreMappedThroughTheHostTaiClock) {
    OpenTrackioSettings s = loopback();
    s.timestamps = OpenTrackioTimestamps::ptp;
    s.timing.latency = Duration::from_ms(2.0);
    OpenTrackioSource src("otio", s);
    src.start();
    UdpSender tx("127.0.0.1", src.bound_port());
    // A sample 40 ms old in TAI.
    const MonoInstant mono_instant = now_monotonic() - Duration::from_ms(40.0);
    const std::int64_t tai_ns = mono_instant.ns + tai_minus_monotonic_ns();
    otio::Sample a = camera(5.0);
    a.timing.sample_timestamp =
        otio::Timestamp{tai_ns / 1'000'000'000, static_cast<std::uint32_t>(tai_ns % 1'000'000'000)};
    otio::Sample b = camera(6.0);  // none: arrival
    otio::Sample c = camera(7.0);
    c.timing.sample_timestamp = otio::Timestamp{1, 0};  // 1970: another clock
    ASSERT_TRUE(tx.send(datagram(a, 1)));
    ASSERT_TRUE(tx.send(datagram(b, 2)));
    ASSERT_TRUE(tx.send(datagram(c, 3)));
    const std::vector<TrackingSample> got = drain_until(src, 3);
    ASSERT_EQ(got.size(), 3u);
    // The device's instant, minus the latency; the only error is reading the TAI offset twice.
    EXPECT_NEAR(static_cast<double>((got[0].t - (mono_instant - Duration::from_ms(2.0))).ns), 0.0, 1e6);
    EXPECT_LT(got[0].t, got[0].received - Duration::from_ms(30.0));
    EXPECT_EQ((got[1].received - got[1].t).ns, 2'000'000);
    EXPECT_EQ((got[2].received - got[2].t).ns, 2'000'000);
    const SourceHealth h = src.health();
    EXPECT_EQ(count(h.events, "no sample timestamp"), 1u);
    EXPECT_EQ(count(h.events, "implausible sample timestamp"), 1u);
}

// timestamps = "device": the tracker's clock is its own (another origin, 75 ppm fast); the fit
// against the arrivals (1 ms mean one-sided jitter) puts each sample at its true instant.
TEST(OpenTrackioSource, DeviceTimestampsAreFittedToTheHostClock) {
    OpenTrackioSettings s = loopback();
    s.timestamps = OpenTrackioTimestamps::device;
    s.timing.latency = Duration::from_ms(2.0);
    OpenTrackioSource src("otio", s);  // never started: datagrams are fed directly
    const TickClock fields(Rational{60000, 1001});
    const std::int64_t host0 = 50'000'000'000'000;  // ~14 h of uptime
    const std::int64_t device0 = 1'234'567'890'123'456'789;
    const auto device_ns = [&](std::int64_t k) {
        return device0 + std::llround(static_cast<double>(fields.instant_ns(k)) * (1.0 + 75e-6));
    };
    std::mt19937_64 rng(42);
    std::exponential_distribution<double> jitter(1e-6);  // mean 1 ms
    std::int64_t worst = 0;
    std::vector<TrackingSample> got;
    for (std::int64_t k = 0; k < 1800; ++k) {
        const std::int64_t truth = host0 + fields.instant_ns(k);
        otio::Sample m = camera(static_cast<double>(k % 360));
        const std::int64_t d = device_ns(k);
        m.timing.sample_timestamp = otio::Timestamp{d / 1'000'000'000, static_cast<std::uint32_t>(d % 1'000'000'000)};
        src.handle_datagram(datagram(m, static_cast<std::uint16_t>(k)), MonoInstant{truth + std::llround(jitter(rng))});
        got.clear();
        src.drain(got);
        ASSERT_EQ(got.size(), 1u) << k;
        EXPECT_LE(got[0].t, got[0].received - Duration::from_ms(2.0));
        if (k >= 600) {  // after 10 s
            worst = std::max(worst, std::abs(got[0].t.ns + 2'000'000 - truth));
        }
    }
    EXPECT_LT(worst, 20'000);
    EXPECT_NEAR(src.device_clock_skew_ppm(), 75.0, 2.0);
    EXPECT_EQ(count(src.health().events, "device clock resets"), 0u);
    // The tracker restarts its clock from 0: one reset, and the sample is taken at its arrival.
    otio::Sample m = camera(1.0);
    m.timing.sample_timestamp = otio::Timestamp{0, 5};
    const MonoInstant r{host0 + fields.instant_ns(1800) + 300'000};
    src.handle_datagram(datagram(m, 1800), r);
    got.clear();
    src.drain(got);
    ASSERT_EQ(got.size(), 1u);
    EXPECT_EQ(got[0].t, r - Duration::from_ms(2.0));
    const SourceHealth h = src.health();
    EXPECT_EQ(count(h.events, "device clock resets"), 1u);
    EXPECT_EQ(count(h.events, "device clock steps back"), 1u);
    EXPECT_EQ(count(h.events, "no sample timestamp"), 0u);
}

TEST(OpenTrackioSource, PtpToMonotonicArithmetic) {
    const auto t = ptp_to_monotonic(otio::Timestamp{1'700'000'000, 250'000'000}, 1'699'999'000'000'000'000);
    ASSERT_TRUE(t);
    EXPECT_EQ(t->ns, 1'000'250'000'000LL);
    EXPECT_FALSE(ptp_to_monotonic(otio::Timestamp{9'000'000'001, 0}, 0));
    EXPECT_FALSE(ptp_to_monotonic(otio::Timestamp{1, 1'000'000'000}, 0));
    // CLOCK_TAI is ahead of CLOCK_MONOTONIC by about the time since 1970: decades, not seconds.
    EXPECT_GT(tai_minus_monotonic_ns(), 1'000'000'000LL * 86400 * 365 * 40);
}

TEST(OpenTrackioSource, SendersNotAllowedAreCounted) {
    OpenTrackioSettings s = loopback();
    s.allowed_senders = {"127.0.0.1"};
    OpenTrackioSource src("otio", s);
    src.start();
    UdpSender stranger("127.0.0.1", src.bound_port(), "127.0.0.2");
    UdpSender friendly("127.0.0.1", src.bound_port(), "127.0.0.1");
    ASSERT_TRUE(stranger.send(datagram(camera(1.0), 1)));
    ASSERT_TRUE(friendly.send(datagram(camera(2.0), 2)));
    ASSERT_TRUE(wait_until([&] {
        const SourceHealth h = src.health();
        return h.samples_accepted == 1 && count(h.rejected, "sender not allowed") == 1;
    }));
    std::vector<TrackingSample> got;
    src.drain(got);
    ASSERT_EQ(got.size(), 1u);
    expect_camera(got[0], 2.0);
}

TEST(OpenTrackioSource, AHalfSentPayloadIsGivenUpAfterASecond) {
    OpenTrackioSource src("otio", loopback());
    src.start();
    UdpSender tx("127.0.0.1", src.bound_port());
    const auto segs = otio::encode_segments(1, 7, otio::encode_payload(camera(1.0), otio::Encoding::json), 100);
    ASSERT_TRUE(tx.send(segs[0]));
    EXPECT_TRUE(wait_until([&] { return count(src.health().rejected, "incomplete payload") == 1; }));
    // The rest of it, late: stale.
    ASSERT_TRUE(tx.send(segs[1]));
    EXPECT_TRUE(wait_until([&] { return count(src.health().rejected, "stale segment") == 1; }));
    EXPECT_EQ(src.health().samples_accepted, 0u);
}

TEST(OpenTrackioSource, SecondSourceOnTheSamePortFailsLoudly) {
    OpenTrackioSource a("a", loopback());
    a.start();
    OpenTrackioSettings s = loopback();
    s.port = a.bound_port();
    OpenTrackioSource b("b", s);
    try {
        b.start();
        FAIL() << "expected DeviceError";
    } catch (const DeviceError& e) {
        EXPECT_NE(std::string(e.what()).find(std::to_string(s.port)), std::string::npos) << e.what();
    }
}

TEST(OpenTrackioSource, JoiningOnAMissingInterfaceNamesIt) {
    OpenTrackioSettings s = loopback();
    s.bind = "0.0.0.0";
    s.multicast_group = "239.135.1.9";
    s.interface_name = "nosuchif0";
    OpenTrackioSource src("otio", s);
    try {
        src.start();
        FAIL() << "expected DeviceError";
    } catch (const DeviceError& e) {
        EXPECT_NE(std::string(e.what()).find("nosuchif0"), std::string::npos) << e.what();
    }
}

// ---- Multicast on loopback ----

// Whether this host can loop a multicast datagram through `lo`, checked with plain sockets
// (independent of the code under test); `why` says what failed.
bool multicast_on_lo(std::string& why) {
    const unsigned lo = if_nametoindex("lo");
    if (lo == 0) {
        why = "no interface named lo";
        return false;
    }
    const int rx = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    const int tx = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_ANY);
    bool ok = ::bind(rx, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
    socklen_t len = sizeof a;
    ok = ok && ::getsockname(rx, reinterpret_cast<sockaddr*>(&a), &len) == 0;
    ip_mreqn m{};
    inet_pton(AF_INET, "239.135.1.250", &m.imr_multiaddr);
    m.imr_ifindex = static_cast<int>(lo);
    if (ok && ::setsockopt(rx, IPPROTO_IP, IP_ADD_MEMBERSHIP, &m, sizeof m) != 0) {
        why = std::string("IP_ADD_MEMBERSHIP on lo failed: ") + std::strerror(errno);
        ok = false;
    }
    ip_mreqn out{};
    out.imr_ifindex = static_cast<int>(lo);
    if (ok && ::setsockopt(tx, IPPROTO_IP, IP_MULTICAST_IF, &out, sizeof out) != 0) {
        why = std::string("IP_MULTICAST_IF lo failed: ") + std::strerror(errno);
        ok = false;
    }
    if (ok) {
        sockaddr_in to = a;
        to.sin_addr = m.imr_multiaddr;
        const char probe[] = "probe";
        if (::sendto(tx, probe, sizeof probe, 0, reinterpret_cast<sockaddr*>(&to), sizeof to) < 0) {
            why = std::string("sending to 239.135.1.250 on lo failed: ") + std::strerror(errno);
            ok = false;
        }
    }
    if (ok) {
        pollfd p{rx, POLLIN, 0};
        if (::poll(&p, 1, 2000) != 1) {
            why = "joined 239.135.1.250 on lo, but nothing came back within 2 s";
            ok = false;
        }
    }
    ::close(rx);
    ::close(tx);
    return ok;
}

UdpSender multicast_sender(const std::string& group, std::uint16_t port) {
    UdpSenderOptions o;
    o.address = group;
    o.port = port;
    o.local_address = "127.0.0.1";
    o.interface_name = "lo";
    o.connect = false;
    return UdpSender(o);
}

TEST(OpenTrackioMulticast, ReceivesItsGroupOnLoopback) {
    std::string why;
    if (!multicast_on_lo(why)) {
        GTEST_SKIP() << "multicast on lo does not work here: " << why;
    }
    OpenTrackioSettings s = loopback();
    s.bind = "0.0.0.0";
    s.multicast_group = opentrackio_multicast_group(17);
    s.interface_name = "lo";
    OpenTrackioSource src("otio", s);
    src.start();
    UdpSender tx = multicast_sender(s.multicast_group, src.bound_port());
    ASSERT_TRUE(tx.send(datagram(camera(12.0), 1))) << std::strerror(tx.last_error());
    ASSERT_TRUE(tx.send(datagram(camera(13.0), 2, otio::Encoding::cbor)));
    const std::vector<TrackingSample> got = drain_until(src, 2);
    ASSERT_EQ(got.size(), 2u);
    expect_camera(got[0], 12.0);
    expect_camera(got[1], 13.0);
}

// One tracker seen by several cameras: two daemons (vsetd@cam1, vsetd@cam2) join the same group
// on the same port and each gets every datagram; a unicast listener cannot take that port.
TEST(OpenTrackioMulticast, TwoInstancesShareAGroupAndEachGetsEveryDatagram) {
    std::string why;
    if (!multicast_on_lo(why)) {
        GTEST_SKIP() << "multicast on lo does not work here: " << why;
    }
    OpenTrackioSettings s = loopback();
    s.bind = "0.0.0.0";
    s.multicast_group = opentrackio_multicast_group(19);
    s.interface_name = "lo";
    OpenTrackioSource cam1("cam1", s);
    cam1.start();
    s.port = cam1.bound_port();
    OpenTrackioSource cam2("cam2", s);
    ASSERT_NO_THROW(cam2.start());
    UdpSender tx = multicast_sender(s.multicast_group, s.port);
    ASSERT_TRUE(tx.send(datagram(camera(21.0), 1))) << std::strerror(tx.last_error());
    ASSERT_TRUE(tx.send(datagram(camera(22.0), 2)));
    for (OpenTrackioSource* src : {&cam1, &cam2}) {
        const std::vector<TrackingSample> got = drain_until(*src, 2);
        ASSERT_EQ(got.size(), 2u) << src->name();
        expect_camera(got[0], 21.0);
        expect_camera(got[1], 22.0);
    }
    OpenTrackioSettings unicast = loopback();
    unicast.bind = "0.0.0.0";
    unicast.port = s.port;
    OpenTrackioSource other("unicast", unicast);
    EXPECT_THROW(other.start(), DeviceError);
}

TEST(OpenTrackioMulticast, OtherGroupsOnTheSamePortAreNotDelivered) {
    std::string why;
    if (!multicast_on_lo(why)) {
        GTEST_SKIP() << "multicast on lo does not work here: " << why;
    }
    OpenTrackioSettings s = loopback();
    s.bind = "0.0.0.0";
    s.multicast_group = "239.135.1.21";
    s.interface_name = "lo";
    OpenTrackioSource src("otio", s);
    src.start();
    // Someone else on this host joins 239.135.1.22 (on another port): the group then reaches lo,
    // and without IP_MULTICAST_ALL off the source would see its datagrams to its own port too.
    UdpReceiverOptions other;
    other.bind_address = "0.0.0.0";
    other.multicast_group = "239.135.1.22";
    other.interface_name = "lo";
    UdpReceiver neighbour(other);
    UdpSender to_other = multicast_sender("239.135.1.22", src.bound_port());
    UdpSender to_mine = multicast_sender(s.multicast_group, src.bound_port());
    ASSERT_TRUE(to_other.send(datagram(camera(1.0), 1)));
    ASSERT_TRUE(to_mine.send(datagram(camera(2.0), 2)));
    const std::vector<TrackingSample> got = drain_until(src, 1);
    ASSERT_EQ(got.size(), 1u);
    expect_camera(got[0], 2.0);
    EXPECT_EQ(src.health().frames_received, 1u);
}

TEST(OpenTrackioMulticast, ReceiverRefusesUnicastBindWithAGroup) {
    UdpReceiverOptions o;
    o.bind_address = "127.0.0.1";
    o.multicast_group = "239.135.1.1";
    EXPECT_THROW(UdpReceiver r(o), DeviceError);
    o.bind_address = "0.0.0.0";
    o.multicast_group = "10.0.0.1";
    EXPECT_THROW(UdpReceiver r(o), DeviceError);
    o.multicast_group = "";
    o.interface_name = "lo";
    EXPECT_THROW(UdpReceiver r(o), DeviceError);
}

// ---- Config ----

using test_support::source_table;

OpenTrackioSettings settings_of(const std::string& body) {
    auto doc = config::Document::parse_string("[[source]]\ntype = \"opentrackio\"\nname = \"o\"\n" + body, "t.toml");
    config::Table t = source_table(doc);
    return opentrackio_settings_from(t);
}

std::string config_error(const std::string& body) {
    try {
        settings_of(body);
    } catch (const config::ConfigError& e) {
        const std::string prefix = "source[0].";
        const std::string key = e.key.starts_with(prefix) ? e.key.substr(prefix.size()) : e.key;
        return key + ": " + e.what_expected;
    }
    return "no error";
}

TEST(OpenTrackioConfig, Defaults) {
    const OpenTrackioSettings s = settings_of("");
    EXPECT_EQ(s.bind, "127.0.0.1");
    EXPECT_EQ(s.port, 55555);
    EXPECT_FALSE(s.source_number);
    EXPECT_TRUE(s.multicast_group.empty());
    EXPECT_TRUE(s.interface_name.empty());
    EXPECT_EQ(s.timestamps, OpenTrackioTimestamps::arrival);
    EXPECT_EQ(s.checksum, otio::ChecksumVariant::standard);
    EXPECT_EQ(s.sensor_width_mm, 0.0);
    EXPECT_EQ(s.timing.latency.ns, 0);
    EXPECT_TRUE(s.mount.is_identity());
}

TEST(OpenTrackioConfig, SourceNumberSelectsTheRecommendedGroup) {
    const OpenTrackioSettings s = settings_of("source_number = 7\ninterface = \"eth0\"\n");
    EXPECT_EQ(s.source_number, 7u);
    EXPECT_EQ(s.multicast_group, "239.135.1.7");
    EXPECT_EQ(s.bind, "0.0.0.0");
    EXPECT_EQ(s.interface_name, "eth0");
    // An explicit group wins; "" is unicast.
    EXPECT_EQ(settings_of("source_number = 7\nmulticast_group = \"239.1.2.3\"\n").multicast_group, "239.1.2.3");
    const OpenTrackioSettings u = settings_of("source_number = 7\nmulticast_group = \"\"\n");
    EXPECT_TRUE(u.multicast_group.empty());
    EXPECT_EQ(u.bind, "127.0.0.1");
    EXPECT_EQ(settings_of("multicast_group = \"239.135.1.9\"\nbind = \"239.135.1.9\"\n").bind, "239.135.1.9");
}

TEST(OpenTrackioConfig, EveryKey) {
    const OpenTrackioSettings s = settings_of(
        "bind = \"0.0.0.0\"\nport = 6000\nallowed_senders = [\"10.0.0.5\"]\ntimestamps = \"ptp\"\n"
        "checksum = \"fletcher16-swapped\"\nsensor_width_mm = 9.59\nlatency_ms = 3.5\nsample_rate = \"59.94\"\n"
        "[source.mount]\nposition = [1.0, 2.0, 0.5]\n");
    EXPECT_EQ(s.bind, "0.0.0.0");
    EXPECT_EQ(s.port, 6000);
    EXPECT_EQ(s.allowed_senders, std::vector<std::string>{"10.0.0.5"});
    EXPECT_EQ(s.timestamps, OpenTrackioTimestamps::ptp);
    EXPECT_EQ(s.checksum, otio::ChecksumVariant::swapped);
    EXPECT_EQ(s.sensor_width_mm, 9.59);
    EXPECT_EQ(s.timing.latency.ns, 3'500'000);
    ASSERT_TRUE(s.timing.sample_rate);
    EXPECT_EQ(*s.timing.sample_rate, (Rational{60000, 1001}));
    EXPECT_EQ(s.mount.base.position, glm::dvec3(1.0, 2.0, 0.5));
    EXPECT_EQ(settings_of("checksum = \"fletcher16-mod255\"\n").checksum, otio::ChecksumVariant::mod255);
}

TEST(OpenTrackioConfig, DeviceTimestampsAndTheirClockLimits) {
    const OpenTrackioSettings s =
        settings_of("timestamps = \"device\"\n[source.device_clock]\nmax_skew_ppm = 200\njump_ms = 50\n");
    EXPECT_EQ(s.timestamps, OpenTrackioTimestamps::device);
    EXPECT_EQ(s.device_clock.max_skew_ppm, 200.0);
    EXPECT_EQ(s.device_clock.jump_threshold, Duration::from_ms(50.0));
    EXPECT_EQ(s.device_clock.ticks_per_second, (Rational{1'000'000'000, 1}));
    EXPECT_EQ(settings_of("timestamps = \"device\"\n").device_clock.max_skew_ppm, 500.0);
    EXPECT_EQ(config_error("[source.device_clock]\nmax_skew_ppm = 200\n").substr(0, 13), "device_clock:");
    EXPECT_EQ(config_error("timestamps = \"device\"\n[source.device_clock]\nmax_skew_ppm = 1e6\n").substr(0, 26),
              "device_clock.max_skew_ppm:");
    EXPECT_NE(config_error("timestamps = \"device\"\n[source.device_clock]\nwindow = 3\n").find("window"),
              std::string::npos);
}

TEST(OpenTrackioConfig, BadValuesAreLocated) {
    EXPECT_EQ(config_error("port = 0\n").substr(0, 5), "port:");
    EXPECT_EQ(config_error("source_number = 201\n").substr(0, 14), "source_number:");
    EXPECT_EQ(config_error("source_number = 0\n").substr(0, 14), "source_number:");
    EXPECT_EQ(config_error("multicast_group = \"10.1.2.3\"\n").substr(0, 16), "multicast_group:");
    EXPECT_EQ(config_error("interface = \"eth0\"\n").substr(0, 10), "interface:");  // unicast
    EXPECT_EQ(config_error("source_number = 1\ninterface = \"a-very-long-interface-name\"\n").substr(0, 10),
              "interface:");
    EXPECT_EQ(config_error("source_number = 1\nbind = \"127.0.0.1\"\n").substr(0, 5), "bind:");
    EXPECT_EQ(config_error("bind = \"localhost\"\n").substr(0, 5), "bind:");
    EXPECT_EQ(config_error("allowed_senders = [\"x\"]\n").substr(0, 16), "allowed_senders:");
    EXPECT_EQ(config_error("timestamps = \"gps\"\n").substr(0, 11), "timestamps:");
    EXPECT_EQ(config_error("checksum = \"crc\"\n").substr(0, 9), "checksum:");
    EXPECT_EQ(config_error("sensor_width_mm = 0\n").substr(0, 16), "sensor_width_mm:");
    EXPECT_EQ(config_error("sample_rate = \"fast\"\n").substr(0, 12), "sample_rate:");
    EXPECT_NE(config_error("colour = \"red\"\n").find("colour"), std::string::npos);
}

TEST(OpenTrackioConfig, TheRegistryBuildsIt) {
    const DriverInfo* d = find_driver("opentrackio");
    ASSERT_NE(d, nullptr);
    auto doc =
        config::Document::parse_string("[[source]]\ntype = \"opentrackio\"\nname = \"o\"\nport = 55560\n", "t.toml");
    config::Table t = source_table(doc);
    auto src = d->make("o", t);
    ASSERT_NE(src, nullptr);
    EXPECT_EQ(src->name(), "o");
    EXPECT_EQ(src->health().state, "stopped");  // nothing opened
}

}  // namespace
}  // namespace vset::drivers
