// Live video from a V4L2 capture device (capture cards, vivid): `[input] type = "v4l2"`.
//
// Set-up, in the order drivers expect: open (by path, or by card name among the capture nodes
// /dev/video*), VIDIOC_QUERYCAP (video capture + streaming), VIDIOC_S_FMT (the daemon's raster,
// UYVY or YUYV, the field order), and a refusal naming the device and what it offered when the
// driver changes any of them; the default crop and a compose target covering the whole buffer
// where the driver has them (VIDIOC_S_SELECTION); VIDIOC_S_PARM (a hint; many cards take the rate from the signal),
// then VIDIOC_REQBUFS / QUERYBUF / mmap / QBUF and STREAMON.
//
// A capture thread polls the device (never the field loop), dequeues each buffer, splits it into
// fields by its field order (woven INTERLACED_*, sequential SEQ_*, one field per buffer
// ALTERNATE, or a progressive frame NONE), unpacks each to planar 4:2:2 into a small ring and
// queues the buffer again; take_field() copies from the ring (drivers/field_ring.hpp, which the
// simulated camera uses too). Each field's capture instant is the kernel's buffer timestamp
// (CLOCK_MONOTONIC where the driver says V4L2_BUF_FLAG_TIMESTAMP_MONOTONIC; with an end-of-frame
// stamp, minus the buffer's duration) plus a field period for the second field of a frame. Fields
// are numbered like the simulated camera's: the first frame after a (re)start is the one of the
// field clock (TickClock of the frame rate on CLOCK_MONOTONIC) nearest to its stamp, and from
// there the driver's sequence numbers count on, so a gap is counted as dropped frames and the
// genlock (`reference = "video"`) sees the camera's own numbering.
//
// Signal loss: no buffer for loss_fields field periods, the input's status saying
// V4L2_IN_ST_NO_SIGNAL / NO_SYNC / NO_H_LOCK (VIDIOC_ENUMINPUT, read a few times a second), or
// the device gone (ENODEV, EIO, POLLERR). Health says so; take_field() then returns false (the
// loop keeps the last field) or, with on_loss = slate, fills the 75 % colour bars. A device that
// went away is reopened from the capture thread with a backoff of 0.25 s doubling to 4 s, each
// attempt counted and the first of a run logged.
#pragma once

#include <linux/videodev2.h>

#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "core/image.hpp"
#include "core/time.hpp"
#include "core/video_format.hpp"
#include "drivers/field_ring.hpp"
#include "drivers/video_input.hpp"

namespace vset::config {
class Table;
}

namespace vset::drivers {

// The field order asked of the device. automatic: NONE for progressive formats, INTERLACED_TB or
// _BT (the format's own order) for interlaced ones.
enum class CaptureFieldOrder : std::uint8_t {
    automatic,
    none,
    interlaced,  // woven, top first for 50 Hz, bottom first for 59.94 Hz standards (V4L2's rule)
    interlaced_tb,
    interlaced_bt,
    seq_tb,
    seq_bt,
    alternate,
};
enum class OnLoss : std::uint8_t { last, slate };

struct V4l2CaptureSettings {
    std::string device;  // a node path ("/dev/video0"), or
    std::string card;    // a card name as VIDIOC_QUERYCAP reports it ("vivid", "DeckLink ...")
    std::uint32_t pixelformat = V4L2_PIX_FMT_UYVY;
    CaptureFieldOrder field_order = CaptureFieldOrder::automatic;
    OnLoss on_loss = OnLoss::last;
    int loss_fields = 10;  // no buffer for this many field periods: signal lost
};

// Reads [input] keys device / card (exactly one), pixel_format, field_order, on_loss,
// loss_fields; the caller finishes the table. Checks the field order against `format`.
V4l2CaptureSettings v4l2_capture_settings_from(config::Table& t, const VideoFormat& format);

std::uint32_t capture_pixelformat(const std::string& name);  // "UYVY", "YUYV"; 0 for others
// The V4L2 field code to ask for.
std::uint32_t capture_field_code(const VideoFormat& format, CaptureFieldOrder order);
// Empty when the order suits the format (progressive: NONE; interlaced: any interlaced order
// whose first field is the format's); else why not.
std::string field_order_mismatch(const VideoFormat& format, CaptureFieldOrder order);
v4l2_format make_capture_format(const VideoFormat& format, std::uint32_t pixelformat, std::uint32_t field);
// Empty when the node can stream video capture; else why not.
std::string check_capture_caps(const v4l2_capability& caps);
// Empty when the driver kept size, pixel format and field; else what it offered instead.
std::string check_capture_format(const v4l2_format& wanted, const v4l2_format& got);

// A V4L2 node as VIDIOC_QUERYCAP describes it.
struct VideoNode {
    std::string path;
    std::string card;
    std::string driver;
    std::uint32_t caps = 0;  // device_caps where reported
};
std::vector<VideoNode> list_video_nodes();  // /dev/video0..63 that answer VIDIOC_QUERYCAP
// The first capture-capable node whose card is `card`; throws DeviceError naming the card and
// the capture cards there are (or that there are none).
std::string find_capture_card(const std::vector<VideoNode>& nodes, const std::string& card);

// Where field k (0: the first in time) of a buffer lies: its rows start at `first_row` and are
// `row_step` apart; `parity` 0 top, 1 bottom. For ALTERNATE the buffer holds one field, whose
// parity the buffer's own field (TOP / BOTTOM) gives. first_parity: the format's first field.
struct FieldRows {
    int first_row = 0;
    int row_step = 1;
    int parity = 0;
};
int fields_per_buffer(std::uint32_t field);
FieldRows field_rows(std::uint32_t field, int buffer_height, int k, int first_parity, std::uint32_t buffer_field);
// Unpacks `rows` packed rows (UYVY or YUYV, `width` pixels, `stride` bytes apart) into `out`.
void unpack_422(const std::uint8_t* data, std::size_t stride, int width, int rows, std::uint32_t pixelformat,
                Image422& out);

// The capture instant of a buffer's first field from its timestamp and flags (end-of-frame
// stamps moved back by `buffer_duration`). `monotonic` says whether the stamp is on
// CLOCK_MONOTONIC; when it is not, the caller stamps the buffer itself.
MonoInstant buffer_start_instant(const v4l2_buffer& b, Duration buffer_duration, bool& monotonic);

// Field numbering from the driver's frame sequence (see the header comment).
class CaptureNumbering {
public:
    CaptureNumbering(const VideoFormat& format);
    // Forget the anchor: the next frame is placed by its stamp again.
    void reset() { anchored_ = false; }
    // The index of field `field_in_frame` (0 first, 1 second) of the frame with driver sequence
    // `sequence`, whose first field was captured at `first_field`. Adds sequence gaps to `dropped`.
    std::int64_t index(std::uint32_t sequence, int field_in_frame, MonoInstant first_field, std::uint64_t& dropped);

private:
    TickClock frames_;
    Duration half_frame_;
    int fields_per_frame_;
    bool anchored_ = false;
    std::uint32_t base_sequence_ = 0;
    std::uint32_t last_sequence_ = 0;
    std::int64_t base_frame_ = 0;
};

class V4l2CaptureInput final : public VideoInput {
public:
    static constexpr int kRing = 8;     // fields
    static constexpr int kBuffers = 4;  // driver buffers

    V4l2CaptureInput(std::string name, V4l2CaptureSettings settings);
    ~V4l2CaptureInput() override;
    V4l2CaptureInput(const V4l2CaptureInput&) = delete;
    V4l2CaptureInput& operator=(const V4l2CaptureInput&) = delete;

    const std::string& name() const override { return name_; }
    // Opens and configures the device and starts the capture thread. Throws DeviceError naming the
    // device when it is not a capture device or refuses the format. A device that is not there
    // (yet) is not an error: the thread keeps trying, and health says so.
    void start(const VideoFormat& format) override;
    void stop() override;
    bool take_field(std::int64_t index, VideoField& out) override;
    // -1 while the signal is lost: the ring's old fields are not the live picture (a genlocked
    // loop must not take them for new stamps, nor show them over the slate).
    std::int64_t latest_index() const override { return lost_.load() ? -1 : latest_.load(); }
    VideoInputHealth health() const override;
    const V4l2CaptureSettings& settings() const { return settings_; }

private:
    struct Mapping {
        void* data = nullptr;
        std::size_t length = 0;
    };
    // Opens, configures and starts streaming; throws DeviceError.
    void open_device();
    void close_device();
    // Makes the picture cover the whole buffer (VIDIOC_S_SELECTION compose); else why not.
    void run();
    // One dequeued buffer into the ring.
    void publish(const v4l2_buffer& b);
    // How long one buffer's fields last.
    Duration buffer_duration() const;
    // Polls the input's status; returns why there is no signal, or "".
    std::string input_status();
    void set_lost(const std::string& why);
    void set_live();
    void set_state(std::string s);
    bool wait_stop(Duration d);

    std::string name_;
    V4l2CaptureSettings settings_;
    VideoFormat format_;
    std::string path_;  // the node in use
    std::string card_;
    int fd_ = -1;
    int stop_fd_ = -1;  // eventfd: stop() wakes the thread
    std::uint32_t field_ = V4L2_FIELD_NONE;
    std::size_t stride_ = 0;
    int buffer_height_ = 0;
    std::vector<Mapping> mapped_;
    std::unique_ptr<CaptureNumbering> numbering_;
    FieldRing ring_{kRing};
    Image422 slate_;
    std::thread thread_;
    std::atomic<bool> stop_{false};
    std::atomic<bool> running_{false};
    std::atomic<bool> lost_{true};
    std::atomic<std::uint64_t> captured_{0}, missing_{0}, dropped_{0}, losses_{0}, reopens_{0};
    std::atomic<std::int64_t> latest_{-1};
    bool warned_clock_ = false;
    mutable std::mutex state_mutex_;
    std::string state_ = "stopped";
};

}  // namespace vset::drivers
