// V4L2 output against the kernel's vivid driver: its video output is looped to its capture input
// ("Loop Video", on-screen text off), the sink writes known frames, and what comes back through
// capture must be, byte for byte, one of the frames (or, ALTERNATE, fields) a correct sink writes
// (tests/sinks/pattern.hpp's reference packing, not sinks/packing.cpp). The sink itself selects
// the output connector and sets its signal (S_STD on S-Video, the enumerated DV timings on HDMI);
// the test sets the capture side by hand (CEA constants, standards) and checks what the sink set.
// vivid loops INTERLACED_TB/_BT and ALTERNATE but not SEQ_TB/_BT (vivid_vid_can_loop), so the
// sequential layout is tested through v4l2loopback. Skipped without vivid; the kernel tier
// (tests/kernel/run_guest.sh) loads it with a capture and an output node and runs these.
#include <linux/v4l2-dv-timings.h>
#include <poll.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <cerrno>
#include <cstring>
#include <optional>
#include <ostream>
#include <string>
#include <vector>

#include "drivers/v4l2_common.hpp"
#include "pattern.hpp"
#include "sinks/v4l2_output.hpp"
#include "v4l2_nodes.hpp"

namespace vset::sinks {
namespace {

using test::Fd;
using test::set_control;
using test::xioctl;

struct VividNodes {
    std::string capture, output;
};

// vivid's first capture and output nodes (modprobe vivid n_devs=1 node_types=0x101), if loaded.
std::optional<VividNodes> find_vivid() {
    VividNodes n{test::find_node("vivid", V4L2_CAP_VIDEO_CAPTURE), test::find_node("vivid", V4L2_CAP_VIDEO_OUTPUT)};
    if (n.capture.empty() || n.output.empty()) {
        return std::nullopt;
    }
    return n;
}

// The index of the input (capture) or output whose name starts with `prefix` ("S-Video", "HDMI").
int find_connector(int fd, bool output, const std::string& prefix) {
    for (std::uint32_t i = 0; i < 16; ++i) {
        std::string name;
        if (output) {
            v4l2_output o{};
            o.index = i;
            if (xioctl(fd, VIDIOC_ENUMOUTPUT, &o) < 0) {
                break;
            }
            name = reinterpret_cast<const char*>(o.name);
        } else {
            v4l2_input in{};
            in.index = i;
            if (xioctl(fd, VIDIOC_ENUMINPUT, &in) < 0) {
                break;
            }
            name = reinterpret_cast<const char*>(in.name);
        }
        if (name.rfind(prefix, 0) == 0) {
            return static_cast<int>(i);
        }
    }
    return -1;
}

struct LoopCase {
    const char* format;     // core/video_format.hpp name
    const char* connector;  // vivid's S-Video connectors carry SDTV standards, HDMI carries DV timings
    PackedFormat pixel_format;
    V4l2FieldMode field = V4l2FieldMode::automatic;
};

bool alternate(const LoopCase& c) {
    return c.field == V4l2FieldMode::alternate;
}

// The CEA-861 timings of the HDMI cases, written out (linux/v4l2-dv-timings.h), not enumerated.
bool cea_timings(const std::string& format, v4l2_dv_timings& t) {
    const v4l2_dv_timings p720 = V4L2_DV_BT_CEA_1280X720P50;
    const v4l2_dv_timings i1080 = V4L2_DV_BT_CEA_1920X1080I50;
    if (format == "720p50") {
        t = p720;
    } else if (format == "1080i50") {
        t = i1080;
    } else {
        return false;
    }
    return true;
}

// Points vivid's capture at a connector type and raster. Returns what failed.
std::string select_signal(int fd, bool output, const LoopCase& c) {
    const int index = find_connector(fd, output, c.connector);
    if (index < 0) {
        return std::string("no ") + c.connector + (output ? " output" : " input");
    }
    int i = index;
    if (xioctl(fd, output ? VIDIOC_S_OUTPUT : VIDIOC_S_INPUT, &i) < 0) {
        return std::string(output ? "VIDIOC_S_OUTPUT: " : "VIDIOC_S_INPUT: ") + std::strerror(errno);
    }
    const VideoFormat f = *find_format(c.format);
    if (std::string(c.connector) == "S-Video") {
        v4l2_std_id std = f.height == 576 ? V4L2_STD_PAL : V4L2_STD_NTSC_M;
        if (xioctl(fd, VIDIOC_S_STD, &std) < 0) {
            return std::string("VIDIOC_S_STD: ") + std::strerror(errno);
        }
        return "";
    }
    v4l2_dv_timings t{};
    if (!cea_timings(c.format, t)) {
        return std::string("no DV timings in this test for ") + c.format;
    }
    return xioctl(fd, VIDIOC_S_DV_TIMINGS, &t) == 0 ? "" : std::string("VIDIOC_S_DV_TIMINGS: ") + std::strerror(errno);
}

void PrintTo(const LoopCase& c, std::ostream* os) {
    *os << c.format << " over " << c.connector << " as " << packed_format_name(c.pixel_format)
        << (alternate(c) ? ", ALTERNATE" : "");
}

class VividLoop : public ::testing::TestWithParam<LoopCase> {};

TEST_P(VividLoop, CaptureReadsBackTheFramesTheSinkWrote) {
    const std::optional<VividNodes> vivid = find_vivid();
    if (!vivid) {
        GTEST_SKIP() << "no vivid capture and output nodes on this kernel: the kernel tier runs this";
    }
    const LoopCase& c = GetParam();
    const VideoFormat f = *find_format(c.format);

    const Fd cap(vivid->capture);
    ASSERT_GE(cap.fd, 0) << vivid->capture << ": " << std::strerror(errno);
    ASSERT_EQ(select_signal(cap.fd, false, c), "") << vivid->capture;
    // The capture side as the sink will set the output: vivid loops only identical formats.
    v4l2_format want = make_output_format(f, c.pixel_format, c.field);
    want.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    drivers::reset_capture_crop(cap.fd);
    v4l2_format got = want;
    ASSERT_EQ(xioctl(cap.fd, VIDIOC_S_FMT, &got), 0) << std::strerror(errno);
    ASSERT_EQ(check_output_format(want, got), "") << "vivid's capture side";
    // Whatever an earlier test (an ALTERNATE capture) left: the loop fills the whole buffer.
    ASSERT_EQ(drivers::compose_whole_buffer(cap.fd, got.fmt.pix.width, got.fmt.pix.height), "");
    ASSERT_EQ(set_control(cap.fd, "Loop Video", 1), "");
    ASSERT_EQ(set_control(cap.fd, "OSD Text Mode", 0, "None"), "");

    V4l2Settings settings = test::settings(vivid->output, c.pixel_format, c.field);
    settings.connector = c.connector;
    V4l2OutputSink sink(SinkOptions{"vivid", SinkContent::program, 4, Duration::from_seconds(2.0)}, settings);
    ASSERT_NO_THROW(sink.open(f));
    {
        // The sink chose the output's signal: the standard or the timings the capture side has.
        const Fd out(vivid->output);
        if (std::string(c.connector) == "S-Video") {
            v4l2_std_id std = 0;
            ASSERT_EQ(xioctl(out.fd, VIDIOC_G_STD, &std), 0) << std::strerror(errno);
            EXPECT_EQ(std, f.height == 576 ? V4L2_STD_PAL : V4L2_STD_NTSC_M);
        } else {
            v4l2_dv_timings t{}, want_t{};
            ASSERT_TRUE(cea_timings(c.format, want_t));
            ASSERT_EQ(xioctl(out.fd, VIDIOC_G_DV_TIMINGS, &t), 0) << std::strerror(errno);
            EXPECT_EQ(t.bt.width, want_t.bt.width);
            EXPECT_EQ(t.bt.height, want_t.bt.height);
            EXPECT_EQ(t.bt.interlaced, want_t.bt.interlaced);
            EXPECT_EQ(t.bt.pixelclock, want_t.bt.pixelclock);
            EXPECT_EQ(t.bt.hfrontporch + t.bt.hsync + t.bt.hbackporch,
                      want_t.bt.hfrontporch + want_t.bt.hsync + want_t.bt.hbackporch);
        }
    }

    // Frame k's first luma byte is 16 + 29k (+ 71 for a bottom field) mod 220: it narrows the
    // candidates before a whole comparison.
    const int kFrames = f.height > 576 ? 80 : 200;
    const std::size_t stride = got.fmt.pix.bytesperline;
    ASSERT_EQ(stride, packed_row_bytes(c.pixel_format, f.width)) << "this test compares unpadded rows";
    const std::size_t y0_offset = c.pixel_format == PackedFormat::uyvy ? 1 : 0;
    // What a correct sink writes for frame j: the frame, or (ALTERNATE) each field of it.
    const auto expected = [&](std::int64_t j, int parity) {
        const Image422 frame = test::expected_frame(f, j).picture;
        if (alternate(c)) {
            const Image422 field = test::field_of(frame, parity);
            return c.pixel_format == PackedFormat::nv12 ? test::nv12_reference(field, 2 + parity)
                                                        : test::packed_reference(field, c.pixel_format);
        }
        return c.pixel_format == PackedFormat::nv12 ? test::nv12_reference(frame, f.interlaced() ? 1 : 0)
                                                    : test::packed_reference(frame, c.pixel_format);
    };
    int captured = 0, named = 0;
    std::size_t best_mismatch = SIZE_MAX;
    bool matched = false;
    test::MmapCapture capture(cap.fd);
    ASSERT_EQ(capture.start(), "") << vivid->capture;
    std::uint32_t wrong_field_flags = 0;
    for (int k = 0; k < kFrames && !matched; ++k) {
        for (int i = 0; i < f.fields_per_frame(); ++i) {
            const std::int64_t n = std::int64_t{k} * f.fields_per_frame() + i;
            sink.consume(test::make_field(f, n), test::make_matte(f, n));
        }
        // Paces the feed at about one frame per captured buffer (synchronisation, not a timing check).
        test::MmapCapture::Buffer got_buf;
        if (!capture.next(got_buf, 100)) {
            continue;
        }
        ++captured;
        const std::uint8_t* buf = got_buf.data;
        for (int j = 0; j <= k && !matched; ++j) {
            for (int parity = 0; parity < (alternate(c) ? 2 : 1) && !matched; ++parity) {
                if (buf[y0_offset] != test::y_at(j, parity, 0, 0)) {
                    continue;
                }
                ++named;
                const std::vector<std::uint8_t> expect = expected(j, parity);
                if (got_buf.bytes < expect.size()) {
                    continue;
                }
                std::size_t mismatch = 0;
                for (std::size_t b = 0; b < expect.size(); ++b) {
                    mismatch += buf[b] != expect[b];
                }
                best_mismatch = std::min(best_mismatch, mismatch);
                matched = mismatch == 0;
                // The capture side's field flag says which field vivid looped: the one we sent.
                const std::uint32_t want_field =
                    alternate(c) ? static_cast<std::uint32_t>(parity == 0 ? V4L2_FIELD_TOP : V4L2_FIELD_BOTTOM)
                                 : v4l2_field_code(f, c.field);
                wrong_field_flags += matched && got_buf.field != want_field;
            }
        }
    }
    EXPECT_EQ(wrong_field_flags, 0u) << "a looped buffer carried another field flag than the field it holds";
    const std::string state = sink.health().state;
    sink.close();
    EXPECT_TRUE(matched) << captured << " frames captured, " << named
                         << " looked like a written frame, fewest differing bytes " << best_mismatch
                         << "; sink: " << state;
    EXPECT_GT(captured, 0);
}

// A burst far faster than vivid's 25 frames/s output takes: the sink's four driver buffers fill,
// VIDIOC_DQBUF on the non-blocking fd says EAGAIN, and the frame is dropped and counted, never
// waited for. Every frame fed is accounted for: written, dropped or discarded.
TEST(VividOutput, AFullQueueDropsAndCountsEveryFrame) {
    const std::optional<VividNodes> vivid = find_vivid();
    if (!vivid) {
        GTEST_SKIP() << "no vivid output node on this kernel: the kernel tier runs this";
    }
    const VideoFormat f = *find_format("576i50");
    V4l2Settings settings = test::settings(vivid->output, PackedFormat::yuyv);
    settings.connector = "S-Video";
    V4l2OutputSink sink(SinkOptions{"vivid", SinkContent::program, 4, Duration::from_seconds(5.0)}, settings);
    ASSERT_NO_THROW(sink.open(f));
    // Two fields made once, renumbered: the feed is copies only.
    VideoField top = test::make_field(f, 0), bottom = test::make_field(f, 1);
    const cv::Mat matte = test::make_matte(f, 0);
    constexpr int kFrames = 200;
    for (int k = 0; k < kFrames; ++k) {
        top.index = 2 * k;
        bottom.index = 2 * k + 1;
        sink.consume(top, matte);
        sink.consume(bottom, matte);
    }
    sink.close();
    const SinkHealth h = sink.health();
    EXPECT_EQ(h.frames_written + h.frames_dropped + h.frames_discarded, static_cast<std::uint64_t>(kFrames))
        << h.frames_written << " written, " << h.frames_dropped << " dropped, " << h.frames_discarded << " discarded";
    EXPECT_EQ(h.write_errors, 0u);
    EXPECT_GT(h.frames_written, 0u);
}

INSTANTIATE_TEST_SUITE_P(Formats, VividLoop,
                         ::testing::Values(LoopCase{"576i50", "S-Video", PackedFormat::yuyv},
                                           LoopCase{"576i50", "S-Video", PackedFormat::uyvy},
                                           LoopCase{"576i50", "S-Video", PackedFormat::nv12},
                                           LoopCase{"576i50", "S-Video", PackedFormat::yuyv, V4l2FieldMode::alternate},
                                           LoopCase{"720p50", "HDMI", PackedFormat::yuyv},
                                           LoopCase{"720p50", "HDMI", PackedFormat::nv12},
                                           LoopCase{"1080i50", "HDMI", PackedFormat::uyvy, V4l2FieldMode::alternate}),
                         [](const auto& p) {
                             std::string s = std::string(p.param.format) + "_" +
                                             std::string(packed_format_name(p.param.pixel_format)) +
                                             (alternate(p.param) ? "_alternate" : "");
                             for (char& ch : s) {
                                 if (ch == '.') {
                                     ch = '_';
                                 }
                             }
                             return s;
                         });

}  // namespace
}  // namespace vset::sinks
