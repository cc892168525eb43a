// The simulated USB HID tracker: its reports against the ground truth, its report descriptor,
// and (where the kernel has uhid) the whole path through the kernel's hidraw and hidapi.
#include "sim/hid_device.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <chrono>
#include <random>
#include <thread>

#include <gtest/gtest.h>

#include "config/reader.hpp"
#include "drivers/hid_source.hpp"
#include "tracking/camera.hpp"

namespace vset::sim {
namespace {

constexpr const char* kFields =
    "[fields]\n"
    "pan = { offset = 0, type = \"int32\", scale = 0.0001 }\n"
    "tilt = { offset = 4, type = \"int32\", scale = 0.0001 }\n"
    "roll = { offset = 8, type = \"int32\", scale = 0.0001 }\n"
    "x = { offset = 12, type = \"int32\", scale = 0.00001 }\n"
    "y = { offset = 16, type = \"int32\", scale = 0.00001 }\n"
    "z = { offset = 20, type = \"int32\", scale = 0.00001 }\n"
    "zoom = { offset = 24, type = \"uint16\", scale = 0.01 }\n";

HidDeviceSettings device_settings() {
    auto doc = config::Document::parse_string(std::string("report_id = 3\nrate = \"100\"\n") + kFields, "sim.toml");
    auto root = doc->root();
    return hid_device_settings_from(root);
}

TEST(HidDevice, ReportDescriptorIsAVendorInputReportOfTheLayoutsSize) {
    // Written out from the HID 1.11 item encoding: page FF00, usage 1, application collection,
    // report id 3, 0..255, 8 bits, 26 of them (0x96 = report count with a 2-byte argument), input.
    const std::vector<std::uint8_t> want = {0x06, 0x00, 0xFF, 0x09, 0x01, 0xA1, 0x01, 0x85, 0x03, 0x15, 0x00, 0x26,
                                            0xFF, 0x00, 0x75, 0x08, 0x96, 0x1A, 0x00, 0x09, 0x01, 0x81, 0x02, 0xC0};
    EXPECT_EQ(hid_report_descriptor(3, 26), want);
    EXPECT_EQ(hid_report_descriptor(0, 26).size(), want.size() - 2);  // no Report ID item
}

TEST(HidDevice, ReportsCarryTheGroundTruthWithinTheFieldQuantisation) {
    const HidDeviceSettings s = device_settings();
    const CameraScript script = CameraScript::default_move();
    HidDevice dev(script, s);  // never started: report() is pure
    for (std::int64_t k = 0; k < 1800; k += 47) {
        drivers::hid::Values v{};
        ASSERT_EQ(drivers::hid::decode(s.layout, dev.report(k), v), drivers::hid::Reject::none);
        const tracking::TrackingSample got = drivers::sample_from_hid(v, {});
        const tracking::CameraState truth = script.at(dev.instant(k));
        const double angle = std::abs(glm::dot(got.pose.orientation, truth.pose.orientation));
        EXPECT_NEAR(angle, 1.0, 1e-9) << k;  // 0.0001-degree fields
        EXPECT_NEAR(got.pose.position.x, truth.pose.position.x, 0.5e-5) << k;
        EXPECT_NEAR(got.pose.position.z, truth.pose.position.z, 0.5e-5) << k;
        EXPECT_NEAR(got.zoom_raw, tracking::rad_to_deg(truth.hfov), 0.005) << k;  // zoom carries hfov in degrees
    }
}

// A simulated device whose clock runs 150 ppm fast, stamping reports with a 16-bit 100 kHz
// counter (a wrap every 0.66 s), and the daemon's report path (HidSource::handle_report, as its
// I/O thread calls it; uhid is not needed): each sample lands on the instant its report
// describes, read with the device's 3 ms latency and 1 ms mean jitter.
TEST(HidDevice, ItsSkewedCounterPutsTheDaemonsSamplesAtTheirInstants) {
    auto doc =
        config::Document::parse_string(std::string("report_id = 3\nrate = \"100\"\nclock_ppm = 150\n"
                                                   "latency_ms = 3\n") +
                                           kFields + "timestamp = { offset = 26, type = \"uint16\", hz = 100000 }\n",
                                       "sim.toml");
    auto root = doc->root();
    const HidDeviceSettings s = hid_device_settings_from(root);
    EXPECT_EQ(s.clock_ppm, 150.0);
    HidDevice dev(CameraScript::default_move(), s);
    drivers::HidSourceSettings rx;
    rx.device = "/dev/hidraw-unused";
    rx.layout = s.layout;
    rx.timing.latency = Duration::from_ms(3.0);
    drivers::HidSource src("hid", rx);
    std::mt19937_64 rng(5);
    std::exponential_distribution<double> jitter(1e-6);
    std::int64_t worst = 0;
    std::vector<tracking::TrackingSample> got;
    for (std::int64_t k = 360'000; k < 363'000; ++k) {  // an hour into the run, 30 s of reports
        const std::vector<std::uint8_t> r = dev.report(k);
        // The counter is the device clock at t_k = k * 10 ms, 1000.15 ticks per report, to the nearest tick.
        ASSERT_EQ(drivers::hid::timestamp_counter(s.layout, r),
                  static_cast<std::uint32_t>(((k * 100'015 + 50) / 100) & 0xFFFF));
        const MonoInstant read = dev.instant(k) + Duration::from_ms(3.0) + Duration{std::llround(jitter(rng))};
        src.handle_report(r, read);
        got.clear();
        src.drain(got);
        ASSERT_EQ(got.size(), 1u);
        if (k >= 361'000) {
            worst = std::max(worst, std::abs((got[0].t - dev.instant(k)).ns));
        }
    }
    EXPECT_LT(worst, 25'000);  // 20 us of fit, 5 us of tick rounding
    EXPECT_NEAR(src.device_clock_skew_ppm(), 150.0, 2.0);
    EXPECT_EQ(src.health().events.count("device clock resets"), 0u);
}

// The kernel path: uhid -> hid core -> hidraw -> hidapi -> HidSource. Needs /dev/uhid (the
// kernel-in-the-loop tier has it); skipped where the kernel lacks it.
TEST(HidDevice, RoundTripThroughTheKernel) {
    const int probe = ::open("/dev/uhid", O_RDWR | O_CLOEXEC);
    if (probe < 0) {
        GTEST_SKIP() << "no /dev/uhid on this kernel (CONFIG_UHID): the qemu test tier runs this";
    }
    ::close(probe);
    HidDeviceSettings s = device_settings();
    const CameraScript script = CameraScript::default_move();
    HidDevice dev(script, s);
    dev.start();
    drivers::HidSourceSettings rx;
    rx.vendor_id = s.vendor_id;
    rx.product_id = s.product_id;
    rx.layout = s.layout;
    drivers::HidSource src("hid", rx);
    src.start();
    std::vector<tracking::TrackingSample> got;
    const MonoInstant deadline = now_monotonic() + Duration::from_seconds(10.0);
    while (got.size() < 20 && now_monotonic() < deadline) {
        src.drain(got);
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    ASSERT_GE(got.size(), 20u) << src.device_error();
    // Each sample matches the truth at some report instant near its arrival: compare against the
    // truth at the sample's own arrival minus up to one period.
    for (const auto& g : got) {
        double best = 0.0;
        for (int back = 0; back <= 5; ++back) {
            const tracking::CameraState t = script.at(g.received - Duration::from_ms(10.0 * back));
            best = std::max(best, std::abs(glm::dot(g.pose.orientation, t.pose.orientation)));
        }
        EXPECT_GT(best, 1.0 - 1e-6);
    }
    dev.unplug();
    const MonoInstant lost_deadline = now_monotonic() + Duration::from_seconds(5.0);
    while (src.health().events.count("device lost") == 0 && now_monotonic() < lost_deadline) {
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    EXPECT_EQ(src.health().events.count("device lost"), 1u);
    dev.replug();
    got.clear();
    const MonoInstant back_deadline = now_monotonic() + Duration::from_seconds(5.0);
    while (got.empty() && now_monotonic() < back_deadline) {
        src.drain(got);
        std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    EXPECT_FALSE(got.empty()) << "no samples after replug: " << src.device_error();
    src.stop();
    dev.stop();
}

}  // namespace
}  // namespace vset::sim
