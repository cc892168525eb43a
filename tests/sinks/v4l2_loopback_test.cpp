// V4L2 output into v4l2loopback (loaded with exclusive_caps=1, as browsers need it), read back by
// an independent consumer: ffmpeg's v4l2 demuxer, or (where ffmpeg's start-up under emulation
// would make the tier slow) a plain read() on the capture side, which also checks the format
// consumers are told (G_FMT: pixel format and field). Every frame ffmpeg hands over must be, byte for
// byte, the frame a correct sink writes (tests/sinks/pattern.hpp's reference packing), for each
// pixel format (YUYV, UYVY, NV12), field layout v4l2loopback passes on (NONE, INTERLACED_TB,
// SEQ_TB: it keeps the producer's field in the format; it has no per-buffer field, so no
// ALTERNATE) and I/O method (mmap streaming and write()). Skipped without a v4l2loopback device
// or ffmpeg; the kernel tier (tests/kernel/run_guest.sh) builds the module against Debian's
// kernel and runs this.
#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <ostream>
#include <string>
#include <thread>
#include <vector>

#include "core/slate.hpp"
#include "core/time.hpp"
#include "pattern.hpp"
#include "sinks/v4l2_output.hpp"
#include "tests/support/run_tool.hpp"
#include "tests/support/wait_until.hpp"
#include "v4l2_nodes.hpp"

namespace vset::sinks {
namespace {

struct LoopbackCase {
    const char* name;
    PackedFormat pixel_format;
    V4l2FieldMode field;
    V4l2Io io;
    bool interlaced;
    bool by_ffmpeg;  // else the test's own read() on the capture side (ffmpeg costs seconds under emulation)
};

void PrintTo(const LoopbackCase& c, std::ostream* os) {
    *os << c.name;
}

// With exclusive_caps=1 the node offers output until a producer streams, capture after.
std::string loopback_node() {
    return test::find_node("v4l2 loopback", V4L2_CAP_VIDEO_OUTPUT | V4L2_CAP_VIDEO_CAPTURE);
}

// Runs ffmpeg on `node` for `frames` frames of `ffmpeg_format` while `feed` runs; returns its
// stdout (the raw frames) or fails the test.
struct Readback {
    bool capture_ready = false;
    bool ok = false;
    std::string out, said;
};

bool wait_capture_ready(const std::string& node) {
    // The producer is streaming once the node offers capture to consumers.
    return test_support::wait_until(
        [&] {
            const test::Fd probe(node);
            return (test::node_caps(probe.fd) & V4L2_CAP_VIDEO_CAPTURE) != 0;
        },
        20.0);
}

// `frames` frames of `frame_bytes` read() from the capture side; `said` has what went wrong,
// and the format the capture side reports goes to `format`.
Readback read_capture(const std::string& node, std::size_t frame_bytes, int frames, v4l2_format& format) {
    Readback r;
    r.capture_ready = wait_capture_ready(node);
    if (!r.capture_ready) {
        return r;
    }
    const test::Fd cap(node);
    format = v4l2_format{};
    format.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    if (cap.fd < 0 || test::xioctl(cap.fd, VIDIOC_G_FMT, &format) < 0) {
        r.said = std::string("capture G_FMT: ") + std::strerror(errno);
        return r;
    }
    std::vector<char> buf(frame_bytes * 2);
    for (int i = 0; i < frames; ++i) {
        ssize_t n = -1;
        const bool got = test_support::wait_until(
            [&] {
                n = ::read(cap.fd, buf.data(), buf.size());
                return n > 0 || (n < 0 && errno != EAGAIN);
            },
            20.0);
        if (!got || n <= 0) {
            r.said = "read() on the capture side: " + std::string(n < 0 ? std::strerror(errno) : "nothing");
            return r;
        }
        r.out.append(buf.data(), static_cast<std::size_t>(n));
    }
    r.ok = true;
    return r;
}

Readback read_back(const std::string& node, const char* ffmpeg_format, int frames) {
    Readback r;
    r.capture_ready = wait_capture_ready(node);
    const std::string errors = test::temp_dir() + "/ffmpeg.err";
    if (r.capture_ready) {
        r.out = test_support::run("timeout 60 ffmpeg -nostdin -v warning -f v4l2 -input_format " +
                                      std::string(ffmpeg_format) + " -i " + node + " -frames:v " +
                                      std::to_string(frames) + " -c:v copy -f rawvideo - 2>" + errors,
                                  r.ok);
    }
    std::ifstream in(errors);
    r.said.assign(std::istreambuf_iterator<char>(in), {});
    std::filesystem::remove_all(std::filesystem::path(errors).parent_path());
    return r;
}

const char* ffmpeg_name(PackedFormat pf) {
    return pf == PackedFormat::nv12 ? "nv12" : pf == PackedFormat::uyvy ? "uyvy422" : "yuyv422";
}

// The bytes of frame `picture` in the case's layout, by the references in pattern.hpp.
std::vector<std::uint8_t> expected_bytes(const VideoFormat& f, const LoopbackCase& c, std::int64_t picture) {
    const Image422 frame = test::expected_frame(f, picture).picture;
    if (c.pixel_format == PackedFormat::nv12) {
        return test::nv12_reference(frame, f.interlaced() ? 1 : 0);
    }
    if (c.field == V4l2FieldMode::sequential) {
        std::vector<std::uint8_t> out = test::packed_reference(test::field_of(frame, 0), c.pixel_format);
        const std::vector<std::uint8_t> bottom = test::packed_reference(test::field_of(frame, 1), c.pixel_format);
        out.insert(out.end(), bottom.begin(), bottom.end());
        return out;
    }
    return test::packed_reference(frame, c.pixel_format);
}

class V4l2LoopbackReadback : public ::testing::TestWithParam<LoopbackCase> {};

TEST_P(V4l2LoopbackReadback, FfmpegReadsBackTheFramesTheSinkWrote) {
    const std::string node = loopback_node();
    if (node.empty()) {
        GTEST_SKIP() << "no v4l2loopback device on this kernel: the kernel tier runs this";
    }
    const LoopbackCase& c = GetParam();
    if (c.by_ffmpeg && !test_support::have_tool("ffmpeg")) {
        GTEST_SKIP() << "ffmpeg is not installed";
    }
    // Small, so ffmpeg is quick under emulation.
    const VideoFormat f = c.interlaced ? test::small_format(Scan::interlaced, FieldOrder::top_first, 320, 240)
                                       : test::small_format(Scan::progressive, FieldOrder::none, 320, 240);
    V4l2OutputSink sink(SinkOptions{"loopback", SinkContent::program, 4, Duration::from_seconds(2.0)},
                        test::settings(node, c.pixel_format, c.field, c.io));
    ASSERT_NO_THROW(sink.open(f));

    // One picture in every frame: v4l2loopback lets a reader take the buffer the producer is
    // refilling (its ring has no ownership), so frames of different pictures could tear into each
    // other; with one picture a tear is invisible and any differing byte is the sink's.
    constexpr std::int64_t kPicture = 7;
    std::atomic<bool> stop{false};
    std::thread feeder([&] {
        for (std::int64_t n = 0; !stop; ++n) {
            VideoField v = test::make_field(f, kPicture * f.fields_per_frame() + n % f.fields_per_frame());
            v.index = n;
            v.capture = now_monotonic();  // the buffer timestamps consumers see must increase
            sink.consume(v, test::make_matte(f, kPicture));
            std::this_thread::sleep_for(std::chrono::milliseconds(15));  // pacing, not a timing check
        }
    });
    const std::vector<std::uint8_t> want = expected_bytes(f, c, kPicture);
    v4l2_format seen{};
    const Readback r =
        c.by_ffmpeg ? read_back(node, ffmpeg_name(c.pixel_format), 3) : read_capture(node, want.size(), 3, seen);
    stop = true;
    feeder.join();
    const std::string state = sink.health().state;
    sink.close();
    ASSERT_TRUE(r.capture_ready) << node << " never offered capture; sink: " << state;
    ASSERT_TRUE(r.ok) << (c.by_ffmpeg ? "ffmpeg" : "the capture side") << " failed reading " << node << ": " << r.said
                      << "; sink: " << state;
    if (!c.by_ffmpeg) {
        // Consumers are told the layout the sink wrote.
        const v4l2_format sent = make_output_format(f, c.pixel_format, c.field);
        EXPECT_EQ(seen.fmt.pix.pixelformat, sent.fmt.pix.pixelformat);
        EXPECT_EQ(v4l2_field_name(seen.fmt.pix.field), v4l2_field_name(sent.fmt.pix.field));
        EXPECT_EQ(seen.fmt.pix.width, sent.fmt.pix.width);
        EXPECT_EQ(seen.fmt.pix.height, sent.fmt.pix.height);
    }
    const std::size_t frame_bytes = want.size();
    ASSERT_EQ(r.out.size(), 3 * frame_bytes) << "ffmpeg returned " << r.out.size() << " bytes: " << r.said;
    for (std::size_t i = 0; i < 3; ++i) {
        const auto* got = reinterpret_cast<const std::uint8_t*>(r.out.data()) + i * frame_bytes;
        std::size_t differ = 0;
        for (std::size_t b = 0; b < frame_bytes; ++b) {
            differ += got[b] != want[b];
        }
        EXPECT_EQ(differ, 0u) << "frame " << i << " read by ffmpeg differs from the frame the sink wrote";
    }
}

INSTANTIATE_TEST_SUITE_P(
    Layouts, V4l2LoopbackReadback,
    ::testing::Values(
        LoopbackCase{"yuyv_progressive_mmap", PackedFormat::yuyv, V4l2FieldMode::progressive, V4l2Io::automatic, false,
                     true},
        LoopbackCase{"nv12_progressive_mmap", PackedFormat::nv12, V4l2FieldMode::automatic, V4l2Io::mmap, false, true},
        LoopbackCase{"yuyv_interlaced_tb_mmap", PackedFormat::yuyv, V4l2FieldMode::interlaced, V4l2Io::mmap, true,
                     false},
        LoopbackCase{"uyvy_seq_tb_mmap", PackedFormat::uyvy, V4l2FieldMode::sequential, V4l2Io::mmap, true, false},
        LoopbackCase{"nv12_interlaced_tb_mmap", PackedFormat::nv12, V4l2FieldMode::interlaced, V4l2Io::mmap, true,
                     false},
        // Last: after a write() producer v4l2loopback (0.12) offers only capture, in that
        // producer's format, until the module is reloaded (no STREAMOFF ends a write() session).
        LoopbackCase{"yuyv_interlaced_tb_write", PackedFormat::yuyv, V4l2FieldMode::interlaced, V4l2Io::write, true,
                     false}),
    [](const auto& p) { return std::string(p.param.name); });

// Before the first composite the sink keeps the cadence with the slate (core/slate's colour
// bars): a consumer that opens the device gets frames, and they are the slate.
TEST(V4l2Loopback, SlateAtTheCadenceBeforeTheFirstComposite) {
    const std::string node = loopback_node();
    if (node.empty()) {
        GTEST_SKIP() << "no v4l2loopback device on this kernel: the kernel tier runs this";
    }
    const VideoFormat f = test::small_format(Scan::progressive, FieldOrder::none, 320, 240);
    SinkOptions o{"loopback", SinkContent::program, 4, Duration::from_seconds(2.0)};
    o.fill = IdleFill::repeat;
    V4l2OutputSink sink(o, test::settings(node, PackedFormat::yuyv, V4l2FieldMode::progressive));
    ASSERT_NO_THROW(sink.open(f));
    v4l2_format seen{};
    const Readback r = read_capture(node, 320u * 240u * 2u, 2, seen);
    const SinkHealth h = sink.health();
    sink.close();
    ASSERT_TRUE(r.capture_ready) << node << " never offered capture: no slate was queued; sink: " << h.state;
    ASSERT_TRUE(r.ok) << "the capture side failed reading " << node << ": " << r.said;
    ASSERT_EQ(r.out.size(), 2u * 320u * 240u * 2u) << r.said;
    // YUYV of the bars: Y0 Cb Y1 Cr per pixel pair, every frame the same.
    Image422 bars;
    colour_bars_75(f.matrix, 320, 240, bars);
    std::size_t not_slate = 0;
    for (std::size_t b = 0; b < r.out.size(); ++b) {
        const std::size_t i = b % (320u * 240u * 2u);
        const int row = static_cast<int>(i / (320u * 2u));
        const int col = static_cast<int>(i % (320u * 2u));
        const int x = col / 2;
        const std::uint8_t want = col % 2 == 0   ? bars.y.at<std::uint8_t>(row, x)
                                  : col % 4 == 1 ? bars.cb.at<std::uint8_t>(row, x / 2)
                                                 : bars.cr.at<std::uint8_t>(row, x / 2);
        not_slate += static_cast<std::uint8_t>(r.out[b]) != want;
    }
    EXPECT_EQ(not_slate, 0u) << "the frames before the first composite are not the slate (75 % bars)";
    EXPECT_GE(h.frames_filled, 2u);
    EXPECT_EQ(h.frames_written, 0u);
}

}  // namespace
}  // namespace vset::sinks
