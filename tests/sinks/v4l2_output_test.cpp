// V4L2 output: the structs handed to the driver, checked without a kernel, and the open errors
// this machine can produce (no V4L2 here; the qemu tier drives real devices).
#include "sinks/v4l2_output.hpp"

#include <gtest/gtest.h>

#include <cstring>

#include "pattern.hpp"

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

std::string open_error(const std::string& device) {
    auto sink =
        std::make_unique<V4l2OutputSink>(SinkOptions{"out", SinkContent::program, 4, Duration::from_seconds(1.0)},
                                         device, PackedFormat::yuyv, V4l2FieldMode::automatic);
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
