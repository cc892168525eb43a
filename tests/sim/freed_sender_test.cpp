#include "sim/freed_sender.hpp"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <thread>
#include <vector>

#include "config/reader.hpp"
#include "drivers/freed.hpp"
#include "drivers/freed_profile.hpp"
#include "drivers/freed_sample.hpp"
#include "drivers/freed_udp.hpp"
#include "sim/camera_script.hpp"
#include "tracking/camera.hpp"

namespace vset::sim {
namespace {

namespace freed = drivers::freed;

constexpr double kAngleLsb = 1.0 / 32768.0;
constexpr double kMmLsb = 1.0 / 64.0;

// A plain loopback UDP socket on a kernel-chosen port.
class Receiver {
public:
    Receiver() {
        fd_ = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
        sockaddr_in a{};
        a.sin_family = AF_INET;
        a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
        a.sin_port = 0;
        EXPECT_EQ(::bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
        socklen_t len = sizeof a;
        ::getsockname(fd_, reinterpret_cast<sockaddr*>(&a), &len);
        port_ = ntohs(a.sin_port);
    }
    ~Receiver() { ::close(fd_); }
    std::uint16_t port() const { return port_; }
    // Waits up to timeout_ms for one datagram; empty on timeout.
    std::vector<std::uint8_t> receive(int timeout_ms, MonoInstant* when = nullptr) {
        pollfd p{fd_, POLLIN, 0};
        if (::poll(&p, 1, timeout_ms) != 1) {
            return {};
        }
        std::vector<std::uint8_t> buf(256);
        const ssize_t n = ::recv(fd_, buf.data(), buf.size(), 0);
        if (when) {
            *when = now_monotonic();
        }
        buf.resize(n > 0 ? static_cast<std::size_t>(n) : 0);
        return buf;
    }

private:
    int fd_ = -1;
    std::uint16_t port_ = 0;
};

FreedSenderSettings to(std::uint16_t port) {
    FreedSenderSettings s;
    s.host = "127.0.0.1";
    s.port = port;
    return s;
}

// The sample index whose low 16 bits are `spare` and whose instant is the latest at or before t.
std::int64_t sample_index(const TickClock& clock, MonoInstant t, std::uint16_t spare) {
    const std::int64_t latest = clock.last_tick_at_or_before(t.ns);
    return latest - ((latest - spare) & 0xFFFF);
}

TEST(FreedSender, SendsTheGroundTruthAsD1) {
    Receiver rx;
    FreedSenderSettings s = to(rx.port());
    s.camera_id = 7;
    s.latency_ms = 20.0;
    const CameraScript script = CameraScript::default_move();
    FreedSender sender(script, s);
    const TickClock clock(s.rate);
    sender.start();
    int got = 0;
    for (int i = 0; i < 400 && got < 20; ++i) {
        MonoInstant when;
        const auto bytes = rx.receive(100, &when);
        if (bytes.empty()) {
            continue;
        }
        ++got;
        const freed::DecodeResult r = freed::decode_d1(bytes);
        ASSERT_TRUE(r.ok()) << freed::reject_reason(r.reject);
        const freed::D1& m = r.message;
        EXPECT_EQ(m.camera, 7);
        // The latency is a lower bound on when a sample can arrive, so t_k <= when - latency.
        const std::int64_t k = sample_index(clock, when - Duration::from_ms(s.latency_ms), m.spare);
        const MonoInstant t{clock.instant_ns(k)};
        EXPECT_GE((when - t).ms(), s.latency_ms);
        const Keyframe truth = script.sample_at(t);
        EXPECT_NEAR(m.pan_deg, truth.pan_deg, 0.5 * kAngleLsb + 1e-12);
        EXPECT_NEAR(m.tilt_deg, truth.tilt_deg, 0.5 * kAngleLsb + 1e-12);
        EXPECT_NEAR(m.roll_deg, truth.roll_deg, 0.5 * kAngleLsb + 1e-12);
        EXPECT_NEAR(m.x_mm, truth.x_m * 1000.0, 0.5 * kMmLsb + 1e-9);
        EXPECT_NEAR(m.y_mm, truth.y_m * 1000.0, 0.5 * kMmLsb + 1e-9);
        EXPECT_NEAR(m.z_mm, truth.z_m * 1000.0, 0.5 * kMmLsb + 1e-9);
        const double zoom = s.lens.zoom_for_hfov(tracking::deg_to_rad(truth.hfov_deg));
        EXPECT_NEAR(static_cast<double>(m.zoom), zoom, 0.5 + 1e-9);
        // Read back through the lens, the zoom gives the true field of view to within a count.
        const double hfov = s.lens.hfov_for_zoom(m.zoom);
        const double per_count = std::abs(s.lens.hfov_for_zoom(m.zoom + 1.0) - hfov);
        EXPECT_NEAR(hfov, tracking::deg_to_rad(truth.hfov_deg), per_count);
        // And exactly what sample(k) predicts.
        const FreedSample predicted = sender.sample(k);
        EXPECT_TRUE(std::equal(bytes.begin(), bytes.end(), predicted.bytes.begin()));
    }
    sender.stop();
    EXPECT_EQ(got, 20);
    const FreedSenderCounters c = sender.counters();
    EXPECT_GE(c.sent, 20u);
    EXPECT_EQ(c.corrupted, 0u);
    EXPECT_EQ(c.dropped, 0u);
    EXPECT_EQ(c.send_errors, 0u);
}

TEST(FreedSender, CorruptProbabilityOneGivesOnlyBadChecksums) {
    Receiver rx;
    FreedSenderSettings s = to(rx.port());
    s.corrupt_probability = 1.0;
    s.rate = Rational{100, 1};
    FreedSender sender(CameraScript::default_move(), s);
    sender.start();
    int got = 0;
    for (int i = 0; i < 400 && got < 10; ++i) {
        const auto bytes = rx.receive(100);
        if (bytes.empty()) {
            continue;
        }
        ++got;
        EXPECT_EQ(freed::decode_d1(bytes).reject, freed::Reject::bad_checksum);
    }
    sender.stop();
    EXPECT_EQ(got, 10);
    const FreedSenderCounters c = sender.counters();
    EXPECT_EQ(c.corrupted, c.sent);
}

TEST(FreedSender, DropProbabilityOneSendsNothing) {
    Receiver rx;
    FreedSenderSettings s = to(rx.port());
    s.drop_probability = 1.0;
    s.rate = Rational{200, 1};
    FreedSender sender(CameraScript::default_move(), s);
    sender.start();
    for (int i = 0; i < 200 && sender.counters().dropped < 5; ++i) {
        EXPECT_TRUE(rx.receive(10).empty());
    }
    sender.stop();
    EXPECT_GE(sender.counters().dropped, 5u);
    EXPECT_EQ(sender.counters().sent, 0u);
    EXPECT_TRUE(rx.receive(0).empty());
}

TEST(FreedSender, NoiseDropsAndCorruptionHaveTheConfiguredStatistics) {
    FreedSenderSettings s = to(9);  // never started: sample() is pure
    s.noise_angle_deg = 0.1;
    s.noise_position_mm = 2.0;
    s.drop_probability = 0.25;
    s.corrupt_probability = 0.1;
    const CameraScript script = CameraScript::default_move();
    FreedSender sender(script, s);
    FreedSender same(script, s);
    const int n = 4000;
    double sum = 0, sum2 = 0, psum2 = 0;
    int drops = 0, corrupt = 0;
    for (int k = 0; k < n; ++k) {
        const FreedSample a = sender.sample(1'000'000 + k);
        const FreedSample b = same.sample(1'000'000 + k);
        ASSERT_EQ(a.bytes, b.bytes);  // a pure function of (seed, k)
        const Keyframe truth = script.sample_at(a.t);
        const double e = a.message.pan_deg - truth.pan_deg;
        sum += e, sum2 += e * e;
        const double ep = a.message.z_mm - truth.z_m * 1000.0;
        psum2 += ep * ep;
        drops += a.drop ? 1 : 0;
        corrupt += a.corrupt ? 1 : 0;
        EXPECT_EQ(freed::decode_d1(a.bytes).reject, a.corrupt ? freed::Reject::bad_checksum : freed::Reject::none);
    }
    EXPECT_NEAR(sum / n, 0.0, 0.01);
    EXPECT_NEAR(std::sqrt(sum2 / n), 0.1, 0.01);
    EXPECT_NEAR(std::sqrt(psum2 / n), 2.0, 0.2);
    EXPECT_NEAR(drops / double(n), 0.25, 0.03);
    EXPECT_NEAR(corrupt / double(n), 0.1, 0.02);
    // A different seed gives different noise.
    s.seed = 2;
    FreedSender other(script, s);
    EXPECT_NE(other.sample(1'000'000).bytes, sender.sample(1'000'000).bytes);
}

TEST(FreedSender, SampleInstantsAreTicksOfTheRateOnEpochZero) {
    FreedSenderSettings s = to(9);
    s.rate = Rational{60000, 1001};
    FreedSender sender(CameraScript::default_move(), s);
    EXPECT_EQ(sender.sample(0).t.ns, 0);
    EXPECT_EQ(sender.sample(60000).t.ns, 1001LL * 1'000'000'000);
    EXPECT_EQ(sender.sample(70000).message.spare, 70000 & 0xFFFF);
}

TEST(FreedSender, ParsesHostPort) {
    std::string h;
    std::uint16_t p = 0;
    parse_host_port("127.0.0.1:40000", h, p);
    EXPECT_EQ(h, "127.0.0.1");
    EXPECT_EQ(p, 40000);
    parse_host_port("[::1]:6301", h, p);
    EXPECT_EQ(h, "::1");
    EXPECT_EQ(p, 6301);
    parse_host_port("studio-hub:1111", h, p);
    EXPECT_EQ(h, "studio-hub");
    for (const char* bad : {"", "host", "host:", ":40000", "host:0", "host:65536", "host:12a", "::1:40000", "[::1]"}) {
        EXPECT_THROW(parse_host_port(bad, h, p), std::invalid_argument) << bad;
    }
    EXPECT_THROW(FreedSender(CameraScript::default_move(),
                             [] {
                                 FreedSenderSettings s;
                                 s.host = "no-such-host.invalid";
                                 return s;
                             }()),
                 std::runtime_error);
}

TEST(FreedSenderConfig, ReadsSettingsAndRejectsBadOnes) {
    auto doc = config::Document::parse_string(R"(
[sim.freed]
host = "10.0.0.5"
port = 6301
rate = "50"
latency_ms = 35
noise_angle_deg = 0.01
camera_id = 3
corrupt_probability = 0.5

[sim.freed.lens]
zoom = [0, 1000]
hfov_deg = [50, 10]
)",
                                              "freed.toml");
    auto t = doc->root().table("sim")->table("freed");
    const FreedSenderSettings s = freed_sender_settings_from(*t);
    EXPECT_EQ(s.host, "10.0.0.5");
    EXPECT_EQ(s.port, 6301);
    EXPECT_EQ(s.rate, (Rational{50, 1}));
    EXPECT_DOUBLE_EQ(s.latency_ms, 35.0);
    EXPECT_EQ(s.camera_id, 3);
    EXPECT_DOUBLE_EQ(s.corrupt_probability, 0.5);
    EXPECT_NEAR(s.lens.zoom_for_hfov(tracking::deg_to_rad(30.0)), 500.0, 1e-9);

    auto expect_error = [](const std::string& text, const std::string& key, int line) {
        auto d = config::Document::parse_string(text, "freed.toml");
        auto tt = d->root().table("sim")->table("freed");
        try {
            (void)freed_sender_settings_from(*tt);
            ADD_FAILURE() << "accepted: " << text;
        } catch (const config::ConfigError& e) {
            EXPECT_EQ(e.key, key) << e.what();
            EXPECT_EQ(e.line, line) << e.what();
        }
    };
    expect_error("[sim.freed]\nrate = \"59.9\"\n", "sim.freed.rate", 2);
    expect_error("[sim.freed]\nport = 0\n", "sim.freed.port", 2);
    expect_error("[sim.freed]\ndrop_probability = 1.5\n", "sim.freed.drop_probability", 2);
    expect_error("[sim.freed]\nlatency = 3\n", "sim.freed.latency", 2);
    expect_error("[sim.freed]\n[sim.freed.lens]\nzoom = [0, 1]\nhfov_deg = [50, 10]\nextra = 1\n",
                 "sim.freed.lens.extra", 5);
}

// Every vendor profile: what the daemon reads back through the same profile is the ground truth,
// within the wire's quantisation of each field.
TEST(FreedSender, EveryProfileCarriesTheTrueFieldOfView) {
    for (const auto p :
         {drivers::FreedProfile::generic, drivers::FreedProfile::sony, drivers::FreedProfile::panasonic,
          drivers::FreedProfile::zcam, drivers::FreedProfile::stype, drivers::FreedProfile::signed_center}) {
        FreedSenderSettings s = to(9);  // never started: sample() is pure
        s.profile = p;
        s.lens = drivers::default_lens_for(p);
        FreedSender sender(CameraScript::default_move(), s);
        drivers::FreedCommonSettings rx;
        rx.profile = p;
        rx.lens = drivers::default_lens_for(p);
        const char* name = drivers::freed_profile_name(p);
        for (std::int64_t k = 0; k < 18 * 60; k += 37) {
            const FreedSample fs = sender.sample(k);
            const freed::DecodeResult d = freed::decode_d1(fs.bytes);
            ASSERT_TRUE(d.ok()) << name;
            const tracking::TrackingSample got = drivers::sample_from_d1(d.message, rx, nullptr);
            const Keyframe truth = CameraScript::default_move().sample_at(fs.t);
            // One zoom count is 55 degrees over the range; Panasonic's 2730 counts are the
            // coarsest (0.02 degrees); Z-CAM's 0.01 mm of focal length is finer still.
            EXPECT_NEAR(tracking::rad_to_deg(got.hfov), truth.hfov_deg, 0.011) << name << " k=" << k;
            if (p == drivers::FreedProfile::zcam) {
                EXPECT_NEAR(got.focus_m, truth.focus_m, 0.5e-4) << "k=" << k;  // 0.1 mm
                EXPECT_DOUBLE_EQ(got.iris_fstop, 2.8);
            }
            if (p == drivers::FreedProfile::sony || p == drivers::FreedProfile::zcam) {
                EXPECT_EQ(*drivers::read_lens_fields(p, d.message).counter, static_cast<unsigned>(k & 0xF));
            }
        }
    }
}

TEST(FreedSender, SilencesFollowTheMovesClock) {
    FreedSenderSettings s = to(9);
    s.rate = Rational{100, 1};
    s.silence_every_s = 2.0;
    s.silence_s = 0.5;
    FreedSender sender(CameraScript::default_move(), s);
    // Samples at k / 100 s: silent for the first half second of every two.
    EXPECT_TRUE(sender.sample(0).silent);
    EXPECT_TRUE(sender.sample(49).silent);
    EXPECT_FALSE(sender.sample(50).silent);
    EXPECT_FALSE(sender.sample(199).silent);
    EXPECT_TRUE(sender.sample(200).silent);
}

// The wire's faults against the real UDP source: bursts lose nothing, truncated datagrams are
// rejected by reason, and after a silence samples come back.
TEST(FreedSender, BurstsTruncationAndSilenceAgainstTheDriver) {
    drivers::FreedUdpSettings rx;
    rx.port = 0;
    rx.lens = drivers::default_freed_lens();
    drivers::FreedUdpSource src("faults", rx);
    src.start();
    FreedSenderSettings s = to(src.bound_port());
    s.rate = Rational{200, 1};
    s.burst_length = 8;
    s.truncate_probability = 0.1;
    s.silence_every_s = 1.0;
    s.silence_s = 0.3;
    FreedSender sender(CameraScript::default_move(), s);
    sender.start();
    std::vector<tracking::TrackingSample> got;
    const MonoInstant deadline = now_monotonic() + Duration::from_seconds(10.0);
    // Run through at least two silences.
    while (now_monotonic() < deadline && (sender.counters().silenced < 120 || got.size() < 200)) {
        src.drain(got);
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    sender.stop();
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    src.drain(got);
    const FreedSenderCounters c = sender.counters();
    const drivers::SourceHealth h = src.health();
    ASSERT_GT(c.silenced, 0u);
    ASSERT_GT(c.truncated, 0u);
    // Every datagram the sender handed the kernel is accounted for: accepted or rejected.
    EXPECT_EQ(h.frames_received, c.sent);
    EXPECT_EQ(h.rejected.at("wrong length"), c.truncated);
    EXPECT_EQ(h.samples_accepted, c.sent - c.truncated);
    EXPECT_EQ(got.size(), h.samples_accepted);
    // A silence shows as a gap of about 0.3 s between samples, and samples follow it: the source
    // recovered by itself.
    std::size_t after_gap = 0;
    bool gap = false;
    for (std::size_t i = 1; i < got.size(); ++i) {
        if ((got[i].received - got[i - 1].received).seconds() > 0.25) {
            gap = true;
            after_gap = 0;
        } else if (gap) {
            ++after_gap;
        }
    }
    EXPECT_TRUE(gap);
    EXPECT_GE(after_gap, 10u);
}

}  // namespace
}  // namespace vset::sim
