#include "sinks/frame_sink.hpp"

#include <sys/eventfd.h>
#include <unistd.h>

#include <pthread.h>
#include <algorithm>
#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstring>
#include <exception>

#include "core/slate.hpp"

namespace vset::sinks {

namespace {

std::int64_t floor_div(std::int64_t a, std::int64_t b) {
    const std::int64_t q = a / b;
    return (a % b != 0 && (a < 0) != (b < 0)) ? q - 1 : q;
}

// Copies the rows of `src` to rows first, first + step, ... of `dst` (same width and type).
void copy_rows(const cv::Mat& src, cv::Mat& dst, int first, int step) {
    const std::size_t bytes = static_cast<std::size_t>(src.cols) * src.elemSize();
    for (int r = 0; r < src.rows; ++r) {
        const int dr = first + r * step;
        if (dr < dst.rows) {
            std::memcpy(dst.ptr(dr), src.ptr(r), bytes);
        }
    }
}

// Repeats the lines of one field of a woven frame into the other field's lines.
void repeat_field_lines(cv::Mat& frame, int present_parity) {
    const std::size_t bytes = static_cast<std::size_t>(frame.cols) * frame.elemSize();
    for (int r = 1 - present_parity; r < frame.rows; r += 2) {
        // For the first line of a missing top field, the nearest present line is the one below.
        const int from = present_parity == 0 ? r - 1 : (r + 1 < frame.rows ? r + 1 : r - 1);
        std::memcpy(frame.ptr(r), frame.ptr(from), bytes);
    }
}

std::string with_suppressed(std::string msg, std::uint64_t suppressed) {
    if (suppressed > 0) {
        msg += " (" + std::to_string(suppressed) + " similar messages suppressed)";
    }
    return msg;
}

}  // namespace

FrameSink::FrameSink(SinkOptions options, std::unique_ptr<FrameOutput> output)
    : options_(std::move(options)), output_(std::move(output)) {
    if (options_.queue_frames < 2 || options_.queue_frames > 64) {
        throw SinkError("sink '" + options_.name + "': queue_frames must be 2..64");
    }
}

FrameSink::~FrameSink() {
    close();
}

void FrameSink::open(const VideoFormat& format) {
    close();
    if (format.width <= 0 || format.height <= 0 || format.width % 2 != 0) {
        throw SinkError("sink '" + options_.name + "': format " + format.name + " needs a positive, even width");
    }
    format_ = format;
    cancel_fd_ = ::eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
    if (cancel_fd_ < 0) {
        throw SinkError("sink '" + options_.name + "': eventfd: " + std::strerror(errno));
    }
    try {
        output_->open(format_, options_.content, cancel_fd_);
    } catch (...) {
        ::close(cancel_fd_);
        cancel_fd_ = -1;
        throw;
    }

    const auto n = static_cast<std::size_t>(options_.queue_frames);
    pool_.resize(n);
    const auto blank = [this](Frame& f) {
        if (options_.content == SinkContent::program) {
            f.picture.create(format_.width, format_.height);
            f.picture.fill(16, 128, 128);
        } else {
            f.matte.create(format_.height, format_.width, CV_8UC1);
            f.matte.setTo(0);
        }
        f.filler = false;
    };
    for (Frame& f : pool_) {
        blank(f);
    }
    if (options_.fill != IdleFill::none) {
        // The slate: 75 % colour bars on a program sink, a transparent key on a matte sink.
        blank(slate_);
        if (options_.content == SinkContent::program) {
            colour_bars_75(format_.matrix, format_.width, format_.height, slate_.picture);
        }
        slate_.fields = 3;
        blank(last_);
        last_.fields = 3;
    }
    frame_period_ =
        Duration{static_cast<std::int64_t>(1'000'000'000LL * format_.frame_rate.den / format_.frame_rate.num)};
    have_written_ = false;
    free_.clear();
    free_.reserve(n);
    for (std::size_t i = n; i-- > 0;) {
        free_.push_back(static_cast<int>(i));
    }
    ready_.assign(n, -1);
    ready_head_ = ready_count_ = 0;
    writing_ = stopping_ = false;
    cancelled_ = false;
    pending_ = -1;
    have_last_ = dropping_ = false;
    for (auto* c : {&frames_written_, &frames_dropped_, &frames_field_filled_, &fields_missing_, &fields_rejected_,
                    &frames_discarded_, &reader_lost_, &write_errors_, &frames_filled_}) {
        *c = 0;
    }
    writer_ = std::thread([this] { writer_loop(); });
    open_ = true;
}

void FrameSink::reject(std::int64_t index, const std::string& why) {
    fields_rejected_.fetch_add(1, std::memory_order_relaxed);
    std::uint64_t suppressed = 0;
    if (reject_log_.allow(suppressed)) {
        log::warning(with_suppressed(
            "sink '" + options_.name + "': field " + std::to_string(index) + " not written: " + why, suppressed));
    }
}

int FrameSink::acquire_buffer() {
    const std::lock_guard lock(mutex_);
    if (free_.empty()) {
        return -1;
    }
    const int b = free_.back();
    free_.pop_back();
    return b;
}

void FrameSink::place_field(const VideoField& field, const cv::Mat& matte, int parity, Frame& frame) {
    const bool il = format_.interlaced();
    const int first = il ? parity : 0;
    const int step = il ? 2 : 1;
    if (options_.content == SinkContent::program) {
        copy_rows(field.image.y, frame.picture.y, first, step);
        copy_rows(field.image.cb, frame.picture.cb, first, step);
        copy_rows(field.image.cr, frame.picture.cr, first, step);
    } else {
        copy_rows(matte, frame.matte, first, step);
    }
}

void FrameSink::consume(const VideoField& field, const cv::Mat& matte) {
    if (!open_) {
        reject(field.index, "the sink is not open");
        return;
    }
    const std::int64_t n = field.index;
    const int fh = format_.field_height();
    if (options_.content == SinkContent::program) {
        if (field.image.width() != format_.width || field.image.height() != fh) {
            reject(n, "picture is " + std::to_string(field.image.width()) + "x" + std::to_string(field.image.height()) +
                          ", the format's field is " + std::to_string(format_.width) + "x" + std::to_string(fh));
            return;
        }
    } else if (matte.type() != CV_8UC1 || matte.cols != format_.width || matte.rows != fh) {
        reject(n, "matte is not a CV_8UC1 " + std::to_string(format_.width) + "x" + std::to_string(fh) + " field");
        return;
    }
    const int parity = format_.parity_of_field(n);
    if (field.interlaced != format_.interlaced() || field.parity != parity) {
        // Weaving by a parity that disagrees with the field clock would swap or shift lines.
        reject(n, "its parity/scan does not match field " + std::to_string(n) + " of " + format_.name);
        return;
    }
    if (have_last_ && n <= last_index_) {
        reject(n, "out of order or repeated (last field was " + std::to_string(last_index_) + ")");
        return;
    }
    if (have_last_ && n > last_index_ + 1) {
        const std::int64_t missing = n - last_index_ - 1;
        fields_missing_.fetch_add(static_cast<std::uint64_t>(missing), std::memory_order_relaxed);
        std::uint64_t suppressed = 0;
        if (gap_log_.allow(suppressed)) {
            log::warning(with_suppressed("sink '" + options_.name + "': " + std::to_string(missing) +
                                             " field(s) missing before field " + std::to_string(n),
                                         suppressed));
        }
    }
    const bool had_last = have_last_;
    const std::int64_t last_frame = floor_div(last_index_, format_.fields_per_frame());
    have_last_ = true;
    last_index_ = n;

    const int fpf = format_.fields_per_frame();
    const std::int64_t frame_no = floor_div(n, fpf);
    const int pos = static_cast<int>(n - frame_no * fpf);  // 0: first field of its frame
    if (pending_ >= 0 && pool_[static_cast<std::size_t>(pending_)].number != frame_no) {
        finish_pending();  // its second field never came
    }
    if (options_.fill != IdleFill::none && had_last && frame_no > last_frame + 1) {
        queue_fillers(last_frame + 1, frame_no - 1);  // whole frames the compositor missed
    }
    if (dropping_ && dropping_frame_ == frame_no) {
        return;  // the first field of this frame was already dropped (and counted) for want of a buffer
    }
    dropping_ = false;
    if (pending_ < 0) {
        pending_ = acquire_buffer();
        if (pending_ < 0) {
            dropping_ = true;
            dropping_frame_ = frame_no;
            frames_dropped_.fetch_add(1, std::memory_order_relaxed);
            std::uint64_t suppressed = 0;
            if (drop_log_.allow(suppressed)) {
                log::warning(with_suppressed("sink '" + options_.name + "': frame " + std::to_string(frame_no) +
                                                 " dropped: all " + std::to_string(options_.queue_frames) +
                                                 " frame buffers are waiting for the writer (" + output_->state() + ")",
                                             suppressed));
            }
            return;
        }
        Frame& f = pool_[static_cast<std::size_t>(pending_)];
        f.number = frame_no;
        f.capture = field.capture;
        f.second_capture = field.capture;
        f.fields = 0;
        f.filler = false;
    }
    Frame& f = pool_[static_cast<std::size_t>(pending_)];
    (pos == 0 ? f.capture : f.second_capture) = field.capture;
    place_field(field, matte, parity, f);
    f.fields = static_cast<std::uint8_t>(f.fields | (1u << pos));
    if (pos == fpf - 1) {
        finish_pending();
    }
}

void FrameSink::queue_fillers(std::int64_t from_frame, std::int64_t to_frame) {
    // At most queue_frames - 2 (room for the frame before and after the gap): a longer gap is a stall the writer's
    // timer covers anyway.
    const std::int64_t last = std::min(to_frame, from_frame + options_.queue_frames - 3);
    for (std::int64_t k = from_frame; k <= last; ++k) {
        const int b = acquire_buffer();
        if (b < 0) {
            frames_dropped_.fetch_add(1, std::memory_order_relaxed);
            return;
        }
        Frame& f = pool_[static_cast<std::size_t>(b)];
        f.number = k;
        f.filler = true;
        {
            const std::lock_guard lock(mutex_);
            ready_[(ready_head_ + ready_count_) % ready_.size()] = b;
            ++ready_count_;
        }
        wake_.notify_one();
    }
}

void FrameSink::finish_pending() {
    Frame& f = pool_[static_cast<std::size_t>(pending_)];
    if (format_.interlaced()) {
        // Each field's instant, for outputs that stamp fields (V4L2_FIELD_ALTERNATE).
        const Duration field_period{frame_period_.ns / 2};
        if (!(f.fields & 2)) {
            f.second_capture = f.capture + field_period;
        } else if (!(f.fields & 1)) {
            f.capture = f.second_capture - field_period;
        }
    }
    if (format_.interlaced() && f.fields != 3) {
        const int present_pos = (f.fields & 1) ? 0 : 1;
        const int present_parity = format_.parity_of_field(f.number * 2 + present_pos);
        if (options_.content == SinkContent::program) {
            repeat_field_lines(f.picture.y, present_parity);
            repeat_field_lines(f.picture.cb, present_parity);
            repeat_field_lines(f.picture.cr, present_parity);
        } else {
            repeat_field_lines(f.matte, present_parity);
        }
        frames_field_filled_.fetch_add(1, std::memory_order_relaxed);
        std::uint64_t suppressed = 0;
        if (fill_log_.allow(suppressed)) {
            log::warning(with_suppressed("sink '" + options_.name + "': frame " + std::to_string(f.number) +
                                             " written with its " + (present_parity == 0 ? "bottom" : "top") +
                                             " field missing (lines repeated from the other field)",
                                         suppressed));
        }
    }
    {
        const std::lock_guard lock(mutex_);
        ready_[(ready_head_ + ready_count_) % ready_.size()] = pending_;
        ++ready_count_;
    }
    wake_.notify_one();
    pending_ = -1;
}

void FrameSink::writer_loop() {
    // A vanished pipe reader must come back as EPIPE, not as a SIGPIPE that kills the daemon;
    // SIGPIPE from write() goes to the writing thread, so blocking it here is enough.
    sigset_t pipe_set;
    sigemptyset(&pipe_set);
    sigaddset(&pipe_set, SIGPIPE);
    pthread_sigmask(SIG_BLOCK, &pipe_set, nullptr);

    output_->begin();
    const auto have_work = [this] { return ready_count_ > 0 || stopping_; };
    // Cadence: a filler is due a frame period after open(), then a period and a half after the
    // last frame (half a period of grace for a late one), then every period while none comes.
    MonoInstant due = now_monotonic() + frame_period_;
    std::unique_lock lock(mutex_);
    for (;;) {
        if (options_.fill == IdleFill::none) {
            wake_.wait(lock, have_work);
        } else if (const Duration left = due - now_monotonic();
                   !wake_.wait_for(lock, std::chrono::nanoseconds(std::max<std::int64_t>(left.ns, 0)), have_work)) {
            writing_ = true;
            lock.unlock();
            const std::int64_t number = have_written_ ? last_written_number_ + 1 : 0;
            const MonoInstant at = have_written_ ? last_written_capture_ + frame_period_ : now_monotonic();
            const WriteOutcome outcome = write_filler(number, at);
            if (outcome == WriteOutcome::written && have_written_) {
                last_written_number_ = number;
                last_written_capture_ = at;
            }
            // After an output that stalled for several periods: on from now, not a burst to catch up.
            due = std::max(due + frame_period_, now_monotonic() + Duration{frame_period_.ns / 2});
            lock.lock();
            writing_ = false;
            idle_.notify_all();
            continue;
        }
        if (ready_count_ == 0) {
            break;  // stopping, and everything is written
        }
        const int b = ready_[ready_head_];
        ready_head_ = (ready_head_ + 1) % ready_.size();
        --ready_count_;
        writing_ = true;
        lock.unlock();

        const Frame& f = pool_[static_cast<std::size_t>(b)];
        if (f.filler) {
            // A frame the compositor missed, unless a timed filler already stood in for it.
            if (!have_written_ || f.number > last_written_number_) {
                const MonoInstant at =
                    have_written_
                        ? last_written_capture_ + Duration{frame_period_.ns * (f.number - last_written_number_)}
                        : now_monotonic();
                if (write_filler(f.number, at) == WriteOutcome::written && have_written_) {
                    last_written_number_ = f.number;
                    last_written_capture_ = at;
                }
            }
        } else {
            WriteOutcome outcome = WriteOutcome::cancelled;
            if (!cancelled_) {
                try {
                    outcome = output_->write(f);
                } catch (const std::exception& e) {
                    // An escaping exception would end the writer thread and the daemon with it.
                    outcome = WriteOutcome::failed;
                    log::error("sink '" + options_.name + "': frame " + std::to_string(f.number) + ": " + e.what());
                }
            }
            count(outcome);
            if (options_.fill != IdleFill::none) {
                if (options_.fill == IdleFill::repeat) {
                    if (options_.content == SinkContent::program) {
                        f.picture.copy_to(last_.picture);
                    } else {
                        f.matte.copyTo(last_.matte);
                    }
                }
                have_written_ = true;
                last_written_number_ = f.number;
                last_written_capture_ = f.capture;
                due = now_monotonic() + Duration{frame_period_.ns * 3 / 2};
            }
        }

        lock.lock();
        writing_ = false;
        free_.push_back(b);
        idle_.notify_all();
    }
}

WriteOutcome FrameSink::write_filler(std::int64_t number, MonoInstant capture) {
    // Before the first composite there is nothing to repeat: the slate.
    Frame& fill = options_.fill == IdleFill::repeat && have_written_ ? last_ : slate_;
    fill.number = number;
    fill.capture = capture;
    fill.second_capture = capture + Duration{frame_period_.ns / 2};
    WriteOutcome outcome = WriteOutcome::cancelled;
    if (!cancelled_) {
        try {
            outcome = output_->write(fill);
        } catch (const std::exception& e) {
            outcome = WriteOutcome::failed;
            log::error("sink '" + options_.name + "': filler frame " + std::to_string(number) + ": " + e.what());
        }
    }
    if (outcome == WriteOutcome::written) {
        frames_filled_.fetch_add(1, std::memory_order_relaxed);
    } else {
        count(outcome);
    }
    return outcome;
}

void FrameSink::count(WriteOutcome outcome) {
    switch (outcome) {
        case WriteOutcome::written:
            frames_written_.fetch_add(1, std::memory_order_relaxed);
            break;
        case WriteOutcome::reader_lost:
            reader_lost_.fetch_add(1, std::memory_order_relaxed);
            frames_discarded_.fetch_add(1, std::memory_order_relaxed);
            break;
        case WriteOutcome::failed:
            write_errors_.fetch_add(1, std::memory_order_relaxed);
            frames_discarded_.fetch_add(1, std::memory_order_relaxed);
            break;
        case WriteOutcome::discarded:
        case WriteOutcome::cancelled:
            frames_discarded_.fetch_add(1, std::memory_order_relaxed);
            break;
        case WriteOutcome::dropped:
            frames_dropped_.fetch_add(1, std::memory_order_relaxed);
            break;
    }
}

void FrameSink::close() {
    if (!open_) {
        return;
    }
    if (pending_ >= 0) {
        finish_pending();  // the last frame, possibly with one field only
    }
    std::uint64_t discarded_before = 0;
    bool gave_up = false;
    {
        std::unique_lock lock(mutex_);
        stopping_ = true;
        wake_.notify_all();
        const auto timeout = std::chrono::nanoseconds(options_.drain_timeout.ns);
        if (!idle_.wait_for(lock, timeout, [this] { return ready_count_ == 0 && !writing_; })) {
            // The output is stalled (e.g. a FIFO reader that stopped reading): unblock the write.
            gave_up = true;
            discarded_before = frames_discarded_;
            cancelled_ = true;
            const std::uint64_t one = 1;
            const ssize_t ignored = ::write(cancel_fd_, &one, sizeof one);
            static_cast<void>(ignored);
        }
    }
    writer_.join();
    if (gave_up) {
        log::warning("sink '" + options_.name + "': output stalled for " +
                     std::to_string(options_.drain_timeout.ns / 1000000) + " ms at close; " +
                     std::to_string(frames_discarded_ - discarded_before) + " queued frame(s) not written");
    }
    output_->close();
    ::close(cancel_fd_);
    cancel_fd_ = -1;
    open_ = false;
}

SinkHealth FrameSink::health() const {
    SinkHealth h;
    h.frames_written = frames_written_;
    h.frames_dropped = frames_dropped_;
    h.frames_field_filled = frames_field_filled_;
    h.fields_missing = fields_missing_;
    h.fields_rejected = fields_rejected_;
    h.frames_discarded = frames_discarded_;
    h.reader_lost = reader_lost_;
    h.write_errors = write_errors_;
    h.frames_filled = frames_filled_;
    h.state = open_ ? output_->state() : "closed";
    return h;
}

}  // namespace vset::sinks
