#include "drivers/v4l2_capture.hpp"

#include <fcntl.h>
#include <poll.h>
#include <sys/eventfd.h>
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <utility>

#include <opencv2/core.hpp>

#include "config/reader.hpp"
#include "core/log.hpp"
#include "core/slate.hpp"
#include "drivers/source.hpp"
#include "drivers/v4l2_common.hpp"

namespace vset::drivers {

namespace {

// The device is not there (yet): the capture thread waits for it, unlike a refusal.
struct MissingDevice final : DeviceError {
    using DeviceError::DeviceError;
};

std::uint32_t node_caps(const v4l2_capability& c) {
    return (c.capabilities & V4L2_CAP_DEVICE_CAPS) ? c.device_caps : c.capabilities;
}

std::string hex(std::uint32_t v) {
    char buf[16];
    std::snprintf(buf, sizeof buf, "0x%x", v);
    return buf;
}

bool single_field(std::uint32_t field) {
    return field == V4L2_FIELD_ALTERNATE || field == V4L2_FIELD_TOP || field == V4L2_FIELD_BOTTOM;
}

// The first field in time of a two-field layout (0 top, 1 bottom); -1 for other layouts.
int first_parity_of(std::uint32_t field, const VideoFormat& format) {
    switch (field) {
        case V4L2_FIELD_INTERLACED:
            return format.field_order == FieldOrder::bottom_first ? 1 : 0;
        case V4L2_FIELD_INTERLACED_TB:
        case V4L2_FIELD_SEQ_TB:
            return 0;
        case V4L2_FIELD_INTERLACED_BT:
        case V4L2_FIELD_SEQ_BT:
            return 1;
        default:
            return -1;
    }
}

std::int64_t period_ns(Rational rate) {
    return static_cast<std::int64_t>(std::llround(1e9 * static_cast<double>(rate.den) / static_cast<double>(rate.num)));
}

}  // namespace

V4l2CaptureSettings v4l2_capture_settings_from(config::Table& t, const VideoFormat& format) {
    V4l2CaptureSettings s;
    s.device = t.string("device", "");
    s.card = t.string("card", "");
    if (s.device.empty() == s.card.empty()) {
        t.fail(s.device.empty() ? "device" : "card",
               "give exactly one of device (a node such as \"/dev/video0\") and card (a capture card's name)");
    }
    s.pixelformat = capture_pixelformat(t.choice("pixel_format", "UYVY", {"UYVY", "YUYV"}));
    const std::string order =
        t.choice("field_order", "auto",
                 {"auto", "none", "interlaced", "interlaced_tb", "interlaced_bt", "seq_tb", "seq_bt", "alternate"});
    static constexpr std::pair<const char*, CaptureFieldOrder> orders[] = {
        {"auto", CaptureFieldOrder::automatic},
        {"none", CaptureFieldOrder::none},
        {"interlaced", CaptureFieldOrder::interlaced},
        {"interlaced_tb", CaptureFieldOrder::interlaced_tb},
        {"interlaced_bt", CaptureFieldOrder::interlaced_bt},
        {"seq_tb", CaptureFieldOrder::seq_tb},
        {"seq_bt", CaptureFieldOrder::seq_bt},
        {"alternate", CaptureFieldOrder::alternate}};
    for (const auto& [n, o] : orders) {
        if (order == n) {
            s.field_order = o;
        }
    }
    if (const std::string why = field_order_mismatch(format, s.field_order); !why.empty()) {
        t.fail("field_order", why);
    }
    s.on_loss = t.choice("on_loss", "last", {"last", "slate"}) == "slate" ? OnLoss::slate : OnLoss::last;
    s.loss_fields = static_cast<int>(t.integer("loss_fields", s.loss_fields, 1, 1000));
    return s;
}

std::uint32_t capture_pixelformat(const std::string& name) {
    if (name == "UYVY") {
        return V4L2_PIX_FMT_UYVY;
    }
    if (name == "YUYV") {
        return V4L2_PIX_FMT_YUYV;
    }
    return 0;
}

std::uint32_t capture_field_code(const VideoFormat& format, CaptureFieldOrder order) {
    switch (order) {
        case CaptureFieldOrder::automatic:
            if (!format.interlaced()) {
                return V4L2_FIELD_NONE;
            }
            return format.field_order == FieldOrder::bottom_first ? V4L2_FIELD_INTERLACED_BT : V4L2_FIELD_INTERLACED_TB;
        case CaptureFieldOrder::none:
            return V4L2_FIELD_NONE;
        case CaptureFieldOrder::interlaced:
            return V4L2_FIELD_INTERLACED;
        case CaptureFieldOrder::interlaced_tb:
            return V4L2_FIELD_INTERLACED_TB;
        case CaptureFieldOrder::interlaced_bt:
            return V4L2_FIELD_INTERLACED_BT;
        case CaptureFieldOrder::seq_tb:
            return V4L2_FIELD_SEQ_TB;
        case CaptureFieldOrder::seq_bt:
            return V4L2_FIELD_SEQ_BT;
        case CaptureFieldOrder::alternate:
            return V4L2_FIELD_ALTERNATE;
    }
    return V4L2_FIELD_NONE;
}

std::string field_order_mismatch(const VideoFormat& format, CaptureFieldOrder order) {
    if (order == CaptureFieldOrder::automatic) {
        return {};
    }
    const std::uint32_t code = capture_field_code(format, order);
    if (!format.interlaced()) {
        return code == V4L2_FIELD_NONE ? std::string()
                                       : format.name +
                                             " is progressive: capture it with field_order = \"none\" (or "
                                             "\"auto\"), not " +
                                             v4l2_field_name(code);
    }
    if (code == V4L2_FIELD_NONE) {
        return format.name + " is interlaced: field_order = \"none\" would capture whole frames as one picture";
    }
    const int first = format.field_order == FieldOrder::bottom_first ? 1 : 0;
    const int have = first_parity_of(code, format);
    if (have >= 0 && have != first) {
        return format.name + " has the " + (first ? "bottom" : "top") + " field first, " + v4l2_field_name(code) +
               " the " + (have ? "bottom" : "top") + " field";
    }
    return {};
}

v4l2_format make_capture_format(const VideoFormat& format, std::uint32_t pixelformat, std::uint32_t field) {
    v4l2_format f{};
    f.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    v4l2_pix_format& p = f.fmt.pix;
    p.width = static_cast<std::uint32_t>(format.width);
    // V4L2: for one-field buffers the height is the field's.
    p.height = static_cast<std::uint32_t>(single_field(field) ? format.field_height() : format.height);
    p.pixelformat = pixelformat;
    p.field = field;
    p.bytesperline = 2 * p.width;
    p.sizeimage = p.bytesperline * p.height;
    const bool sd = format.matrix == Matrix::bt601;
    p.colorspace = sd ? V4L2_COLORSPACE_SMPTE170M : V4L2_COLORSPACE_REC709;
    p.ycbcr_enc = sd ? V4L2_YCBCR_ENC_601 : V4L2_YCBCR_ENC_709;
    p.quantization = V4L2_QUANTIZATION_LIM_RANGE;
    p.xfer_func = V4L2_XFER_FUNC_709;
    return f;
}

std::string check_capture_caps(const v4l2_capability& caps) {
    const std::uint32_t c = node_caps(caps);
    if (!(c & V4L2_CAP_VIDEO_CAPTURE)) {
        if (c & V4L2_CAP_VIDEO_CAPTURE_MPLANE) {
            return "only has a multi-planar video capture, which this input does not drive (caps " + hex(c) + ")";
        }
        return "is not a video capture device (no V4L2_CAP_VIDEO_CAPTURE; caps " + hex(c) +
               (c & V4L2_CAP_VIDEO_OUTPUT ? ", it is an output device)" : ")");
    }
    if (!(c & V4L2_CAP_STREAMING)) {
        return "cannot stream (no V4L2_CAP_STREAMING; caps " + hex(c) + ")";
    }
    return {};
}

std::string check_capture_format(const v4l2_format& wanted, const v4l2_format& got) {
    const v4l2_pix_format& w = wanted.fmt.pix;
    const v4l2_pix_format& g = got.fmt.pix;
    if (g.width == w.width && g.height == w.height && g.pixelformat == w.pixelformat && g.field == w.field) {
        if (g.bytesperline < 2 * g.width || g.sizeimage < g.bytesperline * g.height) {
            return "the driver returned bytesperline " + std::to_string(g.bytesperline) + " and sizeimage " +
                   std::to_string(g.sizeimage) + ", too small for " + std::to_string(g.width) + "x" +
                   std::to_string(g.height);
        }
        return {};
    }
    return "asked for " + std::to_string(w.width) + "x" + std::to_string(w.height) + " " + fourcc(w.pixelformat) +
           " field " + v4l2_field_name(w.field) + ", the device offers " + std::to_string(g.width) + "x" +
           std::to_string(g.height) + " " + fourcc(g.pixelformat) + " field " + v4l2_field_name(g.field) +
           " (is its input on the right standard or timings, and does field_order suit it?)";
}

std::vector<VideoNode> list_video_nodes() {
    std::vector<VideoNode> nodes;
    for (int i = 0; i < 64; ++i) {
        const std::string path = "/dev/video" + std::to_string(i);
        const int fd = ::open(path.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC);
        if (fd < 0) {
            continue;
        }
        v4l2_capability c{};
        if (xioctl(fd, VIDIOC_QUERYCAP, &c) == 0) {
            nodes.push_back(
                {path, reinterpret_cast<const char*>(c.card), reinterpret_cast<const char*>(c.driver), node_caps(c)});
        }
        ::close(fd);
    }
    return nodes;
}

std::string find_capture_card(const std::vector<VideoNode>& nodes, const std::string& card) {
    std::string offered;
    for (const VideoNode& n : nodes) {
        if (!(n.caps & V4L2_CAP_VIDEO_CAPTURE)) {
            continue;
        }
        if (n.card == card) {
            return n.path;
        }
        offered += (offered.empty() ? "\"" : ", \"") + n.card + "\" (" + n.path + ")";
    }
    throw MissingDevice("no V4L2 capture card named \"" + card + "\"; " +
                        (offered.empty() ? std::string("there is no video capture node (/dev/video*) at all")
                                         : "the capture cards here are " + offered));
}

int fields_per_buffer(std::uint32_t field) {
    return field == V4L2_FIELD_NONE || single_field(field) ? 1 : 2;
}

FieldRows field_rows(std::uint32_t field, int buffer_height, int k, int first_parity, std::uint32_t buffer_field) {
    switch (field) {
        case V4L2_FIELD_INTERLACED: {
            const int p = k == 0 ? first_parity : 1 - first_parity;
            return {p, 2, p};
        }
        case V4L2_FIELD_INTERLACED_TB:
            return {k, 2, k};
        case V4L2_FIELD_INTERLACED_BT:
            return {1 - k, 2, 1 - k};
        case V4L2_FIELD_SEQ_TB:  // the top field's lines, then the bottom's
            return {k * (buffer_height / 2), 1, k};
        case V4L2_FIELD_SEQ_BT:  // the bottom field's lines first
            return {k * (buffer_height / 2), 1, 1 - k};
        case V4L2_FIELD_ALTERNATE:
        case V4L2_FIELD_TOP:
        case V4L2_FIELD_BOTTOM: {
            const std::uint32_t f = field == V4L2_FIELD_ALTERNATE ? buffer_field : field;
            return {0, 1, f == V4L2_FIELD_BOTTOM ? 1 : 0};
        }
        default:
            return {0, 1, 0};
    }
}

void unpack_422(const std::uint8_t* data, std::size_t stride, int width, int rows, std::uint32_t pixelformat,
                Image422& out) {
    out.create(width, rows);
    // A 2-pixel group is 4 bytes; the luma plane read as pairs takes Y0 and Y1 in one go.
    const cv::Mat src(rows, width / 2, CV_8UC4, const_cast<std::uint8_t*>(data), stride);
    cv::Mat dst[3] = {cv::Mat(rows, width / 2, CV_8UC2, out.y.data, out.y.step), out.cb, out.cr};
    static constexpr int uyvy[] = {1, 0, 3, 1, 0, 2, 2, 3};  // Cb Y0 Cr Y1
    static constexpr int yuyv[] = {0, 0, 2, 1, 1, 2, 3, 3};  // Y0 Cb Y1 Cr
    cv::mixChannels(&src, 1, dst, 3, pixelformat == V4L2_PIX_FMT_YUYV ? yuyv : uyvy, 4);
}

MonoInstant buffer_start_instant(const v4l2_buffer& b, Duration buffer_duration, bool& monotonic) {
    monotonic = (b.flags & V4L2_BUF_FLAG_TIMESTAMP_MASK) == V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC;
    const std::int64_t ns = static_cast<std::int64_t>(b.timestamp.tv_sec) * 1'000'000'000 +
                            static_cast<std::int64_t>(b.timestamp.tv_usec) * 1000;
    const bool end_of_frame = (b.flags & V4L2_BUF_FLAG_TSTAMP_SRC_MASK) == V4L2_BUF_FLAG_TSTAMP_SRC_EOF;
    return MonoInstant{end_of_frame ? ns - buffer_duration.ns : ns};
}

CaptureNumbering::CaptureNumbering(const VideoFormat& format)
    : frames_(format.frame_rate),
      half_frame_(Duration{period_ns(format.frame_rate) / 2}),
      fields_per_frame_(format.fields_per_frame()) {}

std::int64_t CaptureNumbering::index(std::uint32_t sequence, int field_in_frame, MonoInstant first_field,
                                     std::uint64_t& dropped) {
    const std::uint32_t step = sequence - last_sequence_;  // modulo 2^32: a wrap is a step of 1
    // A driver that restarted its count (or jumped absurdly) is placed by the stamp again.
    if (!anchored_ || step > (1u << 20)) {
        base_frame_ = frames_.last_tick_at_or_before((first_field + half_frame_).ns);
        base_sequence_ = sequence;
        anchored_ = true;
    } else if (step > 1) {
        dropped += step - 1;
    }
    last_sequence_ = sequence;
    const std::int64_t frame =
        base_frame_ + static_cast<std::int64_t>(static_cast<std::uint32_t>(sequence - base_sequence_));
    return frame * fields_per_frame_ + field_in_frame;
}

V4l2CaptureInput::V4l2CaptureInput(std::string name, V4l2CaptureSettings settings)
    : name_(std::move(name)), settings_(std::move(settings)) {}

V4l2CaptureInput::~V4l2CaptureInput() {
    stop();
}

void V4l2CaptureInput::start(const VideoFormat& format) {
    if (thread_.joinable()) {
        throw DeviceError(name_ + ": already started");
    }
    if (format.width <= 0 || format.width % 2 != 0 || format.height <= 0) {
        throw DeviceError(name_ + ": format " + format.name + " needs an even, positive width");
    }
    format_ = format;
    numbering_ = std::make_unique<CaptureNumbering>(format_);
    // Every buffer now: the capture thread and take_field never allocate.
    ring_.allocate(format_.width, format_.field_height());
    slate_field(format_, slate_);
    latest_.store(-1);
    lost_.store(true);
    stop_.store(false);
    stop_fd_ = ::eventfd(0, EFD_CLOEXEC | EFD_NONBLOCK);
    if (stop_fd_ < 0) {
        throw DeviceError(name_ + ": eventfd: " + std::strerror(errno));
    }
    try {
        open_device();
    } catch (const MissingDevice& e) {
        log::warning("input \"" + name_ + "\": " + e.what() + "; waiting for it");
        set_state(std::string("waiting: ") + e.what());
    } catch (...) {
        ::close(stop_fd_);
        stop_fd_ = -1;
        throw;
    }
    running_.store(true);
    thread_ = std::thread([this] { run(); });
}

void V4l2CaptureInput::stop() {
    stop_.store(true);
    if (stop_fd_ >= 0) {
        const std::uint64_t one = 1;
        static_cast<void>(::write(stop_fd_, &one, sizeof one));
    }
    if (thread_.joinable()) {
        thread_.join();
    }
    close_device();
    if (stop_fd_ >= 0) {
        ::close(stop_fd_);
        stop_fd_ = -1;
    }
    if (running_.exchange(false)) {
        set_state("stopped");
    }
}

void V4l2CaptureInput::open_device() {
    const std::string path =
        settings_.device.empty() ? find_capture_card(list_video_nodes(), settings_.card) : settings_.device;
    const int fd = ::open(path.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) {
        const int e = errno;
        std::string msg = "cannot open V4L2 capture " + path + ": " + std::strerror(e);
        if (e == ENOENT || e == ENODEV || e == ENXIO) {
            throw MissingDevice(msg);
        }
        throw DeviceError(msg + (e == EACCES ? " (is the daemon in the 'video' group?)" : ""));
    }
    fd_ = fd;
    path_ = path;
    try {
        v4l2_capability caps{};
        if (xioctl(fd_, VIDIOC_QUERYCAP, &caps) < 0) {
            throw DeviceError(path_ + " is not a V4L2 device (VIDIOC_QUERYCAP: " + std::strerror(errno) + ")");
        }
        card_ = reinterpret_cast<const char*>(caps.card);
        const std::string who = "V4L2 capture " + path_ + " (" + card_ + ")";
        if (const std::string why = check_capture_caps(caps); !why.empty()) {
            throw DeviceError(who + " " + why);
        }
        reset_capture_crop(fd_);
        const v4l2_format wanted =
            make_capture_format(format_, settings_.pixelformat, capture_field_code(format_, settings_.field_order));
        v4l2_format got = wanted;
        if (xioctl(fd_, VIDIOC_S_FMT, &got) < 0) {
            const int e = errno;
            throw DeviceError(
                who + (e == EBUSY ? " is busy: another program is capturing from it"
                                  : std::string(" refused the format (VIDIOC_S_FMT: ") + std::strerror(e) + ")"));
        }
        if (const std::string why = check_capture_format(wanted, got); !why.empty()) {
            throw DeviceError(who + ": " + why);
        }
        field_ = got.fmt.pix.field;
        stride_ = got.fmt.pix.bytesperline;
        buffer_height_ = static_cast<int>(got.fmt.pix.height);
        if (const std::string why = compose_whole_buffer(fd_, static_cast<std::uint32_t>(format_.width),
                                                         static_cast<std::uint32_t>(buffer_height_));
            !why.empty()) {
            throw DeviceError(who + ": " + why);
        }
        // A hint only: most capture cards take the rate from the signal.
        v4l2_streamparm parm{};
        parm.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        parm.parm.capture.timeperframe.numerator = static_cast<std::uint32_t>(format_.frame_rate.den);
        parm.parm.capture.timeperframe.denominator = static_cast<std::uint32_t>(format_.frame_rate.num);
        static_cast<void>(xioctl(fd_, VIDIOC_S_PARM, &parm));

        v4l2_requestbuffers req{};
        req.count = kBuffers;
        req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        req.memory = V4L2_MEMORY_MMAP;
        if (xioctl(fd_, VIDIOC_REQBUFS, &req) < 0 || req.count < 2) {
            throw DeviceError(who + " gave no mmap buffers (VIDIOC_REQBUFS: " + std::strerror(errno) + ")");
        }
        const std::size_t need = stride_ * static_cast<std::size_t>(buffer_height_);
        for (std::uint32_t i = 0; i < req.count; ++i) {
            v4l2_buffer b{};
            b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
            b.memory = V4L2_MEMORY_MMAP;
            b.index = i;
            if (xioctl(fd_, VIDIOC_QUERYBUF, &b) < 0) {
                throw DeviceError("VIDIOC_QUERYBUF on " + path_ + " failed: " + std::strerror(errno));
            }
            if (b.length < need) {
                throw DeviceError(who + " offers buffers of " + std::to_string(b.length) + " bytes for frames of " +
                                  std::to_string(need));
            }
            void* p = ::mmap(nullptr, b.length, PROT_READ | PROT_WRITE, MAP_SHARED, fd_, b.m.offset);
            if (p == MAP_FAILED) {
                throw DeviceError("cannot mmap a buffer of " + who + ": " + std::strerror(errno));
            }
            mapped_.push_back({p, b.length});
            if (xioctl(fd_, VIDIOC_QBUF, &b) < 0) {
                throw DeviceError("VIDIOC_QBUF on " + path_ + " failed: " + std::strerror(errno));
            }
        }
        int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        if (xioctl(fd_, VIDIOC_STREAMON, &type) < 0) {
            throw DeviceError(who + " does not start streaming (VIDIOC_STREAMON: " + std::strerror(errno) + ")");
        }
    } catch (...) {
        close_device();
        throw;
    }
    numbering_->reset();
    set_state("capturing from " + path_ + " (" + card_ + "), " + std::to_string(format_.width) + "x" +
              std::to_string(buffer_height_) + " " + fourcc(settings_.pixelformat) + " field " +
              v4l2_field_name(field_) + "; waiting for the first frame");
    log::notice("input \"" + name_ + "\": capturing from " + path_ + " (" + card_ + ") as " + format_.name + " " +
                fourcc(settings_.pixelformat) + " field " + v4l2_field_name(field_));
}

void V4l2CaptureInput::close_device() {
    if (fd_ < 0) {
        return;
    }
    int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
    static_cast<void>(xioctl(fd_, VIDIOC_STREAMOFF, &type));
    for (const Mapping& m : mapped_) {
        ::munmap(m.data, m.length);
    }
    mapped_.clear();
    ::close(fd_);
    fd_ = -1;
}

bool V4l2CaptureInput::wait_stop(Duration d) {
    pollfd p{stop_fd_, POLLIN, 0};
    const int ms = static_cast<int>(std::max<std::int64_t>(1, d.ns / 1'000'000));
    return ::poll(&p, 1, ms) > 0 || stop_.load();
}

void V4l2CaptureInput::set_state(std::string s) {
    const std::lock_guard lock(state_mutex_);
    state_ = std::move(s);
}

void V4l2CaptureInput::set_lost(const std::string& why) {
    if (lost_.load()) {
        return;
    }
    const std::string shown = settings_.on_loss == OnLoss::slate ? "colour bars" : "the last field";
    log::warning("input \"" + name_ + "\": signal lost on " + path_ + ": " + why + "; showing " + shown);
    // State and counter first: whoever sees the flag sees why (only this thread writes them).
    set_state("signal lost on " + path_ + ": " + why + " (showing " + shown + ")");
    losses_.fetch_add(1);
    lost_.store(true);
}

void V4l2CaptureInput::set_live() {
    if (!lost_.load()) {
        return;
    }
    // A signal that comes back may have another phase: place its first frame by its stamp.
    numbering_->reset();
    if (losses_.load() > 0) {
        log::notice("input \"" + name_ + "\": signal back on " + path_);
    }
    set_state("capturing from " + path_ + " (" + card_ + "), " + std::to_string(format_.width) + "x" +
              std::to_string(buffer_height_) + " " + fourcc(settings_.pixelformat) + " field " +
              v4l2_field_name(field_));
    lost_.store(false);
}

std::string V4l2CaptureInput::input_status() {
    int index = 0;
    if (xioctl(fd_, VIDIOC_G_INPUT, &index) < 0) {
        return {};  // a node without inputs reports no status
    }
    v4l2_input in{};
    in.index = static_cast<std::uint32_t>(index);
    if (xioctl(fd_, VIDIOC_ENUMINPUT, &in) < 0) {
        return {};
    }
    if (in.status & V4L2_IN_ST_NO_POWER) {
        return "the input has no power (V4L2_IN_ST_NO_POWER)";
    }
    if (in.status & V4L2_IN_ST_NO_SIGNAL) {
        return "no signal (V4L2_IN_ST_NO_SIGNAL)";
    }
    if (in.status & V4L2_IN_ST_NO_SYNC) {
        return "no sync (V4L2_IN_ST_NO_SYNC)";
    }
    if (in.status & V4L2_IN_ST_NO_H_LOCK) {
        return "no horizontal lock (V4L2_IN_ST_NO_H_LOCK)";
    }
    if (in.capabilities & V4L2_IN_CAP_DV_TIMINGS) {
        v4l2_dv_timings t{};
        if (xioctl(fd_, VIDIOC_QUERY_DV_TIMINGS, &t) < 0) {
            switch (errno) {
                case ENOLINK:
                    return "no signal (VIDIOC_QUERY_DV_TIMINGS: no link)";
                case ENOLCK:
                    return "no lock (VIDIOC_QUERY_DV_TIMINGS)";
                case ERANGE:
                    return "timings out of range (VIDIOC_QUERY_DV_TIMINGS)";
                default:
                    return {};
            }
        }
        if (t.type == V4L2_DV_BT_656_1120 &&
            (static_cast<int>(t.bt.width) != format_.width || static_cast<int>(t.bt.height) != format_.height ||
             (t.bt.interlaced != 0) != format_.interlaced())) {
            return "the signal is now " + std::to_string(t.bt.width) + "x" + std::to_string(t.bt.height) +
                   (t.bt.interlaced ? "i" : "p") + ", not " + format_.name;
        }
    }
    return {};
}

Duration V4l2CaptureInput::buffer_duration() const {
    const int fields = fields_per_buffer(field_);
    return Duration{period_ns(format_.field_rate()) * (fields == 1 && format_.interlaced() ? 1 : fields)};
}

void V4l2CaptureInput::publish(const v4l2_buffer& b) {
    const Duration field_period{period_ns(format_.field_rate())};
    const int fields = fields_per_buffer(field_);
    const Duration duration = buffer_duration();
    bool monotonic = false;
    MonoInstant start = buffer_start_instant(b, duration, monotonic);
    if (!monotonic) {
        // Not on CLOCK_MONOTONIC (or unknown): the dequeue instant is the best there is.
        start = now_monotonic() - duration;
        if (!warned_clock_) {
            warned_clock_ = true;
            log::warning("input \"" + name_ + "\": " + path_ +
                         " does not stamp buffers on CLOCK_MONOTONIC; using the dequeue time");
        }
    }
    const auto* data = static_cast<const std::uint8_t*>(mapped_[b.index].data);
    const int first_parity = format_.field_order == FieldOrder::bottom_first ? 1 : 0;
    set_live();
    for (int k = 0; k < fields; ++k) {
        const FieldRows rows = field_rows(field_, buffer_height_, k, first_parity, b.field);
        const int in_frame = !format_.interlaced() ? 0 : fields == 2 ? k : rows.parity == first_parity ? 0 : 1;
        // One-field buffers: `start` is this field's; the frame began a field earlier for the second.
        const MonoInstant frame_start = fields == 1 ? start - Duration{field_period.ns * in_frame} : start;
        std::uint64_t dropped = 0;
        const std::int64_t index = numbering_->index(b.sequence, in_frame, frame_start, dropped);
        dropped_.fetch_add(dropped, std::memory_order_relaxed);
        VideoField& spare = ring_.spare();
        unpack_422(data + static_cast<std::size_t>(rows.first_row) * stride_,
                   stride_ * static_cast<std::size_t>(rows.row_step), format_.width, format_.field_height(),
                   settings_.pixelformat, spare.image);
        spare.index = index;
        spare.parity = format_.interlaced() ? rows.parity : 0;
        spare.interlaced = format_.interlaced();
        spare.capture = frame_start + Duration{field_period.ns * in_frame};
        ring_.publish(index);
        latest_.store(index);
        captured_.fetch_add(1, std::memory_order_relaxed);
    }
}

void V4l2CaptureInput::run() {
    const std::int64_t field_ns = period_ns(format_.field_rate());
    const Duration loss_after{field_ns * settings_.loss_fields};
    const Duration status_every = Duration::from_ms(200.0);
    const int poll_ms = static_cast<int>(std::max<std::int64_t>(1, 2 * field_ns / 1'000'000));
    Duration backoff = Duration::from_ms(250.0);
    std::uint64_t attempts = fd_ < 0 ? 1 : 0;  // since the device went away (start() tried once, and said so)
    MonoInstant last_buffer = now_monotonic();
    MonoInstant next_status = last_buffer;
    bool no_signal = false;
    // After a loss, buffers that began before the status query that saw the signal back were
    // filled without it (the status is polled, the driver fills ahead): they are not pictures.
    MonoInstant settled_from = last_buffer;
    bool settling = false;  // until a buffer begins after settled_from
    while (!stop_.load()) {
        if (fd_ < 0) {
            try {
                ++attempts;
                reopens_.fetch_add(1);
                open_device();
                log::notice("input \"" + name_ + "\": " + path_ + " is back after " + std::to_string(attempts) +
                            " attempt(s)");
                attempts = 0;
                backoff = Duration::from_ms(250.0);
                last_buffer = now_monotonic();
                no_signal = false;
            } catch (const std::exception& e) {
                if (attempts == 1) {
                    log::warning("input \"" + name_ + "\": " + e.what() + "; retrying");
                }
                set_state(std::string("waiting for the device: ") + e.what() + " (" + std::to_string(attempts) +
                          " attempts)");
                if (wait_stop(backoff)) {
                    break;
                }
                backoff = Duration{std::min<std::int64_t>(2 * backoff.ns, Duration::from_seconds(4.0).ns)};
                continue;
            }
        }
        pollfd p[2] = {{fd_, POLLIN, 0}, {stop_fd_, POLLIN, 0}};
        const int r = ::poll(p, 2, poll_ms);
        if (r < 0 && errno != EINTR) {
            break;
        }
        if (p[1].revents != 0) {
            break;
        }
        int gone = 0;  // errno of a device that went away
        if (p[0].revents & POLLIN) {
            v4l2_buffer b{};
            b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
            b.memory = V4L2_MEMORY_MMAP;
            if (xioctl(fd_, VIDIOC_DQBUF, &b) == 0) {
                // A buffer of noise from a device without a signal is not a picture.
                bool drop = false;
                if (settling) {
                    bool monotonic = false;
                    const MonoInstant began = buffer_start_instant(b, buffer_duration(), monotonic);
                    // Without monotonic stamps there is no telling: the first buffer is dropped.
                    drop = !monotonic || began < settled_from;
                    settling = monotonic && drop;
                }
                if (!(b.flags & V4L2_BUF_FLAG_ERROR) && !no_signal && b.index < mapped_.size()) {
                    last_buffer = now_monotonic();  // a settling buffer is a sign of life too
                    if (!drop) {
                        publish(b);
                    }
                }
                if (xioctl(fd_, VIDIOC_QBUF, &b) < 0) {
                    gone = errno;
                }
            } else if (errno != EAGAIN) {
                gone = errno;
            }
        } else if (p[0].revents & (POLLERR | POLLHUP | POLLNVAL)) {
            gone = ENODEV;
        }
        const MonoInstant now = now_monotonic();
        if (gone == 0 && now >= next_status) {
            next_status = now + status_every;
            const std::string why = input_status();
            if (no_signal && why.empty()) {
                settled_from = now_monotonic();
                settling = true;
            }
            no_signal = !why.empty();
            if (no_signal) {
                set_lost(why);
            }
        }
        if (gone != 0) {
            set_lost(std::string("the device went away (") + std::strerror(gone) + ")");
            close_device();
            continue;
        }
        if (!no_signal && now - last_buffer > loss_after) {
            set_lost("no frame for " + std::to_string(settings_.loss_fields) + " field periods");
        }
    }
}

bool V4l2CaptureInput::take_field(std::int64_t index, VideoField& out) {
    if (ring_.take(index, out)) {
        return true;
    }
    missing_.fetch_add(1, std::memory_order_relaxed);
    if (settings_.on_loss == OnLoss::slate && lost_.load() && !slate_.empty()) {
        slate_.copy_to(out.image);
    }
    return false;
}

VideoInputHealth V4l2CaptureInput::health() const {
    VideoInputHealth h;
    h.fields_captured = captured_.load();
    h.fields_missing = missing_.load();
    h.frames_dropped = dropped_.load();
    h.signal_losses = losses_.load();
    h.reopens = reopens_.load();
    h.signal_lost = lost_.load();
    const std::lock_guard lock(state_mutex_);
    h.state = state_;
    return h;
}

}  // namespace vset::drivers
