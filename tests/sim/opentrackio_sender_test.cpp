// The simulated OpenTrackIO tracker (sim/opentrackio_sender.hpp): round trips through the real
// driver against the ground truth, the datagrams it predicts, its faults and its config.
#include "sim/opentrackio_sender.hpp"

#include <arpa/inet.h>
#include <net/if.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <map>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "config/reader.hpp"
#include "drivers/opentrackio.hpp"
#include "drivers/opentrackio_source.hpp"
#include "drivers/udp_socket.hpp"
#include "sim/sim_device.hpp"
#include "tests/support/wait_until.hpp"
#include "tracking/camera.hpp"

namespace vset::sim {
namespace {

namespace otio = drivers::opentrackio;
using Bytes = std::vector<std::uint8_t>;
using tracking::TrackingSample;

using test_support::wait_until;

std::uint64_t count(const std::map<std::string, std::uint64_t>& m, const std::string& key) {
    const auto it = m.find(key);
    return it == m.end() ? 0 : it->second;
}

drivers::OpenTrackioSettings loopback_source(drivers::OpenTrackioTimestamps ts) {
    drivers::OpenTrackioSettings s;
    s.bind = "127.0.0.1";
    s.port = 0;
    s.timestamps = ts;
    return s;
}

OpenTrackioSenderSettings to(std::uint16_t port) {
    OpenTrackioSenderSettings s;
    s.host = "127.0.0.1";
    s.port = port;
    s.rate = Rational{100, 1};
    return s;
}

// The tick nearest to t.
std::int64_t nearest_tick(const TickClock& clock, MonoInstant t) {
    return clock.last_tick_at_or_before(t.ns + clock.nominal_period().ns / 2);
}

// A driver sample against the ground truth at t_k, within the precision of the wire numbers
// (exact doubles) and the arithmetic of composing, decomposing and the lens formula.
void expect_truth(const TrackingSample& got, const CameraScript& script, MonoInstant t_k,
                  const OpenTrackioSenderSettings& s, bool hfov_known = true) {
    const Keyframe truth = script.sample_at(t_k);
    EXPECT_NEAR(got.pose.position.x, truth.x_m, 1e-12);
    EXPECT_NEAR(got.pose.position.y, truth.y_m, 1e-12);
    EXPECT_NEAR(got.pose.position.z, truth.z_m, 1e-12);
    const tracking::PanTiltRoll a = tracking::ptr_from_orientation(got.pose.orientation);
    EXPECT_NEAR(tracking::rad_to_deg(a.pan), truth.pan_deg, 1e-9);
    EXPECT_NEAR(tracking::rad_to_deg(a.tilt), truth.tilt_deg, 1e-9);
    EXPECT_NEAR(tracking::rad_to_deg(a.roll), truth.roll_deg, 1e-9);
    if (hfov_known) {
        EXPECT_NEAR(got.hfov, tracking::deg_to_rad(truth.hfov_deg), 1e-12);
    } else {
        EXPECT_EQ(got.hfov, 0.0);
    }
    EXPECT_EQ(got.focus_m, truth.focus_m);
    EXPECT_EQ(got.iris_fstop, s.f_stop);
}

struct RoundTrip {
    otio::Encoding encoding;
    int transforms;
    std::size_t max_segment;
};

class OpenTrackioRoundTrip : public ::testing::TestWithParam<RoundTrip> {};

TEST_P(OpenTrackioRoundTrip, DriverSamplesAreTheGroundTruth) {
    const RoundTrip p = GetParam();
    drivers::OpenTrackioSource src("otio", loopback_source(drivers::OpenTrackioTimestamps::ptp));
    src.start();
    OpenTrackioSenderSettings s = to(src.bound_port());
    s.encoding = p.encoding;
    s.transforms = p.transforms;
    s.max_segment_bytes = p.max_segment;
    s.latency_ms = 3.0;
    const CameraScript script = CameraScript::default_move();
    OpenTrackioSender sender(script, s);
    const TickClock clock(s.rate);
    sender.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 25;
    })) << got.size();
    sender.stop();
    std::set<std::int64_t> ks;
    for (const TrackingSample& t : got) {
        // PTP mode: t is the sample's own instant, mapped from TAI; it names its tick.
        const std::int64_t k = nearest_tick(clock, t.t);
        const MonoInstant t_k{clock.instant_ns(k)};
        EXPECT_LT(std::abs((t.t - t_k).ns), 1'000'000) << "the TAI offset read twice differs by more than 1 ms";
        EXPECT_GE((t.received - t_k).ms(), s.latency_ms);
        ks.insert(k);
        expect_truth(t, script, t_k, s);
    }
    EXPECT_EQ(ks.size(), got.size());  // every sample once
    const drivers::SourceHealth h = src.health();
    EXPECT_TRUE(h.rejected.empty());
    EXPECT_GE(count(h.events, "static blocks"), 1u);  // the first sample carries it
    EXPECT_EQ(count(h.events, "hfov unknown"), 0u);
    if (p.max_segment < 400) {
        EXPECT_EQ(count(h.events, "segmented samples"), h.samples_accepted);
    } else {
        EXPECT_EQ(count(h.events, "segmented samples"), 0u);
    }
    const OpenTrackioSenderCounters c = sender.counters();
    EXPECT_GE(c.samples, got.size());
    EXPECT_EQ(c.send_errors, 0u);
}

INSTANTIATE_TEST_SUITE_P(Encodings, OpenTrackioRoundTrip,
                         ::testing::Values(RoundTrip{otio::Encoding::json, 1, 1400},
                                           RoundTrip{otio::Encoding::cbor, 1, 1400},
                                           RoundTrip{otio::Encoding::json, 2, 200},
                                           RoundTrip{otio::Encoding::cbor, 2, 128}));

TEST(OpenTrackioSender, ArrivalModeStampsOnTheKernelReceiveTime) {
    drivers::OpenTrackioSettings rs = loopback_source(drivers::OpenTrackioTimestamps::arrival);
    drivers::OpenTrackioSource src("otio", rs);
    src.start();
    OpenTrackioSenderSettings s = to(src.bound_port());
    s.latency_ms = 5.0;
    const CameraScript script = CameraScript::default_move();
    OpenTrackioSender sender(script, s);
    const TickClock clock(s.rate);
    sender.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 10;
    }));
    sender.stop();
    for (const TrackingSample& t : got) {
        EXPECT_EQ(t.t, t.received);
        // Sent 5 ms after t_k (or later, on a busy machine): the sample is the ground truth of one
        // tick at least 5 ms before its arrival; the focus distance channel tells which.
        const std::int64_t latest = clock.last_tick_at_or_before((t.received - Duration::from_ms(s.latency_ms)).ns);
        std::int64_t k = latest;
        for (std::int64_t c = latest; c > latest - 50; --c) {
            if (script.sample_at(MonoInstant{clock.instant_ns(c)}).focus_m == t.focus_m) {
                k = c;
                break;
            }
        }
        expect_truth(t, script, MonoInstant{clock.instant_ns(k)}, s);
    }
}

// A plain loopback UDP socket on a kernel-chosen port.
class Receiver {
public:
    Receiver() {
        fd_ = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
        sockaddr_in a{};
        a.sin_family = AF_INET;
        a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
        EXPECT_EQ(::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
        socklen_t len = sizeof a;
        ::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &len);
        port_ = ntohs(a.sin_port);
    }
    ~Receiver() { ::close(fd_); }
    std::uint16_t port() const { return port_; }
    Bytes receive(int timeout_ms) {
        pollfd p{fd_, POLLIN, 0};
        if (::poll(&p, 1, timeout_ms) != 1) {
            return {};
        }
        Bytes buf(65536);
        const ssize_t n = ::recv(fd_, buf.data(), buf.size(), 0);
        buf.resize(n > 0 ? static_cast<std::size_t>(n) : 0);
        return buf;
    }

private:
    int fd_ = -1;
    std::uint16_t port_ = 0;
};

TEST(OpenTrackioSender, DatagramsAreWhatSampleKPredicts) {
    Receiver rx;
    OpenTrackioSenderSettings s = to(rx.port());
    s.static_interval_s = 0.1;  // every 10th sample at 100/s
    s.max_segment_bytes = 300;
    s.encoding = otio::Encoding::cbor;
    s.noise_angle_deg = 0.05;
    s.noise_position_mm = 1.0;
    const CameraScript script = CameraScript::default_move();
    OpenTrackioSender sender(script, s);
    sender.start();
    otio::Reassembler reasm;
    int samples = 0;
    int statics = 0;
    bool first = true;
    for (int i = 0; i < 2000 && samples < 30; ++i) {
        const Bytes d = rx.receive(100);
        if (d.empty()) {
            continue;
        }
        const otio::ParsedDatagram p = otio::parse_datagram(d);
        ASSERT_TRUE(p.ok()) << otio::reject_reason(p.reject);
        const auto o = reasm.add(p);
        ASSERT_FALSE(o.abandoned);
        if (o.status == otio::Reassembler::Status::pending) {
            continue;
        }
        ASSERT_EQ(o.status, otio::Reassembler::Status::complete);
        const otio::PayloadResult r = otio::decode_payload(o.encoding, o.payload);
        ASSERT_TRUE(r.ok) << r.error;
        const otio::Sample& m = r.sample;
        ++samples;
        // The header's sequence and timing.sequenceNumber are k mod 65536; the timestamp gives k.
        ASSERT_TRUE(m.timing.sample_timestamp);
        const auto t = drivers::ptp_to_monotonic(*m.timing.sample_timestamp, drivers::tai_minus_monotonic_ns());
        ASSERT_TRUE(t);
        const std::int64_t k = nearest_tick(TickClock(s.rate), *t);
        EXPECT_EQ(m.timing.sequence_number, k & 0xFFFF);
        EXPECT_EQ(o.sequence, k & 0xFFFF);
        const bool with_static = first || sender.static_due(k);
        EXPECT_EQ(m.static_data.has_value(), with_static) << k;
        statics += with_static ? 1 : 0;
        first = false;
        // Everything but the timestamp (which depends on the clocks when it was sent) is exact.
        const OpenTrackioSimSample want = sender.sample(k, with_static, 0);
        ASSERT_EQ(m.transforms.size(), 1u);
        const otio::Transform& a = m.transforms[0];
        const otio::Transform& b = want.message.transforms[0];
        EXPECT_EQ(a.x, b.x);
        EXPECT_EQ(a.y, b.y);
        EXPECT_EQ(a.z, b.z);
        EXPECT_EQ(a.pan_deg, b.pan_deg);
        EXPECT_EQ(a.tilt_deg, b.tilt_deg);
        EXPECT_EQ(a.roll_deg, b.roll_deg);
        EXPECT_EQ(m.lens->pinhole_focal_length_mm, want.message.lens->pinhole_focal_length_mm);
        EXPECT_EQ(m.source_number, 1);
        EXPECT_EQ(m.timing.sample_rate->num, 100);
        // The noise is there: the pose is not the truth.
        EXPECT_NE(a.pan_deg, script.sample_at(MonoInstant{TickClock(s.rate).instant_ns(k)}).pan_deg);
    }
    sender.stop();
    EXPECT_EQ(samples, 30);
    EXPECT_GE(statics, 3);
    EXPECT_LE(statics, 5);
    EXPECT_GT(sender.counters().segmented, 0u);  // a CBOR sample with its static block > 300 bytes
}

TEST(OpenTrackioSender, SampleIsPureAndFaultsShapeTheDatagrams) {
    OpenTrackioSenderSettings s = to(9);  // never started
    s.max_segment_bytes = 100;
    s.drop_probability = 0.1;
    s.duplicate_probability = 0.2;
    s.corrupt_probability = 0.15;
    s.segment_drop_probability = 0.1;
    s.reorder_probability = 0.3;
    const CameraScript script = CameraScript::default_move();
    OpenTrackioSender a(script, s);
    OpenTrackioSender b(script, s);
    const int n = 3000;
    int drops = 0, dups = 0, corrupt = 0, missing = 0, reordered = 0;
    for (int i = 0; i < n; ++i) {
        const std::int64_t k = 5'000'000 + i;
        const OpenTrackioSimSample x = a.sample(k, false, 37);
        const OpenTrackioSimSample y = b.sample(k, false, 37);
        ASSERT_EQ(x.datagrams, y.datagrams);  // a pure function of (seed, k)
        ASSERT_GE(x.segments.size(), 2u);     // 100-byte segments: always split
        drops += x.drop;
        dups += x.duplicate && !x.drop;
        corrupt += x.corrupt && !x.drop;
        missing += x.segment_dropped;
        reordered += x.reordered;
        if (x.drop) {
            EXPECT_TRUE(x.datagrams.empty());
            continue;
        }
        std::size_t expected = x.segments.size() - (x.segment_dropped ? 1 : 0);
        expected *= x.duplicate ? 2 : 1;
        ASSERT_EQ(x.datagrams.size(), expected);
        int bad = 0;
        for (const Bytes& d : x.datagrams) {
            bad += otio::parse_datagram(d).reject == otio::Reject::bad_checksum;
        }
        EXPECT_EQ(bad, x.corrupt ? (x.duplicate ? 2 : 1) : 0);
        if (x.reordered && !x.corrupt && !x.segment_dropped) {
            EXPECT_EQ(x.datagrams.front(), x.segments.back());
        }
        if (x.duplicate) {
            EXPECT_EQ(x.datagrams[0], x.datagrams[1]);
        }
    }
    EXPECT_NEAR(drops / double(n), 0.1, 0.02);
    EXPECT_NEAR(dups / double(n - drops), 0.2, 0.03);
    EXPECT_NEAR(corrupt / double(n - drops), 0.15, 0.03);
    EXPECT_NEAR(missing / double(n - drops), 0.1, 0.02);
    EXPECT_NEAR(reordered / double(n - drops), 0.3, 0.03);
    // The sample timestamp is t_k shifted by the offset given.
    const OpenTrackioSimSample z = a.sample(5'000'000, false, 1'000'000'000);
    const auto& ts = *z.message.timing.sample_timestamp;
    EXPECT_EQ(ts.seconds * 1'000'000'000 + ts.nanoseconds, z.t.ns + 1'000'000'000);
    // Another seed, other faults.
    s.seed = 2;
    OpenTrackioSender c(script, s);
    int differ = 0;
    for (int i = 0; i < 50; ++i) {
        differ += c.sample(5'000'000 + i, false, 37).datagrams != a.sample(5'000'000 + i, false, 37).datagrams;
    }
    EXPECT_GT(differ, 10);
}

TEST(OpenTrackioSender, NoiseHasTheConfiguredSigma) {
    OpenTrackioSenderSettings s = to(9);
    s.noise_angle_deg = 0.1;
    s.noise_position_mm = 2.0;
    const CameraScript script = CameraScript::default_move();
    OpenTrackioSender a(script, s);
    const int n = 4000;
    double sum = 0, sum2 = 0, psum2 = 0;
    for (int i = 0; i < n; ++i) {
        const OpenTrackioSimSample x = a.sample(1'000'000 + i, false, 0);
        const Keyframe truth = script.sample_at(x.t);
        const double e = x.message.transforms[0].pan_deg - truth.pan_deg;
        sum += e;
        sum2 += e * e;
        const double ep = (x.message.transforms[0].z - truth.z_m) * 1000.0;
        psum2 += ep * ep;
    }
    EXPECT_NEAR(sum / n, 0.0, 0.01);
    EXPECT_NEAR(std::sqrt(sum2 / n), 0.1, 0.01);
    EXPECT_NEAR(std::sqrt(psum2 / n), 2.0, 0.2);
}

TEST(OpenTrackioSender, TheDriverCountsInjectedFaultsAndKeepsGoing) {
    drivers::OpenTrackioSource src("otio", loopback_source(drivers::OpenTrackioTimestamps::ptp));
    src.start();
    OpenTrackioSenderSettings s = to(src.bound_port());
    s.rate = Rational{200, 1};
    s.max_segment_bytes = 150;
    s.duplicate_probability = 0.2;
    s.corrupt_probability = 0.1;
    s.segment_drop_probability = 0.1;
    s.reorder_probability = 0.3;
    s.drop_probability = 0.05;
    s.static_interval_s = 0.05;  // every 10th sample: the first one may be lost
    const CameraScript script = CameraScript::default_move();
    OpenTrackioSender sender(script, s);
    const TickClock clock(s.rate);
    sender.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        const drivers::SourceHealth h = src.health();
        return got.size() >= 60 && count(h.rejected, "duplicate") > 0 && count(h.rejected, "bad checksum") > 0 &&
               count(h.rejected, "incomplete payload") > 0;
    })) << got.size();
    sender.stop();
    // Until a static block gets through the field of view is unknown (0); from then on, known.
    bool known = false;
    for (const TrackingSample& t : got) {
        known = known || t.hfov != 0.0;
        expect_truth(t, script, MonoInstant{clock.instant_ns(nearest_tick(clock, t.t))}, s, known);
    }
    EXPECT_TRUE(known);
    const drivers::SourceHealth h = src.health();
    // Only the faults it injected: nothing malformed, nothing out of range.
    for (const auto& [reason, n] : h.rejected) {
        EXPECT_TRUE(reason == "duplicate" || reason == "bad checksum" || reason == "incomplete payload" ||
                    reason == "stale segment")
            << reason << " " << n;
    }
    // The tracker comes back after a pause: samples again.
    const std::size_t before = got.size();
    sender.start();
    EXPECT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= before + 10;
    }));
    sender.stop();
}

TEST(OpenTrackioSender, MulticastOnLoopback) {
    const unsigned lo = if_nametoindex("lo");
    drivers::OpenTrackioSettings rs = loopback_source(drivers::OpenTrackioTimestamps::ptp);
    rs.bind = "0.0.0.0";
    rs.multicast_group = drivers::opentrackio_multicast_group(5);
    rs.interface_name = "lo";
    rs.source_number = 5;
    drivers::OpenTrackioSource src("otio", rs);
    if (lo == 0) {
        GTEST_SKIP() << "no interface named lo";
    }
    try {
        src.start();
    } catch (const drivers::DeviceError& e) {
        GTEST_SKIP() << "cannot join a multicast group on lo here: " << e.what();
    }
    OpenTrackioSenderSettings s = to(src.bound_port());
    s.host = rs.multicast_group;
    s.interface_name = "lo";
    s.local_address = "127.0.0.1";
    s.source_number = 5;
    const CameraScript script = CameraScript::default_move();
    OpenTrackioSender sender(script, s);
    EXPECT_NE(sender.describe().find("multicast on lo"), std::string::npos) << sender.describe();
    const TickClock clock(s.rate);
    sender.start();
    std::vector<TrackingSample> got;
    const bool arrived = wait_until([&] {
        src.drain(got);
        return got.size() >= 10;
    });
    sender.stop();
    if (got.empty() && sender.counters().datagrams > 0) {
        GTEST_SKIP() << "joined 239.135.1.5 on lo, but multicast does not loop back on this host";
    }
    ASSERT_TRUE(arrived) << got.size();
    for (const TrackingSample& t : got) {
        expect_truth(t, script, MonoInstant{clock.instant_ns(nearest_tick(clock, t.t))}, s);
    }
    EXPECT_TRUE(src.health().rejected.empty());
}

// ---- Config ----

OpenTrackioSenderSettings settings_of(const std::string& body) {
    auto doc = config::Document::parse_string("[sim.opentrackio]\n" + body, "t.toml");
    auto t = doc->root().table("sim")->table("opentrackio");
    return opentrackio_sender_settings_from(*t);
}

TEST(OpenTrackioSenderConfig, DefaultsAndEveryKey) {
    const OpenTrackioSenderSettings d = settings_of("");
    EXPECT_EQ(d.host, "127.0.0.1");
    EXPECT_EQ(d.port, 55555);
    EXPECT_EQ(d.rate, (Rational{60000, 1001}));
    EXPECT_EQ(d.encoding, otio::Encoding::json);
    EXPECT_EQ(d.source_number, 1u);
    EXPECT_EQ(d.static_interval_s, 2.0);
    EXPECT_EQ(d.max_segment_bytes, 1400u);
    const OpenTrackioSenderSettings s = settings_of(
        "host = \"239.135.1.3\"\nport = 6000\ninterface = \"eth0\"\nlocal_address = \"192.0.2.2\"\n"
        "multicast_ttl = 4\nmulticast_loopback = false\nrate = \"50\"\nlatency_ms = 8\nencoding = \"cbor\"\n"
        "checksum = \"fletcher16-mod255\"\nsource_number = 3\ntransforms = 2\nstatic_interval_s = 1.5\n"
        "sensor_width_mm = 23.76\nsensor_height_mm = 13.37\nf_stop = 4\nmax_segment_bytes = 512\n"
        "noise_angle_deg = 0.01\nnoise_position_mm = 0.5\nseed = 9\ndrop_probability = 0.01\n"
        "duplicate_probability = 0.02\ncorrupt_probability = 0.03\nsegment_drop_probability = 0.04\n"
        "reorder_probability = 0.05\n");
    EXPECT_EQ(s.host, "239.135.1.3");
    EXPECT_EQ(s.port, 6000);
    EXPECT_EQ(s.interface_name, "eth0");
    EXPECT_EQ(s.local_address, "192.0.2.2");
    EXPECT_EQ(s.multicast_ttl, 4);
    EXPECT_FALSE(s.multicast_loopback);
    EXPECT_EQ(s.rate, (Rational{50, 1}));
    EXPECT_EQ(s.latency_ms, 8.0);
    EXPECT_EQ(s.encoding, otio::Encoding::cbor);
    EXPECT_EQ(s.checksum, otio::ChecksumVariant::mod255);
    EXPECT_EQ(s.source_number, 3u);
    EXPECT_EQ(s.transforms, 2);
    EXPECT_EQ(s.static_interval_s, 1.5);
    EXPECT_EQ(s.sensor_width_mm, 23.76);
    EXPECT_EQ(s.sensor_height_mm, 13.37);
    EXPECT_EQ(s.f_stop, 4.0);
    EXPECT_EQ(s.max_segment_bytes, 512u);
    EXPECT_EQ(s.noise_angle_deg, 0.01);
    EXPECT_EQ(s.noise_position_mm, 0.5);
    EXPECT_EQ(s.seed, 9u);
    EXPECT_EQ(s.drop_probability, 0.01);
    EXPECT_EQ(s.duplicate_probability, 0.02);
    EXPECT_EQ(s.corrupt_probability, 0.03);
    EXPECT_EQ(s.segment_drop_probability, 0.04);
    EXPECT_EQ(s.reorder_probability, 0.05);
}

TEST(OpenTrackioSenderConfig, BadValuesThrow) {
    for (const char* body : {"port = 0\n", "rate = \"5000\"\n", "encoding = \"xml\"\n", "transforms = 3\n",
                             "max_segment_bytes = 10\n", "source_number = 201\n", "drop_probability = 2\n",
                             "local_address = \"here\"\n", "checksum = \"crc\"\n", "unknown = 1\n"}) {
        EXPECT_THROW(settings_of(body), config::ConfigError) << body;
    }
}

TEST(OpenTrackioSenderConfig, TheSimTableBuildsIt) {
    const SimDeviceInfo* d = find_sim_device("opentrackio");
    ASSERT_NE(d, nullptr);
    auto doc = config::Document::parse_string("[sim.opentrackio]\nport = 55599\n", "t.toml");
    auto t = doc->root().table("sim")->table("opentrackio");
    auto dev = d->make(CameraScript::default_move(), *t);
    ASSERT_NE(dev, nullptr);
    EXPECT_NE(dev->describe().find("127.0.0.1:55599"), std::string::npos) << dev->describe();
    EXPECT_NE(dev->summary().find("sent 0 samples"), std::string::npos) << dev->summary();
}

}  // namespace
}  // namespace vset::sim
