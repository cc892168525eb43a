// FreeD vendor profiles: the meaning of zoom, focus and spare, from the vendor conventions in
// shared/reference/protocols.md (values computed by hand from those rules, not by the code).
#include "drivers/freed_profile.hpp"

#include <cmath>
#include <string>

#include <gtest/gtest.h>

#include "config/reader.hpp"
#include "drivers/freed_sample.hpp"
#include "drivers/freed_udp.hpp"
#include "tracking/camera.hpp"

namespace vset::drivers {
namespace {

using tracking::deg_to_rad;
using tracking::rad_to_deg;

freed::D1 with_lens(std::uint32_t zoom, std::uint32_t focus, std::uint16_t spare) {
    freed::D1 m;
    m.zoom = zoom;
    m.focus = focus;
    m.spare = spare;
    return m;
}

FreedCommonSettings profile(FreedProfile p) {
    FreedCommonSettings s;
    s.profile = p;
    s.lens = default_lens_for(p);
    return s;
}

double hfov_deg(FreedProfile p, std::uint32_t zoom) {
    return rad_to_deg(sample_from_d1(with_lens(zoom, 0, 0), profile(p), nullptr).hfov);
}

TEST(FreedProfile, NamesRoundTripAndNcamIsStype) {
    for (const FreedProfile p : {FreedProfile::generic, FreedProfile::sony, FreedProfile::panasonic, FreedProfile::zcam,
                                 FreedProfile::stype, FreedProfile::signed_center}) {
        EXPECT_EQ(freed_profile_from_name(freed_profile_name(p)), p);
    }
    EXPECT_EQ(freed_profile_from_name("ncam"), FreedProfile::stype);
    EXPECT_FALSE(freed_profile_from_name("Sony").has_value());
    EXPECT_FALSE(freed_profile_from_name("").has_value());
}

TEST(FreedProfile, EachDefaultLensSpansTheVendorsZoomRange) {
    // The documented ranges, wide end 60 degrees, tele end 5 degrees.
    EXPECT_DOUBLE_EQ(hfov_deg(FreedProfile::generic, 0), 60.0);
    EXPECT_DOUBLE_EQ(hfov_deg(FreedProfile::generic, 0x10000), 5.0);
    EXPECT_DOUBLE_EQ(hfov_deg(FreedProfile::sony, 0), 60.0);
    EXPECT_DOUBLE_EQ(hfov_deg(FreedProfile::sony, 0x7AC0), 5.0);
    EXPECT_NEAR(hfov_deg(FreedProfile::sony, 0x3D60), 32.5, 1e-9);  // half way
    EXPECT_DOUBLE_EQ(hfov_deg(FreedProfile::panasonic, 0x555), 60.0);
    EXPECT_DOUBLE_EQ(hfov_deg(FreedProfile::panasonic, 0xFFF), 5.0);
    EXPECT_DOUBLE_EQ(hfov_deg(FreedProfile::stype, 0), 60.0);
    EXPECT_DOUBLE_EQ(hfov_deg(FreedProfile::stype, 0xFFFFFF), 5.0);
    // Signed around 0x80000: 0 is the wide end, 0xFFFFF the tele end, 0x80000 reads as 0.
    EXPECT_DOUBLE_EQ(hfov_deg(FreedProfile::signed_center, 0), 60.0);
    EXPECT_DOUBLE_EQ(hfov_deg(FreedProfile::signed_center, 0xFFFFF), 5.0);
    EXPECT_NEAR(hfov_deg(FreedProfile::signed_center, 0x80000), 32.49997377393129, 1e-9);
}

TEST(FreedProfile, SignedAroundHalfMegReadsZeroAtTheCentre) {
    const FreedLensReading r = read_lens_fields(FreedProfile::signed_center, with_lens(0x80000, 0x7FFFF, 0));
    EXPECT_EQ(r.zoom, 0.0);
    EXPECT_EQ(r.focus, -1.0);
    EXPECT_EQ(read_lens_fields(FreedProfile::signed_center, with_lens(0, 0xFFFFF, 0)).zoom, -524288.0);
    EXPECT_EQ(read_lens_fields(FreedProfile::signed_center, with_lens(0, 0xFFFFF, 0)).focus, 524287.0);
}

TEST(FreedProfile, ZoomOutsideTheRangeIsClampedAndSaidSo) {
    bool clamped = false;
    const auto s = sample_from_d1(with_lens(0x8000, 0, 0), profile(FreedProfile::sony), &clamped);
    EXPECT_TRUE(clamped);  // 0x8000 > 0x7AC0
    EXPECT_DOUBLE_EQ(rad_to_deg(s.hfov), 5.0);
    (void)sample_from_d1(with_lens(0x100, 0, 0), profile(FreedProfile::panasonic), &clamped);
    EXPECT_TRUE(clamped);  // below 0x555
}

TEST(FreedProfile, SonySpareCarriesIrisAndFrameCounter) {
    // 0x3118: counter 3, iris 0x118 = 280 -> F2.80.
    const FreedLensReading r = read_lens_fields(FreedProfile::sony, with_lens(0, 0x1000, 0x3118));
    ASSERT_TRUE(r.iris_fstop && r.counter);
    EXPECT_DOUBLE_EQ(*r.iris_fstop, 2.8);
    EXPECT_EQ(*r.counter, 3u);
    EXPECT_FALSE(r.focus_m.has_value());  // Sony focus is counts, not a distance
    const FreedLensReading top = read_lens_fields(FreedProfile::sony, with_lens(0, 0, 0xFFFF));
    EXPECT_EQ(*top.counter, 15u);
    EXPECT_DOUBLE_EQ(*top.iris_fstop, 40.95);
}

TEST(FreedProfile, ZcamReportsFocalLengthFocusDistanceAndIris) {
    // zoom 5000 = 50.00 mm; focus 35000 = 3500.0 mm; spare 0xA0B4: sequence 10, iris 0x0B4 = F1.80.
    FreedCommonSettings s = profile(FreedProfile::zcam);
    EXPECT_TRUE(s.lens.empty());
    const auto sample = sample_from_d1(with_lens(5000, 35000, 0xA0B4), s, nullptr);
    // 2 atan(23.76 / (2 * 50)) on the default Super 35 width.
    EXPECT_NEAR(rad_to_deg(sample.hfov), 26.731283946000662, 1e-9);
    EXPECT_DOUBLE_EQ(sample.focus_m, 3.5);
    EXPECT_DOUBLE_EQ(sample.iris_fstop, 1.8);
    EXPECT_EQ(*read_lens_fields(FreedProfile::zcam, with_lens(5000, 35000, 0xA0B4)).counter, 10u);
    // A focal length below 1 mm is no lens at all: not reported rather than a 180-degree view.
    EXPECT_EQ(sample_from_d1(with_lens(50, 0, 0), s, nullptr).hfov, 0.0);
    EXPECT_EQ(sample_from_d1(with_lens(0, 0, 0), s, nullptr).hfov, 0.0);
}

TEST(FreedProfile, PanasonicSpareIsTheRawIris) {
    const FreedLensReading r = read_lens_fields(FreedProfile::panasonic, with_lens(0x800, 0x900, 0x0ABC));
    ASSERT_TRUE(r.iris_raw.has_value());
    EXPECT_EQ(*r.iris_raw, 0x0ABCu);
    EXPECT_FALSE(r.iris_fstop.has_value());
    EXPECT_FALSE(r.counter.has_value());
}

TEST(FreedProfile, WriteThenReadIsTheIdentityOnTheWireGrid) {
    for (const FreedProfile p : {FreedProfile::generic, FreedProfile::sony, FreedProfile::panasonic, FreedProfile::zcam,
                                 FreedProfile::stype, FreedProfile::signed_center}) {
        freed::D1 m;
        const double zoom = p == FreedProfile::zcam ? 35.5 : p == FreedProfile::signed_center ? -1234.0 : 2000.0;
        const double focus = p == FreedProfile::zcam ? 2.75 : 1500.0;
        write_lens_fields(p, zoom, focus, 7, 4.0, m);
        const FreedLensReading r = read_lens_fields(p, m);
        EXPECT_DOUBLE_EQ(r.zoom, zoom) << freed_profile_name(p);
        EXPECT_DOUBLE_EQ(r.focus, focus) << freed_profile_name(p);
        if (r.counter) {
            EXPECT_EQ(*r.counter, 7u) << freed_profile_name(p);
        }
        if (r.iris_fstop) {
            EXPECT_DOUBLE_EQ(*r.iris_fstop, 4.0) << freed_profile_name(p);
        }
    }
}

TEST(FreedProfile, CounterGapsAreCountedAcrossTheWrap) {
    FreedCommonSettings s = profile(FreedProfile::sony);
    FreedPublisher pub(s);
    // Counters 14, 15, 0, 1, 3: the wrap 15 -> 0 is fine, 1 -> 3 lost a message.
    for (const unsigned c : {14u, 15u, 0u, 1u, 3u}) {
        pub.publish(with_lens(0, 0, static_cast<std::uint16_t>(c << 12 | 280)), now_monotonic());
    }
    SourceHealth h;
    pub.fill_health(h);
    EXPECT_EQ(h.samples_accepted, 5u);
    EXPECT_EQ(h.events["frame counter gaps"], 1u);
    // Generic spare is not a counter: no gaps, whatever it holds.
    FreedPublisher generic(profile(FreedProfile::generic));
    for (const std::uint16_t spare : {0x1000, 0x5000, 0x2000}) {
        generic.publish(with_lens(0, 0, spare), now_monotonic());
    }
    SourceHealth g;
    generic.fill_health(g);
    EXPECT_EQ(g.events.count("frame counter gaps"), 0u);
}

TEST(FreedProfile, ChosenPerSourceInTheConfig) {
    auto doc = config::Document::parse_string(
        "[[source]]\ntype = \"freed-udp\"\nprofile = \"z-cam\"\nsensor_width_mm = 17.3\n", "p.toml");
    auto t = doc->root().tables("source").at(0);
    const FreedUdpSettings s = freed_udp_settings_from(t);
    EXPECT_EQ(s.profile, FreedProfile::zcam);
    EXPECT_DOUBLE_EQ(s.sensor_width_mm, 17.3);
    EXPECT_TRUE(s.lens.empty());

    auto sony = config::Document::parse_string("[[source]]\ntype = \"freed-udp\"\nprofile = \"sony\"\n", "s.toml");
    auto st = sony->root().tables("source").at(0);
    const FreedUdpSettings ss = freed_udp_settings_from(st);
    EXPECT_DOUBLE_EQ(ss.lens.hfov_for_zoom(0x7AC0), deg_to_rad(5.0));

    auto bad = config::Document::parse_string("[[source]]\ntype = \"freed-udp\"\nprofile = \"canon\"\n", "b.toml");
    auto bt = bad->root().tables("source").at(0);
    try {
        (void)freed_udp_settings_from(bt);
        FAIL() << "an unknown profile was accepted";
    } catch (const config::ConfigError& e) {
        EXPECT_NE(std::string(e.what()).find("source[0].profile"), std::string::npos) << e.what();
        EXPECT_NE(std::string(e.what()).find("z-cam"), std::string::npos) << e.what();
    }
}

}  // namespace
}  // namespace vset::drivers
