// USB HID report layouts: decoding against bytes written out by hand from the layout (little-
// endian, as HID is), every rejection, the config checks, and the source's report path.
#include "drivers/hid_report.hpp"

#include <chrono>
#include <cmath>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "config/reader.hpp"
#include "drivers/hid_source.hpp"
#include "tracking/camera.hpp"

namespace vset::drivers {
namespace {

using hid::Axis;

constexpr const char* kLayout =
    "[[source]]\ntype = \"hid\"\ndevice = \"/dev/hidraw9\"\nreport_id = 1\n"
    "[source.fields]\n"
    "pan = { offset = 0, type = \"int32\", scale = 0.0001 }\n"
    "tilt = { offset = 4, type = \"int16\", scale = 0.01 }\n"
    "x = { offset = 6, type = \"float32\" }\n"
    "zoom = { offset = 10, type = \"uint16\" }\n";

HidSourceSettings settings_of(const std::string& text) {
    auto doc = config::Document::parse_string(text, "hid.toml");
    auto t = doc->root().tables("source").at(0);
    return hid_source_settings_from(t);
}

// pan 90.0 deg = 900000 = 0x000DBBA0; tilt -30.00 = -3000 = 0xF448; x 1.5f = 0x3FC00000; zoom 0x1234.
const std::vector<std::uint8_t> kReport = {0x01, 0xA0, 0xBB, 0x0D, 0x00, 0x48, 0xF4,
                                           0x00, 0x00, 0xC0, 0x3F, 0x34, 0x12};

double at(const hid::Values& v, Axis a) {
    return v[static_cast<std::size_t>(a)].value();
}

TEST(HidReport, DecodesAHandWrittenReport) {
    const HidSourceSettings s = settings_of(kLayout);
    EXPECT_EQ(s.layout.report_size(), 13u);
    hid::Values v{};
    ASSERT_EQ(hid::decode(s.layout, kReport, v), hid::Reject::none);
    EXPECT_NEAR(at(v, Axis::pan), 90.0, 1e-12);
    EXPECT_NEAR(at(v, Axis::tilt), -30.0, 1e-12);
    EXPECT_EQ(at(v, Axis::x), 1.5);
    EXPECT_EQ(at(v, Axis::zoom), 4660.0);
    EXPECT_FALSE(v[static_cast<std::size_t>(Axis::roll)].has_value());
    // Devices pad reports: longer is fine.
    std::vector<std::uint8_t> padded = kReport;
    padded.resize(64, 0xEE);
    EXPECT_EQ(hid::decode(s.layout, padded, v), hid::Reject::none);
}

TEST(HidReport, RejectsWrongIdShortReportsAndNonNumbers) {
    const HidSourceSettings s = settings_of(kLayout);
    hid::Values v{};
    std::vector<std::uint8_t> other = kReport;
    other[0] = 0x02;
    EXPECT_EQ(hid::decode(s.layout, other, v), hid::Reject::wrong_report_id);
    EXPECT_EQ(hid::decode(s.layout, std::span(kReport).first(12), v), hid::Reject::short_report);
    EXPECT_EQ(hid::decode(s.layout, {}, v), hid::Reject::short_report);
    std::vector<std::uint8_t> nan = kReport;
    nan[7] = 0x00, nan[8] = 0x00, nan[9] = 0xC0, nan[10] = 0x7F;  // 0x7FC00000: a quiet NaN
    EXPECT_EQ(hid::decode(s.layout, nan, v), hid::Reject::not_finite);
    EXPECT_EQ(hid::reject_reason(hid::Reject::not_finite), "not a finite number");
}

TEST(HidReport, UnnumberedReportsStartAtByteZero) {
    const HidSourceSettings s = settings_of(
        "[[source]]\ntype = \"hid\"\nvendor_id = 0x1209\nproduct_id = 0x7654\n"
        "[source.fields]\nroll = { offset = 0, type = \"int8\", scale = 0.5 }\n"
        "z = { offset = 1, type = \"uint32\", scale = 0.001, bias = -1.0 }\n");
    EXPECT_EQ(s.layout.report_id, 0);
    EXPECT_EQ(s.vendor_id, 0x1209);
    const std::vector<std::uint8_t> r = {0xF6, 0xDC, 0x05, 0x00, 0x00};  // roll -10 * 0.5; z 1500 * 0.001 - 1
    hid::Values v{};
    ASSERT_EQ(hid::decode(s.layout, r, v), hid::Reject::none);
    EXPECT_DOUBLE_EQ(at(v, Axis::roll), -5.0);
    EXPECT_DOUBLE_EQ(at(v, Axis::z), 0.5);
}

TEST(HidReport, EncodeIsTheInverseOnTheFieldGrid) {
    const HidSourceSettings s = settings_of(kLayout);
    hid::Values v{};
    v[static_cast<std::size_t>(Axis::pan)] = 90.0;
    v[static_cast<std::size_t>(Axis::tilt)] = -30.0;
    v[static_cast<std::size_t>(Axis::x)] = 1.5;
    v[static_cast<std::size_t>(Axis::zoom)] = 4660.0;
    EXPECT_EQ(hid::encode(s.layout, v), kReport);
    // Saturation at the edges of a field's range, not wrap-around.
    v[static_cast<std::size_t>(Axis::tilt)] = 1e6;
    const auto r = hid::encode(s.layout, v);
    EXPECT_EQ(r[5], 0xFF);
    EXPECT_EQ(r[6], 0x7F);
}

TEST(HidReport, ConfigMistakesAreLocated) {
    const auto fails_at = [](const std::string& text, const std::string& where) {
        try {
            (void)settings_of(text);
            ADD_FAILURE() << "accepted: " << text;
        } catch (const config::ConfigError& e) {
            EXPECT_NE(std::string(e.what()).find(where), std::string::npos) << e.what();
        }
    };
    const std::string head = "[[source]]\ntype = \"hid\"\ndevice = \"/dev/hidraw0\"\n";
    fails_at(head, "source[0].fields");
    fails_at(head + "[source.fields]\n", "source[0].fields");
    fails_at(
        head + "[source.fields]\npan = { offset = 0, type = \"int32\" }\ntilt = { offset = 3, type = \"int16\" }\n",
        "source[0].fields.tilt.offset");
    fails_at(head + "[source.fields]\npan = { offset = 0, type = \"int64\" }\n", "source[0].fields.pan.type");
    fails_at(head + "[source.fields]\npan = { offset = 0, type = \"int8\", scale = 0 }\n",
             "source[0].fields.pan.scale");
    fails_at(head + "[source.fields]\nyaw = { offset = 0, type = \"int8\" }\n", "source[0].fields.yaw");
    fails_at("[[source]]\ntype = \"hid\"\n[source.fields]\npan = { offset = 0, type = \"int8\" }\n", "source[0]");
}

TEST(HidSource, ReportsBecomeSamplesAndBadOnesAreCounted) {
    HidSource src("hid", settings_of(kLayout));
    src.handle_report(kReport, MonoInstant{1'000'000});
    std::vector<std::uint8_t> other = kReport;
    other[0] = 0x07;
    src.handle_report(other, MonoInstant{2'000'000});
    src.handle_report(std::span(kReport).first(5), MonoInstant{3'000'000});
    std::vector<tracking::TrackingSample> got;
    src.drain(got);
    ASSERT_EQ(got.size(), 1u);
    const tracking::PanTiltRoll a = tracking::ptr_from_orientation(got[0].pose.orientation);
    EXPECT_NEAR(tracking::rad_to_deg(a.pan), 90.0, 1e-9);
    EXPECT_NEAR(tracking::rad_to_deg(a.tilt), -30.0, 1e-9);
    EXPECT_DOUBLE_EQ(got[0].pose.position.x, 1.5);
    EXPECT_EQ(got[0].zoom_raw, 4660.0);
    EXPECT_EQ(got[0].hfov, 0.0);  // no lens table: not reported
    const SourceHealth h = src.health();
    EXPECT_EQ(h.frames_received, 3u);
    EXPECT_EQ(h.samples_accepted, 1u);
    EXPECT_EQ(h.rejected.at("wrong report id"), 1u);
    EXPECT_EQ(h.rejected.at("short report"), 1u);
}

// A 16-bit, 1 kHz tick counter after the zoom field.
const std::string kTimedLayout = std::string(kLayout) + "timestamp = { offset = 12, type = \"uint16\", hz = 1000 }\n";

TEST(HidReport, ATimestampCounterIsPartOfTheLayout) {
    const HidSourceSettings s = settings_of(kTimedLayout);
    ASSERT_TRUE(s.layout.timestamp);
    EXPECT_EQ(s.layout.timestamp->bits, 16u);
    EXPECT_EQ(s.layout.timestamp->clock.ticks_per_second, (Rational{1000, 1}));
    EXPECT_EQ(s.layout.timestamp->clock.max_skew_ppm, 500.0);
    EXPECT_EQ(s.layout.report_size(), 15u);
    std::vector<std::uint8_t> r = kReport;
    r.insert(r.end(), {0xCD, 0xAB});  // 0xABCD at offset 12 (bytes 13..14 after the id)
    hid::Values v{};
    ASSERT_EQ(hid::decode(s.layout, r, v), hid::Reject::none);
    EXPECT_EQ(at(v, Axis::zoom), 4660.0);
    EXPECT_EQ(hid::timestamp_counter(s.layout, r), 0xABCDu);
    EXPECT_EQ(hid::encode(s.layout, v, 0xABCD), r);
    EXPECT_FALSE(hid::timestamp_counter(s.layout, std::span(r).first(14)));
    EXPECT_FALSE(hid::timestamp_counter(settings_of(kLayout).layout, r));  // no timestamp field
    // A 12-bit counter in a 16-bit field: only its bits count, both ways.
    const HidSourceSettings twelve = settings_of(std::string(kLayout) +
                                                 "timestamp = { offset = 12, type = \"uint16\", bits = 12, hz = 500, "
                                                 "max_skew_ppm = 100, jump_ms = 5 }\n");
    EXPECT_EQ(twelve.layout.timestamp->bits, 12u);
    EXPECT_EQ(twelve.layout.timestamp->clock.max_skew_ppm, 100.0);
    EXPECT_EQ(twelve.layout.timestamp->clock.jump_threshold, Duration::from_ms(5.0));
    EXPECT_EQ(hid::timestamp_counter(twelve.layout, r), 0xBCDu);
    const auto e = hid::encode(twelve.layout, v, 0xFFFF);
    EXPECT_EQ(e[13], 0xFF);
    EXPECT_EQ(e[14], 0x0F);
}

TEST(HidReport, TimestampConfigMistakesAreLocated) {
    const auto fails_at = [](const std::string& ts, const std::string& where) {
        try {
            (void)settings_of(std::string(kLayout) + "timestamp = " + ts + "\n");
            ADD_FAILURE() << "accepted: " << ts;
        } catch (const config::ConfigError& e) {
            EXPECT_NE(std::string(e.what()).find(where), std::string::npos) << e.what();
        }
    };
    fails_at("{ offset = 12, type = \"uint16\" }", "source[0].fields.timestamp");                    // no hz
    fails_at("{ offset = 12, type = \"int16\", hz = 1000 }", "source[0].fields.timestamp.type");     // signed
    fails_at("{ offset = 11, type = \"uint16\", hz = 1000 }", "source[0].fields.timestamp.offset");  // on zoom
    fails_at("{ offset = 12, type = \"uint16\", bits = 17, hz = 1000 }", "source[0].fields.timestamp.bits");
    fails_at("{ offset = 12, type = \"uint16\", hz = 0 }", "source[0].fields.timestamp.hz");
    fails_at("{ offset = 12, type = \"uint16\", hz = 1000, max_skew_ppm = 0 }",
             "source[0].fields.timestamp.max_skew_ppm");
    fails_at("{ offset = 12, type = \"uint16\", hz = 1000, scale = 2 }", "source[0].fields.timestamp");
}

// A device clock 120 ppm fast with a 16-bit 1 kHz counter (a wrap every 65 s), read with 1 ms
// mean jitter: the samples land on the device's instants, over several wraps, without a reset.
TEST(HidSource, TheDeviceCounterIsMappedToHostTime) {
    HidSourceSettings settings = settings_of(kTimedLayout);
    settings.timing.latency = Duration::from_ms(1.0);
    HidSource src("hid", settings);
    const std::int64_t host0 = 7'000'000'000'000;
    std::mt19937_64 rng(3);
    std::exponential_distribution<double> jitter(1e-6);
    hid::Values v{};
    v[static_cast<std::size_t>(Axis::pan)] = 10.0;
    std::int64_t worst = 0;
    std::vector<tracking::TrackingSample> got;
    for (std::int64_t k = 0; k < 30'000; ++k) {  // 250 Hz for 120 s
        const std::int64_t ticks = 40'000 + k * 4;
        const std::int64_t truth = host0 + std::llround(static_cast<double>(k * 4'000'000) / (1.0 + 120e-6));
        src.handle_report(hid::encode(settings.layout, v, static_cast<std::uint32_t>(ticks)),
                          MonoInstant{truth + std::llround(jitter(rng))});
        got.clear();
        src.drain(got);
        ASSERT_EQ(got.size(), 1u);
        if (k >= 2500) {
            worst = std::max(worst, std::abs(got[0].t.ns + 1'000'000 - truth));
        }
    }
    EXPECT_LT(worst, 20'000);
    EXPECT_NEAR(src.device_clock_skew_ppm(), 120.0, 2.0);
    EXPECT_EQ(src.health().events.count("device clock resets"), 0u);
    // The device restarts (its counter from 0, mid-range away): one reset.
    const MonoInstant r{host0 + 121'000'000'000};
    src.handle_report(hid::encode(settings.layout, v, 0), r);
    src.drain(got);
    EXPECT_EQ(got.back().t, r - Duration::from_ms(1.0));
    EXPECT_EQ(src.health().events.at("device clock resets"), 1u);
}

TEST(HidSource, AMissingDeviceIsWaitedForNotFatal) {
    HidSourceSettings s = settings_of(kLayout);
    s.device = "/nonexistent/hidraw";
    HidSource src("hid", s);
    src.start();
    const MonoInstant deadline = now_monotonic() + Duration::from_seconds(5.0);
    while (src.device_error().empty() && now_monotonic() < deadline) {
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    EXPECT_EQ(src.health().state, "waiting for device");
    EXPECT_NE(src.device_error().find("/nonexistent/hidraw"), std::string::npos) << src.device_error();
    std::vector<tracking::TrackingSample> got;
    src.drain(got);  // never blocks
    EXPECT_TRUE(got.empty());
    src.stop();
    EXPECT_EQ(src.health().state, "stopped");
}

}  // namespace
}  // namespace vset::drivers
