// Raw packed sink through FIFOs: exact bytes, a reader that comes late or goes away, a reader
// that stops reading, and stdout.
#include "sinks/raw.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <thread>

#include "pattern.hpp"
#include "sinks/packing.hpp"

namespace vset::sinks {
namespace {

// Opens the read end without waiting for a writer, then reads blocking.
int open_reader(const std::string& path) {
    const int fd = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC);
    if (fd >= 0) {
        ::fcntl(fd, F_SETFL, ::fcntl(fd, F_GETFL) & ~O_NONBLOCK);
    }
    return fd;
}

std::vector<std::uint8_t> read_up_to(int fd, std::size_t limit) {
    std::vector<std::uint8_t> out;
    std::uint8_t buf[65536];
    while (out.size() < limit) {
        const ssize_t n = ::read(fd, buf, std::min(sizeof buf, limit - out.size()));
        if (n < 0 && errno == EINTR) {
            continue;
        }
        if (n <= 0) {
            break;
        }
        out.insert(out.end(), buf, buf + n);
    }
    return out;
}

// Waits for the writer thread to get somewhere (synchronisation only, not a timing check).
bool eventually(const std::function<bool()>& done) {
    const auto limit = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    while (!done()) {
        if (std::chrono::steady_clock::now() > limit) {
            return false;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    return true;
}

std::vector<std::uint8_t> packed_frames(const VideoFormat& f, std::initializer_list<std::int64_t> frames,
                                        PackedFormat pf) {
    std::vector<std::uint8_t> out;
    for (std::int64_t k : frames) {
        const auto p = test::packed_reference(test::expected_frame(f, k).picture, pf);
        out.insert(out.end(), p.begin(), p.end());
    }
    return out;
}

void feed_frame(Sink& sink, const VideoFormat& f, std::int64_t frame) {
    for (int i = 0; i < f.fields_per_frame(); ++i) {
        const std::int64_t n = frame * f.fields_per_frame() + i;
        sink.consume(test::make_field(f, n), test::make_matte(f, n));
    }
}

SinkOptions options(SinkContent content = SinkContent::program, int queue = 4, double drain_s = 5.0) {
    return SinkOptions{"raw", content, queue, Duration::from_seconds(drain_s)};
}

class Raw : public ::testing::Test {
protected:
    void SetUp() override {
        // Default SIGPIPE disposition: if the sink let a SIGPIPE through, this test program would die.
        ::signal(SIGPIPE, SIG_DFL);
        dir_ = test::temp_dir();
        fifo_ = dir_ + "/out.fifo";
        ASSERT_EQ(::mkfifo(fifo_.c_str(), 0600), 0);
    }
    void TearDown() override { std::filesystem::remove_all(dir_); }
    std::string dir_;
    std::string fifo_;
};

class RawPacking : public Raw, public ::testing::WithParamInterface<PackedFormat> {};

TEST_P(RawPacking, FifoCarriesPackedFramesInOrder) {
    const PackedFormat pf = GetParam();
    const VideoFormat f = test::small_format(Scan::interlaced, FieldOrder::bottom_first);
    const int rfd = open_reader(fifo_);
    ASSERT_GE(rfd, 0);
    auto sink = std::make_unique<RawSink>(options(), fifo_, pf);
    sink->open(f);
    // Only now: a FIFO read with no writer yet would return EOF at once.
    std::vector<std::uint8_t> got;
    std::thread reader([&] { got = read_up_to(rfd, SIZE_MAX); });  // to EOF: the sink's close()
    EXPECT_EQ(sink->health().state, "writing to FIFO " + fifo_);
    for (std::int64_t k = 0; k < 3; ++k) {
        feed_frame(*sink, f, k);
    }
    sink->close();
    reader.join();
    ::close(rfd);
    EXPECT_EQ(got, packed_frames(f, {0, 1, 2}, pf));
    EXPECT_EQ(sink->health().frames_written, 3u);
}

INSTANTIATE_TEST_SUITE_P(Formats, RawPacking, ::testing::Values(PackedFormat::uyvy, PackedFormat::yuyv),
                         [](const auto& p) { return std::string(packed_format_name(p.param)); });

TEST_F(Raw, PackingMatchesTheByteOrderDefinition) {
    const VideoFormat f = test::small_format(Scan::progressive, FieldOrder::none, 8, 2);
    const auto e = test::expected_frame(f, 3);
    std::vector<std::uint8_t> uyvy(32), yuyv(32);
    pack_422(e.picture, PackedFormat::uyvy, uyvy.data(), 16);
    pack_422(e.picture, PackedFormat::yuyv, yuyv.data(), 16);
    EXPECT_EQ(uyvy[0], e.picture.cb.at<std::uint8_t>(0, 0));
    EXPECT_EQ(uyvy[1], e.picture.y.at<std::uint8_t>(0, 0));
    EXPECT_EQ(uyvy[2], e.picture.cr.at<std::uint8_t>(0, 0));
    EXPECT_EQ(uyvy[3], e.picture.y.at<std::uint8_t>(0, 1));
    EXPECT_EQ(yuyv[0], e.picture.y.at<std::uint8_t>(0, 0));
    EXPECT_EQ(yuyv[1], e.picture.cb.at<std::uint8_t>(0, 0));
    EXPECT_EQ(yuyv[2], e.picture.y.at<std::uint8_t>(0, 1));
    EXPECT_EQ(yuyv[3], e.picture.cr.at<std::uint8_t>(0, 0));
    EXPECT_EQ(yuyv[16 + 5], e.picture.cb.at<std::uint8_t>(1, 1));
}

TEST_F(Raw, MatteGoesOutAsALimitedRangeKey) {
    EXPECT_EQ(key_level(0), 16);
    EXPECT_EQ(key_level(255), 235);
    EXPECT_EQ(key_level(128), 126);  // 16 + 128 * 219 / 255 = 125.9
    const VideoFormat f = test::small_format(Scan::interlaced, FieldOrder::top_first);
    const std::string file = dir_ + "/key.yuyv";
    auto sink = std::make_unique<RawSink>(options(SinkContent::matte), file, PackedFormat::yuyv);
    sink->open(f);
    feed_frame(*sink, f, 1);
    sink->close();
    std::ifstream in(file, std::ios::binary);
    const std::vector<std::uint8_t> got{std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
    const cv::Mat m = test::expected_frame(f, 1).matte;
    std::vector<std::uint8_t> want;
    for (int r = 0; r < m.rows; ++r) {
        for (int c = 0; c < m.cols; ++c) {
            want.push_back(key_level(m.at<std::uint8_t>(r, c)));
            want.push_back(128);
        }
    }
    EXPECT_EQ(got, want);
}

TEST_F(Raw, VanishedReaderIsCountedAndANewOneIsServed) {
    const VideoFormat f = test::small_format(Scan::interlaced, FieldOrder::top_first);
    const std::size_t frame_bytes = 2u * static_cast<std::size_t>(f.width * f.height);
    int rfd = open_reader(fifo_);
    ASSERT_GE(rfd, 0);
    auto sink = std::make_unique<RawSink>(options(), fifo_, PackedFormat::uyvy);
    sink->open(f);
    std::vector<std::uint8_t> first;
    std::thread reader([&] {
        first = read_up_to(rfd, 2 * frame_bytes);
        ::close(rfd);  // goes away mid-run
    });
    feed_frame(*sink, f, 0);
    feed_frame(*sink, f, 1);
    reader.join();
    EXPECT_EQ(first, packed_frames(f, {0, 1}, PackedFormat::uyvy));

    feed_frame(*sink, f, 2);  // EPIPE: no reader any more
    feed_frame(*sink, f, 3);  // no reader: discarded
    ASSERT_TRUE(eventually([&] { return sink->health().frames_discarded == 2; }));
    SinkHealth h = sink->health();
    EXPECT_EQ(h.reader_lost, 1u);
    EXPECT_EQ(h.frames_written, 2u);
    EXPECT_EQ(h.state, "no reader on FIFO " + fifo_);

    rfd = open_reader(fifo_);  // a new reader gets the following frames
    ASSERT_GE(rfd, 0);
    feed_frame(*sink, f, 4);
    sink->close();
    EXPECT_EQ(read_up_to(rfd, SIZE_MAX), packed_frames(f, {4}, PackedFormat::uyvy));
    ::close(rfd);
    h = sink->health();
    EXPECT_EQ(h.frames_written, 3u);
    EXPECT_EQ(h.reader_lost, 1u);
    EXPECT_EQ(h.frames_discarded, 2u);

    sigset_t pending;
    sigpending(&pending);
    EXPECT_FALSE(sigismember(&pending, SIGPIPE)) << "a SIGPIPE was left pending";
}

TEST_F(Raw, OpenWithoutAReaderDoesNotWait) {
    const VideoFormat f = test::small_format(Scan::progressive, FieldOrder::none);
    auto sink = std::make_unique<RawSink>(options(), fifo_, PackedFormat::yuyv);
    sink->open(f);  // would hang forever with a blocking open
    EXPECT_EQ(sink->health().state, "no reader on FIFO " + fifo_);
    feed_frame(*sink, f, 0);
    feed_frame(*sink, f, 1);
    ASSERT_TRUE(eventually([&] { return sink->health().frames_discarded == 2; }));
    const int rfd = open_reader(fifo_);
    ASSERT_GE(rfd, 0);
    feed_frame(*sink, f, 2);
    sink->close();
    EXPECT_EQ(read_up_to(rfd, SIZE_MAX), packed_frames(f, {2}, PackedFormat::yuyv));
    ::close(rfd);
    EXPECT_EQ(sink->health().frames_written, 1u);
    EXPECT_EQ(sink->health().reader_lost, 0u);
}

TEST_F(Raw, StalledReaderMakesFramesDropNotConsumeBlock) {
    // 256 KiB frames: more than a pipe holds, so the first write waits on a reader that never reads.
    const VideoFormat f = test::small_format(Scan::progressive, FieldOrder::none, 512, 256);
    const int rfd = open_reader(fifo_);
    ASSERT_GE(rfd, 0);
    auto sink = std::make_unique<RawSink>(options(SinkContent::program, 4, 0.1), fifo_, PackedFormat::uyvy);
    sink->open(f);
    for (std::int64_t k = 0; k < 10; ++k) {
        feed_frame(*sink, f, k);  // returns every time: this test would hang otherwise
    }
    // Frame 0 is stuck in write(), frames 1..3 hold the other buffers; 4..9 are dropped.
    EXPECT_EQ(sink->health().frames_dropped, 6u);
    sink->close();  // gives up on the stalled reader after the drain timeout
    const SinkHealth h = sink->health();
    EXPECT_EQ(h.frames_written, 0u);
    EXPECT_EQ(h.frames_dropped, 6u);
    EXPECT_EQ(h.frames_discarded, 4u);
    ::close(rfd);
}

TEST_F(Raw, DashWritesToStdout) {
    const VideoFormat f = test::small_format(Scan::interlaced, FieldOrder::top_first);
    int p[2];
    ASSERT_EQ(::pipe(p), 0);
    const pid_t child = ::fork();
    ASSERT_GE(child, 0);
    if (child == 0) {
        ::dup2(p[1], STDOUT_FILENO);
        ::close(p[0]);
        ::close(p[1]);
        auto sink = std::make_unique<RawSink>(options(), "-", PackedFormat::uyvy);
        sink->open(f);
        feed_frame(*sink, f, 0);
        feed_frame(*sink, f, 1);
        sink->close();
        ::_exit(sink->health().frames_written == 2 ? 0 : 1);
    }
    ::close(p[1]);
    const std::vector<std::uint8_t> got = read_up_to(p[0], SIZE_MAX);
    ::close(p[0]);
    int status = 0;
    ::waitpid(child, &status, 0);
    EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0);
    EXPECT_EQ(got, packed_frames(f, {0, 1}, PackedFormat::uyvy));
}

}  // namespace
}  // namespace vset::sinks
