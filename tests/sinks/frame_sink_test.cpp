// Frame assembly and the writer thread, seen through an output that records what it is given.
#include "sinks/frame_sink.hpp"

#include <gtest/gtest.h>

#include <condition_variable>
#include <mutex>
#include <vector>

#include "core/slate.hpp"
#include "pattern.hpp"
#include "tests/support/wait_until.hpp"

namespace vset::sinks {
namespace {

using test::expected_frame;
using test::make_field;
using test::make_matte;

struct Recorded {
    std::int64_t number = 0;
    MonoInstant capture;
    Image422 picture;
    cv::Mat matte;
};

// Copies every frame it is asked to write. With `gated`, write() waits until release() (or the
// sink's cancel), standing in for an output that has stalled.
class RecordingOutput final : public FrameOutput {
public:
    struct Shared {
        std::mutex m;
        std::condition_variable cv;
        std::vector<Recorded> frames;
        bool gated = false;
        int begun = 0;
        void release() {
            {
                const std::lock_guard lock(m);
                gated = false;
            }
            cv.notify_all();
        }
    };
    explicit RecordingOutput(std::shared_ptr<Shared> s) : s_(std::move(s)) {}
    void open(const VideoFormat&, SinkContent content, int) override { content_ = content; }
    void begin() override {
        const std::lock_guard lock(s_->m);
        ++s_->begun;
    }
    WriteOutcome write(const Frame& f) override {
        std::unique_lock lock(s_->m);
        s_->cv.wait(lock, [this] { return !s_->gated; });
        Recorded r;
        r.number = f.number;
        r.capture = f.capture;
        if (content_ == SinkContent::program) {
            f.picture.copy_to(r.picture);
        } else {
            f.matte.copyTo(r.matte);
        }
        s_->frames.push_back(std::move(r));
        return WriteOutcome::written;
    }
    void close() override {}
    std::string state() const override { return "recording"; }

private:
    std::shared_ptr<Shared> s_;
    SinkContent content_ = SinkContent::program;
};

struct Rig {
    std::shared_ptr<RecordingOutput::Shared> shared = std::make_shared<RecordingOutput::Shared>();
    std::unique_ptr<FrameSink> sink;
    VideoFormat format;

    Rig(VideoFormat f, SinkContent content = SinkContent::program, int queue = 4, IdleFill fill = IdleFill::none)
        : format(std::move(f)) {
        SinkOptions o;
        o.name = "rec";
        o.content = content;
        o.queue_frames = queue;
        o.fill = fill;
        sink = std::make_unique<FrameSink>(o, std::make_unique<RecordingOutput>(shared));
        sink->open(format);
    }
    void feed(std::int64_t index) { sink->consume(make_field(format, index), make_matte(format, index)); }
};

bool same(const cv::Mat& a, const cv::Mat& b) {
    return a.size() == b.size() && a.type() == b.type() && cv::countNonZero(a != b) == 0;
}

void expect_picture(const Image422& got, const Image422& want, const std::string& what) {
    EXPECT_TRUE(same(got.y, want.y)) << what << ": Y";
    EXPECT_TRUE(same(got.cb, want.cb)) << what << ": Cb";
    EXPECT_TRUE(same(got.cr, want.cr)) << what << ": Cr";
}

TEST(FrameSink, WeavesTopFirstFieldsIntoFrames) {
    Rig rig(test::small_format(Scan::interlaced, FieldOrder::top_first));
    for (int n = 0; n < 6; ++n) {
        rig.feed(n);
    }
    rig.sink->close();
    ASSERT_EQ(rig.shared->frames.size(), 3u);
    for (int k = 0; k < 3; ++k) {
        EXPECT_EQ(rig.shared->frames[static_cast<std::size_t>(k)].number, k);
        expect_picture(rig.shared->frames[static_cast<std::size_t>(k)].picture, expected_frame(rig.format, k).picture,
                       "frame " + std::to_string(k));
    }
    const SinkHealth h = rig.sink->health();
    EXPECT_EQ(h.frames_written, 3u);
    EXPECT_EQ(h.frames_dropped, 0u);
    EXPECT_EQ(h.frames_field_filled, 0u);
    EXPECT_EQ(h.state, "closed");
}

TEST(FrameSink, BottomFirstPutsTheEvenFieldOnOddLines) {
    const VideoFormat ntsc = *find_format("486i59.94");
    Rig rig(ntsc);
    // Field 0 is the bottom field for a bottom-first format: it must land on frame lines 1, 3, ...
    rig.feed(0);
    rig.feed(1);
    rig.sink->close();
    ASSERT_EQ(rig.shared->frames.size(), 1u);
    const Image422& got = rig.shared->frames[0].picture;
    expect_picture(got, expected_frame(ntsc, 0).picture, "486i frame 0");
    EXPECT_EQ(got.y.at<std::uint8_t>(1, 5), test::y_at(0, 1, 0, 5));  // line 1 = bottom field row 0
    EXPECT_EQ(got.y.at<std::uint8_t>(0, 5), test::y_at(0, 0, 0, 5));
}

TEST(FrameSink, ProgressiveFieldsAreFrames) {
    Rig rig(test::small_format(Scan::progressive, FieldOrder::none));
    for (int n = 10; n < 13; ++n) {
        rig.feed(n);
    }
    rig.sink->close();
    ASSERT_EQ(rig.shared->frames.size(), 3u);
    for (int k = 0; k < 3; ++k) {
        EXPECT_EQ(rig.shared->frames[static_cast<std::size_t>(k)].number, 10 + k);
        expect_picture(rig.shared->frames[static_cast<std::size_t>(k)].picture,
                       expected_frame(rig.format, 10 + k).picture, "frame");
    }
}

TEST(FrameSink, MissingSecondFieldIsRepeatedFromTheFirst) {
    Rig rig(test::small_format(Scan::interlaced, FieldOrder::top_first));
    for (int n : {0, 1, 2, 4, 5}) {  // field 3 (bottom of frame 1) never arrives
        rig.feed(n);
    }
    rig.sink->close();
    ASSERT_EQ(rig.shared->frames.size(), 3u);
    expect_picture(rig.shared->frames[0].picture, expected_frame(rig.format, 0).picture, "frame 0");
    expect_picture(rig.shared->frames[1].picture, expected_frame(rig.format, 1, 1).picture, "frame 1 (filled)");
    expect_picture(rig.shared->frames[2].picture, expected_frame(rig.format, 2).picture, "frame 2");
    const SinkHealth h = rig.sink->health();
    EXPECT_EQ(h.frames_written, 3u);
    EXPECT_EQ(h.frames_field_filled, 1u);
    EXPECT_EQ(h.fields_missing, 1u);
}

TEST(FrameSink, MissingFirstFieldIsRepeatedFromTheSecond) {
    const VideoFormat ntsc = test::small_format(Scan::interlaced, FieldOrder::bottom_first);
    Rig rig(ntsc);
    for (int n : {0, 1, 3}) {  // field 2 (the bottom field, first of frame 1) never arrives
        rig.feed(n);
    }
    rig.sink->close();
    ASSERT_EQ(rig.shared->frames.size(), 2u);
    expect_picture(rig.shared->frames[1].picture, expected_frame(ntsc, 1, 1).picture, "frame 1 (filled)");
    EXPECT_EQ(rig.sink->health().frames_field_filled, 1u);
    EXPECT_EQ(rig.sink->health().fields_missing, 1u);
}

TEST(FrameSink, CloseWritesTheLastHalfFrame) {
    Rig rig(test::small_format(Scan::interlaced, FieldOrder::top_first));
    rig.feed(0);
    rig.feed(1);
    rig.feed(2);
    rig.sink->close();
    ASSERT_EQ(rig.shared->frames.size(), 2u);
    expect_picture(rig.shared->frames[1].picture, expected_frame(rig.format, 1, 1).picture, "frame 1");
    EXPECT_EQ(rig.sink->health().frames_field_filled, 1u);
}

TEST(FrameSink, OutOfOrderAndMislabelledFieldsAreRejected) {
    Rig rig(test::small_format(Scan::interlaced, FieldOrder::top_first));
    rig.feed(0);
    rig.feed(1);
    rig.feed(3);
    rig.feed(2);  // late: frame 1 has already gone out with its first field repeated
    rig.feed(3);  // repeated
    VideoField wrong = make_field(rig.format, 4);
    wrong.parity = 1;  // field 4 of a top-first format is a top field
    rig.sink->consume(wrong, make_matte(rig.format, 4));
    VideoField small = make_field(test::small_format(Scan::interlaced, FieldOrder::top_first, 16, 12), 4);
    rig.sink->consume(small, make_matte(rig.format, 4));
    rig.sink->close();
    ASSERT_EQ(rig.shared->frames.size(), 2u);
    expect_picture(rig.shared->frames[1].picture, expected_frame(rig.format, 1, 0).picture, "frame 1");
    const SinkHealth h = rig.sink->health();
    EXPECT_EQ(h.fields_rejected, 4u);
    EXPECT_EQ(h.fields_missing, 1u);
    EXPECT_EQ(h.frames_written, 2u);
}

TEST(FrameSink, MatteIsWovenLikeThePicture) {
    Rig rig(test::small_format(Scan::interlaced, FieldOrder::bottom_first), SinkContent::matte);
    for (int n = 0; n < 4; ++n) {
        rig.feed(n);
    }
    rig.sink->close();
    ASSERT_EQ(rig.shared->frames.size(), 2u);
    EXPECT_TRUE(same(rig.shared->frames[0].matte, expected_frame(rig.format, 0).matte));
    EXPECT_TRUE(same(rig.shared->frames[1].matte, expected_frame(rig.format, 1).matte));
}

TEST(FrameSink, StalledWriterDropsAndCountsInsteadOfBlocking) {
    Rig rig(test::small_format(Scan::interlaced, FieldOrder::top_first), SinkContent::program, 4);
    rig.shared->gated = true;       // the output takes nothing until released
    for (int n = 0; n < 20; ++n) {  // 10 frames; consume() must return every time
        rig.feed(n);
    }
    SinkHealth h = rig.sink->health();
    // The 4 buffers are held by frames 0..3 (one being written, three queued); 4..9 are dropped.
    EXPECT_EQ(h.frames_dropped, 6u);
    EXPECT_EQ(h.frames_written, 0u);
    rig.shared->release();
    rig.sink->close();
    h = rig.sink->health();
    EXPECT_EQ(h.frames_written, 4u);
    EXPECT_EQ(h.frames_dropped, 6u);
    ASSERT_EQ(rig.shared->frames.size(), 4u);
    for (int k = 0; k < 4; ++k) {
        EXPECT_EQ(rig.shared->frames[static_cast<std::size_t>(k)].number, k);
        expect_picture(rig.shared->frames[static_cast<std::size_t>(k)].picture, expected_frame(rig.format, k).picture,
                       "frame");
    }
}

TEST(FrameSink, FramesAfterADropAreWhole) {
    Rig rig(test::small_format(Scan::interlaced, FieldOrder::top_first), SinkContent::program, 2);
    rig.shared->gated = true;
    for (int n = 0; n < 6; ++n) {  // frames 0, 1 fill the pool; frame 2 is dropped (both fields)
        rig.feed(n);
    }
    rig.shared->release();
    rig.sink->close();  // drains frames 0, 1
    EXPECT_EQ(rig.sink->health().frames_dropped, 1u);
    EXPECT_EQ(rig.sink->health().frames_field_filled, 0u);  // the dropped frame's second field is no gap

    rig.sink->open(rig.format);  // reopen: counters start again, the pool is reused
    for (int n = 6; n < 10; ++n) {
        rig.feed(n);
    }
    rig.sink->close();
    ASSERT_EQ(rig.shared->frames.size(), 4u);
    EXPECT_EQ(rig.shared->frames[2].number, 3);
    expect_picture(rig.shared->frames[3].picture, expected_frame(rig.format, 4).picture, "frame 4");
    EXPECT_EQ(rig.sink->health().frames_written, 2u);
    EXPECT_EQ(rig.shared->begun, 2);
}

TEST(FrameSink, ConsumeBeforeOpenIsRejectedNotFatal) {
    auto shared = std::make_shared<RecordingOutput::Shared>();
    FrameSink sink(SinkOptions{"rec", SinkContent::program, 4, Duration::from_seconds(1.0)},
                   std::make_unique<RecordingOutput>(shared));
    const VideoFormat f = test::small_format(Scan::progressive, FieldOrder::none);
    sink.consume(make_field(f, 0), make_matte(f, 0));
    EXPECT_EQ(sink.health().fields_rejected, 1u);
    sink.close();  // idempotent without open
    EXPECT_THROW(FrameSink(SinkOptions{"bad", SinkContent::program, 1, Duration::from_seconds(1.0)},
                           std::make_unique<RecordingOutput>(shared)),
                 SinkError);
}

// --- Cadence: fillers for missed frames and before the first composite ---------------------------

// A frame rate so low (one frame per 100 s) that the writer's timer never fires during a test:
// the fillers seen are the ones consume() queued for skipped indices, deterministically.
VideoFormat glacial(Scan scan) {
    VideoFormat f = test::small_format(scan, scan == Scan::interlaced ? FieldOrder::top_first : FieldOrder::none);
    f.frame_rate = Rational{1, 100};
    return f;
}

void feed_at(Rig& rig, std::int64_t index, MonoInstant at) {
    VideoField v = make_field(rig.format, index);
    v.capture = at;
    rig.sink->consume(v, make_matte(rig.format, index));
}

// The slate: core/slate's 75 % colour bars at the frame raster.
bool is_slate(const VideoFormat& f, const Image422& p) {
    Image422 bars;
    colour_bars_75(f.matrix, f.width, f.height, bars);
    return cv::countNonZero(p.y != bars.y) == 0 && cv::countNonZero(p.cb != bars.cb) == 0 &&
           cv::countNonZero(p.cr != bars.cr) == 0;
}

TEST(FrameSinkCadence, RepeatStandsInForFramesTheCompositorMissed) {
    Rig rig(glacial(Scan::progressive), SinkContent::program, 4, IdleFill::repeat);
    const Duration period = Duration::from_seconds(100.0);
    const MonoInstant t0{5'000'000'000};
    feed_at(rig, 0, t0);
    feed_at(rig, 3, t0 + Duration{3 * period.ns});  // frames 1 and 2 never came
    rig.sink->close();
    const auto& fr = rig.shared->frames;
    ASSERT_EQ(fr.size(), 4u);
    for (std::size_t k = 0; k < 4; ++k) {
        EXPECT_EQ(fr[k].number, static_cast<std::int64_t>(k));
        // Stamped on the field clock: the last frame's instant plus whole frame periods.
        EXPECT_EQ(fr[k].capture.ns, t0.ns + static_cast<std::int64_t>(k) * period.ns) << "frame " << k;
    }
    expect_picture(fr[1].picture, expected_frame(rig.format, 0).picture, "filler 1 repeats frame 0");
    expect_picture(fr[2].picture, expected_frame(rig.format, 0).picture, "filler 2 repeats frame 0");
    expect_picture(fr[3].picture, expected_frame(rig.format, 3).picture, "frame 3");
    const SinkHealth h = rig.sink->health();
    EXPECT_EQ(h.frames_written, 2u);
    EXPECT_EQ(h.frames_filled, 2u);
    EXPECT_EQ(h.fields_missing, 2u);
}

TEST(FrameSinkCadence, SlateStandsInForMissedInterlacedFrames) {
    Rig rig(glacial(Scan::interlaced), SinkContent::program, 4, IdleFill::slate);
    const MonoInstant t0{1'000'000'000};
    feed_at(rig, 0, t0);
    feed_at(rig, 1, t0);
    feed_at(rig, 6, t0);  // frames 1 and 2 skipped; frame 3 starts
    feed_at(rig, 7, t0);
    rig.sink->close();
    const auto& fr = rig.shared->frames;
    ASSERT_EQ(fr.size(), 4u);
    EXPECT_EQ(fr[1].number, 1);
    EXPECT_EQ(fr[2].number, 2);
    EXPECT_TRUE(is_slate(rig.format, fr[1].picture));
    EXPECT_TRUE(is_slate(rig.format, fr[2].picture));
    expect_picture(fr[0].picture, expected_frame(rig.format, 0).picture, "frame 0");
    expect_picture(fr[3].picture, expected_frame(rig.format, 3).picture, "frame 3");
    EXPECT_EQ(rig.sink->health().frames_filled, 2u);
}

TEST(FrameSinkCadence, MatteFillerIsATransparentKey) {
    Rig rig(glacial(Scan::progressive), SinkContent::matte, 4, IdleFill::slate);
    feed_at(rig, 0, MonoInstant{0});
    feed_at(rig, 2, MonoInstant{0});
    rig.sink->close();
    const auto& fr = rig.shared->frames;
    ASSERT_EQ(fr.size(), 3u);
    EXPECT_EQ(cv::countNonZero(fr[1].matte), 0);
    EXPECT_TRUE(same(fr[2].matte, expected_frame(rig.format, 2).matte));
}

TEST(FrameSinkCadence, AGapLongerThanThePoolIsFilledAsFarAsBuffersGo) {
    Rig rig(glacial(Scan::progressive), SinkContent::program, 3, IdleFill::repeat);
    feed_at(rig, 0, MonoInstant{0});
    feed_at(rig, 50, MonoInstant{0});  // the writer's timer covers a stall this long
    rig.sink->close();
    const auto& fr = rig.shared->frames;
    ASSERT_GE(fr.size(), 2u);
    EXPECT_EQ(fr.front().number, 0);
    EXPECT_EQ(fr.back().number, 50);
    EXPECT_LE(fr.size(), 4u);  // at most queue_frames - 2 fillers: no unbounded burst
}

TEST(FrameSinkCadence, WithoutFillMissedFramesStayMissing) {
    Rig rig(glacial(Scan::progressive));
    feed_at(rig, 0, MonoInstant{0});
    feed_at(rig, 3, MonoInstant{0});
    rig.sink->close();
    ASSERT_EQ(rig.shared->frames.size(), 2u);
    EXPECT_EQ(rig.sink->health().frames_filled, 0u);
}

TEST(FrameSinkCadence, SlateAtTheFrameRateBeforeTheFirstComposite) {
    VideoFormat f = test::small_format(Scan::progressive, FieldOrder::none);
    f.frame_rate = Rational{50, 1};
    Rig rig(f, SinkContent::program, 4, IdleFill::repeat);
    // Nothing consumed yet: the writer keeps the output fed with the slate (a wait, not a timing check).
    const bool slates = test_support::wait_until(
        [&] {
            const std::lock_guard lock(rig.shared->m);
            return rig.shared->frames.size() >= 3;
        },
        30.0);
    ASSERT_TRUE(slates) << "no slate frames before the first composite";
    feed_at(rig, 0, now_monotonic());
    rig.sink->close();
    const auto& fr = rig.shared->frames;
    for (std::size_t k = 0; k < 3; ++k) {
        EXPECT_TRUE(is_slate(rig.format, fr[k].picture)) << "slate " << k;
    }
    const SinkHealth h = rig.sink->health();
    EXPECT_GE(h.frames_filled, 3u);
    EXPECT_EQ(h.frames_written, 1u);
    // Frame 0 went out after the slates, as itself.
    bool found = false;
    for (std::size_t k = 3; k < fr.size(); ++k) {
        found = found || (!is_slate(rig.format, fr[k].picture) && fr[k].number == 0);
    }
    EXPECT_TRUE(found);
}

}  // namespace
}  // namespace vset::sinks
