// Y4M sink: exact headers, and files that ffmpeg decodes back to the bytes that went in.
#include "sinks/y4m.hpp"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>

#include "pattern.hpp"

namespace vset::sinks {
namespace {

std::string run(const std::string& cmd) {
    std::string out;
    FILE* p = ::popen(cmd.c_str(), "r");
    if (p == nullptr) {
        return out;
    }
    char buf[4096];
    std::size_t n = 0;
    while ((n = std::fread(buf, 1, sizeof buf, p)) > 0) {
        out.append(buf, n);
    }
    const int status = ::pclose(p);
    if (status != 0) {
        ADD_FAILURE() << cmd << " exited with " << status;
    }
    return out;
}

std::vector<std::uint8_t> read_bytes(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// What ffprobe says about the first video stream, as "key=value" lines.
std::string probe(const std::string& file) {
    return run(
        "ffprobe -v error -select_streams v:0 -count_frames -show_entries "
        "stream=width,height,pix_fmt,color_range,field_order,r_frame_rate,sample_aspect_ratio,nb_read_frames "
        "-of default=noprint_wrappers=1 '" +
        file + "'");
}

void write_fields(Sink& sink, const VideoFormat& f, const std::vector<std::int64_t>& indices) {
    for (std::int64_t n : indices) {
        sink.consume(test::make_field(f, n), test::make_matte(f, n));
    }
}

std::vector<std::int64_t> range(std::int64_t first, std::int64_t count) {
    std::vector<std::int64_t> v;
    for (std::int64_t i = 0; i < count; ++i) {
        v.push_back(first + i);
    }
    return v;
}

class Y4m : public ::testing::Test {
protected:
    void SetUp() override { dir_ = test::temp_dir(); }
    void TearDown() override { std::filesystem::remove_all(dir_); }
    std::string path(const std::string& name) const { return dir_ + "/" + name; }
    std::string dir_;
};

TEST(Y4mHeader, FollowsTheFormat) {
    EXPECT_EQ(y4m_header(*find_format("1080i59.94"), SinkContent::program),
              "YUV4MPEG2 W1920 H1080 F30000:1001 It A1:1 C422 XCOLORRANGE=LIMITED\n");
    EXPECT_EQ(y4m_header(*find_format("486i59.94"), SinkContent::program),
              "YUV4MPEG2 W720 H486 F30000:1001 Ib A10:11 C422 XCOLORRANGE=LIMITED\n");
    EXPECT_EQ(y4m_header(*find_format("1080p50"), SinkContent::program),
              "YUV4MPEG2 W1920 H1080 F50:1 Ip A1:1 C422 XCOLORRANGE=LIMITED\n");
    EXPECT_EQ(y4m_header(*find_format("1080i59.94"), SinkContent::matte),
              "YUV4MPEG2 W1920 H1080 F30000:1001 It A1:1 Cmono XCOLORRANGE=FULL\n");
}

TEST_F(Y4m, FileLayoutIsHeaderThenFramePlanes) {
    const VideoFormat f = test::small_format(Scan::interlaced, FieldOrder::top_first);
    auto sink = std::make_unique<Y4mSink>("program", path("a.y4m"), SinkContent::program, 4);
    EXPECT_EQ(sink->name(), "program");
    sink->open(f);
    write_fields(*sink, f, range(0, 4));
    sink->close();
    std::vector<std::uint8_t> want;
    const std::string header = y4m_header(f, SinkContent::program);
    want.insert(want.end(), header.begin(), header.end());
    for (int k = 0; k < 2; ++k) {
        const std::string tag = "FRAME\n";
        want.insert(want.end(), tag.begin(), tag.end());
        const auto e = test::expected_frame(f, k);
        test::append_plane(want, e.picture.y);
        test::append_plane(want, e.picture.cb);
        test::append_plane(want, e.picture.cr);
    }
    EXPECT_EQ(read_bytes(path("a.y4m")), want);
    EXPECT_EQ(sink->health().frames_written, 2u);
}

// Writes `frames` frames of the pattern in `format`, has ffmpeg decode them to raw planes and
// compares them byte for byte with what the frames must hold.
void decode_and_compare(const std::string& file, const VideoFormat& f, SinkContent content,
                        const std::vector<std::int64_t>& fields, const std::vector<std::int64_t>& frames,
                        const std::vector<int>& missing_parity) {
    auto sink = std::make_unique<Y4mSink>(SinkOptions{"y4m", content, 4, Duration::from_seconds(2.0)}, file);
    sink->open(f);
    write_fields(*sink, f, fields);
    sink->close();
    ASSERT_EQ(sink->health().frames_written, frames.size());
    ASSERT_EQ(sink->health().frames_dropped, 0u);

    const std::string raw = file + ".raw";
    const std::string pix = content == SinkContent::matte ? "gray" : "yuv422p";
    run("ffmpeg -nostdin -v error -y -i '" + file + "' -f rawvideo -pix_fmt " + pix + " '" + raw + "'");
    std::vector<std::uint8_t> want;
    for (std::size_t i = 0; i < frames.size(); ++i) {
        const auto e = test::expected_frame(f, frames[i], missing_parity[i]);
        if (content == SinkContent::matte) {
            test::append_plane(want, e.matte);
        } else {
            test::append_plane(want, e.picture.y);
            test::append_plane(want, e.picture.cb);
            test::append_plane(want, e.picture.cr);
        }
    }
    const std::vector<std::uint8_t> got = read_bytes(raw);
    ASSERT_EQ(got.size(), want.size());
    EXPECT_TRUE(got == want) << "ffmpeg decoded different bytes";
}

TEST_F(Y4m, Ntsc486iDecodesExactlyAsBottomFirst) {
    const VideoFormat f = *find_format("486i59.94");
    decode_and_compare(path("ntsc.y4m"), f, SinkContent::program, range(0, 6), {0, 1, 2}, {-1, -1, -1});
    const std::string p = probe(path("ntsc.y4m"));
    EXPECT_NE(p.find("width=720\n"), std::string::npos) << p;
    EXPECT_NE(p.find("height=486\n"), std::string::npos) << p;
    EXPECT_NE(p.find("pix_fmt=yuv422p\n"), std::string::npos) << p;
    EXPECT_NE(p.find("color_range=tv\n"), std::string::npos) << p;
    EXPECT_NE(p.find("field_order=bb\n"), std::string::npos) << p;
    EXPECT_NE(p.find("r_frame_rate=30000/1001\n"), std::string::npos) << p;
    EXPECT_NE(p.find("sample_aspect_ratio=10:11\n"), std::string::npos) << p;
    EXPECT_NE(p.find("nb_read_frames=3\n"), std::string::npos) << p;
}

TEST_F(Y4m, Hd1080iDecodesExactlyAsTopFirst) {
    const VideoFormat f = *find_format("1080i59.94");
    decode_and_compare(path("hd.y4m"), f, SinkContent::program, range(4, 4), {2, 3}, {-1, -1});
    const std::string p = probe(path("hd.y4m"));
    EXPECT_NE(p.find("field_order=tt\n"), std::string::npos) << p;
    EXPECT_NE(p.find("r_frame_rate=30000/1001\n"), std::string::npos) << p;
    EXPECT_NE(p.find("nb_read_frames=2\n"), std::string::npos) << p;
}

TEST_F(Y4m, Progressive1080p50MatteIsMono) {
    const VideoFormat f = *find_format("1080p50");
    decode_and_compare(path("matte.y4m"), f, SinkContent::matte, range(0, 2), {0, 1}, {-1, -1});
    const std::string p = probe(path("matte.y4m"));
    EXPECT_NE(p.find("pix_fmt=gray\n"), std::string::npos) << p;
    EXPECT_NE(p.find("color_range=pc\n"), std::string::npos) << p;
    EXPECT_NE(p.find("field_order=progressive\n"), std::string::npos) << p;
    EXPECT_NE(p.find("r_frame_rate=50/1\n"), std::string::npos) << p;
    EXPECT_NE(p.find("nb_read_frames=2\n"), std::string::npos) << p;
}

TEST_F(Y4m, InterlacedMatteIsWovenAndFlagged) {
    const VideoFormat f = *find_format("486i59.94");
    decode_and_compare(path("key.y4m"), f, SinkContent::matte, range(0, 4), {0, 1}, {-1, -1});
    EXPECT_NE(probe(path("key.y4m")).find("field_order=bb\n"), std::string::npos);
}

TEST_F(Y4m, MissingFieldIsFilledCountedAndStillDecodes) {
    const VideoFormat f = *find_format("486i59.94");
    // Field 3 (frame 1's second field: top, in a bottom-first format) and all of frame 3 never arrive.
    decode_and_compare(path("gap.y4m"), f, SinkContent::program, {0, 1, 2, 4, 5, 8, 9}, {0, 1, 2, 4}, {-1, 0, -1, -1});
    // decode_and_compare checked the bytes; the counters say what happened.
    auto sink = std::make_unique<Y4mSink>(SinkOptions{"y4m", SinkContent::program, 4, Duration::from_seconds(2.0)},
                                          path("gap2.y4m"));
    sink->open(f);
    write_fields(*sink, f, {0, 1, 2, 4, 5, 8, 9});
    sink->close();
    const SinkHealth h = sink->health();
    EXPECT_EQ(h.frames_written, 4u);
    EXPECT_EQ(h.frames_field_filled, 1u);
    EXPECT_EQ(h.fields_missing, 3u);
    EXPECT_NE(probe(path("gap2.y4m")).find("nb_read_frames=4\n"), std::string::npos);
}

TEST_F(Y4m, LateFifoReaderGetsTheHeaderFirst) {
    const VideoFormat f = test::small_format(Scan::interlaced, FieldOrder::bottom_first);
    const std::string fifo = path("y4m.fifo");
    ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
    Y4mSink sink(SinkOptions{"y4m", SinkContent::program, 4, Duration::from_seconds(2.0)}, fifo);
    sink.open(f);  // no reader yet: must not wait
    write_fields(sink, f, range(0, 2));
    // Synchronise with the writer thread: frame 0 has been discarded for want of a reader.
    for (int i = 0; i < 10000 && sink.health().frames_discarded == 0; ++i) {
        ::usleep(1000);
    }
    ASSERT_EQ(sink.health().frames_discarded, 1u);
    const int rfd = ::open(fifo.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
    ASSERT_GE(rfd, 0);
    write_fields(sink, f, range(2, 2));
    sink.close();  // everything is in the pipe now (one small frame)
    std::vector<std::uint8_t> got(1 << 16);
    const ssize_t n = ::read(rfd, got.data(), got.size());
    ::close(rfd);
    ASSERT_GT(n, 0);
    got.resize(static_cast<std::size_t>(n));
    std::vector<std::uint8_t> want;
    const std::string head = y4m_header(f, SinkContent::program) + "FRAME\n";
    want.insert(want.end(), head.begin(), head.end());
    const auto e = test::expected_frame(f, 1);
    test::append_plane(want, e.picture.y);
    test::append_plane(want, e.picture.cb);
    test::append_plane(want, e.picture.cr);
    EXPECT_EQ(got, want);
}

TEST_F(Y4m, UnwritablePathNamesIt) {
    auto sink = std::make_unique<Y4mSink>(SinkOptions{"y", SinkContent::program, 4, Duration::from_seconds(2.0)},
                                          path("no/such/dir/a.y4m"));
    try {
        sink->open(test::small_format(Scan::progressive, FieldOrder::none));
        FAIL() << "open() did not throw";
    } catch (const SinkError& e) {
        EXPECT_EQ(std::string(e.what()),
                  "cannot open " + path("no/such/dir/a.y4m") + " for writing: No such file or directory");
    }
}

}  // namespace
}  // namespace vset::sinks
