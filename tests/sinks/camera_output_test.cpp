#include "sinks/camera_output.hpp"

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "config/reader.hpp"
#include "core/video_format.hpp"
#include "drivers/camera_wire.hpp"
#include "drivers/freed.hpp"
#include "drivers/freed_profile.hpp"
#include "drivers/freed_udp.hpp"
#include "drivers/opentrackio.hpp"
#include "drivers/opentrackio_source.hpp"
#include "drivers/source.hpp"
#include "drivers/udp_socket.hpp"
#include "sinks/freed_output.hpp"
#include "sinks/opentrackio_output.hpp"
#include "tests/support/test_pty.hpp"
#include "tests/support/wait_until.hpp"
#include "tracking/camera.hpp"

namespace vset::sinks {
namespace {

namespace otio = drivers::opentrackio;
using test_support::wait_until;
using tracking::deg_to_rad;
using tracking::rad_to_deg;

// FreeD's wire units (protocols.md): 1/32768 degree, 1/64 mm. Rounding to the nearest unit
// errs by at most half a unit per axis; three rotations each off by at most that compose to a
// rotation off by at most their sum.
constexpr double kAngleLsbDeg = 1.0 / 32768.0;
constexpr double kPositionLsbMm = 1.0 / 64.0;
constexpr double kRotationBoundDeg = 1.5 * kAngleLsbDeg + 1e-9;
constexpr double kPositionBoundM = 0.5 * kPositionLsbMm * 1e-3 + 1e-12;
// The generic default lens maps 0..0x10000 counts to 60..5 degrees: half a count of rounding.
constexpr double kHfovBoundDeg = 0.5 * 55.0 / 65536.0 + 1e-9;

VideoFormat format_1080i() {
    VideoFormat f;
    f.name = "1080i50";
    f.width = 1920;
    f.height = 1080;
    f.frame_rate = Rational{25, 1};
    f.scan = Scan::interlaced;
    f.field_order = FieldOrder::top_first;
    return f;
}

PublishedCamera camera_at(std::int64_t field, double pan, double tilt, double roll, glm::dvec3 pos, double hfov_deg) {
    PublishedCamera c;
    c.field_index = field;
    c.capture = MonoInstant{1'000'000'000LL + field * 20'000'000LL};
    c.capture_tai = TaiInstant{1'700'000'037'000'000'000LL + field * 20'000'000LL};
    c.camera.pose.position = pos;
    c.camera.pose.orientation = tracking::orientation_from_ptr({deg_to_rad(pan), deg_to_rad(tilt), deg_to_rad(roll)});
    c.camera.hfov = deg_to_rad(hfov_deg);
    c.camera.focus_m = 3.25;
    return c;
}

// The angle (degrees) of the rotation between two orientations.
double angle_between_deg(const glm::dquat& a, const glm::dquat& b) {
    const double d = std::min(1.0, std::abs(glm::dot(a, b)));
    return rad_to_deg(2.0 * std::acos(d));
}

glm::dquat orientation_of(const drivers::freed::D1& m) {
    return tracking::orientation_from_ptr({deg_to_rad(m.pan_deg), deg_to_rad(m.tilt_deg), deg_to_rad(m.roll_deg)});
}

std::shared_ptr<config::Document> parse(const std::string& text) {
    return config::Document::parse_string(text, "outputs.toml");
}

std::unique_ptr<CameraOutput> make(const std::string& text) {
    auto doc = parse(text);
    auto tables = doc->root().tables("tracking_output");
    EXPECT_EQ(tables.size(), 1u);
    return make_camera_output(tables.at(0));
}

std::uint64_t dropped(const CameraOutputHealth& h, const std::string& reason) {
    const auto it = h.dropped.find(reason);
    return it == h.dropped.end() ? 0 : it->second;
}
std::uint64_t events(const CameraOutputHealth& h, const std::string& name) {
    const auto it = h.events.find(name);
    return it == h.events.end() ? 0 : it->second;
}

// A set of cameras that reaches every quadrant, the 24-bit position range and the poles.
std::vector<PublishedCamera> test_cameras() {
    std::vector<PublishedCamera> v;
    v.push_back(camera_at(0, 0.0, 0.0, 0.0, {0.0, 0.0, 0.0}, 40.0));
    v.push_back(camera_at(1, 37.123456, -12.5, 0.3, {1.2345678, -2.5005, 1.5}, 30.0));
    v.push_back(camera_at(2, -179.99, 45.0, -7.77, {-100.0, 120.0, -3.0}, 5.0));
    v.push_back(camera_at(3, 179.5, -80.0, 170.0, {0.0078, -0.0078, 130.0}, 60.0));
    v.push_back(camera_at(4, 12.0, 89.9, 33.0, {3.0, 4.0, 5.0}, 17.5));
    return v;
}

// ---- FreeD: the encoder against the codec ----

TEST(FreedOutput, EncodesWithinTheWireQuantisation) {
    FreedOutputSettings s;
    s.camera_id = 7;
    for (const PublishedCamera& c : test_cameras()) {
        const FreedEncoded e = freed_d1_for(c, s);
        const auto bytes = drivers::freed::encode_d1(e.message);
        const drivers::freed::DecodeResult d = drivers::freed::decode_d1(bytes);
        ASSERT_TRUE(d.ok());
        EXPECT_EQ(d.message.camera, 7);
        EXPECT_LE(angle_between_deg(orientation_of(d.message), c.camera.pose.orientation), kRotationBoundDeg)
            << "field " << c.field_index;
        EXPECT_NEAR(d.message.x_mm * 1e-3, c.camera.pose.position.x, kPositionBoundM);
        EXPECT_NEAR(d.message.y_mm * 1e-3, c.camera.pose.position.y, kPositionBoundM);
        EXPECT_NEAR(d.message.z_mm * 1e-3, c.camera.pose.position.z, kPositionBoundM);
        // The same default lens a FreeD source reads it with.
        const double hfov = drivers::default_freed_lens().hfov_for_zoom(d.message.zoom);
        EXPECT_NEAR(rad_to_deg(hfov), rad_to_deg(c.camera.hfov), kHfovBoundDeg);
        EXPECT_EQ(d.message.spare, static_cast<std::uint16_t>(c.field_index));  // generic: the field index
        EXPECT_FALSE(e.position_clamped);
    }
}

TEST(FreedOutput, TiltAtThePolesGivesFiniteValidPacketsOfTheSameView) {
    FreedOutputSettings s;
    for (const double tilt : {90.0, -90.0}) {
        for (const double roll : {0.0, 25.0, -140.0}) {
            const PublishedCamera c = camera_at(9, 30.0, tilt, roll, {1.0, 2.0, 3.0}, 20.0);
            const auto bytes = drivers::freed::encode_d1(freed_d1_for(c, s).message);
            const drivers::freed::DecodeResult d = drivers::freed::decode_d1(bytes);
            ASSERT_TRUE(d.ok());
            EXPECT_TRUE(std::isfinite(d.message.pan_deg));
            EXPECT_NEAR(d.message.tilt_deg, tilt, 0.5 * kAngleLsbDeg + 1e-9);
            EXPECT_EQ(d.message.roll_deg, 0.0);  // not separable from pan there: pan carries it
            // What a receiver renders: the same view (within the tilt's quantisation; near the
            // pole a tiny tilt error can move pan/roll a lot, the view only by the error).
            EXPECT_LE(angle_between_deg(orientation_of(d.message), c.camera.pose.orientation), 1e-4)
                << "tilt " << tilt << " roll " << roll;
        }
    }
}

TEST(FreedOutput, PositionsBeyondTheWireRangeSaturateAndAreFlagged) {
    const PublishedCamera c = camera_at(1, 0.0, 0.0, 0.0, {200.0, -200.0, 1.0}, 30.0);
    const FreedEncoded e = freed_d1_for(c, FreedOutputSettings{});
    EXPECT_TRUE(e.position_clamped);
    const drivers::freed::DecodeResult d = drivers::freed::decode_d1(drivers::freed::encode_d1(e.message));
    ASSERT_TRUE(d.ok());
    EXPECT_DOUBLE_EQ(d.message.x_mm, 0x7FFFFF / 64.0);
    EXPECT_DOUBLE_EQ(d.message.y_mm, -0x800000 / 64.0);
}

TEST(FreedOutput, RawLensCountsPassThroughUnlessTurnedOff) {
    PublishedCamera c = camera_at(3, 10.0, 0.0, 0.0, {0.0, 0.0, 1.0}, 30.0);
    c.zoom_raw = 123456.0;
    c.focus_raw = 4321.0;
    FreedOutputSettings s;
    s.focus_counts = 99;
    FreedEncoded e = freed_d1_for(c, s);
    EXPECT_TRUE(e.raw_lens);
    EXPECT_EQ(e.message.zoom, 123456u);
    EXPECT_EQ(e.message.focus, 4321u);
    // Counts beyond the 24-bit field clamp rather than wrap.
    c.zoom_raw = 1e9;
    EXPECT_EQ(freed_d1_for(c, s).message.zoom, 0xFFFFFFu);

    s.raw_lens = false;
    e = freed_d1_for(c, s);
    EXPECT_FALSE(e.raw_lens);
    EXPECT_EQ(e.message.zoom, static_cast<std::uint32_t>(std::lround(s.lens.zoom_for_hfov(c.camera.hfov))));
    EXPECT_EQ(e.message.focus, 99u);
}

TEST(FreedOutput, ZcamSendsTheFocalLengthAndFocusDistance) {
    FreedOutputSettings s;
    s.profile = drivers::FreedProfile::zcam;
    s.lens = drivers::default_lens_for(s.profile);  // empty: from the sensor width
    s.sensor_width_mm = 23.76;
    const PublishedCamera c = camera_at(21, 0.0, 0.0, 0.0, {0.0, 0.0, 1.0}, 30.0);
    const FreedEncoded e = freed_d1_for(c, s);
    const drivers::FreedLensReading r = drivers::read_lens_fields(s.profile, e.message);
    ASSERT_TRUE(r.focal_length_mm && r.focus_m);
    const double f = 23.76 / (2.0 * std::tan(deg_to_rad(15.0)));  // 44.34 mm
    EXPECT_NEAR(*r.focal_length_mm, f, 0.005);                    // mm x100 on the wire
    EXPECT_NEAR(*r.focus_m, 3.25, 0.00005);                       // mm x10
    EXPECT_EQ(*r.counter, 21u % 16u);
}

// ---- FreeD over real transports ----

TEST(FreedUdpOutputTest, RoundTripThroughTheFreedSource) {
    drivers::FreedUdpSettings rs;
    rs.port = 0;
    rs.lens = drivers::default_freed_lens();
    drivers::FreedUdpSource source("listener", rs);
    source.start();
    ASSERT_NE(source.bound_port(), 0);

    auto out = make("[[tracking_output]]\ntype = \"freed-udp\"\naddress = \"127.0.0.1\"\ncamera_id = 4\nport = " +
                    std::to_string(source.bound_port()) + "\n");
    out->start(format_1080i());
    std::vector<tracking::TrackingSample> got;
    const auto cams = test_cameras();
    for (const PublishedCamera& c : cams) {
        const std::size_t before = got.size();
        out->publish(c);
        ASSERT_TRUE(wait_until([&] {
            source.drain(got);
            return got.size() > before;
        })) << "field "
            << c.field_index;
    }
    out->stop();
    source.stop();
    ASSERT_EQ(got.size(), cams.size());
    for (std::size_t i = 0; i < cams.size(); ++i) {
        const auto& c = cams[i].camera;
        EXPECT_LE(angle_between_deg(got[i].pose.orientation, c.pose.orientation), kRotationBoundDeg) << i;
        EXPECT_NEAR(got[i].pose.position.x, c.pose.position.x, kPositionBoundM) << i;
        EXPECT_NEAR(got[i].pose.position.y, c.pose.position.y, kPositionBoundM) << i;
        EXPECT_NEAR(got[i].pose.position.z, c.pose.position.z, kPositionBoundM) << i;
        EXPECT_NEAR(rad_to_deg(got[i].hfov), rad_to_deg(c.hfov), kHfovBoundDeg) << i;
    }
    const CameraOutputHealth h = out->health();
    EXPECT_EQ(h.published, cams.size());
    EXPECT_EQ(h.sent, cams.size());
    EXPECT_TRUE(h.dropped.empty());
    EXPECT_EQ(h.state, "stopped");
}

TEST(FreedUdpOutputTest, RefusedDestinationIsCountedAndNeverBlocks) {
    std::uint16_t port = 0;
    {
        drivers::UdpReceiverOptions o;  // a port that was free a moment ago, and is closed now
        drivers::UdpReceiver probe(o);
        port = probe.port();
    }
    auto out = make(
        "[[tracking_output]]\ntype = \"freed-udp\"\naddress = \"127.0.0.1\"\nport = " + std::to_string(port) + "\n");
    out->start(format_1080i());
    std::int64_t field = 0;
    // Loopback answers with ICMP port unreachable; the connected socket reports it on a later send.
    ASSERT_TRUE(wait_until([&] {
        out->publish(camera_at(field++, 1.0, 2.0, 3.0, {0.0, 0.0, 1.0}, 30.0));
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
        return dropped(out->health(), "destination refused") > 0;
    }));
    out->stop();
    const CameraOutputHealth h = out->health();
    std::uint64_t accounted = h.sent;
    for (const auto& [reason, n] : h.dropped) {
        accounted += n;
    }
    EXPECT_EQ(h.published, static_cast<std::uint64_t>(field));
    // Every field is sent or dropped with a reason (the last ones may still have been queued at stop()).
    EXPECT_LE(accounted, h.published);
    EXPECT_GE(accounted + QueuedCameraOutput::kQueueCapacity, h.published);
}

TEST(FreedUdpOutputTest, FieldsBeforeStartAndInvalidCamerasAreCounted) {
    drivers::UdpReceiverOptions o;
    drivers::UdpReceiver rx(o);
    auto out =
        make("[[tracking_output]]\ntype = \"freed-udp\"\naddress = \"127.0.0.1\"\nport = " + std::to_string(rx.port()) +
             "\n");
    out->publish(camera_at(0, 0.0, 0.0, 0.0, {0.0, 0.0, 0.0}, 30.0));
    EXPECT_EQ(dropped(out->health(), "not running"), 1u);
    out->start(format_1080i());
    PublishedCamera bad = camera_at(1, 0.0, 0.0, 0.0, {std::nan(""), 0.0, 0.0}, 30.0);
    out->publish(bad);
    ASSERT_TRUE(wait_until([&] { return dropped(out->health(), "invalid camera") == 1; }));
    bad = camera_at(2, 0.0, 0.0, 0.0, {0.0, 0.0, 0.0}, 0.0);  // no field of view
    out->publish(bad);
    ASSERT_TRUE(wait_until([&] { return dropped(out->health(), "invalid camera") == 2; }));
    PublishedCamera predicted = camera_at(3, 0.0, 0.0, 0.0, {0.0, 0.0, 0.0}, 30.0);
    predicted.predicted = true;
    out->publish(predicted);
    drivers::Datagram d;
    ASSERT_EQ(rx.receive(d, 5000), drivers::ReceiveStatus::datagram);
    const auto decoded = drivers::freed::decode_d1(d.bytes);
    ASSERT_TRUE(decoded.ok());
    EXPECT_EQ(decoded.message.spare, 3);  // the invalid fields never went out
    out->stop();
    EXPECT_EQ(events(out->health(), "predicted"), 1u);
    EXPECT_EQ(out->health().sent, 1u);
}

// The independent Python decoder of protocols.md reads the encoder's bytes the same way.
TEST(FreedOutput, ReferenceDecoderAgrees) {
    if (std::system("python3 --version > /dev/null 2>&1") != 0) {
        GTEST_SKIP() << "python3 is not available";
    }
    const auto cams = test_cameras();
    const std::string capture = ::testing::TempDir() + "/camera_output_freed.bin";
    {
        std::ofstream f(capture, std::ios::binary);
        for (const PublishedCamera& c : cams) {
            const auto b = drivers::freed::encode_d1(freed_d1_for(c, FreedOutputSettings{}).message);
            const char len[2] = {0, static_cast<char>(b.size())};
            f.write(len, 2);
            f.write(reinterpret_cast<const char*>(b.data()), static_cast<std::streamsize>(b.size()));
        }
    }
    const std::string cmd = std::string("python3 ") + VSET_SOURCE_DIR +
                            "/tests/decode/reference_decoder.py datagrams " + capture + " generic";
    std::FILE* p = ::popen(cmd.c_str(), "r");
    ASSERT_NE(p, nullptr);
    std::vector<std::string> lines;
    char buf[4096];
    while (std::fgets(buf, sizeof buf, p)) {
        lines.emplace_back(buf);
    }
    ASSERT_EQ(::pclose(p), 0);
    ASSERT_EQ(lines.size(), cams.size());
    auto field = [](const std::string& line, const std::string& key) {
        const auto at = line.find("\"" + key + "\":");
        EXPECT_NE(at, std::string::npos) << key << " in " << line;
        return std::stod(line.substr(at + key.size() + 3));
    };
    for (std::size_t i = 0; i < cams.size(); ++i) {
        const auto d = drivers::freed::decode_d1(drivers::freed::encode_d1(freed_d1_for(cams[i], {}).message));
        ASSERT_TRUE(d.ok());
        // The reference prints 6 decimals.
        EXPECT_NEAR(field(lines[i], "pan_deg"), d.message.pan_deg, 5e-7) << lines[i];
        EXPECT_NEAR(field(lines[i], "tilt_deg"), d.message.tilt_deg, 5e-7) << lines[i];
        EXPECT_NEAR(field(lines[i], "roll_deg"), d.message.roll_deg, 5e-7) << lines[i];
        EXPECT_NEAR(field(lines[i], "x_mm"), cams[i].camera.pose.position.x * 1e3, 0.5 * kPositionLsbMm + 5e-7);
        EXPECT_NEAR(field(lines[i], "y_mm"), cams[i].camera.pose.position.y * 1e3, 0.5 * kPositionLsbMm + 5e-7);
        EXPECT_NEAR(field(lines[i], "z_mm"), cams[i].camera.pose.position.z * 1e3, 0.5 * kPositionLsbMm + 5e-7);
        EXPECT_NEAR(field(lines[i], "hfov_deg"), rad_to_deg(cams[i].camera.hfov), kHfovBoundDeg + 5e-7);
        EXPECT_EQ(field(lines[i], "spare"), static_cast<double>(i));
    }
    std::remove(capture.c_str());
}

// Splits a serial capture into D1 frames (the encoder never sends anything between them).
std::vector<drivers::freed::D1> frames_of(const std::vector<std::uint8_t>& bytes) {
    std::vector<drivers::freed::D1> out;
    EXPECT_EQ(bytes.size() % drivers::freed::kD1Size, 0u);
    for (std::size_t at = 0; at + drivers::freed::kD1Size <= bytes.size(); at += drivers::freed::kD1Size) {
        const auto d = drivers::freed::decode_d1(std::span(bytes).subspan(at, drivers::freed::kD1Size));
        EXPECT_TRUE(d.ok()) << drivers::freed::reject_reason(d.reject);
        out.push_back(d.message);
    }
    return out;
}

TEST(FreedSerialOutputTest, RoundTripOverAPseudoTerminal) {
    test_support::TestPty pty;
    auto out = make("[[tracking_output]]\ntype = \"freed-serial\"\ndevice = \"" + pty.slave() +
                    "\"\ncamera_id = 2\nprofile = \"sony\"\n");
    out->start(format_1080i());
    EXPECT_EQ(out->health().state, "running");
    std::vector<std::uint8_t> bytes;
    const auto cams = test_cameras();
    for (const PublishedCamera& c : cams) {
        const std::size_t want = bytes.size() + drivers::freed::kD1Size;
        out->publish(c);
        ASSERT_TRUE(wait_until([&] {
            const auto more = pty.read_all();
            bytes.insert(bytes.end(), more.begin(), more.end());
            return bytes.size() >= want;
        }));
    }
    const auto frames = frames_of(bytes);
    ASSERT_EQ(frames.size(), cams.size());
    const tracking::LensTable sony = drivers::default_lens_for(drivers::FreedProfile::sony);
    for (std::size_t i = 0; i < cams.size(); ++i) {
        EXPECT_EQ(frames[i].camera, 2);
        EXPECT_LE(angle_between_deg(orientation_of(frames[i]), cams[i].camera.pose.orientation), kRotationBoundDeg);
        EXPECT_NEAR(frames[i].x_mm * 1e-3, cams[i].camera.pose.position.x, kPositionBoundM);
        // Sony's zoom range is 0..0x7AC0 over 60..5 degrees: half a count of that.
        EXPECT_NEAR(rad_to_deg(sony.hfov_for_zoom(frames[i].zoom)), rad_to_deg(cams[i].camera.hfov),
                    0.5 * 55.0 / 0x7AC0 + 1e-9);
        EXPECT_EQ(drivers::read_lens_fields(drivers::FreedProfile::sony, frames[i]).counter,
                  static_cast<unsigned>(cams[i].field_index % 16));
    }
    out->stop();
    EXPECT_EQ(out->health().sent, cams.size());
}

TEST(FreedSerialOutputTest, AVanishedDeviceIsCountedAndNeverBlocks) {
    auto pty = std::make_unique<test_support::TestPty>();
    auto out = make("[[tracking_output]]\ntype = \"freed-serial\"\ndevice = \"" + pty->slave() + "\"\n");
    out->start(format_1080i());
    out->publish(camera_at(0, 0.0, 0.0, 0.0, {0.0, 0.0, 1.0}, 30.0));
    ASSERT_TRUE(wait_until([&] { return out->health().sent == 1; }));
    pty->close();  // the adapter is pulled
    std::int64_t field = 1;
    ASSERT_TRUE(wait_until([&] {
        out->publish(camera_at(field++, 0.0, 0.0, 0.0, {0.0, 0.0, 1.0}, 30.0));
        const CameraOutputHealth h = out->health();
        return events(h, "device lost") == 1 && dropped(h, "no device") > 0;
    }));
    const CameraOutputHealth h = out->health();
    EXPECT_EQ(h.state, "waiting for device");
    EXPECT_NE(h.error.find(pty->slave()), std::string::npos) << h.error;
    EXPECT_EQ(h.sent, 1u);
    out->stop();
}

TEST(FreedSerialOutputTest, AMissingDeviceIsWaitedFor) {
    auto out = make("[[tracking_output]]\ntype = \"freed-serial\"\ndevice = \"/dev/vset-no-such-tty\"\n");
    EXPECT_NO_THROW(out->start(format_1080i()));
    EXPECT_EQ(out->health().state, "waiting for device");
    EXPECT_NE(out->health().error.find("/dev/vset-no-such-tty"), std::string::npos);
    out->publish(camera_at(0, 0.0, 0.0, 0.0, {0.0, 0.0, 1.0}, 30.0));
    ASSERT_TRUE(wait_until([&] { return dropped(out->health(), "no device") == 1; }));
    out->stop();
    EXPECT_EQ(out->health().state, "stopped");
}

TEST(FreedSerialOutputTest, AFullLineCostsFieldsNeverTheFieldLoop) {
    test_support::TestPty pty;  // nobody reads the master: the pty buffer fills
    auto out = make("[[tracking_output]]\ntype = \"freed-serial\"\ndevice = \"" + pty.slave() + "\"\n");
    out->start(format_1080i());
    std::int64_t field = 0;
    ASSERT_TRUE(wait_until([&] {
        out->publish(camera_at(field++, 0.0, 0.0, 0.0, {0.0, 0.0, 1.0}, 30.0));
        std::this_thread::sleep_for(std::chrono::microseconds(200));
        return dropped(out->health(), "device busy") > 0;
    }));
    out->stop();
    // What made it into the buffer is whole, valid frames, except at most the one the stalled
    // line cut short at the end (kStallTimeoutMs).
    auto bytes = pty.read_all();
    ASSERT_GT(bytes.size(), drivers::freed::kD1Size);
    bytes.resize(bytes.size() - bytes.size() % drivers::freed::kD1Size);
    const auto frames = frames_of(bytes);
    ASSERT_FALSE(frames.empty());
    // In field order (superseded fields leave gaps), none torn before the end.
    for (std::size_t i = 1; i < frames.size(); ++i) {
        EXPECT_GT(frames[i].spare, frames[i - 1].spare);
    }
}

// ---- OpenTrackIO ----

struct ReceivedSample {
    otio::Sample sample;
    std::uint16_t sequence = 0;
    std::uint32_t segments = 0;
};

// Receives and reassembles one sample with the project's decoder; nullopt on timeout.
std::optional<ReceivedSample> receive_sample(drivers::UdpReceiver& rx, otio::Reassembler& r, int timeout_ms) {
    const MonoInstant deadline = now_monotonic() + Duration::from_ms(timeout_ms);
    drivers::Datagram d;
    while (now_monotonic() < deadline) {
        if (rx.receive(d, 20) != drivers::ReceiveStatus::datagram) {
            continue;
        }
        const otio::ParsedDatagram p = otio::parse_datagram(d.bytes);
        EXPECT_TRUE(p.ok()) << otio::reject_reason(p.reject);
        if (!p.ok()) {
            continue;
        }
        const otio::Reassembler::Outcome o = r.add(p);
        if (o.status == otio::Reassembler::Status::complete) {
            const otio::PayloadResult pr = otio::decode_payload(o.encoding, o.payload);
            EXPECT_TRUE(pr.ok) << pr.error;
            return ReceivedSample{pr.sample, o.sequence, o.segments};
        }
    }
    return std::nullopt;
}

void expect_sample_matches(const ReceivedSample& got, const PublishedCamera& c, double sensor_width_mm) {
    const otio::Sample& s = got.sample;
    EXPECT_EQ(got.sequence, static_cast<std::uint16_t>(c.field_index));
    ASSERT_TRUE(s.timing.sequence_number);
    EXPECT_EQ(*s.timing.sequence_number, c.field_index);
    ASSERT_TRUE(s.timing.sample_timestamp);
    // Exact: TAI nanoseconds split into seconds and nanoseconds.
    EXPECT_EQ(s.timing.sample_timestamp->seconds * 1'000'000'000LL + s.timing.sample_timestamp->nanoseconds,
              c.capture_tai->ns);
    EXPECT_EQ(s.timing.mode, "internal");
    ASSERT_TRUE(s.timing.sample_rate);
    EXPECT_EQ(s.timing.sample_rate->num, 50);
    EXPECT_EQ(s.timing.sample_rate->denom, 1);
    ASSERT_EQ(s.transforms.size(), 1u);
    const tracking::Pose pose = otio::camera_pose(s.transforms);
    // JSON doubles in shortest round-trip form and CBOR float64 are exact; what remains is the
    // Euler round trip in double precision.
    EXPECT_LE(angle_between_deg(pose.orientation, c.camera.pose.orientation), 1e-9);
    EXPECT_NEAR(glm::length(pose.position - c.camera.pose.position), 0.0, 1e-12);
    ASSERT_TRUE(s.lens && s.lens->pinhole_focal_length_mm);
    EXPECT_NEAR(tracking::hfov_from_focal_length(*s.lens->pinhole_focal_length_mm, sensor_width_mm), c.camera.hfov,
                1e-12);
    ASSERT_TRUE(s.lens->focus_distance_m);
    EXPECT_DOUBLE_EQ(*s.lens->focus_distance_m, c.camera.focus_m);
}

TEST(OpenTrackioOutputTest, MulticastToTheSourceNumbersGroup) {
    drivers::UdpReceiverOptions ro;
    ro.bind_address = "0.0.0.0";
    ro.multicast_group = drivers::opentrackio_multicast_group(7);
    ro.interface_name = "lo";
    std::unique_ptr<drivers::UdpReceiver> rx;
    try {
        rx = std::make_unique<drivers::UdpReceiver>(ro);
    } catch (const drivers::DeviceError& e) {
        GTEST_SKIP() << "this machine refuses multicast on lo: " << e.what();
    }
    auto out = make("[[tracking_output]]\ntype = \"opentrackio\"\nsource_number = 7\ninterface = \"lo\"\nport = " +
                    std::to_string(rx->port()) + "\n");
    auto* otio_out = dynamic_cast<OpenTrackioOutput*>(out.get());
    ASSERT_NE(otio_out, nullptr);
    EXPECT_EQ(otio_out->destination().address, "239.135.1.7");  // the spec's sourceNumber convention
    try {
        out->start(format_1080i());
    } catch (const drivers::DeviceError& e) {
        GTEST_SKIP() << "this machine refuses multicast on lo: " << e.what();
    }
    otio::Reassembler r;
    const auto cams = test_cameras();
    for (std::size_t i = 0; i < cams.size(); ++i) {
        out->publish(cams[i]);
        const auto got = receive_sample(*rx, r, 3000);
        if (!got && i == 0) {
            GTEST_SKIP() << "multicast on lo delivered nothing here (no multicast route?)";
        }
        ASSERT_TRUE(got) << "field " << i;
        EXPECT_EQ(got->sample.source_number, 7);
        expect_sample_matches(*got, cams[i], 9.59);
        // The static block rides on the first sample only (the next is due in 2 s).
        EXPECT_EQ(got->sample.static_data.has_value(), i == 0);
        if (i == 0) {
            EXPECT_DOUBLE_EQ(*got->sample.static_data->sensor_width_mm, 9.59);
            EXPECT_EQ(*got->sample.static_data->resolution_width, 1920);
        }
    }
    out->stop();
    const CameraOutputHealth h = out->health();
    EXPECT_EQ(h.sent, cams.size());
    EXPECT_EQ(events(h, "static blocks"), 1u);
}

TEST(OpenTrackioOutputTest, SegmentedCborUnicastReassembles) {
    drivers::UdpReceiverOptions ro;
    drivers::UdpReceiver rx(ro);
    auto out = make(
        "[[tracking_output]]\ntype = \"opentrackio\"\naddress = \"127.0.0.1\"\nencoding = \"cbor\"\n"
        "max_segment_bytes = 64\nsensor_width_mm = 23.76\nstatic_interval_s = 0.01\nport = " +
        std::to_string(rx.port()) + "\n");
    out->start(format_1080i());
    otio::Reassembler r;
    const auto cams = test_cameras();
    for (const PublishedCamera& c : cams) {
        out->publish(c);
        const auto got = receive_sample(rx, r, 3000);
        ASSERT_TRUE(got);
        EXPECT_GT(got->segments, 1u);
        expect_sample_matches(*got, c, 23.76);
        EXPECT_TRUE(got->sample.static_data);  // every 10 ms: fields are 20 ms apart
    }
    out->stop();
}

TEST(OpenTrackioOutputTest, TiltAtThePolesGivesAFiniteSampleOfTheSameView) {
    for (const double tilt : {90.0, -90.0}) {
        const PublishedCamera c = camera_at(5, -60.0, tilt, 45.0, {1.0, 2.0, 3.0}, 20.0);
        const otio::Sample s =
            opentrackio_sample_for(c, OpenTrackioOutputSettings{}, c.capture_tai->ns, Rational{50, 1}, false, 0, 0);
        const auto payload = otio::encode_payload(s, otio::Encoding::json);
        const otio::PayloadResult back = otio::decode_payload(0x01, payload);  // rejects non-finite numbers
        ASSERT_TRUE(back.ok) << back.error;
        EXPECT_EQ(back.sample.transforms.at(0).roll_deg, 0.0);
        EXPECT_LE(angle_between_deg(otio::camera_pose(back.sample.transforms).orientation, c.camera.pose.orientation),
                  1e-6);
    }
}

TEST(OpenTrackioOutputTest, WithoutATaiInstantTheHostsTaiClockIsUsed) {
    drivers::UdpReceiverOptions ro;
    drivers::UdpReceiver rx(ro);
    auto out = make("[[tracking_output]]\ntype = \"opentrackio\"\naddress = \"127.0.0.1\"\nport = " +
                    std::to_string(rx.port()) + "\n");
    out->start(format_1080i());
    PublishedCamera c = camera_at(1, 0.0, 0.0, 0.0, {0.0, 0.0, 1.0}, 30.0);
    c.capture = now_monotonic();
    c.capture_tai.reset();
    out->publish(c);
    otio::Reassembler r;
    const auto got = receive_sample(rx, r, 3000);
    ASSERT_TRUE(got && got->sample.timing.sample_timestamp);
    const auto mono =
        drivers::ptp_to_monotonic(*got->sample.timing.sample_timestamp, drivers::tai_minus_monotonic_ns());
    ASSERT_TRUE(mono);
    // Both mappings read the same two clocks; they agree to the reads' jitter, far below a field.
    EXPECT_LT(std::llabs((*mono - c.capture).ns), 1'000'000);
    out->stop();
}

// ---- Config ----

void expect_config_error(const std::string& text, const std::string& key, int line) {
    auto doc = parse(text);
    auto tables = doc->root().tables("tracking_output");
    ASSERT_EQ(tables.size(), 1u);
    try {
        (void)make_camera_output(tables[0]);
        ADD_FAILURE() << "accepted: " << text;
    } catch (const config::ConfigError& e) {
        EXPECT_EQ(e.file, "outputs.toml");
        EXPECT_NE(e.key.find(key), std::string::npos) << e.what();
        EXPECT_EQ(e.line, line) << e.what();
    }
}

TEST(CameraOutputConfig, ErrorsAreLocatedBeforeAnythingOpens) {
    const std::string head = "[[tracking_output]]\n";
    expect_config_error(head + "type = \"ndi\"\n", "type", 2);
    expect_config_error(head + "type = \"freed-udp\"\nport = 40000\n", "tracking_output[0]", 1);  // no address
    expect_config_error(head + "type = \"freed-udp\"\naddress = \"studio-pc\"\n", "address", 3);
    expect_config_error(head + "type = \"freed-udp\"\naddress = \"255.255.255.255\"\n", "address", 3);
    expect_config_error(head + "type = \"freed-udp\"\naddress = \"10.0.0.2\"\nport = 70000\n", "port", 4);
    expect_config_error(head + "type = \"freed-udp\"\naddress = \"10.0.0.2\"\ninterface = \"lo\"\n", "interface", 4);
    expect_config_error(head + "type = \"freed-udp\"\naddress = \"10.0.0.2\"\nmulticast_ttl = 3\n", "multicast_ttl", 4);
    expect_config_error(head + "type = \"freed-udp\"\naddress = \"10.0.0.2\"\nprofile = \"vinten\"\n", "profile", 4);
    expect_config_error(head + "type = \"freed-udp\"\naddress = \"10.0.0.2\"\ncamera_id = 256\n", "camera_id", 4);
    expect_config_error(head + "type = \"freed-udp\"\naddress = \"10.0.0.2\"\nzoom = 3\n", "zoom", 4);  // unknown key
    expect_config_error(head + "type = \"freed-udp\"\naddress = \"10.0.0.2\"\n[tracking_output.lens]\nzoom = [0, 1]\n",
                        "hfov_deg", 4);
    expect_config_error(head + "type = \"freed-serial\"\n", "tracking_output[0]", 1);  // no device
    expect_config_error(head + "type = \"freed-serial\"\ndevice = \"/dev/ttyS0\"\nbaud = 12345\n", "baud", 4);
    expect_config_error(head + "type = \"opentrackio\"\nsource_number = 0\n", "source_number", 3);
    expect_config_error(head + "type = \"opentrackio\"\nsource_number = 201\n", "source_number", 3);
    expect_config_error(head + "type = \"opentrackio\"\nencoding = \"xml\"\n", "encoding", 3);
    expect_config_error(head + "type = \"opentrackio\"\nmax_segment_bytes = 10\n", "max_segment_bytes", 3);
    expect_config_error(head + "type = \"opentrackio\"\nname = \"\"\n", "name", 3);
}

TEST(CameraOutputConfig, DefaultsFollowTheProtocols) {
    auto out = make("[[tracking_output]]\ntype = \"opentrackio\"\nsource_number = 12\n");
    EXPECT_EQ(out->name(), "opentrackio");
    const auto* o = dynamic_cast<OpenTrackioOutput*>(out.get());
    ASSERT_NE(o, nullptr);
    EXPECT_EQ(o->destination().address, "239.135.1.12");
    EXPECT_EQ(o->destination().port, otio::kDefaultPort);
    EXPECT_EQ(o->destination().multicast_ttl, 1);
    EXPECT_EQ(out->describe(), "OpenTrackIO JSON source 12 to 239.135.1.12:55555 (multicast)");

    auto f = make("[[tracking_output]]\ntype = \"freed-udp\"\nname = \"to-unreal\"\naddress = \"10.1.2.3\"\n");
    EXPECT_EQ(f->name(), "to-unreal");
    EXPECT_EQ(f->type(), "freed-udp");
    EXPECT_EQ(f->describe(), "FreeD D1 camera 1 (generic) to 10.1.2.3:40000");
    EXPECT_EQ(f->health().state, "stopped");
    EXPECT_EQ(camera_output_types().size(), 3u);
}

}  // namespace
}  // namespace vset::sinks
