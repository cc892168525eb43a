// The V4L2 capture input against the kernel's vivid driver (/dev/video0 in the kernel tier): every
// field order at 576i over S-Video, 720p over HDMI, the content of a field against vivid's solid
// test patterns (codes from the BT.601 / BT.709 equations for 100 % white and green), the kernel
// timestamps, signal loss through vivid's signal-mode controls, a refused format, the lookup by
// card name, and the daemon's own wiring (load_studio) through the compositor's key. Skipped
// without vivid; tests/kernel/run_guest.sh runs these in the guest.
#include <linux/v4l2-dv-timings.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <string>
#include <vector>

#include "../e2e/process.hpp"
#include "../e2e/y4m_reader.hpp"
#include "../sinks/v4l2_nodes.hpp"
#include "../support/wait_until.hpp"
#include "config/reader.hpp"
#include "core/colour.hpp"
#include "core/slate.hpp"
#include "daemon/studio.hpp"
#include "drivers/source.hpp"
#include "drivers/v4l2_capture.hpp"
#include "drivers/v4l2_common.hpp"
#include "render/compositor.hpp"

namespace vset::drivers {
namespace {

using sinks::test::Fd;
using sinks::test::find_node;
using sinks::test::set_control;
using test_support::wait_until;

// Points vivid's capture at an S-Video input on PAL or an HDMI input at 720p50, with a
// solid pattern and no on-screen text. Returns what failed.
std::string select_signal(int fd, const std::string& connector, const std::string& pattern) {
    int index = -1;
    for (std::uint32_t i = 0; i < 16 && index < 0; ++i) {
        v4l2_input in{};
        in.index = i;
        if (xioctl(fd, VIDIOC_ENUMINPUT, &in) < 0) {
            break;
        }
        if (std::string(reinterpret_cast<const char*>(in.name)).rfind(connector, 0) == 0) {
            index = static_cast<int>(i);
        }
    }
    if (index < 0) {
        return "no " + connector + " input";
    }
    if (xioctl(fd, VIDIOC_S_INPUT, &index) < 0) {
        return std::string("VIDIOC_S_INPUT: ") + std::strerror(errno);
    }
    if (connector == "S-Video") {
        v4l2_std_id std = V4L2_STD_PAL;
        if (xioctl(fd, VIDIOC_S_STD, &std) < 0) {
            return std::string("VIDIOC_S_STD: ") + std::strerror(errno);
        }
        if (auto e = set_control(fd, "Standard Signal Mode", 0, "Current Standard"); !e.empty()) {
            return e;
        }
    } else {
        v4l2_dv_timings t = V4L2_DV_BT_CEA_1280X720P50;
        if (xioctl(fd, VIDIOC_S_DV_TIMINGS, &t) < 0) {
            return std::string("VIDIOC_S_DV_TIMINGS: ") + std::strerror(errno);
        }
    }
    for (auto e : {set_control(fd, "Loop Video", 0), set_control(fd, "OSD Text Mode", 0, "None"),
                   set_control(fd, "Test Pattern", 0, pattern)}) {
        if (!e.empty()) {
            return e;
        }
    }
    return "";
}

std::string vivid_capture() {
    return find_node("vivid", V4L2_CAP_VIDEO_CAPTURE);
}

#define REQUIRE_VIVID(node)                                                                               \
    const std::string node = vivid_capture();                                                             \
    if (node.empty()) {                                                                                   \
        GTEST_SKIP() << "no vivid capture node on this kernel: the kernel tier (tests/kernel) runs this"; \
    }

struct Codes {
    int y, cb, cr;
};
// The 8-bit limited-range codes of a full-amplitude R'G'B' colour by the matrix equations.
Codes codes_of(Matrix m, double r, double g, double b) {
    const double kr = m == Matrix::bt601 ? 0.299 : 0.2126;
    const double kb = m == Matrix::bt601 ? 0.114 : 0.0722;
    const double y = kr * r + (1 - kr - kb) * g + kb * b;
    return {static_cast<int>(std::lround(16 + 219 * y)),
            static_cast<int>(std::lround(128 + 224 * (b - y) / (2 * (1 - kb)))),
            static_cast<int>(std::lround(128 + 224 * (r - y) / (2 * (1 - kr))))};
}

// The most frequent values of a plane with their counts ("144 x 103680, 145 x 103680").
std::string histogram(const cv::Mat& plane) {
    int counts[256] = {};
    for (int r = 0; r < plane.rows; ++r) {
        for (int x = 0; x < plane.cols; ++x) {
            ++counts[plane.at<std::uint8_t>(r, x)];
        }
    }
    std::string s;
    for (int k = 0; k < 3; ++k) {
        const int v = static_cast<int>(std::max_element(counts, counts + 256) - counts);
        if (counts[v] == 0) {
            break;
        }
        s += (s.empty() ? "" : ", ") + std::to_string(v) + " x " + std::to_string(counts[v]);
        counts[v] = 0;
    }
    return s;
}

// Empty when every sample of `img` is within a code of `c` (vivid's pattern generator rounds its
// own way: its 100 % white is 234); else the planes' most frequent values. On a 50 Hz analog
// standard vivid puts random data (a simulated WSS signal) into the first half of frame line 0,
// the top field's first row: skip_first_row leaves it out.
std::string solid(const Image422& img, Codes c, bool skip_first_row) {
    const cv::Range rows(skip_first_row ? 1 : 0, img.height());
    const auto off = [&](const cv::Mat& plane, int v) {
        const cv::Mat p = plane.rowRange(rows);
        return static_cast<int>(p.total()) - cv::countNonZero(cv::abs(p - v) <= 1);
    };
    const int dy = off(img.y, c.y), dcb = off(img.cb, c.cb), dcr = off(img.cr, c.cr);
    if (dy == 0 && dcb == 0 && dcr == 0) {
        return "";
    }
    return std::to_string(dy) + "/" + std::to_string(dcb) + "/" + std::to_string(dcr) + " samples off " +
           std::to_string(c.y) + "/" + std::to_string(c.cb) + "/" + std::to_string(c.cr) + ": Y " +
           histogram(img.y.rowRange(rows)) + "; Cb " + histogram(img.cb.rowRange(rows)) + "; Cr " +
           histogram(img.cr.rowRange(rows));
}

// The next `count` fields the input publishes (copies), skipping what the ring no longer holds.
std::vector<VideoField> collect(V4l2CaptureInput& in, int count) {
    std::vector<VideoField> got;
    VideoField f;
    std::int64_t next = -1;
    wait_until(
        [&] {
            const std::int64_t latest = in.latest_index();
            if (latest < 0) {
                return false;
            }
            if (next < 0 || latest - next > V4l2CaptureInput::kRing / 2) {
                next = latest;
            }
            for (; next <= latest && static_cast<int>(got.size()) < count; ++next) {
                if (in.take_field(next, f)) {
                    got.emplace_back();
                    got.back().index = f.index;
                    got.back().parity = f.parity;
                    got.back().interlaced = f.interlaced;
                    got.back().capture = f.capture;
                    f.image.copy_to(got.back().image);
                }
            }
            return static_cast<int>(got.size()) >= count;
        },
        30.0);
    return got;
}

// The fields that are not solid `c`, described; empty when all are.
std::string not_solid(const std::vector<VideoField>& fields, Codes c) {
    std::string bad;
    for (std::size_t i = 0; i < fields.size(); ++i) {
        const bool wss = fields[i].interlaced && fields[i].image.height() == 288 && fields[i].parity == 0;
        if (const std::string why = solid(fields[i].image, c, wss); !why.empty()) {
            bad += "field " + std::to_string(fields[i].index) + " (#" + std::to_string(i) + "): " + why + "; ";
        }
    }
    return bad;
}

// The stamps as the driver passes them on: the frame's kernel stamp for its first field, a field
// period later for the second (one stamp per buffer with ALTERNATE).
void expect_stamps(const std::vector<VideoField>& got, const VideoFormat& f, bool stamp_per_field) {
    const std::int64_t period_ns = std::llround(1e9 / f.field_rate().value());
    const VideoField* last_first = nullptr;
    for (std::size_t i = 0; i < got.size(); ++i) {
        EXPECT_EQ(got[i].parity, f.parity_of_field(got[i].index)) << "field " << got[i].index;
        if (i > 0) {
            ASSERT_GT(got[i].index, got[i - 1].index);
            if (!stamp_per_field && got[i].index == got[i - 1].index + 1 && got[i].index % 2 == 1) {
                EXPECT_EQ(got[i].capture.ns - got[i - 1].capture.ns, period_ns) << "field " << got[i].index;
            }
        }
        if (got[i].index % f.fields_per_frame() == 0 || stamp_per_field) {
            if (last_first) {
                EXPECT_GT(got[i].capture.ns, last_first->capture.ns) << "field " << got[i].index;
            }
            last_first = &got[i];
        }
    }
    // vivid's thread stamps each frame when it makes it, some ms early or late under software
    // emulation, and keeps the rate: over the whole run the spacing is the field period.
    const double per_field = static_cast<double>(got.back().capture.ns - got.front().capture.ns) /
                             static_cast<double>(got.back().index - got.front().index);
    EXPECT_NEAR(per_field, static_cast<double>(period_ns), 0.05 * static_cast<double>(period_ns));
    // The numbering is the field clock's: the newest stamp is within a frame of its index's instant.
    const TickClock clock(f.field_rate());
    EXPECT_NEAR(static_cast<double>(got.back().capture.ns - clock.instant_ns(got.back().index)), 0.0,
                static_cast<double>(period_ns * f.fields_per_frame()));
}

struct OrderCase {
    const char* name;
    CaptureFieldOrder order;
    std::uint32_t pixelformat;
};

class VividCaptureOrders : public ::testing::TestWithParam<OrderCase> {};

TEST_P(VividCaptureOrders, WhiteFieldsAt576iWithFieldClockStamps) {
    REQUIRE_VIVID(node);
    {
        const Fd ctl(node);
        ASSERT_EQ(select_signal(ctl.fd, "S-Video", "100% White"), "");
    }
    V4l2CaptureSettings s;
    s.device = node;
    s.field_order = GetParam().order;
    s.pixelformat = GetParam().pixelformat;
    V4l2CaptureInput in("vivid", s);
    const VideoFormat f = *find_format("576i50");
    ASSERT_NO_THROW(in.start(f));
    const std::vector<VideoField> got = collect(in, 60);
    ASSERT_EQ(got.size(), 60u) << in.health().state;
    EXPECT_EQ(not_solid(got, codes_of(Matrix::bt601, 1, 1, 1)), "");
    expect_stamps(got, f, GetParam().order == CaptureFieldOrder::alternate);
    EXPECT_FALSE(in.health().signal_lost) << in.health().state;
    in.stop();
}

INSTANTIATE_TEST_SUITE_P(Layouts, VividCaptureOrders,
                         ::testing::Values(OrderCase{"auto", CaptureFieldOrder::automatic, V4L2_PIX_FMT_UYVY},
                                           OrderCase{"interlaced", CaptureFieldOrder::interlaced, V4L2_PIX_FMT_YUYV},
                                           OrderCase{"seq_tb", CaptureFieldOrder::seq_tb, V4L2_PIX_FMT_UYVY},
                                           OrderCase{"alternate", CaptureFieldOrder::alternate, V4L2_PIX_FMT_YUYV}),
                         [](const ::testing::TestParamInfo<OrderCase>& i) { return std::string(i.param.name); });

// vivid's "Alternating Hor Lines" alternates black and white frame lines: in every layout each
// field must come out solid, the top field one colour and the bottom field the other, and the
// same colours in every layout (a field split on the wrong lines would mix them).
TEST(VividCapture, EveryLayoutSplitsTheSameFields) {
    REQUIRE_VIVID(node);
    {
        const Fd ctl(node);
        ASSERT_EQ(select_signal(ctl.fd, "S-Video", "Alternating Hor Lines"), "");
    }
    const VideoFormat f = *find_format("576i50");
    int top_y = -1;
    for (const CaptureFieldOrder order : {CaptureFieldOrder::interlaced_tb, CaptureFieldOrder::interlaced,
                                          CaptureFieldOrder::seq_tb, CaptureFieldOrder::alternate}) {
        SCOPED_TRACE("field order " + std::to_string(static_cast<int>(order)));
        V4l2CaptureSettings s;
        s.device = node;
        s.field_order = order;
        V4l2CaptureInput in("vivid", s);
        ASSERT_NO_THROW(in.start(f));
        const std::vector<VideoField> got = collect(in, 8);
        ASSERT_EQ(got.size(), 8u) << in.health().state;
        int y[2] = {-1, -1};
        for (const VideoField& field : got) {
            ASSERT_EQ(field.parity, f.parity_of_field(field.index));
            // Row 0 of the top field carries vivid's simulated WSS signal (see solid()).
            const cv::Mat rows = field.image.y.rowRange(1, field.image.height());
            const int y0 = rows.at<std::uint8_t>(0, 0);
            EXPECT_EQ(cv::countNonZero(rows != y0), 0)
                << "field " << field.index << " is not solid: " << histogram(rows);
            if (y[field.parity] < 0) {
                y[field.parity] = y0;
            }
            EXPECT_EQ(y0, y[field.parity]) << "field " << field.index;
        }
        ASSERT_GE(y[0], 0);
        ASSERT_GE(y[1], 0);
        EXPECT_GT(std::abs(y[0] - y[1]), 150) << "top " << y[0] << ", bottom " << y[1];
        if (top_y < 0) {
            top_y = y[0];
        }
        EXPECT_EQ(y[0], top_y) << "the top field's colour differs from the first layout's";
    }
}

TEST(VividCapture, GreenAt576iHasTheBt601Codes) {
    REQUIRE_VIVID(node);
    {
        const Fd ctl(node);
        ASSERT_EQ(select_signal(ctl.fd, "S-Video", "100% Green"), "");
    }
    V4l2CaptureSettings s;
    s.device = node;
    V4l2CaptureInput in("vivid", s);
    ASSERT_NO_THROW(in.start(*find_format("576i50")));
    const std::vector<VideoField> got = collect(in, 4);
    ASSERT_EQ(got.size(), 4u) << in.health().state;
    EXPECT_EQ(not_solid(got, codes_of(Matrix::bt601, 0, 1, 0)), "");
}

TEST(VividCapture, ProgressiveGreenAt720pOverHdmiHasTheBt709Codes) {
    REQUIRE_VIVID(node);
    {
        const Fd ctl(node);
        ASSERT_EQ(select_signal(ctl.fd, "HDMI", "100% Green"), "");
    }
    V4l2CaptureSettings s;
    s.device = node;
    V4l2CaptureInput in("vivid", s);
    const VideoFormat f = *find_format("720p50");
    ASSERT_NO_THROW(in.start(f));
    const std::vector<VideoField> got = collect(in, 40);
    ASSERT_EQ(got.size(), 40u) << in.health().state;
    EXPECT_EQ(not_solid(got, codes_of(Matrix::bt709, 0, 1, 0)), "");
    expect_stamps(got, f, true);
}

TEST(VividCapture, AMismatchIsRefusedNamingTheDeviceAndWhatItOffers) {
    REQUIRE_VIVID(node);
    {
        const Fd ctl(node);
        ASSERT_EQ(select_signal(ctl.fd, "HDMI", "100% White"), "");  // 720p50: progressive only
    }
    V4l2CaptureSettings s;
    s.device = node;
    V4l2CaptureInput in("vivid", s);
    try {
        in.start(*find_format("1080i50"));  // vivid scales the raster, but cannot interlace a 720p signal
        ADD_FAILURE() << "interlaced fields taken from a progressive input";
    } catch (const DeviceError& e) {
        const std::string w = e.what();
        EXPECT_NE(w.find("V4L2 capture " + node), std::string::npos) << w;
        EXPECT_NE(w.find("asked for 1920x1080 UYVY field INTERLACED_TB"), std::string::npos) << w;
        EXPECT_NE(w.find("field NONE"), std::string::npos) << w;
    }
}

TEST(VividCapture, OpensByCardName) {
    REQUIRE_VIVID(node);
    std::string card;
    {
        const Fd ctl(node);
        ASSERT_EQ(select_signal(ctl.fd, "S-Video", "100% White"), "");
        v4l2_capability c{};
        ASSERT_EQ(xioctl(ctl.fd, VIDIOC_QUERYCAP, &c), 0);
        card = reinterpret_cast<const char*>(c.card);
    }
    // vivid's output node has the same card name: only the capture node may be taken.
    EXPECT_EQ(find_capture_card(list_video_nodes(), card), node);
    V4l2CaptureSettings s;
    s.card = card;
    V4l2CaptureInput in("vivid", s);
    ASSERT_NO_THROW(in.start(*find_format("576i50")));
    EXPECT_TRUE(wait_until([&] { return in.latest_index() >= 0; }, 30.0)) << in.health().state;
    EXPECT_NE(in.health().state.find(node), std::string::npos) << in.health().state;
}

TEST(VividCapture, NoSignalIsDetectedShownAsTheSlateAndRecovered) {
    REQUIRE_VIVID(node);
    const Fd ctl(node);
    ASSERT_EQ(select_signal(ctl.fd, "S-Video", "100% White"), "");
    V4l2CaptureSettings s;
    s.device = node;
    s.on_loss = OnLoss::slate;
    V4l2CaptureInput in("vivid", s);
    const VideoFormat f = *find_format("576i50");
    ASSERT_NO_THROW(in.start(f));
    ASSERT_TRUE(wait_until([&] { return in.latest_index() >= 0 && !in.health().signal_lost; }, 30.0))
        << in.health().state;

    ASSERT_EQ(set_control(ctl.fd, "Standard Signal Mode", 0, "No Signal"), "");
    ASSERT_TRUE(wait_until([&] { return in.health().signal_lost; }, 30.0)) << in.health().state;
    EXPECT_NE(in.health().state.find("no signal"), std::string::npos) << in.health().state;
    EXPECT_EQ(in.health().signal_losses, 1u);
    // The field the loop asks for next is not there: the slate is.
    VideoField out;
    EXPECT_FALSE(in.take_field(in.latest_index() + 100, out));
    Image422 bars;
    slate_field(f, bars);
    EXPECT_EQ(cv::norm(out.image.y, bars.y, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(out.image.cb, bars.cb, cv::NORM_INF), 0.0);

    const std::int64_t before = in.latest_index();
    ASSERT_EQ(set_control(ctl.fd, "Standard Signal Mode", 0, "Current Standard"), "");
    ASSERT_TRUE(wait_until([&] { return !in.health().signal_lost && in.latest_index() > before; }, 30.0))
        << in.health().state;
    const std::vector<VideoField> got = collect(in, 4);
    ASSERT_EQ(got.size(), 4u) << in.health().state;
    EXPECT_EQ(not_solid(got, codes_of(Matrix::bt601, 1, 1, 1)), "") << "after the signal came back";
    EXPECT_EQ(in.health().signal_losses, 1u);
}

// A device that is not there at start is waited for and opened from the capture thread when it
// appears (here: a name for vivid's node made after the start), each attempt counted.
TEST(VividCapture, ADeviceThatAppearsLaterIsOpenedByTheCaptureThread) {
    REQUIRE_VIVID(node);
    {
        const Fd ctl(node);
        ASSERT_EQ(select_signal(ctl.fd, "S-Video", "100% White"), "");
    }
    const std::string later = "/dev/vset-capture-later";
    ::unlink(later.c_str());
    V4l2CaptureSettings s;
    s.device = later;
    V4l2CaptureInput in("vivid", s);
    ASSERT_NO_THROW(in.start(*find_format("576i50")));
    EXPECT_TRUE(in.health().signal_lost);
    EXPECT_NE(in.health().state.find("waiting"), std::string::npos) << in.health().state;
    ASSERT_TRUE(wait_until([&] { return in.health().reopens >= 1; }, 30.0)) << in.health().state;
    EXPECT_EQ(in.latest_index(), -1);
    ASSERT_EQ(::symlink(node.c_str(), later.c_str()), 0) << std::strerror(errno);
    const bool opened = wait_until([&] { return in.latest_index() >= 0 && !in.health().signal_lost; }, 30.0);
    ::unlink(later.c_str());
    ASSERT_TRUE(opened) << in.health().state;
    EXPECT_GE(in.health().reopens, 2u);
    const std::vector<VideoField> got = collect(in, 2);
    ASSERT_EQ(got.size(), 2u);
    EXPECT_EQ(not_solid(got, codes_of(Matrix::bt601, 1, 1, 1)), "");
}

// The daemon's wiring: [input] type = "v4l2" as load_studio builds it, through the compositor the
// field loop runs. A solid green camera keys out completely (the composite is the set, exactly as
// with an empty screen of the keyer's backing colour); white is opaque talent and passes through.
TEST(VividCapture, EndToEndThroughTheKeyInTheDaemonsCompositor) {
    REQUIRE_VIVID(node);
    const Fd ctl(node);
    ASSERT_EQ(select_signal(ctl.fd, "S-Video", "100% Green"), "");
    // The smallest built-in panorama: the 4096-wide default takes half a minute to build under
    // software emulation.
    const std::string config = "[video]\nformat = \"576i50\"\n[input]\ntype = \"v4l2\"\ndevice = \"" + node +
                               "\"\n[render.background]\nwidth = 1024\n";
    auto doc = config::Document::parse_string(config, "vivid.toml");
    daemon::Studio studio = daemon::load_studio(*doc);
    ASSERT_NE(dynamic_cast<V4l2CaptureInput*>(studio.input.get()), nullptr);
    ASSERT_NO_THROW(studio.input->start(studio.format));
    render::FieldCompositor compositor(studio.render, studio.format);
    const tracking::CameraState camera;

    // The set alone: the keyer's backing colour, evenly, as the field loop shows before any video.
    VideoField empty, set_only, out;
    cv::Mat matte;
    empty.image.create(studio.format.width, studio.format.field_height());
    {
        std::uint8_t y = 16;
        float cb = 128.f, cr = 128.f;
        const Rgb& b = studio.render.keyer.backing;
        encode_ycbcr(studio.format.matrix, Rgb{oetf_709(b.r), oetf_709(b.g), oetf_709(b.b)}, y, cb, cr);
        empty.image.fill(y, static_cast<std::uint8_t>(std::lround(cb)), static_cast<std::uint8_t>(std::lround(cr)));
    }

    // Bottom fields: the top field's first row carries vivid's simulated WSS data (see solid()).
    auto live_field = [&](std::int64_t after, VideoField& f) {
        return wait_until(
            [&] {
                const std::int64_t i = studio.input->latest_index();
                return i > after && studio.input->take_field(i, f) && f.parity == 1;
            },
            30.0);
    };
    VideoField live;
    ASSERT_TRUE(live_field(-1, live)) << studio.input->health().state;
    empty.index = live.index;
    empty.parity = live.parity;
    empty.interlaced = live.interlaced;
    compositor.process(empty, camera, set_only, matte);
    compositor.process(live, camera, out, matte);
    EXPECT_EQ(cv::countNonZero(matte), 0) << "green keyed to fully transparent";
    EXPECT_EQ(cv::norm(out.image.y, set_only.image.y, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(out.image.cb, set_only.image.cb, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(out.image.cr, set_only.image.cr, cv::NORM_INF), 0.0);

    ASSERT_EQ(set_control(ctl.fd, "Test Pattern", 0, "100% White"), "");
    // Fields already in flight are green: wait for the first white one.
    ASSERT_TRUE(
        wait_until([&] { return live_field(live.index, live) && live.image.y.at<std::uint8_t>(0, 0) > 200; }, 30.0));
    compositor.process(live, camera, out, matte);
    EXPECT_EQ(cv::countNonZero(matte == 255), matte.rows * matte.cols) << "white is opaque talent";
    double ymin = 0, ymax = 0;
    cv::minMaxLoc(out.image.y, &ymin, &ymax);
    EXPECT_GE(ymin, 233.0) << "white (vivid's 234) passes through the key";
    cv::minMaxLoc(out.image.cb, &ymin, &ymax);
    EXPECT_GE(ymin, 127.0);
    EXPECT_LE(ymax, 129.0);
    studio.input->stop();
}

// The whole daemon as a studio runs it: vsetd with vivid's capture as [input] type = "v4l2", the
// field loop, and Y4M sinks for the program and the matte. Every frame both of whose fields had
// live video (the field log says which) is judged: vivid's solid green keys to a fully
// transparent matte, solid white to a fully opaque one that passes through as white.
struct LoggedField {
    std::int64_t index = 0;
    int parity = 0;
    bool video = false;
};

struct DaemonRun {
    testing::Y4mFile program;
    testing::Y4mFile matte;
    std::vector<LoggedField> fields;  // the field log, in order
    std::string err;
};

DaemonRun run_vsetd_on(const std::string& node, const std::string& tag) {
    const std::string dir = testing::make_temp_dir("vivid-daemon-" + tag);
    const std::string cfg = dir + "/vsetd.toml";
    testing::write_file(cfg, "[video]\nformat = \"576i50\"\n[input]\ntype = \"v4l2\"\ndevice = \"" + node +
                                 "\"\n[render.background]\nwidth = 1024\n"
                                 "[[sink]]\ntype = \"y4m\"\nname = \"matte\"\ncontent = \"matte\"\npath = \"" +
                                 dir + "/matte.y4m\"\n");
    const auto r = testing::run({testing::binary("daemon/vsetd"), "--config", cfg, "--duration", "2", "--output",
                                 dir + "/program.y4m", "--field-log", dir + "/fields.jsonl"},
                                120);
    DaemonRun out;
    out.err = "exit " + std::to_string(r.exit_code) + ": " + r.err + r.out;
    if (r.exit_code != 0) {
        return out;
    }
    out.program = testing::read_y4m(dir + "/program.y4m");
    out.matte = testing::read_y4m(dir + "/matte.y4m");
    std::ifstream in(dir + "/fields.jsonl");
    for (std::string line; std::getline(in, line);) {
        const auto j = nlohmann::json::parse(line);
        out.fields.push_back({j["field"].get<std::int64_t>(), j["parity"].get<int>(), j["video"].get<bool>()});
    }
    return out;
}

TEST(VividCapture, TheDaemonKeysVividsCameraIntoItsOutputs) {
    REQUIRE_VIVID(node);
    for (const bool white : {false, true}) {
        SCOPED_TRACE(white ? "100% White" : "100% Green");
        {
            const Fd ctl(node);
            ASSERT_EQ(select_signal(ctl.fd, "S-Video", white ? "100% White" : "100% Green"), "");
        }
        const DaemonRun run = run_vsetd_on(node, white ? "white" : "green");
        ASSERT_FALSE(run.program.y.empty()) << run.err;
        ASSERT_EQ(run.program.y.size(), run.matte.y.size());
        // Judged field by field, by the field log: the emulated guest renders a field in about
        // 100 ms, so the loop skips most fields, and a frame's other field may be lines repeated
        // from this one (not judged). A file frame is each frame number that got a field, in order.
        int judged = 0;
        std::int64_t frame_no = -1;
        int file_frame = -1;
        for (const LoggedField& lf : run.fields) {
            if (lf.index / 2 != frame_no) {
                frame_no = lf.index / 2;
                ++file_frame;
            }
            if (!lf.video || file_frame >= static_cast<int>(run.matte.y.size())) {
                continue;
            }
            ++judged;
            const auto f = static_cast<std::size_t>(file_frame);
            // This field's rows of the woven frame; a top field's first row is vivid's simulated
            // WSS data (see solid()), not the picture.
            for (int r = lf.parity == 0 ? 2 : 1; r < run.matte.height; r += 2) {
                const cv::Mat m = run.matte.y[f].row(r);
                if (white) {
                    ASSERT_EQ(cv::countNonZero(m != 255), 0)
                        << "field " << lf.index << " row " << r << ": white is opaque talent";
                    double ymin = 0;
                    cv::minMaxLoc(run.program.y[f].row(r), &ymin);
                    ASSERT_GE(ymin, 233.0)
                        << "field " << lf.index << " row " << r << ": white (vivid's 234) passes through";
                } else {
                    ASSERT_EQ(cv::countNonZero(m), 0)
                        << "field " << lf.index << " row " << r << ": green keys to the set";
                }
            }
        }
        EXPECT_GE(judged, 5) << "too few fields with live video; " << run.err;
    }
}

}  // namespace
}  // namespace vset::drivers
