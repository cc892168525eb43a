// V4L2 output into v4l2loopback (loaded with exclusive_caps=1, as browsers need it), read back by
// an independent consumer: ffmpeg's v4l2 demuxer. Every frame ffmpeg hands over must be, byte for
// byte, the frame a correct sink writes (tests/sinks/pattern.hpp's reference packing).
// Skipped without a v4l2loopback device or ffmpeg; the kernel tier (tests/kernel/run_guest.sh)
// builds the module against Debian's kernel and runs this.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <thread>
#include <vector>

#include "core/time.hpp"
#include "pattern.hpp"
#include "sinks/v4l2_output.hpp"
#include "tests/support/run_tool.hpp"
#include "tests/support/wait_until.hpp"
#include "v4l2_nodes.hpp"

namespace vset::sinks {
namespace {

TEST(V4l2Loopback, FfmpegReadsBackTheFramesTheSinkWrote) {
    // With exclusive_caps=1 the node offers output until a producer streams, capture after.
    const std::string node = test::find_node("v4l2 loopback", V4L2_CAP_VIDEO_OUTPUT | V4L2_CAP_VIDEO_CAPTURE);
    if (node.empty()) {
        GTEST_SKIP() << "no v4l2loopback device on this kernel: the kernel tier runs this";
    }
    if (!test_support::have_tool("ffmpeg")) {
        GTEST_SKIP() << "ffmpeg is not installed";
    }
    // Small and progressive (v4l2loopback takes nothing else), so ffmpeg is quick under emulation.
    const VideoFormat f = test::small_format(Scan::progressive, FieldOrder::none, 320, 240);
    V4l2OutputSink sink(SinkOptions{"loopback", SinkContent::program, 4, Duration::from_seconds(2.0)}, node,
                        PackedFormat::yuyv, V4l2FieldMode::progressive);
    ASSERT_NO_THROW(sink.open(f));

    // One picture in every frame: v4l2loopback lets a reader take the buffer the producer is
    // refilling (its ring has no ownership), so frames of different pictures could tear into each
    // other; with one picture a tear is invisible and any differing byte is the sink's.
    constexpr std::int64_t kPicture = 7;
    std::atomic<bool> stop{false};
    std::thread feeder([&] {
        for (std::int64_t n = 0; !stop; ++n) {
            VideoField v = test::make_field(f, kPicture);
            v.index = n;
            v.capture = now_monotonic();  // the buffer timestamps consumers see must increase
            sink.consume(v, test::make_matte(f, kPicture));
            std::this_thread::sleep_for(std::chrono::milliseconds(30));  // pacing, not a timing check
        }
    });
    // The producer is streaming once the node offers capture to consumers.
    const bool capture_ready = test_support::wait_until(
        [&] {
            const test::Fd probe(node);
            return (test::node_caps(probe.fd) & V4L2_CAP_VIDEO_CAPTURE) != 0;
        },
        20.0);
    bool ok = false;
    std::string out;
    const std::string errors = test::temp_dir() + "/ffmpeg.err";
    if (capture_ready) {
        out = test_support::run("timeout 60 ffmpeg -nostdin -v warning -f v4l2 -input_format yuyv422 -i " + node +
                                    " -frames:v 3 -c:v copy -f rawvideo - 2>" + errors,
                                ok);
    }
    std::string ffmpeg_said;
    {
        std::ifstream in(errors);
        ffmpeg_said.assign(std::istreambuf_iterator<char>(in), {});
    }
    std::filesystem::remove_all(std::filesystem::path(errors).parent_path());
    stop = true;
    feeder.join();
    const std::string state = sink.health().state;
    sink.close();
    ASSERT_TRUE(capture_ready) << node << " never offered capture; sink: " << state;
    ASSERT_TRUE(ok) << "ffmpeg failed reading " << node << ": " << ffmpeg_said << "; sink: " << state;

    const std::size_t frame_bytes = static_cast<std::size_t>(f.width) * f.height * 2;
    ASSERT_EQ(out.size(), 3 * frame_bytes) << "ffmpeg returned " << out.size() << " bytes: " << ffmpeg_said;
    const std::vector<std::uint8_t> want =
        test::packed_reference(test::expected_frame(f, kPicture).picture, PackedFormat::yuyv);
    for (std::size_t i = 0; i < 3; ++i) {
        const auto* got = reinterpret_cast<const std::uint8_t*>(out.data()) + i * frame_bytes;
        std::size_t differ = 0;
        for (std::size_t b = 0; b < frame_bytes; ++b) {
            differ += got[b] != want[b];
        }
        EXPECT_EQ(differ, 0u) << "frame " << i << " read by ffmpeg differs from the frame the sink wrote";
    }
}

}  // namespace
}  // namespace vset::sinks
