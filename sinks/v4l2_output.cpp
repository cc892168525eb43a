#include "sinks/v4l2_output.hpp"

#include <fcntl.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cerrno>
#include <cmath>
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
    V4l2Output(V4l2Settings settings, std::string who) : s_(std::move(settings)), who_(std::move(who)) {}
    ~V4l2Output() override { close(); }
    V4l2Output(const V4l2Output&) = delete;
    V4l2Output& operator=(const V4l2Output&) = delete;

    void open(const VideoFormat& format, SinkContent content, int cancel_fd) override {
        close();
        content_ = content;
        cancel_fd_ = cancel_fd;
        format_ = format;
        if (const std::string why = check_field_mode(format, s_.field, s_.pixel_format); !why.empty()) {
            throw SinkError("V4L2 output " + s_.device + ": " + why);
        }
        // Non-blocking: a full queue (DQBUF) or a write the driver cannot take never waits in the kernel.
        fd_ = ::open(s_.device.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC);
        if (fd_ < 0) {
            const int e = errno;
            if (e == EBUSY) {
                throw SinkError("V4L2 output " + s_.device + " is busy: in use by another producer (" +
                                std::strerror(e) + ")");
            }
            std::string msg = "cannot open V4L2 output " + s_.device + ": " + std::strerror(e);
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
        set_state("writing to " + s_.device + " (" + std::string(packed_format_name(s_.pixel_format)) + ", field " +
                  v4l2_field_name(field_) + ", " + (mapped_.empty() ? "write()" : "mmap streaming") + signal_ + ")");
    }

    WriteOutcome write(const Frame& frame) override {
        if (!mapped_.empty()) {
            return write_streaming(frame);
        }
        pack(frame, -1, buffer_.data());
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
    // Packs the frame (parity < 0) or one of its fields (ALTERNATE) in the negotiated layout.
    void pack(const Frame& frame, int parity, std::uint8_t* out) {
        const PackedFormat pf = s_.pixel_format;
        const bool matte = content_ == SinkContent::matte;
        if (parity >= 0) {
            if (matte) {
                pack_key(field_rows(frame.matte, parity), pf, out, stride_);
            } else if (pf == PackedFormat::nv12) {
                pack_nv12(field_rows(frame.picture, parity),
                          parity == 0 ? ChromaSiting::top_field : ChromaSiting::bottom_field, out, stride_, scratch_);
            } else {
                pack_422(field_rows(frame.picture, parity), pf, out, stride_);
            }
            return;
        }
        if (field_ == V4L2_FIELD_SEQ_TB || field_ == V4L2_FIELD_SEQ_BT) {
            // Packed 4:2:2 only (check_field_mode): the earlier field's rows, then the later's.
            const int first = field_ == V4L2_FIELD_SEQ_TB ? 0 : 1;
            const std::size_t half = stride_ * static_cast<std::size_t>(format_.field_height());
            for (int i = 0; i < 2; ++i) {
                const int p = i == 0 ? first : 1 - first;
                if (matte) {
                    pack_key(field_rows(frame.matte, p), pf, out + i * half, stride_);
                } else {
                    pack_422(field_rows(frame.picture, p), pf, out + i * half, stride_);
                }
            }
            return;
        }
        if (matte) {
            pack_key(frame.matte, pf, out, stride_);
        } else if (pf == PackedFormat::nv12) {
            // A woven frame's chroma stays within its fields, whatever the buffer is flagged.
            pack_nv12(frame.picture, format_.interlaced() ? ChromaSiting::interlaced : ChromaSiting::progressive, out,
                      stride_, scratch_);
        } else {
            pack_422(frame.picture, pf, out, stride_);
        }
    }

    WriteOutcome failed(const char* what, int error) {
        const std::string why = error == ENODEV ? std::string("the device has gone away") : std::strerror(error);
        set_state(std::string(what) + " error on " + s_.device + ": " + why);
        std::uint64_t suppressed = 0;
        if (log_.allow(suppressed)) {
            log::error(who_ + ": cannot " + what + " a frame to " + s_.device + ": " + why +
                       (suppressed ? " (" + std::to_string(suppressed) + " similar messages suppressed)" : ""));
        }
        return WriteOutcome::failed;
    }

    // A buffer to fill: one never queued, else one the driver is done with. -1: the queue is
    // full (EAGAIN), -2: an error (errno).
    int acquire() {
        if (!free_.empty()) {
            const int b = free_.back();
            free_.pop_back();
            return b;
        }
        v4l2_buffer b{};
        b.type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
        b.memory = V4L2_MEMORY_MMAP;
        if (xioctl(fd_, VIDIOC_DQBUF, &b) < 0) {
            return errno == EAGAIN ? -1 : -2;
        }
        return static_cast<int>(b.index);
    }

    // mmap streaming: one buffer a frame, or two (ALTERNATE: one a field, in temporal order).
    WriteOutcome write_streaming(const Frame& frame) {
        const int buffers = field_ == V4L2_FIELD_ALTERNATE ? 2 : 1;
        std::array<int, 2> idx{-1, -1};
        for (int i = 0; i < buffers; ++i) {
            idx[static_cast<std::size_t>(i)] = acquire();
            if (idx[static_cast<std::size_t>(i)] < 0) {
                const int e = errno;
                for (int j = 0; j < i; ++j) {
                    free_.push_back(idx[static_cast<std::size_t>(j)]);  // stays ours for the next frame
                }
                if (idx[static_cast<std::size_t>(i)] != -1) {
                    return failed("dequeue", e);
                }
                std::uint64_t suppressed = 0;
                if (full_log_.allow(suppressed)) {
                    log::warning(
                        who_ + ": frame " + std::to_string(frame.number) + " dropped: all " +
                        std::to_string(mapped_.size()) + " buffers are queued to " + s_.device +
                        " (it takes frames slower than they come)" +
                        (suppressed ? " (" + std::to_string(suppressed) + " similar messages suppressed)" : ""));
                }
                return WriteOutcome::dropped;
            }
        }
        for (int i = 0; i < buffers; ++i) {
            v4l2_buffer b{};
            b.type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
            b.memory = V4L2_MEMORY_MMAP;
            b.index = static_cast<std::uint32_t>(idx[static_cast<std::size_t>(i)]);
            auto* data = static_cast<std::uint8_t*>(mapped_[b.index].data);
            MonoInstant at = frame.capture;
            if (buffers == 2) {
                const int parity = format_.parity_of_field(frame.number * 2 + i);
                pack(frame, parity, data);
                b.field = parity == 0 ? V4L2_FIELD_TOP : V4L2_FIELD_BOTTOM;
                b.bytesused = static_cast<std::uint32_t>(field_bytes_);
                at = i == 0 ? frame.capture : frame.second_capture;
            } else {
                pack(frame, -1, data);
                b.field = field_;
                b.bytesused = static_cast<std::uint32_t>(frame_bytes_);
            }
            // The field's instant travels with it to consumers that read timestamps.
            b.timestamp.tv_sec = static_cast<time_t>(at.ns / 1'000'000'000);
            b.timestamp.tv_usec = static_cast<suseconds_t>(at.ns % 1'000'000'000 / 1000);
            if (xioctl(fd_, VIDIOC_QBUF, &b) < 0) {
                return failed("queue", errno);
            }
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
            throw SinkError("V4L2 output " + s_.device +
                            " gave no mmap buffers (VIDIOC_REQBUFS: " + std::strerror(errno) + ")");
        }
        const std::size_t need = field_ == V4L2_FIELD_ALTERNATE ? field_bytes_ : frame_bytes_;
        for (std::uint32_t i = 0; i < req.count; ++i) {
            v4l2_buffer b{};
            b.type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
            b.memory = V4L2_MEMORY_MMAP;
            b.index = i;
            if (xioctl(fd_, VIDIOC_QUERYBUF, &b) < 0) {
                throw SinkError("VIDIOC_QUERYBUF on " + s_.device + " failed: " + std::strerror(errno));
            }
            if (b.length < need) {
                throw SinkError("V4L2 output " + s_.device + " offers buffers of " + std::to_string(b.length) +
                                " bytes for " + (field_ == V4L2_FIELD_ALTERNATE ? "fields" : "frames") + " of " +
                                std::to_string(need));
            }
            void* p = ::mmap(nullptr, b.length, PROT_READ | PROT_WRITE, MAP_SHARED, fd_, b.m.offset);
            if (p == MAP_FAILED) {
                throw SinkError("cannot mmap a buffer of V4L2 output " + s_.device + ": " + std::strerror(errno));
            }
            std::memset(p, 0, b.length);  // driver padding stays zero
            mapped_.push_back({p, b.length});
        }
        free_.clear();
        free_.reserve(mapped_.size());
        for (std::size_t i = mapped_.size(); i-- > 0;) {
            free_.push_back(static_cast<int>(i));
        }
        streaming_ = false;
    }

    void unmap() {
        for (const Mapping& m : mapped_) {
            ::munmap(m.data, m.length);
        }
        mapped_.clear();
        free_.clear();
    }

    // VIDIOC_S_OUTPUT to the output named by `connector`. Throws SinkError.
    void select_connector() {
        std::string names;
        for (std::uint32_t i = 0; i < 64; ++i) {
            v4l2_output o{};
            o.index = i;
            if (xioctl(fd_, VIDIOC_ENUMOUTPUT, &o) < 0) {
                break;
            }
            const std::string name = reinterpret_cast<const char*>(o.name);
            if (name.rfind(s_.connector, 0) == 0) {
                int index = static_cast<int>(i);
                if (xioctl(fd_, VIDIOC_S_OUTPUT, &index) < 0) {
                    throw SinkError("V4L2 output " + s_.device + ": cannot select output '" + name +
                                    "' (VIDIOC_S_OUTPUT: " + std::strerror(errno) + ")");
                }
                return;
            }
            names += (names.empty() ? "" : ", ") + ("'" + name + "'");
        }
        throw SinkError("V4L2 output " + s_.device + " has no output named '" + s_.connector + "...' (it has " +
                        (names.empty() ? std::string("none listed") : names) + ")");
    }

    // DV timings or the analogue standard of the current output, matching the format. Throws SinkError.
    void set_signal(const VideoFormat& format) {
        int index = 0;
        v4l2_output o{};
        if (xioctl(fd_, VIDIOC_G_OUTPUT, &index) < 0) {
            return;  // no outputs to speak of (v4l2loopback before a producer): nothing to set
        }
        o.index = static_cast<std::uint32_t>(index);
        if (xioctl(fd_, VIDIOC_ENUMOUTPUT, &o) < 0) {
            return;
        }
        const std::string name = reinterpret_cast<const char*>(o.name);
        if (o.capabilities & V4L2_OUT_CAP_DV_TIMINGS) {
            std::vector<v4l2_dv_timings> offered;
            for (std::uint32_t i = 0; i < 512; ++i) {
                v4l2_enum_dv_timings e{};
                e.index = i;
                if (xioctl(fd_, VIDIOC_ENUM_DV_TIMINGS, &e) < 0) {
                    break;
                }
                offered.push_back(e.timings);
            }
            std::string why;
            const std::optional<v4l2_dv_timings> t = match_dv_timings(format, offered, why);
            if (!t) {
                throw SinkError("V4L2 output " + s_.device + " ('" + name + "'): " + why +
                                " (set signal = \"keep\" to leave its timings alone)");
            }
            v4l2_dv_timings set = *t;
            if (xioctl(fd_, VIDIOC_S_DV_TIMINGS, &set) < 0) {
                throw SinkError("V4L2 output " + s_.device + " ('" + name + "') refused DV timings " +
                                std::to_string(t->bt.width) + "x" + std::to_string(t->bt.height) +
                                (t->bt.interlaced ? "i" : "p") + " (VIDIOC_S_DV_TIMINGS: " + std::strerror(errno) +
                                ")");
            }
            signal_ = ", DV timings " + std::to_string(t->bt.width) + "x" + std::to_string(t->bt.height) +
                      (t->bt.interlaced ? "i" : "p") + " at " + std::to_string(t->bt.pixelclock) + " Hz";
        } else if (o.capabilities & V4L2_OUT_CAP_STD) {
            v4l2_std_id std = sd_standard(format);
            if (std == 0 || (o.std & std) == 0) {
                // An analogue output (or one that says so, like v4l2loopback) with no standard
                // for this raster: what S_FMT makes of it is checked next.
                log::warning(who_ + ": " + s_.device + " ('" + name + "') is analogue but " +
                             (std == 0 ? "no SD standard has the format " + format.name
                                       : "it does not offer the standard of " + format.name) +
                             "; its standard is left alone");
                return;
            }
            if (xioctl(fd_, VIDIOC_S_STD, &std) < 0) {
                throw SinkError("V4L2 output " + s_.device + " ('" + name + "') refused the standard of " +
                                format.name + " (VIDIOC_S_STD: " + std::strerror(errno) + ")");
            }
            signal_ = std::string(", standard ") + (std == V4L2_STD_PAL ? "PAL" : "NTSC-M");
        }
    }

    // The driver's output formats (VIDIOC_ENUM_FMT); must include ours when it lists any.
    void check_offered_format() {
        std::vector<std::uint32_t> offered;
        for (std::uint32_t i = 0; i < 256; ++i) {
            v4l2_fmtdesc d{};
            d.index = i;
            d.type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
            if (xioctl(fd_, VIDIOC_ENUM_FMT, &d) < 0) {
                break;
            }
            offered.push_back(d.pixelformat);
        }
        if (const std::string why = check_pixel_format_offered(offered, s_.pixel_format); !why.empty()) {
            throw SinkError("V4L2 output " + s_.device + " " + why);
        }
    }

    void configure(const VideoFormat& format) {
        v4l2_capability caps{};
        if (xioctl(fd_, VIDIOC_QUERYCAP, &caps) < 0) {
            const int e = errno;
            if (e == ENOTTY || e == EINVAL) {
                throw SinkError(s_.device + " is not a V4L2 device (VIDIOC_QUERYCAP: " + std::strerror(e) + ")");
            }
            throw SinkError("VIDIOC_QUERYCAP on " + s_.device + " failed: " + std::strerror(e));
        }
        const std::string card = reinterpret_cast<const char*>(caps.card);
        if (const std::string why = check_output_caps(caps); !why.empty()) {
            throw SinkError("V4L2 device " + s_.device + " (" + card + ") " + why);
        }
        if (const std::string why = check_io(caps, s_.io); !why.empty()) {
            throw SinkError("V4L2 output " + s_.device + " (" + card + ") " + why);
        }
        const std::uint32_t c = (caps.capabilities & V4L2_CAP_DEVICE_CAPS) ? caps.device_caps : caps.capabilities;
        const bool streaming = s_.io == V4l2Io::mmap || (s_.io == V4l2Io::automatic && (c & V4L2_CAP_STREAMING));
        if (!streaming && s_.field == V4l2FieldMode::alternate) {
            throw SinkError("V4L2 output " + s_.device +
                            ": field = \"alternate\" needs mmap streaming (a write() carries no field flag)");
        }
        if (!s_.connector.empty()) {
            select_connector();
        }
        signal_.clear();
        if (s_.set_signal) {
            set_signal(format);
        }
        check_offered_format();

        const v4l2_format wanted = make_output_format(format, s_.pixel_format, s_.field);
        v4l2_format got = wanted;
        if (xioctl(fd_, VIDIOC_S_FMT, &got) < 0) {
            const int e = errno;
            if (e == EBUSY) {
                throw SinkError("V4L2 output " + s_.device +
                                " is busy: another producer is streaming to it, so its format cannot be set");
            }
            throw SinkError("V4L2 output " + s_.device + " rejected " + std::to_string(format.width) + "x" +
                            std::to_string(format.height) + " " + fourcc(wanted.fmt.pix.pixelformat) + " field " +
                            v4l2_field_name(wanted.fmt.pix.field) + " (VIDIOC_S_FMT: " + std::strerror(e) + ")");
        }
        if (const std::string why = check_output_format(wanted, got); !why.empty()) {
            throw SinkError("V4L2 output " + s_.device + ": " + why);
        }
        if (got.fmt.pix.colorspace != wanted.fmt.pix.colorspace ||
            got.fmt.pix.quantization != wanted.fmt.pix.quantization) {
            // Colorimetry is metadata; the pixels are still right, so this is worth a warning only.
            log::warning(who_ + ": " + s_.device + " changed the colorimetry to colorspace " +
                         std::to_string(got.fmt.pix.colorspace) + ", quantization " +
                         std::to_string(got.fmt.pix.quantization) + "; consumers may show wrong colours");
        }
        stride_ = got.fmt.pix.bytesperline;
        // The picture's bytes, not sizeimage: v4l2loopback rounds sizeimage up to whole pages, and
        // consumers (ffmpeg) drop a frame whose payload is not the picture's size.
        frame_bytes_ = packed_image_bytes(s_.pixel_format, format.height, stride_);
        field_bytes_ = packed_image_bytes(s_.pixel_format, format.field_height(), stride_);
        field_ = got.fmt.pix.field;

        v4l2_streamparm parm = make_output_parm(format);
        const v4l2_fract want = parm.parm.output.timeperframe;
        if (xioctl(fd_, VIDIOC_S_PARM, &parm) < 0) {
            log::warning(who_ + ": " + s_.device + " does not take a frame rate (VIDIOC_S_PARM: " +
                         std::strerror(errno) + "); consumers may assume another rate");
        } else if (const v4l2_fract got_t = parm.parm.output.timeperframe;
                   static_cast<std::uint64_t>(got_t.numerator) * want.denominator !=
                   static_cast<std::uint64_t>(want.numerator) * got_t.denominator) {
            log::warning(who_ + ": " + s_.device + " set timeperframe " + std::to_string(got_t.numerator) + "/" +
                         std::to_string(got_t.denominator) + " instead of " + std::to_string(want.numerator) + "/" +
                         std::to_string(want.denominator));
        }

        // Streaming where the driver has it (io = "auto"): vb2 drivers (vivid, output cards) on
        // Debian's 6.1 kernel refuse write(), whose emulation queues the frame with a zero payload.
        if (streaming) {
            map_buffers();
        } else {
            buffer_.assign(frame_bytes_, 0);  // once; driver padding stays zero
        }
    }

    void set_state(std::string s) {
        const std::lock_guard lock(state_mutex_);
        state_ = std::move(s);
    }

    V4l2Settings s_;
    std::string who_;
    VideoFormat format_;
    SinkContent content_ = SinkContent::program;
    int fd_ = -1;
    int cancel_fd_ = -1;
    std::size_t stride_ = 0;
    std::size_t frame_bytes_ = 0;
    std::size_t field_bytes_ = 0;
    std::uint32_t field_ = V4L2_FIELD_NONE;
    std::string signal_;                // what set_signal() set, for state()
    std::vector<std::uint8_t> buffer_;  // write() I/O
    Nv12Scratch scratch_;
    struct Mapping {
        void* data;
        std::size_t length;
    };
    std::vector<Mapping> mapped_;  // mmap streaming I/O
    std::vector<int> free_;        // mapped buffers not queued to the driver
    bool streaming_ = false;
    mutable std::mutex state_mutex_;
    std::string state_ = "closed";
    log::RateLimit log_{Duration::from_seconds(1.0)}, full_log_{Duration::from_seconds(1.0)};
};

}  // namespace

std::uint32_t v4l2_pixelformat(PackedFormat f) {
    switch (f) {
        case PackedFormat::uyvy:
            return V4L2_PIX_FMT_UYVY;
        case PackedFormat::yuyv:
            return V4L2_PIX_FMT_YUYV;
        case PackedFormat::nv12:
            return V4L2_PIX_FMT_NV12;
    }
    return V4L2_PIX_FMT_YUYV;
}

std::uint32_t v4l2_field_code(const VideoFormat& format, V4l2FieldMode mode) {
    if (!format.interlaced() || mode == V4l2FieldMode::progressive) {
        return V4L2_FIELD_NONE;
    }
    const bool bt = format.field_order == FieldOrder::bottom_first;
    switch (mode) {
        case V4l2FieldMode::sequential:
            return bt ? V4L2_FIELD_SEQ_BT : V4L2_FIELD_SEQ_TB;
        case V4l2FieldMode::alternate:
            return V4L2_FIELD_ALTERNATE;
        default:
            return bt ? V4L2_FIELD_INTERLACED_BT : V4L2_FIELD_INTERLACED_TB;
    }
}

std::string check_field_mode(const VideoFormat& format, V4l2FieldMode mode, PackedFormat pixel_format) {
    const bool field_modes =
        mode == V4l2FieldMode::interlaced || mode == V4l2FieldMode::sequential || mode == V4l2FieldMode::alternate;
    if (field_modes && !format.interlaced()) {
        return "field = \"" +
               std::string(mode == V4l2FieldMode::interlaced   ? "interlaced"
                           : mode == V4l2FieldMode::sequential ? "sequential"
                                                               : "alternate") +
               "\" needs an interlaced format, and " + format.name + " is progressive";
    }
    if (pixel_format == PackedFormat::nv12) {
        if (mode == V4l2FieldMode::sequential) {
            return "NV12 has no sequential-field layout (V4L2 defines SEQ_TB/_BT for one plane); use field = "
                   "\"interlaced\" or \"alternate\"";
        }
        // 4:2:0 takes one chroma row from two rows of the same field.
        const int rows = format.interlaced() ? 4 : 2;
        if (format.height % rows != 0) {
            return "NV12 needs a height that is a multiple of " + std::to_string(rows) + " for " + format.name +
                   " (its chroma rows average two rows of one field), and it has " + std::to_string(format.height);
        }
    }
    return {};
}

v4l2_format make_output_format(const VideoFormat& format, PackedFormat pixel_format, V4l2FieldMode mode) {
    v4l2_format f{};
    f.type = V4L2_BUF_TYPE_VIDEO_OUTPUT;
    v4l2_pix_format& p = f.fmt.pix;
    p.width = static_cast<std::uint32_t>(format.width);
    p.pixelformat = v4l2_pixelformat(pixel_format);
    p.field = v4l2_field_code(format, mode);
    // ALTERNATE buffers hold one field, and then the format's height is the field's (V4L2 spec).
    p.height = static_cast<std::uint32_t>(p.field == V4L2_FIELD_ALTERNATE ? format.field_height() : format.height);
    p.bytesperline = static_cast<std::uint32_t>(packed_row_bytes(pixel_format, format.width));
    p.sizeimage =
        static_cast<std::uint32_t>(packed_image_bytes(pixel_format, static_cast<int>(p.height), p.bytesperline));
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

std::string check_io(const v4l2_capability& caps, V4l2Io io) {
    const std::uint32_t c = (caps.capabilities & V4L2_CAP_DEVICE_CAPS) ? caps.device_caps : caps.capabilities;
    if (io == V4l2Io::mmap && !(c & V4L2_CAP_STREAMING)) {
        return "has no streaming I/O (no V4L2_CAP_STREAMING; caps " + hex(c) + "): set io = \"write\" or \"auto\"";
    }
    if (io == V4l2Io::write && !(c & V4L2_CAP_READWRITE)) {
        return "does not take write() (no V4L2_CAP_READWRITE; caps " + hex(c) + "): set io = \"mmap\" or \"auto\"";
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
        if (g.field == V4L2_FIELD_ALTERNATE) {
            s += " (it takes one field a buffer: set field = \"alternate\")";
        } else if (g.field == V4L2_FIELD_NONE) {
            s += " (a progressive-only device or signal: set field = \"progressive\")";
        } else if (w.field != V4L2_FIELD_NONE) {
            s += " (set field = \"interlaced\", or field = \"progressive\" for woven frames flagged NONE)";
        }
        add(s);
    }
    const bool nv12 = g.pixelformat == V4L2_PIX_FMT_NV12;
    const std::uint32_t rows = g.height;
    if (why.empty() &&
        (g.bytesperline < (nv12 ? 1 : 2) * g.width || g.sizeimage < g.bytesperline * (nv12 ? rows + rows / 2 : rows))) {
        add("the driver returned bytesperline " + std::to_string(g.bytesperline) + " and sizeimage " +
            std::to_string(g.sizeimage) + ", too small for " + std::to_string(g.width) + "x" +
            std::to_string(g.height));
    }
    return why;
}

std::string check_pixel_format_offered(const std::vector<std::uint32_t>& offered, PackedFormat pixel_format) {
    const std::uint32_t want = v4l2_pixelformat(pixel_format);
    if (offered.empty() || std::find(offered.begin(), offered.end(), want) != offered.end()) {
        return {};
    }
    std::string list;
    for (const std::uint32_t f : offered) {
        list += (list.empty() ? "" : ", ") + fourcc(f);
    }
    return "does not offer " + fourcc(want) + " (pixel_format = \"" + std::string(packed_format_name(pixel_format)) +
           "\"); it offers " + list;
}

double dv_frame_rate(const v4l2_bt_timings& bt) {
    const double total =
        static_cast<double>(V4L2_DV_BT_FRAME_WIDTH(&bt)) * static_cast<double>(V4L2_DV_BT_FRAME_HEIGHT(&bt));
    return total > 0.0 ? static_cast<double>(bt.pixelclock) / total : 0.0;
}

std::optional<v4l2_dv_timings> match_dv_timings(const VideoFormat& format, const std::vector<v4l2_dv_timings>& offered,
                                                std::string& why) {
    const double want = static_cast<double>(format.frame_rate.num) / static_cast<double>(format.frame_rate.den);
    const auto close = [want](double r) { return std::abs(r - want) <= 1e-4 * want; };
    std::optional<v4l2_dv_timings> best;
    std::string rates;
    for (const v4l2_dv_timings& t : offered) {
        if (t.type != V4L2_DV_BT_656_1120) {
            continue;
        }
        const v4l2_bt_timings& bt = t.bt;
        if (static_cast<int>(bt.width) != format.width || static_cast<int>(bt.height) != format.height ||
            (bt.interlaced != 0) != format.interlaced()) {
            continue;
        }
        const double rate = dv_frame_rate(bt);
        rates += (rates.empty() ? "" : ", ") + std::to_string(rate).substr(0, 6);
        v4l2_dv_timings m = t;
        if (close(rate)) {
            m.bt.flags &= ~static_cast<std::uint32_t>(V4L2_DV_FL_REDUCED_FPS);
        } else if ((bt.flags & V4L2_DV_FL_CAN_REDUCE_FPS) && close(rate * 1000.0 / 1001.0)) {
            m.bt.flags |= V4L2_DV_FL_REDUCED_FPS;
        } else {
            continue;
        }
        const bool cea = (bt.standards & V4L2_DV_BT_STD_CEA861) != 0;
        if (!best || (cea && !(best->bt.standards & V4L2_DV_BT_STD_CEA861))) {
            best = m;
        }
    }
    if (!best) {
        const std::string raster =
            std::to_string(format.width) + "x" + std::to_string(format.height) + (format.interlaced() ? "i" : "p");
        why = "none of its " + std::to_string(offered.size()) + " DV timings matches " + format.name + " (" + raster +
              " at " + std::to_string(want).substr(0, 7) + " frames/s)" +
              (rates.empty() ? std::string("; none is ") + raster : "; " + raster + " comes at " + rates + " frames/s");
    }
    return best;
}

v4l2_std_id sd_standard(const VideoFormat& format) {
    if (!format.interlaced() || format.width != 720) {
        return 0;
    }
    const Rational r = format.frame_rate;
    if (format.height == 576 && r.num == 25 * r.den) {
        return V4L2_STD_PAL;
    }
    if ((format.height == 480 || format.height == 486) && r.num * 1001 == 30000 * r.den) {
        return V4L2_STD_NTSC_M;
    }
    return 0;
}

V4l2OutputSink::V4l2OutputSink(SinkOptions options, V4l2Settings settings)
    : FrameSink(options, std::make_unique<V4l2Output>(std::move(settings), "sink '" + options.name + "'")) {}

}  // namespace vset::sinks
