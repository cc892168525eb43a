// V4L2 output: the structs handed to the driver, checked without a kernel, and the open errors
// this machine can produce (no V4L2 here; the qemu tier drives real devices).
#include "sinks/v4l2_output.hpp"

#include <linux/v4l2-dv-timings.h>

#include <gtest/gtest.h>

#include <cstring>

#include "pattern.hpp"
#include "v4l2_nodes.hpp"

namespace vset::sinks {
namespace {

TEST(V4l2Format, Hd1080iIsInterlacedTopFirstRec709) {
    const v4l2_format f = make_output_format(*find_format("1080i59.94"), PackedFormat::yuyv, V4l2FieldMode::automatic);
    EXPECT_EQ(f.type, V4L2_BUF_TYPE_VIDEO_OUTPUT);
    EXPECT_EQ(f.fmt.pix.width, 1920u);
    EXPECT_EQ(f.fmt.pix.height, 1080u);
    EXPECT_EQ(f.fmt.pix.pixelformat, V4L2_PIX_FMT_YUYV);
    EXPECT_EQ(f.fmt.pix.field, V4L2_FIELD_INTERLACED_TB);
    EXPECT_EQ(f.fmt.pix.colorspace, V4L2_COLORSPACE_REC709);
    EXPECT_EQ(f.fmt.pix.ycbcr_enc, V4L2_YCBCR_ENC_709);
    EXPECT_EQ(f.fmt.pix.quantization, V4L2_QUANTIZATION_LIM_RANGE);
    EXPECT_EQ(f.fmt.pix.bytesperline, 3840u);
    EXPECT_EQ(f.fmt.pix.sizeimage, 3840u * 1080u);
}

TEST(V4l2Format, Ntsc486iIsBottomFirstSmpte170m) {
    const v4l2_format f = make_output_format(*find_format("486i59.94"), PackedFormat::uyvy, V4l2FieldMode::automatic);
    EXPECT_EQ(f.fmt.pix.pixelformat, V4L2_PIX_FMT_UYVY);
    EXPECT_EQ(f.fmt.pix.field, V4L2_FIELD_INTERLACED_BT);
    EXPECT_EQ(f.fmt.pix.colorspace, V4L2_COLORSPACE_SMPTE170M);
    EXPECT_EQ(f.fmt.pix.ycbcr_enc, V4L2_YCBCR_ENC_601);
    EXPECT_EQ(f.fmt.pix.quantization, V4L2_QUANTIZATION_LIM_RANGE);
    EXPECT_EQ(f.fmt.pix.bytesperline, 1440u);
    EXPECT_EQ(f.fmt.pix.sizeimage, 1440u * 486u);
}

TEST(V4l2Format, ProgressiveFormatsAndProgressiveModeUseFieldNone) {
    EXPECT_EQ(
        make_output_format(*find_format("1080p59.94"), PackedFormat::yuyv, V4l2FieldMode::automatic).fmt.pix.field,
        V4L2_FIELD_NONE);
    // v4l2loopback takes progressive only: interlaced formats go out as woven frames flagged NONE.
    EXPECT_EQ(
        make_output_format(*find_format("1080i59.94"), PackedFormat::yuyv, V4l2FieldMode::progressive).fmt.pix.field,
        V4L2_FIELD_NONE);
    EXPECT_EQ(
        make_output_format(*find_format("486i59.94"), PackedFormat::yuyv, V4l2FieldMode::progressive).fmt.pix.field,
        V4L2_FIELD_NONE);
    EXPECT_EQ(v4l2_field_code(*find_format("576i50"), V4l2FieldMode::automatic), V4L2_FIELD_INTERLACED_TB);
}

TEST(V4l2Parm, TimePerFrameIsTheFramePeriod) {
    v4l2_streamparm p = make_output_parm(*find_format("1080i59.94"));
    EXPECT_EQ(p.type, V4L2_BUF_TYPE_VIDEO_OUTPUT);
    EXPECT_EQ(p.parm.output.timeperframe.numerator, 1001u);
    EXPECT_EQ(p.parm.output.timeperframe.denominator, 30000u);
    p = make_output_parm(*find_format("1080p59.94"));
    EXPECT_EQ(p.parm.output.timeperframe.numerator, 1001u);
    EXPECT_EQ(p.parm.output.timeperframe.denominator, 60000u);
    p = make_output_parm(*find_format("1080p50"));
    EXPECT_EQ(p.parm.output.timeperframe.numerator, 1u);
    EXPECT_EQ(p.parm.output.timeperframe.denominator, 50u);
}

TEST(V4l2Caps, NeedsVideoOutputAndStreamingOrWrite) {
    v4l2_capability c{};
    c.capabilities = V4L2_CAP_VIDEO_OUTPUT | V4L2_CAP_READWRITE | V4L2_CAP_STREAMING;
    EXPECT_EQ(check_output_caps(c), "");
    // With DEVICE_CAPS set, the node's own caps count, not the whole driver's.
    c.capabilities = V4L2_CAP_VIDEO_OUTPUT | V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_READWRITE | V4L2_CAP_DEVICE_CAPS;
    c.device_caps = V4L2_CAP_VIDEO_CAPTURE | V4L2_CAP_READWRITE;
    EXPECT_NE(check_output_caps(c).find("is not a video output device"), std::string::npos);
    EXPECT_NE(check_output_caps(c).find("capture device"), std::string::npos);
    c.device_caps = V4L2_CAP_VIDEO_OUTPUT | V4L2_CAP_STREAMING;  // vb2 drivers: mmap streaming
    EXPECT_EQ(check_output_caps(c), "");
    c.device_caps = V4L2_CAP_VIDEO_OUTPUT;
    EXPECT_NE(check_output_caps(c).find("supports neither write() nor streaming"), std::string::npos);
    c.device_caps = V4L2_CAP_VIDEO_OUTPUT_MPLANE | V4L2_CAP_READWRITE;
    EXPECT_NE(check_output_caps(c).find("multi-planar"), std::string::npos);
}

TEST(V4l2Format, DriverChangesAreCaught) {
    const v4l2_format want =
        make_output_format(*find_format("1080i59.94"), PackedFormat::yuyv, V4l2FieldMode::automatic);
    EXPECT_EQ(check_output_format(want, want), "");
    v4l2_format got = want;
    got.fmt.pix.field = V4L2_FIELD_NONE;  // what a progressive-only driver does
    EXPECT_NE(check_output_format(want, got).find("from INTERLACED_TB to NONE"), std::string::npos);
    EXPECT_NE(check_output_format(want, got).find("field = \"progressive\""), std::string::npos);
    got.fmt.pix.field = V4L2_FIELD_ALTERNATE;  // vivid's HDMI output with interlaced timings
    EXPECT_NE(check_output_format(want, got).find("set field = \"alternate\""), std::string::npos);
    got = want;
    got.fmt.pix.width = 1280;
    got.fmt.pix.height = 720;
    EXPECT_NE(check_output_format(want, got).find("size from 1920x1080 to 1280x720"), std::string::npos);
    got = want;
    got.fmt.pix.pixelformat = V4L2_PIX_FMT_UYVY;
    EXPECT_NE(check_output_format(want, got).find("pixel format from YUYV to UYVY"), std::string::npos);
    got = want;
    got.fmt.pix.bytesperline = 4096;  // padded rows are fine
    got.fmt.pix.sizeimage = 4096 * 1080;
    EXPECT_EQ(check_output_format(want, got), "");
    got.fmt.pix.bytesperline = 1920;
    EXPECT_NE(check_output_format(want, got).find("too small"), std::string::npos);
}

TEST(V4l2Format, FieldModesOfInterlacedFormats) {
    const VideoFormat hd = *find_format("1080i59.94"), ntsc = *find_format("486i59.94");
    EXPECT_EQ(v4l2_field_code(hd, V4l2FieldMode::interlaced), V4L2_FIELD_INTERLACED_TB);
    EXPECT_EQ(v4l2_field_code(ntsc, V4l2FieldMode::interlaced), V4L2_FIELD_INTERLACED_BT);
    EXPECT_EQ(v4l2_field_code(hd, V4l2FieldMode::sequential), V4L2_FIELD_SEQ_TB);
    EXPECT_EQ(v4l2_field_code(ntsc, V4l2FieldMode::sequential), V4L2_FIELD_SEQ_BT);
    EXPECT_EQ(v4l2_field_code(hd, V4l2FieldMode::alternate), V4L2_FIELD_ALTERNATE);
    // ALTERNATE: one field a buffer, and the format's height is the field's (V4L2 spec).
    const v4l2_format alt = make_output_format(hd, PackedFormat::uyvy, V4l2FieldMode::alternate);
    EXPECT_EQ(alt.fmt.pix.height, 540u);
    EXPECT_EQ(alt.fmt.pix.sizeimage, 3840u * 540u);
    const v4l2_format seq = make_output_format(hd, PackedFormat::uyvy, V4l2FieldMode::sequential);
    EXPECT_EQ(seq.fmt.pix.height, 1080u);
    EXPECT_EQ(seq.fmt.pix.sizeimage, 3840u * 1080u);
}

TEST(V4l2Format, Nv12IsOneLumaByteAPixelPlusHalfAPlane) {
    const v4l2_format f = make_output_format(*find_format("1080i50"), PackedFormat::nv12, V4l2FieldMode::automatic);
    EXPECT_EQ(f.fmt.pix.pixelformat, V4L2_PIX_FMT_NV12);
    EXPECT_EQ(f.fmt.pix.bytesperline, 1920u);
    EXPECT_EQ(f.fmt.pix.sizeimage, 1920u * 1080u * 3u / 2u);
    EXPECT_EQ(check_output_format(f, f), "");
    v4l2_format got = f;
    got.fmt.pix.sizeimage = 1920u * 1080u;  // a driver that forgot the chroma plane
    EXPECT_NE(check_output_format(f, got).find("too small"), std::string::npos);
}

TEST(V4l2Format, FieldModeAndPixelFormatCombinations) {
    EXPECT_EQ(check_field_mode(*find_format("1080i50"), V4l2FieldMode::alternate, PackedFormat::nv12), "");
    EXPECT_EQ(check_field_mode(*find_format("720p50"), V4l2FieldMode::automatic, PackedFormat::nv12), "");
    EXPECT_NE(check_field_mode(*find_format("720p50"), V4l2FieldMode::interlaced, PackedFormat::yuyv)
                  .find("needs an interlaced format, and 720p50 is progressive"),
              std::string::npos);
    EXPECT_NE(check_field_mode(*find_format("1080i50"), V4l2FieldMode::sequential, PackedFormat::nv12)
                  .find("no sequential-field layout"),
              std::string::npos);
    // 486 lines: 243 a field, so no whole 4:2:0 chroma rows per field.
    EXPECT_NE(
        check_field_mode(*find_format("486i59.94"), V4l2FieldMode::automatic, PackedFormat::nv12).find("multiple of 4"),
        std::string::npos);
    EXPECT_EQ(check_field_mode(*find_format("486i59.94"), V4l2FieldMode::automatic, PackedFormat::uyvy), "");
}

TEST(V4l2Caps, PixelFormatMustBeOffered) {
    EXPECT_EQ(check_pixel_format_offered({V4L2_PIX_FMT_YUYV, V4L2_PIX_FMT_NV12}, PackedFormat::nv12), "");
    EXPECT_EQ(check_pixel_format_offered({}, PackedFormat::nv12), "");  // no ENUM_FMT: S_FMT decides
    EXPECT_EQ(check_pixel_format_offered({V4L2_PIX_FMT_YUYV, V4L2_PIX_FMT_UYVY}, PackedFormat::nv12),
              "does not offer NV12 (pixel_format = \"nv12\"); it offers YUYV, UYVY");
    EXPECT_NE(check_pixel_format_offered({V4L2_PIX_FMT_NV12}, PackedFormat::uyvy).find("does not offer UYVY"),
              std::string::npos);
}

TEST(V4l2Caps, IoMethodMustBeOffered) {
    v4l2_capability c{};
    c.capabilities = V4L2_CAP_VIDEO_OUTPUT | V4L2_CAP_STREAMING;
    EXPECT_EQ(check_io(c, V4l2Io::automatic), "");
    EXPECT_EQ(check_io(c, V4l2Io::mmap), "");
    EXPECT_NE(check_io(c, V4l2Io::write).find("does not take write()"), std::string::npos);
    c.capabilities = V4L2_CAP_VIDEO_OUTPUT | V4L2_CAP_READWRITE;
    EXPECT_EQ(check_io(c, V4l2Io::write), "");
    EXPECT_NE(check_io(c, V4l2Io::mmap).find("has no streaming I/O"), std::string::npos);
}

// linux/v4l2-dv-timings.h's initialisers leave the reserved members out.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmissing-field-initializers"

// The timings a HDMI output enumerates, as linux/v4l2-dv-timings.h defines them.
std::vector<v4l2_dv_timings> hdmi_timings() {
    return {V4L2_DV_BT_CEA_640X480P59_94, V4L2_DV_BT_CEA_720X576I50,   V4L2_DV_BT_CEA_1280X720P50,
            V4L2_DV_BT_CEA_1280X720P60,   V4L2_DV_BT_CEA_1920X1080I50, V4L2_DV_BT_CEA_1920X1080I60,
            V4L2_DV_BT_CEA_1920X1080P25,  V4L2_DV_BT_CEA_1920X1080P50, V4L2_DV_BT_CEA_1920X1080P60};
}

TEST(V4l2DvTimings, FrameRateComesFromThePixelClockAndTotalRaster) {
    const v4l2_dv_timings i50 = V4L2_DV_BT_CEA_1920X1080I50, p60 = V4L2_DV_BT_CEA_1280X720P60;
    EXPECT_DOUBLE_EQ(dv_frame_rate(i50.bt), 25.0);  // 74.25 MHz / (2640 x 1125)
    EXPECT_DOUBLE_EQ(dv_frame_rate(p60.bt), 60.0);  // 74.25 MHz / (1650 x 750)
    v4l2_bt_timings zero{};
    EXPECT_EQ(dv_frame_rate(zero), 0.0);
}

TEST(V4l2DvTimings, MatchesWidthHeightScanAndRate) {
    std::string why;
    const auto i50 = match_dv_timings(*find_format("1080i50"), hdmi_timings(), why);
    ASSERT_TRUE(i50) << why;
    EXPECT_EQ(i50->bt.interlaced, 1u);
    EXPECT_EQ(i50->bt.pixelclock, 74250000u);
    EXPECT_EQ(i50->bt.hfrontporch, 528u);  // the 50 Hz raster, not the 60 Hz one (88)
    EXPECT_FALSE(i50->bt.flags & V4L2_DV_FL_REDUCED_FPS);
    const auto p50 = match_dv_timings(*find_format("720p50"), hdmi_timings(), why);
    ASSERT_TRUE(p50) << why;
    EXPECT_EQ(p50->bt.hfrontporch, 440u);
    // 1080p25 and 1080i50 share size and frame rate: the scan decides.
    const auto p25 = match_dv_timings(*find_format("1080p25"), hdmi_timings(), why);
    ASSERT_TRUE(p25) << why;
    EXPECT_EQ(p25->bt.interlaced, 0u);
}

TEST(V4l2DvTimings, NtscRatesUseTheReducedFpsFlag) {
    std::string why;
    const auto i5994 = match_dv_timings(*find_format("1080i59.94"), hdmi_timings(), why);
    ASSERT_TRUE(i5994) << why;
    EXPECT_EQ(i5994->bt.interlaced, 1u);
    EXPECT_EQ(i5994->bt.hfrontporch, 88u);  // the 60 Hz raster, run 1000/1001 slower
    EXPECT_TRUE(i5994->bt.flags & V4L2_DV_FL_REDUCED_FPS);
    const auto p5994 = match_dv_timings(*find_format("720p59.94"), hdmi_timings(), why);
    ASSERT_TRUE(p5994) << why;
    EXPECT_TRUE(p5994->bt.flags & V4L2_DV_FL_REDUCED_FPS);
    // Without CAN_REDUCE_FPS the 60 Hz timings do not stand in for 59.94.
    std::vector<v4l2_dv_timings> strict = hdmi_timings();
    for (v4l2_dv_timings& t : strict) {
        t.bt.flags &= ~static_cast<std::uint32_t>(V4L2_DV_FL_CAN_REDUCE_FPS);
    }
    EXPECT_FALSE(match_dv_timings(*find_format("720p59.94"), strict, why));
    // 60 Hz is not matched by 59.94 Hz timings (the flag only reduces).
    const v4l2_dv_timings p5994_dmt = V4L2_DV_BT_CEA_640X480P59_94;
    EXPECT_FALSE(match_dv_timings(*find_format("720p50"), {p5994_dmt}, why));
}

TEST(V4l2DvTimings, NoMatchSaysWhatWasOffered) {
    std::string why;
    EXPECT_FALSE(match_dv_timings(*find_format("2160p50"), hdmi_timings(), why));
    EXPECT_NE(why.find("none of its 9 DV timings matches 2160p50 (3840x2160p at 50"), std::string::npos) << why;
    EXPECT_NE(why.find("none is 3840x2160p"), std::string::npos) << why;
    EXPECT_FALSE(match_dv_timings(*find_format("1080p59.94"), {V4L2_DV_BT_CEA_1920X1080P50}, why));
    EXPECT_NE(why.find("1920x1080p comes at 50"), std::string::npos) << why;
    EXPECT_FALSE(match_dv_timings(*find_format("1080i50"), {}, why));
}

TEST(V4l2DvTimings, CeaIsPreferredOverOtherStandards) {
    v4l2_dv_timings other = V4L2_DV_BT_CEA_1280X720P50;
    other.bt.standards = V4L2_DV_BT_STD_DMT;
    other.bt.hfrontporch = 1;  // tells the two apart
    std::string why;
    const auto m = match_dv_timings(*find_format("720p50"), {other, V4L2_DV_BT_CEA_1280X720P50}, why);
    ASSERT_TRUE(m);
    EXPECT_EQ(m->bt.hfrontporch, 440u);
}

#pragma GCC diagnostic pop

TEST(V4l2Std, SdFormatsHaveTheirAnalogueStandard) {
    EXPECT_EQ(sd_standard(*find_format("576i50")), V4L2_STD_PAL);
    EXPECT_EQ(sd_standard(*find_format("486i59.94")), V4L2_STD_NTSC_M);
    EXPECT_EQ(sd_standard(*find_format("1080i50")), 0u);
    EXPECT_EQ(sd_standard(*find_format("720p50")), 0u);
}

std::string open_error(const std::string& device) {
    auto sink = std::make_unique<V4l2OutputSink>(
        SinkOptions{"out", SinkContent::program, 4, Duration::from_seconds(1.0)}, test::settings(device));
    try {
        sink->open(*find_format("1080p59.94"));
    } catch (const SinkError& e) {
        EXPECT_EQ(sink->health().state, "closed");
        return e.what();
    }
    return "open() did not throw";
}

TEST(V4l2Open, MissingDeviceIsNamed) {
    EXPECT_EQ(open_error("/dev/video97"), "cannot open V4L2 output /dev/video97: No such file or directory");
}

TEST(V4l2Open, NonV4l2PathIsSaidToBeNoV4l2Device) {
    EXPECT_EQ(open_error("/dev/null"),
              "/dev/null is not a V4L2 device (VIDIOC_QUERYCAP: Inappropriate ioctl for device)");
}

}  // namespace
}  // namespace vset::sinks
