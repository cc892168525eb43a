// Frame assembly and the writer thread, shared by every sink.
//
// consume() runs on the field loop: it copies the field's lines into a preallocated frame buffer
// (weaving the two fields of an interlaced frame) and hands complete frames to the sink's writer
// thread, which does the slow I/O through a FrameOutput. When every buffer is busy the frame is
// dropped and counted; the field loop never waits for I/O.
//
// Cadence (SinkOptions::fill, for outputs that must never go without a picture, such as V4L2):
// the writer emits a filler frame whenever no frame has come for a frame period and a half
// (before the first composite, or while the pipeline stalls), numbered and stamped as the next
// frame on the field clock (the last frame's instant plus whole frame periods), and consume()
// queues a filler for every whole frame the field indices skipped (the compositor missed it).
// A filler is the slate (`slate`, and `repeat` before any composite) or the last frame written
// (`repeat`); fillers are counted in SinkHealth::frames_filled. A filler whose frame was already
// covered by a timed one is not written twice.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <opencv2/core.hpp>

#include "core/image.hpp"
#include "core/log.hpp"
#include "core/time.hpp"
#include "core/video_format.hpp"
#include "sinks/sink.hpp"

namespace vset::sinks {

// One buffer of the pool, allocated at open() and reused for every frame.
struct Frame {
    std::int64_t number = 0;     // frame index: index of its first field / fields per frame
    MonoInstant capture;         // capture instant of the first field that arrived
    Image422 picture;            // program sinks: the woven frame
    cv::Mat matte;               // matte sinks: the woven CV_8UC1 frame
    std::uint8_t fields = 0;     // bit 0: first field present, bit 1: second field present
    MonoInstant second_capture;  // interlaced: the second field's instant (first + a field period if it never came)
    bool filler = false;         // queued by consume() for a skipped frame: the writer writes its filler instead
};

// What a cadence-keeping sink writes when it has no composite for a frame period (see above).
enum class IdleFill : std::uint8_t { none, repeat, slate };

enum class WriteOutcome : std::uint8_t {
    written,
    discarded,    // nobody to write to (no reader on a FIFO yet, or it left earlier)
    reader_lost,  // the reader went away during this frame
    failed,       // any other write error; the output's state() says which
    cancelled,    // close() stopped waiting for a stalled output
    dropped,      // the device's queue was full (no buffer to dequeue): counted as a drop
};

// The file- or device-specific half of a sink. open() and close() run on the caller's thread;
// begin() and write() on the sink's writer thread only (SIGPIPE is blocked there).
class FrameOutput {
public:
    virtual ~FrameOutput() = default;
    // Opens the file or device for `format`; throws SinkError naming it. `cancel_fd` (an eventfd)
    // becomes readable when close() stops waiting: a write blocked on a stalled reader must
    // poll it and return WriteOutcome::cancelled.
    virtual void open(const VideoFormat& format, SinkContent content, int cancel_fd) = 0;
    // First thing on the writer thread, before any frame (e.g. writes a stream header).
    virtual void begin() {}
    virtual WriteOutcome write(const Frame& frame) = 0;
    virtual void close() = 0;
    // What the output is doing, for health(): "writing /tmp/a.y4m", "no reader on FIFO ...".
    virtual std::string state() const = 0;
};

struct SinkOptions {
    std::string name;
    SinkContent content = SinkContent::program;
    int queue_frames = 4;  // preallocated frame buffers (2..64)
    // How long close() waits for queued frames to be written before it gives up on the output.
    Duration drain_timeout = Duration::from_seconds(2.0);
    IdleFill fill = IdleFill::none;  // keep the cadence with fillers (see the top of this file)
};

// The concrete sinks (Y4mSink, RawSink, V4l2OutputSink) are FrameSinks with their output; they add no state.
class FrameSink : public Sink {
public:
    FrameSink(SinkOptions options, std::unique_ptr<FrameOutput> output);
    ~FrameSink() override;
    FrameSink(const FrameSink&) = delete;
    FrameSink& operator=(const FrameSink&) = delete;

    const std::string& name() const override { return options_.name; }
    SinkContent content() const override { return options_.content; }
    void open(const VideoFormat& format) override;
    void consume(const VideoField& field, const cv::Mat& matte) override;
    void close() override;
    SinkHealth health() const override;

private:
    void reject(std::int64_t index, const std::string& why);
    int acquire_buffer();
    void place_field(const VideoField& field, const cv::Mat& matte, int parity, Frame& frame);
    void finish_pending();
    void writer_loop();
    void count(WriteOutcome outcome);
    void queue_fillers(std::int64_t from_frame, std::int64_t to_frame);
    WriteOutcome write_filler(std::int64_t number, MonoInstant capture);

    SinkOptions options_;
    std::unique_ptr<FrameOutput> output_;
    VideoFormat format_;
    std::atomic<bool> open_{false};

    // Field-loop side: only consume() and close() touch these.
    int pending_ = -1;  // buffer being assembled
    bool have_last_ = false;
    std::int64_t last_index_ = 0;
    bool dropping_ = false;  // the rest of frame `dropping_frame_` is skipped: it had no buffer
    std::int64_t dropping_frame_ = 0;

    // Shared with the writer thread, under mutex_. free_ and ready_ are reserved to the pool
    // size at open(), so handing buffers back and forth never allocates.
    mutable std::mutex mutex_;
    std::condition_variable wake_;  // writer: a frame is ready or stop
    std::condition_variable idle_;  // close(): the writer has nothing left
    std::vector<Frame> pool_;
    std::vector<int> free_;
    std::vector<int> ready_;  // ring of buffer numbers, oldest at ready_head_
    std::size_t ready_head_ = 0;
    std::size_t ready_count_ = 0;
    bool writing_ = false;
    bool stopping_ = false;
    std::atomic<bool> cancelled_{false};
    int cancel_fd_ = -1;
    std::thread writer_;

    // Writer side (cadence): the slate, the last frame written, and where the stream stands.
    Frame slate_, last_;
    bool have_written_ = false;
    std::int64_t last_written_number_ = 0;
    MonoInstant last_written_capture_;
    Duration frame_period_{0};

    std::atomic<std::uint64_t> frames_written_{0}, frames_dropped_{0}, frames_field_filled_{0}, fields_missing_{0},
        fields_rejected_{0}, frames_discarded_{0}, reader_lost_{0}, write_errors_{0}, frames_filled_{0};
    log::RateLimit drop_log_{Duration::from_seconds(1.0)}, gap_log_{Duration::from_seconds(1.0)},
        fill_log_{Duration::from_seconds(1.0)}, reject_log_{Duration::from_seconds(1.0)};
};

}  // namespace vset::sinks
