#include "sinks/v4l2_output.hpp"

#include <fcntl.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <mutex>
#include <sstream>
#include <vector>

#include "core/log.hpp"
#include "sinks/stream_io.hpp"

namespace vset::sinks {

namespace {

using drivers::fourcc;
using drivers::xioctl;

std::string hex(std::uint32_t v) {
    std::ostringstream o;
    o << "0x" << std::hex << v;
    return o.str();
}

class V4l2Output final : public FrameOutput {
public:
    V4l2Output(std::string device, PackedFormat pf, V4l2FieldMode mode, std::string who)
        : device_(std::move(device)), pixel_format_(pf), field_mode_(mode), who_(std::move(who)) {}
    ~V4l2Output() override { close(); }
    V4l2Output(const V4l2Output&) = delete;
    V4l2Output& operator=(const V4l2Output&) = delete;

    void open(const VideoFormat& format, SinkContent content, int cancel_fd) override {
        close();
        content_ = content;
        cancel_fd_ = cancel_fd;
        // Non-blocking, so a write the driver cannot take waits in poll(), which close() can cancel.
        fd_ = ::open(device_.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC);
        if (fd_ < 0) {
            const int e = errno;
            if (e == EBUSY) {
                throw SinkError("V4L2 output " + device_ + " is busy: in use by another producer (" + std::strerror(e) +
                                ")");
            }
            std::string msg = "cannot open V4L2 output " + device_ + ": " + std::strerror(e);
            if (e == EACCES) {
                msg += " (is the daemon in the 'video' group?)";
            }
            throw SinkError(msg);
        }
        try {
            configure(format);
        } catch (...) {
            close();
            throw;
        }
        set_state("writing to " + device_);
    }

    WriteOutcome write(const Frame& frame) override {
        if (!mapped_.empty()) {
            return write_streaming(frame);
        }
        pack(frame, buffer_.data());
        const IoResult r = write_once(fd_, buffer_.data(), buffer_.size(), cancel_fd_);
        switch (r.status) {
            case IoStatus::ok:
                return WriteOutcome::written;
            case IoStatus::cancelled:
                return WriteOutcome::cancelled;
            case IoStatus::reader_gone:
            case IoStatus::error:
                break;
        }
        return failed("write", r.error);
    }

    void close() override {
        if (fd_ >= 0) {
            if (!mapped_.empty()) {
                int type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
                xioctl(fd_, VIDIOC_STREAMOFF, &type);
            }
            unmap();
            ::close(fd_);
            fd_ = -1;
        }
        set_state("closed");
    }

    std::string state() const override {
        const std::lock_guard lock(state_mutex_);
        return state_;
    }

private:
    void pack(const Frame& frame, std::uint8_t* out) const {
        if (content_ == SinkContent::matte) {
            pack_key(frame.matte, pixel_format_, out, stride_);
        } else {
            pack_422(frame.picture, pixel_format_, out, stride_);
        }
    }

    WriteOutcome failed(const char* what, int error) {
        const std::string why = error == ENODEV ? std::string("the device has gone away") : std::strerror(error);
        set_state(std::string(what) + " error on " + device_ + ": " + why);
        std::uint64_t suppressed = 0;
        if (log_.allow(suppressed)) {
            log::error(who_ + ": cannot " + what + " a frame to " + device_ + ": " + why +
                       (suppressed ? " (" + std::to_string(suppressed) + " similar messages suppressed)" : ""));
        }
        return WriteOutcome::failed;
    }

    // mmap streaming: fill a buffer the driver has handed back (or one never queued), queue it.
    WriteOutcome write_streaming(const Frame& frame) {
        v4l2_buffer b{};
        b.type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
        b.memory = V4L2_MEMORY_MMAP;
        if (never_queued_ < mapped_.size()) {
            b.index = static_cast<std::uint32_t>(never_queued_++);
        } else {
            while (xioctl(fd_, VIDIOC_DQBUF, &b) < 0) {
                if (errno != EAGAIN) {
                    return failed("dequeue", errno);
                }
                if (!wait_writable(fd_, cancel_fd_)) {
                    return WriteOutcome::cancelled;
                }
            }
        }
        pack(frame, static_cast<std::uint8_t*>(mapped_[b.index].data));
        b.bytesused = static_cast<std::uint32_t>(frame_bytes_);
        b.field = field_;
        b.flags = 0;
        // The capture instant travels with the frame to consumers that read timestamps.
        b.timestamp.tv_sec = static_cast<time_t>(frame.capture.ns / 1'000'000'000);
        b.timestamp.tv_usec = static_cast<suseconds_t>(frame.capture.ns % 1'000'000'000 / 1000);
        if (xioctl(fd_, VIDIOC_QBUF, &b) < 0) {
            return failed("queue", errno);
        }
        if (!streaming_) {
            int type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
            if (xioctl(fd_, VIDIOC_STREAMON, &type) < 0) {
                return failed("start streaming", errno);
            }
            streaming_ = true;
        }
        return WriteOutcome::written;
    }

    // Buffers for mmap streaming, allocated once at open(). Throws SinkError.
    void map_buffers() {
        v4l2_requestbuffers req{};
        req.count = 4;
        req.type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
        req.memory = V4L2_MEMORY_MMAP;
        if (xioctl(fd_, VIDIOC_REQBUFS, &req) < 0 || req.count == 0) {
            throw SinkError("V4L2 output " + device_ +
                            " gave no mmap buffers (VIDIOC_REQBUFS: " + std::strerror(errno) + ")");
        }
        for (std::uint32_t i = 0; i < req.count; ++i) {
            v4l2_buffer b{};
            b.type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
            b.memory = V4L2_MEMORY_MMAP;
            b.index = i;
            if (xioctl(fd_, VIDIOC_QUERYBUF, &b) < 0) {
                throw SinkError("VIDIOC_QUERYBUF on " + device_ + " failed: " + std::strerror(errno));
            }
            if (b.length < frame_bytes_) {
                throw SinkError("V4L2 output " + device_ + " offers buffers of " + std::to_string(b.length) +
                                " bytes for frames of " + std::to_string(frame_bytes_));
            }
            void* p = ::mmap(nullptr, b.length, PROT_READ | PROT_WRITE, MAP_SHARED, fd_, b.m.offset);
            if (p == MAP_FAILED) {
                throw SinkError("cannot mmap a buffer of V4L2 output " + device_ + ": " + std::strerror(errno));
            }
            std::memset(p, 0, b.length);  // driver padding stays zero
            mapped_.push_back({p, b.length});
        }
        never_queued_ = 0;
        streaming_ = false;
    }

    void unmap() {
        for (const Mapping& m : mapped_) {
            ::munmap(m.data, m.length);
        }
        mapped_.clear();
    }

    void configure(const VideoFormat& format) {
        v4l2_capability caps{};
        if (xioctl(fd_, VIDIOC_QUERYCAP, &caps) < 0) {
            const int e = errno;
            if (e == ENOTTY || e == EINVAL) {
                throw SinkError(device_ + " is not a V4L2 device (VIDIOC_QUERYCAP: " + std::strerror(e) + ")");
            }
            throw SinkError("VIDIOC_QUERYCAP on " + device_ + " failed: " + std::strerror(e));
        }
        if (const std::string why = check_output_caps(caps); !why.empty()) {
            throw SinkError("V4L2 device " + device_ + " (" + reinterpret_cast<const char*>(caps.card) + ") " + why);
        }

        const v4l2_format wanted = make_output_format(format, pixel_format_, field_mode_);
        v4l2_format got = wanted;
        if (xioctl(fd_, VIDIOC_S_FMT, &got) < 0) {
            const int e = errno;
            if (e == EBUSY) {
                throw SinkError("V4L2 output " + device_ +
                                " is busy: another producer is streaming to it, so its format cannot be set");
            }
            throw SinkError("V4L2 output " + device_ + " rejected " + std::to_string(format.width) + "x" +
                            std::to_string(format.height) + " " + fourcc(wanted.fmt.pix.pixelformat) + " field " +
                            v4l2_field_name(wanted.fmt.pix.field) + " (VIDIOC_S_FMT: " + std::strerror(e) + ")");
        }
        if (const std::string why = check_output_format(wanted, got); !why.empty()) {
            throw SinkError("V4L2 output " + device_ + ": " + why);
        }
        if (got.fmt.pix.colorspace != wanted.fmt.pix.colorspace ||
            got.fmt.pix.quantization != wanted.fmt.pix.quantization) {
            // Colorimetry is metadata; the pixels are still right, so this is worth a warning only.
            log::warning(who_ + ": " + device_ + " changed the colorimetry to colorspace " +
                         std::to_string(got.fmt.pix.colorspace) + ", quantization " +
                         std::to_string(got.fmt.pix.quantization) + "; consumers may show wrong colours");
        }
        stride_ = got.fmt.pix.bytesperline;
        // The picture's bytes, not sizeimage: v4l2loopback rounds sizeimage up to whole pages, and
        // consumers (ffmpeg) drop a frame whose payload is not bytesperline x height.
        frame_bytes_ = static_cast<std::size_t>(got.fmt.pix.bytesperline) * got.fmt.pix.height;
        field_ = got.fmt.pix.field;

        v4l2_streamparm parm = make_output_parm(format);
        const v4l2_fract want = parm.parm.output.timeperframe;
        if (xioctl(fd_, VIDIOC_S_PARM, &parm) < 0) {
            log::warning(who_ + ": " + device_ + " does not take a frame rate (VIDIOC_S_PARM: " + std::strerror(errno) +
                         "); consumers may assume another rate");
        } else if (const v4l2_fract got_t = parm.parm.output.timeperframe;
                   static_cast<std::uint64_t>(got_t.numerator) * want.denominator !=
                   static_cast<std::uint64_t>(want.numerator) * got_t.denominator) {
            log::warning(who_ + ": " + device_ + " set timeperframe " + std::to_string(got_t.numerator) + "/" +
                         std::to_string(got_t.denominator) + " instead of " + std::to_string(want.numerator) + "/" +
                         std::to_string(want.denominator));
        }

        // Streaming where the driver has it: vb2 drivers (vivid, output cards) on Debian's 6.1
        // kernel refuse write(), whose emulation queues the frame with a zero payload.
        const std::uint32_t c = (caps.capabilities & V4L2_CAP_DEVICE_CAPS) ? caps.device_caps : caps.capabilities;
        if (c & V4L2_CAP_STREAMING) {
            map_buffers();
        } else {
            buffer_.assign(frame_bytes_, 0);  // once; driver padding stays zero
        }
    }

    void set_state(std::string s) {
        const std::lock_guard lock(state_mutex_);
        state_ = std::move(s);
    }

    std::string device_;
    PackedFormat pixel_format_;
    V4l2FieldMode field_mode_;
    std::string who_;
    SinkContent content_ = SinkContent::program;
    int fd_ = -1;
    int cancel_fd_ = -1;
    std::size_t stride_ = 0;
    std::size_t frame_bytes_ = 0;
    std::uint32_t field_ = V4L2_FIELD_NONE;
    std::vector<std::uint8_t> buffer_;  // write() I/O
    struct Mapping {
        void* data;
        std::size_t length;
    };
    std::vector<Mapping> mapped_;  // mmap streaming I/O
    std::size_t never_queued_ = 0;
    bool streaming_ = false;
    mutable std::mutex state_mutex_;
    std::string state_ = "closed";
    log::RateLimit log_{Duration::from_seconds(1.0)};
};

}  // namespace

std::uint32_t v4l2_pixelformat(PackedFormat f) {
    return f == PackedFormat::uyvy ? V4L2_PIX_FMT_UYVY : V4L2_PIX_FMT_YUYV;
}

std::uint32_t v4l2_field_code(const VideoFormat& format, V4l2FieldMode mode) {
    if (!format.interlaced() || mode == V4l2FieldMode::progressive) {
        return V4L2_FIELD_NONE;
    }
    return format.field_order == FieldOrder::bottom_first ? V4L2_FIELD_INTERLACED_BT : V4L2_FIELD_INTERLACED_TB;
}

v4l2_format make_output_format(const VideoFormat& format, PackedFormat pixel_format, V4l2FieldMode mode) {
    v4l2_format f{};
    f.type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
    v4l2_pix_format& p = f.fmt.pix;
    p.width = static_cast<std::uint32_t>(format.width);
    p.height = static_cast<std::uint32_t>(format.height);
    p.pixelformat = v4l2_pixelformat(pixel_format);
    p.field = v4l2_field_code(format, mode);
    p.bytesperline = 2 * p.width;
    p.sizeimage = p.bytesperline * p.height;
    // Set explicitly: left at default, v4l2loopback reports SRGB and consumers convert wrongly.
    const bool sd = format.matrix == Matrix::bt601;
    p.colorspace = sd ? V4L2_COLORSPACE_SMPTE170M : V4L2_COLORSPACE_REC709;
    p.ycbcr_enc = sd ? V4L2_YCBCR_ENC_601 : V4L2_YCBCR_ENC_709;
    p.quantization = V4L2_QUANTIZATION_LIM_RANGE;
    p.xfer_func = V4L2_XFER_FUNC_709;  // BT.601 (SMPTE 170M) uses the BT.709 transfer function too
    return f;
}

v4l2_streamparm make_output_parm(const VideoFormat& format) {
    v4l2_streamparm s{};
    s.type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
    // Time per frame, not per field: 1080i59.94 is 1001/30000.
    s.parm.output.timeperframe.numerator = static_cast<std::uint32_t>(format.frame_rate.den);
    s.parm.output.timeperframe.denominator = static_cast<std::uint32_t>(format.frame_rate.num);
    return s;
}

std::string check_output_caps(const v4l2_capability& caps) {
    const std::uint32_t c = (caps.capabilities & V4L2_CAP_DEVICE_CAPS) ? caps.device_caps : caps.capabilities;
    if (!(c & V4L2_CAP_VIDEO_OUTPUT)) {
        if (c & V4L2_CAP_VIDEO_OUTPUT_MPLANE) {
            return "only has a multi-planar video output, which this sink does not drive (caps " + hex(c) + ")";
        }
        return "is not a video output device (no V4L2_CAP_VIDEO_OUTPUT; caps " + hex(c) +
               (c & V4L2_CAP_VIDEO_CAPTURE ? ", it is a capture device)" : ")");
    }
    if (!(c & (V4L2_CAP_READWRITE | V4L2_CAP_STREAMING))) {
        return "supports neither write() nor streaming I/O (no V4L2_CAP_READWRITE or V4L2_CAP_STREAMING; caps " +
               hex(c) + ")";
    }
    return {};
}

std::string check_output_format(const v4l2_format& wanted, const v4l2_format& got) {
    const v4l2_pix_format& w = wanted.fmt.pix;
    const v4l2_pix_format& g = got.fmt.pix;
    std::string why;
    const auto add = [&why](const std::string& s) { why += (why.empty() ? "" : "; ") + s; };
    if (g.width != w.width || g.height != w.height) {
        add("the driver changed the size from " + std::to_string(w.width) + "x" + std::to_string(w.height) + " to " +
            std::to_string(g.width) + "x" + std::to_string(g.height));
    }
    if (g.pixelformat != w.pixelformat) {
        add("the driver changed the pixel format from " + fourcc(w.pixelformat) + " to " + fourcc(g.pixelformat));
    }
    if (g.field != w.field) {
        std::string s =
            "the driver changed the field from " + v4l2_field_name(w.field) + " to " + v4l2_field_name(g.field);
        if (w.field != V4L2_FIELD_NONE) {
            s += " (for a progressive-only device such as v4l2loopback set field = \"progressive\")";
        }
        add(s);
    }
    if (why.empty() && (g.bytesperline < 2 * g.width || g.sizeimage < g.bytesperline * g.height)) {
        add("the driver returned bytesperline " + std::to_string(g.bytesperline) + " and sizeimage " +
            std::to_string(g.sizeimage) + ", too small for " + std::to_string(g.width) + "x" +
            std::to_string(g.height));
    }
    return why;
}

V4l2OutputSink::V4l2OutputSink(SinkOptions options, std::string device, PackedFormat pixel_format,
                               V4l2FieldMode field_mode)
    : FrameSink(options, std::make_unique<V4l2Output>(std::move(device), pixel_format, field_mode,
                                                      "sink '" + options.name + "'")) {}

}  // namespace vset::sinks
