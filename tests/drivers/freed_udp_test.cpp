#include "drivers/freed_udp.hpp"

#include <chrono>
#include <future>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "core/time.hpp"
#include "drivers/freed.hpp"
#include "drivers/udp_socket.hpp"
#include "tests/support/wait_until.hpp"
#include "tracking/camera.hpp"

namespace vset::drivers {
namespace {

using tracking::TrackingSample;

using test_support::wait_until;

freed::D1 message(std::uint8_t camera, double pan) {
    freed::D1 m;
    m.camera = camera;
    m.pan_deg = pan;
    m.tilt_deg = -12.5;
    m.roll_deg = 0.25;
    m.x_mm = 1000.0;
    m.y_mm = -2500.5;
    m.z_mm = 1500.0;
    m.zoom = 0x8000;  // the middle of the default lens table
    m.focus = 0x1234;
    return m;
}

std::span<const std::uint8_t> bytes_of(const std::vector<std::uint8_t>& v) {
    return v;
}

FreedUdpSettings loopback_settings() {
    FreedUdpSettings s;
    s.bind = "127.0.0.1";
    s.port = 0;  // kernel picks a free port: no collisions between parallel test runs
    s.lens = default_freed_lens();
    return s;
}

std::uint64_t rejected(const SourceHealth& h, const std::string& reason) {
    const auto it = h.rejected.find(reason);
    return it == h.rejected.end() ? 0 : it->second;
}

TEST(FreedUdpSource, AcceptsValidRejectsGarbageByReason) {
    FreedUdpSettings s = loopback_settings();
    s.camera_id = 1;
    s.latency = Duration{7'500'000};
    FreedUdpSource src("cam-a", s);
    EXPECT_EQ(src.health().state, "stopped");
    src.start();
    ASSERT_NE(src.bound_port(), 0);
    UdpSender tx("127.0.0.1", src.bound_port());

    const MonoInstant before_send = now_monotonic();
    const auto valid0 = encode_d1(message(1, 10.0));
    const auto valid1 = encode_d1(message(1, -20.0));
    const auto valid2 = encode_d1(message(1, 30.5));
    std::vector<std::uint8_t> short_msg(valid0.begin(), valid0.end() - 1);
    std::vector<std::uint8_t> long_msg(valid0.begin(), valid0.end());
    long_msg.push_back(0);
    auto bad_sum = valid0;
    bad_sum[28] ^= 0x01;
    auto wrong_type = valid0;
    wrong_type[0] = 0xD2;
    wrong_type[28] = freed::checksum(std::span<const std::uint8_t>(wrong_type).first(28));
    std::mt19937 rng(7);
    std::vector<std::uint8_t> random29(29);
    for (auto& b : random29) {
        b = static_cast<std::uint8_t>(rng());
    }
    random29[0] = 0xD1;
    random29[28] = static_cast<std::uint8_t>(freed::checksum(std::span<const std::uint8_t>(random29).first(28)) + 1);
    std::vector<std::uint8_t> random17(17);
    for (auto& b : random17) {
        b = static_cast<std::uint8_t>(rng());
    }
    const std::vector<std::uint8_t> huge(2000, 0xD1);
    const auto other_camera = encode_d1(message(2, 10.0));

    ASSERT_TRUE(tx.send(valid0));
    ASSERT_TRUE(tx.send(bytes_of(short_msg)));
    ASSERT_TRUE(tx.send(bytes_of(long_msg)));
    ASSERT_TRUE(tx.send(bad_sum));
    ASSERT_TRUE(tx.send(valid1));
    ASSERT_TRUE(tx.send(wrong_type));
    ASSERT_TRUE(tx.send(bytes_of(random29)));
    ASSERT_TRUE(tx.send(bytes_of(random17)));
    ASSERT_TRUE(tx.send(bytes_of(huge)));
    ASSERT_TRUE(tx.send(other_camera));
    ASSERT_TRUE(tx.send(valid2));

    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return src.health().frames_received == 11 && got.size() == 3;
    })) << "frames "
        << src.health().frames_received << ", samples " << got.size();
    const MonoInstant after_drain = now_monotonic();

    const SourceHealth h = src.health();
    EXPECT_EQ(h.samples_accepted, 3u);
    EXPECT_EQ(h.queue_overflows, 0u);
    EXPECT_EQ(rejected(h, "wrong length"), 3u);  // 28, 30 and 17 bytes
    EXPECT_EQ(rejected(h, "bad checksum"), 2u);
    EXPECT_EQ(rejected(h, "wrong message type"), 1u);
    EXPECT_EQ(rejected(h, "datagram too large"), 1u);
    EXPECT_EQ(rejected(h, "camera id mismatch"), 1u);
    EXPECT_EQ(h.rejected.size(), 5u);
    EXPECT_EQ(h.state, "running");
    EXPECT_EQ(h.last_sample, got.back().received);

    const double pans[] = {10.0, -20.0, 30.5};
    for (std::size_t i = 0; i < got.size(); ++i) {
        const TrackingSample& g = got[i];
        EXPECT_EQ(g.sequence, i);
        EXPECT_GE(g.received, before_send);
        EXPECT_LE(g.received, after_drain);
        EXPECT_EQ((g.received - g.t).ns, 7'500'000);
        EXPECT_DOUBLE_EQ(g.pose.position.x, 1.0);
        EXPECT_DOUBLE_EQ(g.pose.position.y, -2.5005);
        EXPECT_DOUBLE_EQ(g.pose.position.z, 1.5);
        const glm::dquat want = tracking::orientation_from_ptr(
            {tracking::deg_to_rad(pans[i]), tracking::deg_to_rad(-12.5), tracking::deg_to_rad(0.25)});
        EXPECT_NEAR(std::abs(glm::dot(g.pose.orientation, want)), 1.0, 1e-12);
        EXPECT_NEAR(tracking::rad_to_deg(tracking::ptr_from_orientation(g.pose.orientation).pan), pans[i], 1e-9);
        EXPECT_DOUBLE_EQ(g.hfov, tracking::deg_to_rad(32.5));  // 60 -> 5 degrees, halfway
        EXPECT_EQ(g.zoom_raw, 0x8000);
        EXPECT_EQ(g.focus_raw, 0x1234);
        EXPECT_EQ(g.focus_m, 0.0);
    }
    src.stop();
    EXPECT_EQ(src.health().state, "stopped");
}

TEST(FreedUdpSource, AnyCameraAcceptsEveryId) {
    FreedUdpSource src("any", loopback_settings());
    src.start();
    UdpSender tx("127.0.0.1", src.bound_port());
    for (int cam : {0, 7, 254, 255}) {
        ASSERT_TRUE(tx.send(encode_d1(message(static_cast<std::uint8_t>(cam), 1.0))));
    }
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 4;
    }));
    EXPECT_EQ(src.health().rejected.size(), 0u);
    EXPECT_EQ(got.front().t, got.front().received);  // zero latency
}

TEST(FreedUdpSource, SendersOutsideTheAllowListAreCounted) {
    FreedUdpSettings s = loopback_settings();
    s.allowed_senders = {"127.0.0.1"};
    FreedUdpSource src("allow", s);
    src.start();
    // The whole of 127/8 is local on Linux, so 127.0.0.2 is a second, distinct sender.
    UdpSender stranger("127.0.0.1", src.bound_port(), "127.0.0.2");
    UdpSender friend_("127.0.0.1", src.bound_port(), "127.0.0.1");
    ASSERT_TRUE(stranger.send(encode_d1(message(1, 1.0))));
    ASSERT_TRUE(stranger.send(encode_d1(message(1, 2.0))));
    ASSERT_TRUE(friend_.send(encode_d1(message(1, 3.0))));
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return src.health().frames_received == 3 && got.size() == 1;
    }));
    EXPECT_EQ(rejected(src.health(), "sender not allowed"), 2u);
    EXPECT_NEAR(tracking::rad_to_deg(tracking::ptr_from_orientation(got[0].pose.orientation).pan), 3.0, 1e-9);
}

TEST(FreedUdpSource, QueueOverflowIsCounted) {
    FreedUdpSource src("ovf", loopback_settings());
    src.start();
    UdpSender tx("127.0.0.1", src.bound_port());
    const std::uint64_t total = FreedUdpSource::kQueueCapacity + 100;
    const auto msg = encode_d1(message(1, 0.0));
    // In batches the socket buffer can always hold, so the kernel never drops one and the counts
    // below are exact.
    for (std::uint64_t sent = 0; sent < total;) {
        const std::uint64_t batch_end = std::min<std::uint64_t>(sent + 50, total);
        for (; sent < batch_end; ++sent) {
            ASSERT_TRUE(tx.send(msg));
        }
        ASSERT_TRUE(wait_until([&] { return src.health().frames_received == sent; }));
    }
    const SourceHealth h = src.health();
    EXPECT_EQ(h.samples_accepted, total);
    EXPECT_EQ(h.queue_overflows, total - FreedUdpSource::kQueueCapacity);
    std::vector<TrackingSample> got;
    src.drain(got);
    EXPECT_EQ(got.size(), FreedUdpSource::kQueueCapacity);
    // The queue keeps the oldest; the overflowing ones were the newest.
    EXPECT_EQ(got.front().sequence, 0u);
    EXPECT_EQ(got.back().sequence, FreedUdpSource::kQueueCapacity - 1);
}

TEST(FreedUdpSource, BindFailureNamesAddressAndPort) {
    UdpReceiverOptions o;
    UdpReceiver holder(o);  // occupies a port
    FreedUdpSettings s = loopback_settings();
    s.port = holder.port();
    FreedUdpSource src("busy", s);
    try {
        src.start();
        FAIL() << "start() should have thrown";
    } catch (const DeviceError& e) {
        const std::string what = e.what();
        EXPECT_NE(what.find("127.0.0.1:" + std::to_string(holder.port())), std::string::npos) << what;
        EXPECT_NE(what.find("Address already in use"), std::string::npos) << what;
    }
    EXPECT_EQ(src.health().state, "stopped");

    FreedUdpSettings far = loopback_settings();
    far.bind = "192.0.2.1";  // TEST-NET-1: not an address of this host
    far.port = 40123;
    FreedUdpSource nowhere("far", far);
    try {
        nowhere.start();
        FAIL() << "start() should have thrown";
    } catch (const DeviceError& e) {
        EXPECT_NE(std::string(e.what()).find("192.0.2.1:40123"), std::string::npos) << e.what();
    }
}

TEST(FreedUdpSource, StopReturnsAndReleasesThePort) {
    FreedUdpSource src("stop", loopback_settings());
    src.start();
    const std::uint16_t port = src.bound_port();
    // A hang guard only (10 s), not a performance expectation: stop() must not block on an idle
    // socket.
    auto stopped = std::async(std::launch::async, [&] { src.stop(); });
    ASSERT_EQ(stopped.wait_for(std::chrono::seconds(10)), std::future_status::ready);
    EXPECT_EQ(src.health().state, "stopped");
    EXPECT_EQ(src.bound_port(), 0);
    src.stop();  // idempotent
    // The socket is closed: the same port can be bound again.
    UdpReceiverOptions o;
    o.port = port;
    EXPECT_NO_THROW(UdpReceiver again(o));
}

TEST(FreedUdpSource, RestartsAfterStop) {
    FreedUdpSource src("restart", loopback_settings());
    src.start();
    src.stop();
    src.start();
    UdpSender tx("127.0.0.1", src.bound_port());
    ASSERT_TRUE(tx.send(encode_d1(message(1, 5.0))));
    std::vector<TrackingSample> got;
    EXPECT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() == 1;
    }));
}

TEST(UdpReceiver, KernelTimestampSenderAndTruncation) {
    UdpReceiverOptions o;
    o.buffer_size = 64;
    UdpReceiver rx(o);
    EXPECT_EQ(rx.endpoint(), "127.0.0.1:" + std::to_string(rx.port()));
    UdpSender tx("127.0.0.1", rx.port());
    Datagram d;
    EXPECT_EQ(rx.receive(d, 0), ReceiveStatus::timeout);

    const std::vector<std::uint8_t> small = {1, 2, 3, 4, 5};
    const MonoInstant before = now_monotonic();
    ASSERT_TRUE(tx.send(bytes_of(small)));
    ReceiveStatus st = ReceiveStatus::timeout;
    for (int i = 0; i < 200 && st == ReceiveStatus::timeout; ++i) {
        st = rx.receive(d, 10);
    }
    const MonoInstant after = now_monotonic();
    ASSERT_EQ(st, ReceiveStatus::datagram);
    EXPECT_EQ(std::vector<std::uint8_t>(d.bytes.begin(), d.bytes.end()), small);
    EXPECT_EQ(d.wire_size, 5u);
    EXPECT_TRUE(d.kernel_timestamp);
    EXPECT_GE(d.received, before);
    EXPECT_LE(d.received, after);
    EXPECT_EQ(format_ipv4(d.sender_address), "127.0.0.1");
    EXPECT_NE(d.sender_port, 0);

    const std::vector<std::uint8_t> big(300, 0xAB);
    ASSERT_TRUE(tx.send(bytes_of(big)));
    st = ReceiveStatus::timeout;
    for (int i = 0; i < 200 && st == ReceiveStatus::timeout; ++i) {
        st = rx.receive(d, 10);
    }
    EXPECT_EQ(st, ReceiveStatus::truncated);
    EXPECT_EQ(d.wire_size, 300u);
    EXPECT_EQ(rx.counters().truncated, 1u);
    EXPECT_EQ(rx.counters().datagrams, 2u);
    EXPECT_EQ(rx.counters().timestamp_fallbacks, 0u);
}

// A flood into a tiny receive buffer: what the kernel drops is counted (SO_RXQ_OVFL), so every
// datagram sent is either read or in kernel_drops. The count rides on the next datagram read,
// so one more is sent after the buffer has been drained.
TEST(UdpReceiver, KernelDropsOfAFullReceiveBufferAreCounted) {
    UdpReceiverOptions o;
    o.receive_buffer_bytes = 4096;  // a few datagrams' worth
    UdpReceiver rx(o);
    UdpSender tx("127.0.0.1", rx.port());
    const std::vector<std::uint8_t> payload(100, 0x5A);
    constexpr int kSent = 2000;
    for (int i = 0; i < kSent; ++i) {
        ASSERT_TRUE(tx.send(bytes_of(payload)));
    }
    Datagram d;
    while (rx.receive(d, 50) == ReceiveStatus::datagram) {
    }
    ASSERT_TRUE(tx.send(bytes_of(payload)));
    ASSERT_EQ(rx.receive(d, 1000), ReceiveStatus::datagram);
    EXPECT_GT(rx.counters().kernel_drops, 0u);
    EXPECT_LT(rx.counters().datagrams, static_cast<std::uint64_t>(kSent));
    EXPECT_EQ(rx.counters().datagrams + rx.counters().kernel_drops, static_cast<std::uint64_t>(kSent + 1));
}

TEST(UdpReceiver, RejectsBadAddresses) {
    UdpReceiverOptions o;
    o.bind_address = "localhost";  // names are not resolved: the config must say what it binds
    EXPECT_THROW(UdpReceiver rx(o), DeviceError);
    o.bind_address = "127.0.0.1";
    o.allowed_senders = {"10.0.0.300"};
    EXPECT_THROW(UdpReceiver rx(o), DeviceError);
    EXPECT_THROW(UdpSender tx("not-an-ip", 1), DeviceError);
}

TEST(Ipv4, ParseAndFormat) {
    std::uint32_t ip = 0;
    ASSERT_TRUE(parse_ipv4("192.168.1.20", ip));
    EXPECT_EQ(ip, 0xC0A80114u);
    EXPECT_EQ(format_ipv4(ip), "192.168.1.20");
    EXPECT_FALSE(parse_ipv4("192.168.1", ip));
    EXPECT_FALSE(parse_ipv4("", ip));
}

}  // namespace
}  // namespace vset::drivers
