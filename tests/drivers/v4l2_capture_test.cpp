// The V4L2 capture input's pure parts, without a kernel: the format and field-order mapping, the
// buffer layouts of the V4L2 spec (built here byte by byte from the spec's definitions, not by
// the driver's code), the timestamps and field numbering, card lookup and the config keys. The
// device itself is driven in the kernel tier (tests/kernel/v4l2_capture_vivid_test.cpp).
#include "drivers/v4l2_capture.hpp"

#include <cstring>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "config/reader.hpp"
#include "core/slate.hpp"
#include "drivers/source.hpp"
#include "drivers/v4l2_common.hpp"

namespace vset::drivers {
namespace {

VideoFormat fmt(const char* name) {
    return *find_format(name);
}

TEST(V4l2CaptureFormat, PixelFormatsAndFieldCodes) {
    EXPECT_EQ(capture_pixelformat("UYVY"), V4L2_PIX_FMT_UYVY);
    EXPECT_EQ(capture_pixelformat("YUYV"), V4L2_PIX_FMT_YUYV);
    EXPECT_EQ(capture_pixelformat("NV12"), 0u);
    EXPECT_EQ(capture_field_code(fmt("720p50"), CaptureFieldOrder::automatic), V4L2_FIELD_NONE);
    EXPECT_EQ(capture_field_code(fmt("576i50"), CaptureFieldOrder::automatic), V4L2_FIELD_INTERLACED_TB);
    EXPECT_EQ(capture_field_code(fmt("486i59.94"), CaptureFieldOrder::automatic), V4L2_FIELD_INTERLACED_BT);
    EXPECT_EQ(capture_field_code(fmt("576i50"), CaptureFieldOrder::seq_tb), V4L2_FIELD_SEQ_TB);
    EXPECT_EQ(capture_field_code(fmt("576i50"), CaptureFieldOrder::alternate), V4L2_FIELD_ALTERNATE);
    EXPECT_EQ(capture_field_code(fmt("576i50"), CaptureFieldOrder::interlaced), V4L2_FIELD_INTERLACED);
}

TEST(V4l2CaptureFormat, FieldOrderMustSuitTheFormat) {
    EXPECT_EQ(field_order_mismatch(fmt("576i50"), CaptureFieldOrder::interlaced_tb), "");
    EXPECT_EQ(field_order_mismatch(fmt("576i50"), CaptureFieldOrder::seq_tb), "");
    EXPECT_EQ(field_order_mismatch(fmt("576i50"), CaptureFieldOrder::alternate), "");
    EXPECT_EQ(field_order_mismatch(fmt("576i50"), CaptureFieldOrder::interlaced), "");
    EXPECT_EQ(field_order_mismatch(fmt("486i59.94"), CaptureFieldOrder::seq_bt), "");
    EXPECT_EQ(field_order_mismatch(fmt("720p50"), CaptureFieldOrder::none), "");
    EXPECT_EQ(field_order_mismatch(fmt("1080i50"), CaptureFieldOrder::automatic), "");

    const std::string bt = field_order_mismatch(fmt("576i50"), CaptureFieldOrder::interlaced_bt);
    EXPECT_NE(bt.find("576i50 has the top field first"), std::string::npos) << bt;
    EXPECT_NE(bt.find("INTERLACED_BT"), std::string::npos) << bt;
    EXPECT_NE(field_order_mismatch(fmt("486i59.94"), CaptureFieldOrder::seq_tb).find("bottom field first"),
              std::string::npos);
    EXPECT_NE(field_order_mismatch(fmt("720p50"), CaptureFieldOrder::alternate).find("progressive"), std::string::npos);
    EXPECT_NE(field_order_mismatch(fmt("1080i59.94"), CaptureFieldOrder::none).find("interlaced"), std::string::npos);
}

TEST(V4l2CaptureFormat, OneFieldBuffersAreFieldHigh) {
    const v4l2_format a = make_capture_format(fmt("576i50"), V4L2_PIX_FMT_YUYV, V4L2_FIELD_ALTERNATE);
    EXPECT_EQ(a.type, V4L2_BUF_TYPE_VIDEO_CAPTURE);
    EXPECT_EQ(a.fmt.pix.width, 720u);
    EXPECT_EQ(a.fmt.pix.height, 288u);
    EXPECT_EQ(a.fmt.pix.bytesperline, 1440u);
    EXPECT_EQ(a.fmt.pix.colorspace, V4L2_COLORSPACE_SMPTE170M);
    const v4l2_format w = make_capture_format(fmt("576i50"), V4L2_PIX_FMT_UYVY, V4L2_FIELD_INTERLACED_TB);
    EXPECT_EQ(w.fmt.pix.height, 576u);
    EXPECT_EQ(w.fmt.pix.pixelformat, V4L2_PIX_FMT_UYVY);
    EXPECT_EQ(make_capture_format(fmt("720p50"), V4L2_PIX_FMT_UYVY, V4L2_FIELD_NONE).fmt.pix.colorspace,
              V4L2_COLORSPACE_REC709);
}

TEST(V4l2CaptureFormat, RefusalsNameWhatTheDeviceOffered) {
    const v4l2_format want = make_capture_format(fmt("576i50"), V4L2_PIX_FMT_UYVY, V4L2_FIELD_INTERLACED_TB);
    EXPECT_EQ(check_capture_format(want, want), "");
    v4l2_format got = want;
    got.fmt.pix.height = 480;
    got.fmt.pix.pixelformat = V4L2_PIX_FMT_YUYV;
    got.fmt.pix.field = V4L2_FIELD_INTERLACED;
    const std::string why = check_capture_format(want, got);
    EXPECT_NE(why.find("720x576 UYVY field INTERLACED_TB"), std::string::npos) << why;
    EXPECT_NE(why.find("offers 720x480 YUYV field INTERLACED"), std::string::npos) << why;
    got = want;
    got.fmt.pix.bytesperline = 100;
    EXPECT_NE(check_capture_format(want, got).find("too small"), std::string::npos);
}

TEST(V4l2CaptureFormat, CapabilitiesRefused) {
    v4l2_capability c{};
    c.capabilities = V4L2_CAP_DEVICE_CAPS;
    c.device_caps = V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_STREAMING;
    EXPECT_EQ(check_capture_caps(c), "");
    c.device_caps = V4L2_CAP_VIDEO_OUTPUT | V4L2_CAP_STREAMING;
    EXPECT_NE(check_capture_caps(c).find("it is an output device"), std::string::npos);
    c.device_caps = V4L2_CAP_VIDEO_CAPTURE_MPLANE | V4L2_CAP_STREAMING;
    EXPECT_NE(check_capture_caps(c).find("multi-planar"), std::string::npos);
    c.device_caps = V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_READWRITE;
    EXPECT_NE(check_capture_caps(c).find("V4L2_CAP_STREAMING"), std::string::npos);
}

TEST(V4l2CaptureCard, FoundAmongCaptureNodesOnly) {
    const std::vector<VideoNode> nodes = {
        {"/dev/video0", "Loopback", "v4l2 loopback", V4L2_CAP_VIDEO_OUTPUT},
        {"/dev/video1", "vivid", "vivid", V4L2_CAP_VIDEO_OUTPUT | V4L2_CAP_STREAMING},
        {"/dev/video2", "vivid", "vivid", V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_STREAMING},
        {"/dev/video3", "DeckLink Duo", "blackmagic", V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_STREAMING},
    };
    EXPECT_EQ(find_capture_card(nodes, "vivid"), "/dev/video2");  // not the output node with the same card
    EXPECT_EQ(find_capture_card(nodes, "DeckLink Duo"), "/dev/video3");
    try {
        (void)find_capture_card(nodes, "Loopback");
        ADD_FAILURE() << "an output-only card was taken for capture";
    } catch (const DeviceError& e) {
        const std::string w = e.what();
        EXPECT_NE(w.find("no V4L2 capture card named \"Loopback\""), std::string::npos) << w;
        EXPECT_NE(w.find("\"vivid\" (/dev/video2), \"DeckLink Duo\" (/dev/video3)"), std::string::npos) << w;
    }
    try {
        (void)find_capture_card({}, "vivid");
        ADD_FAILURE() << "found a card among no nodes";
    } catch (const DeviceError& e) {
        EXPECT_NE(std::string(e.what()).find("no video capture node"), std::string::npos) << e.what();
    }
}

// A packed frame whose every 2-pixel group says where it is: Y0 = row, Y1 = 255 - row,
// Cb = group % 256, Cr = 100 + row % 100, in the byte order `pf` (spec: UYVY = Cb Y0 Cr Y1,
// YUYV = Y0 Cb Y1 Cr), with `pad` bytes after each row.
std::vector<std::uint8_t> packed(int width, int rows, std::uint32_t pf, std::size_t pad) {
    const std::size_t stride = 2 * static_cast<std::size_t>(width) + pad;
    std::vector<std::uint8_t> b(stride * static_cast<std::size_t>(rows), 0xEE);
    for (int r = 0; r < rows; ++r) {
        for (int g = 0; g < width / 2; ++g) {
            std::uint8_t* p = &b[static_cast<std::size_t>(r) * stride + 4 * static_cast<std::size_t>(g)];
            const std::uint8_t y0 = static_cast<std::uint8_t>(r), y1 = static_cast<std::uint8_t>(255 - r),
                               cb = static_cast<std::uint8_t>(g % 256), cr = static_cast<std::uint8_t>(100 + r % 100);
            if (pf == V4L2_PIX_FMT_UYVY) {
                p[0] = cb, p[1] = y0, p[2] = cr, p[3] = y1;
            } else {
                p[0] = y0, p[1] = cb, p[2] = y1, p[3] = cr;
            }
        }
    }
    return b;
}

// Field row `row` of `img` came from buffer row `from`.
void expect_row_from(const Image422& img, int row, int from) {
    for (int x = 0; x < img.width(); ++x) {
        ASSERT_EQ(img.y.at<std::uint8_t>(row, x), x % 2 == 0 ? from : 255 - from) << "row " << row << " x " << x;
    }
    for (int g = 0; g < img.width() / 2; ++g) {
        ASSERT_EQ(img.cb.at<std::uint8_t>(row, g), g % 256);
        ASSERT_EQ(img.cr.at<std::uint8_t>(row, g), 100 + from % 100);
    }
}

TEST(V4l2CaptureUnpack, UyvyAndYuyvWithPaddedRows) {
    for (const std::uint32_t pf : {V4L2_PIX_FMT_UYVY, V4L2_PIX_FMT_YUYV}) {
        const std::vector<std::uint8_t> b = packed(64, 6, pf, 32);
        Image422 img;
        unpack_422(b.data(), 2 * 64 + 32, 64, 6, pf, img);
        ASSERT_EQ(img.width(), 64);
        ASSERT_EQ(img.height(), 6);
        for (int r = 0; r < 6; ++r) {
            expect_row_from(img, r, r);
        }
    }
}

// Where each layout of the spec puts field k's line r, as buffer rows (frame height 8).
struct LayoutCase {
    std::uint32_t field;
    int first_parity;  // the format's
    std::uint32_t buffer_field;
    int k;
    int parity;   // expected
    int rows[4];  // buffer rows of field lines 0..3
};

TEST(V4l2CaptureUnpack, EveryFieldLayoutOfTheSpec) {
    const LayoutCase cases[] = {
        {V4L2_FIELD_INTERLACED_TB, 0, 0, 0, 0, {0, 2, 4, 6}},
        {V4L2_FIELD_INTERLACED_TB, 0, 0, 1, 1, {1, 3, 5, 7}},
        {V4L2_FIELD_INTERLACED_BT, 1, 0, 0, 1, {1, 3, 5, 7}},
        {V4L2_FIELD_INTERLACED_BT, 1, 0, 1, 0, {0, 2, 4, 6}},
        {V4L2_FIELD_INTERLACED, 0, 0, 0, 0, {0, 2, 4, 6}},  // 50 Hz: top first
        {V4L2_FIELD_INTERLACED, 1, 0, 0, 1, {1, 3, 5, 7}},  // M/NTSC: bottom first
        {V4L2_FIELD_SEQ_TB, 0, 0, 0, 0, {0, 1, 2, 3}},      // top field's lines, then the bottom's
        {V4L2_FIELD_SEQ_TB, 0, 0, 1, 1, {4, 5, 6, 7}},
        {V4L2_FIELD_SEQ_BT, 1, 0, 0, 1, {0, 1, 2, 3}},  // bottom field's lines first
        {V4L2_FIELD_SEQ_BT, 1, 0, 1, 0, {4, 5, 6, 7}},
        {V4L2_FIELD_ALTERNATE, 0, V4L2_FIELD_BOTTOM, 0, 1, {0, 1, 2, 3}},
        {V4L2_FIELD_ALTERNATE, 0, V4L2_FIELD_TOP, 0, 0, {0, 1, 2, 3}},
        {V4L2_FIELD_NONE, 0, 0, 0, 0, {0, 1, 2, 3}},
    };
    const std::vector<std::uint8_t> b = packed(16, 8, V4L2_PIX_FMT_UYVY, 0);
    for (const LayoutCase& c : cases) {
        SCOPED_TRACE(v4l2_field_name(c.field) + " k=" + std::to_string(c.k));
        const FieldRows fr = field_rows(c.field, 8, c.k, c.first_parity, c.buffer_field);
        EXPECT_EQ(fr.parity, c.parity);
        Image422 img;
        unpack_422(b.data() + static_cast<std::size_t>(fr.first_row) * 32, 32u * static_cast<std::size_t>(fr.row_step),
                   16, 4, V4L2_PIX_FMT_UYVY, img);
        for (int r = 0; r < 4; ++r) {
            expect_row_from(img, r, c.rows[r]);
        }
    }
    EXPECT_EQ(fields_per_buffer(V4L2_FIELD_INTERLACED_TB), 2);
    EXPECT_EQ(fields_per_buffer(V4L2_FIELD_SEQ_BT), 2);
    EXPECT_EQ(fields_per_buffer(V4L2_FIELD_ALTERNATE), 1);
    EXPECT_EQ(fields_per_buffer(V4L2_FIELD_NONE), 1);
}

TEST(V4l2CaptureTimestamps, EndOfFrameStampsMoveBackAndTheClockIsChecked) {
    v4l2_buffer b{};
    b.timestamp.tv_sec = 12;
    b.timestamp.tv_usec = 345678;
    b.flags = V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC | V4L2_BUF_FLAG_TSTAMP_SRC_SOE;
    bool mono = false;
    EXPECT_EQ(buffer_start_instant(b, Duration{40'000'000}, mono).ns, 12'345'678'000);
    EXPECT_TRUE(mono);
    b.flags = V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC | V4L2_BUF_FLAG_TSTAMP_SRC_EOF;
    EXPECT_EQ(buffer_start_instant(b, Duration{40'000'000}, mono).ns, 12'305'678'000);
    b.flags = V4L2_BUF_FLAG_TIMESTAMP_COPY;
    (void)buffer_start_instant(b, Duration{40'000'000}, mono);
    EXPECT_FALSE(mono);
    b.flags = V4L2_BUF_FLAG_TIMESTAMP_UNKNOWN;
    (void)buffer_start_instant(b, Duration{40'000'000}, mono);
    EXPECT_FALSE(mono);
}

TEST(V4l2CaptureNumbering, AnchoredToTheNearestFrameThenCountedBySequence) {
    CaptureNumbering n(fmt("576i50"));  // frames every 40 ms, two fields each
    std::uint64_t dropped = 0;
    // Frame 250 of the field clock is at 10 s; a stamp 15 ms late is still nearest to it.
    EXPECT_EQ(n.index(7, 0, MonoInstant{10'015'000'000}, dropped), 500);
    EXPECT_EQ(n.index(7, 1, MonoInstant{10'015'000'000}, dropped), 501);
    // The stamps no longer matter: the sequence counts on (a camera a little off the nominal rate).
    EXPECT_EQ(n.index(8, 0, MonoInstant{10'074'000'000}, dropped), 502);
    EXPECT_EQ(dropped, 0u);
    EXPECT_EQ(n.index(11, 0, MonoInstant{10'175'000'000}, dropped), 508);  // 9 and 10 never came
    EXPECT_EQ(dropped, 2u);
    // A restarted count is placed by its stamp again: 20.02 s is nearest frame 500.
    EXPECT_EQ(n.index(0, 0, MonoInstant{20'020'000'000 - 1}, dropped), 1000);
    EXPECT_EQ(dropped, 2u);
    n.reset();
    EXPECT_EQ(n.index(5, 0, MonoInstant{30'021'000'000}, dropped), 1502);  // nearer frame 751
    // Even indices are first fields, as VideoFormat::parity_of_field has it.
    EXPECT_EQ(fmt("576i50").parity_of_field(1502), 0);

    CaptureNumbering p(fmt("720p50"));
    EXPECT_EQ(p.index(0, 0, MonoInstant{1'000'000'000}, dropped), 50);
    EXPECT_EQ(p.index(1, 0, MonoInstant{1'020'000'000}, dropped), 51);
    // The sequence wraps modulo 2^32 without a jump.
    CaptureNumbering w(fmt("720p50"));
    EXPECT_EQ(w.index(0xFFFFFFFFu, 0, MonoInstant{1'000'000'000}, dropped), 50);
    EXPECT_EQ(w.index(0, 0, MonoInstant{1'020'000'000}, dropped), 51);
    EXPECT_EQ(dropped, 2u);
}

std::shared_ptr<config::Document> input_doc(const std::string& body) {
    return config::Document::parse_string("[input]\ntype = \"v4l2\"\n" + body, "in.toml");
}

V4l2CaptureSettings read(const std::string& body, const char* format = "576i50") {
    auto doc = input_doc(body);
    config::Table root = doc->root();
    config::Table t = *root.table("input");
    static_cast<void>(t.string("type", ""));
    V4l2CaptureSettings s = v4l2_capture_settings_from(t, fmt(format));
    t.finish();
    return s;
}

TEST(V4l2CaptureConfig, DefaultsAndEveryKey) {
    const V4l2CaptureSettings d = read("device = \"/dev/video0\"\n");
    EXPECT_EQ(d.device, "/dev/video0");
    EXPECT_EQ(d.card, "");
    EXPECT_EQ(d.pixelformat, V4L2_PIX_FMT_UYVY);
    EXPECT_EQ(d.field_order, CaptureFieldOrder::automatic);
    EXPECT_EQ(d.on_loss, OnLoss::last);
    EXPECT_EQ(d.loss_fields, 10);
    const V4l2CaptureSettings s = read(
        "card = \"vivid\"\npixel_format = \"YUYV\"\nfield_order = \"seq_tb\"\non_loss = \"slate\"\n"
        "loss_fields = 25\n");
    EXPECT_EQ(s.card, "vivid");
    EXPECT_EQ(s.pixelformat, V4L2_PIX_FMT_YUYV);
    EXPECT_EQ(s.field_order, CaptureFieldOrder::seq_tb);
    EXPECT_EQ(s.on_loss, OnLoss::slate);
    EXPECT_EQ(s.loss_fields, 25);
}

void expect_error(const std::string& body, int line, const std::string& key, const std::string& words,
                  const char* format = "576i50") {
    try {
        (void)read(body, format);
        ADD_FAILURE() << "no error for:\n" << body;
    } catch (const config::ConfigError& e) {
        EXPECT_EQ(e.file, "in.toml");
        EXPECT_EQ(e.line, line) << e.what() << "\n" << body;
        EXPECT_EQ(e.key, key) << e.what() << "\n" << body;
        EXPECT_NE(std::string(e.what()).find(words), std::string::npos) << e.what();
    }
}

TEST(V4l2CaptureConfig, ErrorsNameTheKey) {
    // Lines 1-2 are "[input]" and the type.
    expect_error("", 1, "input.device", "exactly one of device");
    expect_error("device = \"/dev/video0\"\ncard = \"vivid\"\n", 4, "input.card", "exactly one of device");
    expect_error("device = \"/dev/video0\"\npixel_format = \"NV12\"\n", 4, "input.pixel_format", "UYVY");
    expect_error("device = \"/dev/video0\"\nfield_order = \"bottom\"\n", 4, "input.field_order", "alternate");
    expect_error("device = \"/dev/video0\"\nfield_order = \"interlaced_bt\"\n", 4, "input.field_order",
                 "top field first");
    expect_error("device = \"/dev/video0\"\nfield_order = \"alternate\"\n", 4, "input.field_order", "progressive",
                 "720p50");
    expect_error("device = \"/dev/video0\"\non_loss = \"black\"\n", 4, "input.on_loss", "slate");
    expect_error("device = \"/dev/video0\"\nloss_fields = 0\n", 4, "input.loss_fields", "");
    // The simulated camera's keys are not a capture card's.
    expect_error("device = \"/dev/video0\"\nclock_ppm = 5\n", 4, "input.clock_ppm", "");
}

TEST(V4l2CaptureInput, AMissingDeviceIsWaitedForWithTheSlateShown) {
    V4l2CaptureSettings s;
    s.device = "/dev/vset-no-such-video-node";
    s.on_loss = OnLoss::slate;
    V4l2CaptureInput in("cap", s);
    const VideoFormat f = fmt("576i50");
    ASSERT_NO_THROW(in.start(f));
    VideoField out;
    out.image.create(f.width, f.field_height());
    out.image.fill(1, 2, 3);
    EXPECT_FALSE(in.take_field(100, out));
    Image422 bars;
    slate_field(f, bars);
    EXPECT_EQ(cv::norm(out.image.y, bars.y, cv::NORM_INF), 0.0);
    EXPECT_EQ(cv::norm(out.image.cr, bars.cr, cv::NORM_INF), 0.0);
    const VideoInputHealth h = in.health();
    EXPECT_TRUE(h.signal_lost);
    EXPECT_EQ(h.fields_captured, 0u);
    EXPECT_EQ(h.fields_missing, 1u);
    EXPECT_NE(h.state.find("/dev/vset-no-such-video-node"), std::string::npos) << h.state;
    EXPECT_EQ(in.latest_index(), -1);
    in.stop();
}

TEST(V4l2CaptureInput, LastFieldModeLeavesThePictureAlone) {
    V4l2CaptureSettings s;
    s.device = "/dev/vset-no-such-video-node";
    V4l2CaptureInput in("cap", s);
    const VideoFormat f = fmt("720p50");
    ASSERT_NO_THROW(in.start(f));
    VideoField out;
    out.image.create(f.width, f.field_height());
    out.image.fill(1, 2, 3);
    EXPECT_FALSE(in.take_field(5, out));
    EXPECT_EQ(out.image.y.at<std::uint8_t>(0, 0), 1);
    EXPECT_EQ(out.image.cb.at<std::uint8_t>(0, 0), 2);
}

TEST(V4l2CaptureInput, ANodeThatIsNotV4l2IsRefusedByName) {
    V4l2CaptureSettings s;
    s.device = "/dev/null";
    V4l2CaptureInput in("cap", s);
    try {
        in.start(fmt("576i50"));
        ADD_FAILURE() << "/dev/null taken for a capture device";
    } catch (const DeviceError& e) {
        EXPECT_NE(std::string(e.what()).find("/dev/null is not a V4L2 device"), std::string::npos) << e.what();
    }
}

}  // namespace
}  // namespace vset::drivers
