// V4L2 video output sink (v4l2loopback, vivid, output cards): mmap streaming where the driver
// streams, else one write() per frame (or as configured, `io`).
//
// Set-up, in the order drivers expect: open, VIDIOC_QUERYCAP (video output + the I/O method),
// optionally VIDIOC_S_OUTPUT (`connector`), the signal on the current output (`signal`):
// VIDIOC_S_DV_TIMINGS with the enumerated timings that match the format (V4L2_OUT_CAP_DV_TIMINGS,
// HDMI/SDI hardware) or VIDIOC_S_STD (V4L2_OUT_CAP_STD, analogue), VIDIOC_ENUM_FMT (the pixel
// format must be offered), VIDIOC_S_FMT (size, YUYV/UYVY/NV12, field, colorimetry, limited
// range), check what the driver kept, VIDIOC_S_PARM (timeperframe = 1 / frame rate), then
// VIDIOC_REQBUFS and mmap of a few buffers (streaming). Each queued buffer carries its field's
// instant on the field clock as its timestamp. A full device queue (VIDIOC_DQBUF on the
// non-blocking fd says EAGAIN) drops the frame and counts it; nothing waits for the driver.
// Field layouts: woven frames (INTERLACED_TB/_BT), one field after the other in each buffer
// (SEQ_TB/_BT), or one field per buffer flagged TOP/BOTTOM (ALTERNATE, two buffers a frame).
// The structs are built by pure functions so they are tested without a kernel; the kernel tier
// (tests/kernel) drives vivid and v4l2loopback.
#pragma once

#include <linux/videodev2.h>

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "core/video_format.hpp"
#include "drivers/v4l2_common.hpp"
#include "sinks/frame_sink.hpp"
#include "sinks/packing.hpp"
#include "sinks/sink.hpp"

namespace vset::sinks {

// "auto": interlaced formats as INTERLACED_TB/_BT (by the format's field order), progressive
// ones as NONE. "progressive": every frame (woven if interlaced) flagged NONE. "interlaced",
// "sequential" (SEQ_TB/_BT) and "alternate" (ALTERNATE) need an interlaced format.
enum class V4l2FieldMode : std::uint8_t { automatic, progressive, interlaced, sequential, alternate };
// "auto": mmap streaming where the driver has it, else write().
enum class V4l2Io : std::uint8_t { automatic, mmap, write };

struct V4l2Settings {
    std::string device;
    PackedFormat pixel_format = PackedFormat::yuyv;
    V4l2FieldMode field = V4l2FieldMode::automatic;
    V4l2Io io = V4l2Io::automatic;
    bool set_signal = true;  // S_DV_TIMINGS / S_STD on outputs that have them
    std::string connector;   // "": the current output; else the output whose name starts with it
};

std::uint32_t v4l2_pixelformat(PackedFormat f);
std::uint32_t v4l2_field_code(const VideoFormat& format, V4l2FieldMode mode);
// Empty when `mode` and `pixel_format` can carry `format`; else why not.
std::string check_field_mode(const VideoFormat& format, V4l2FieldMode mode, PackedFormat pixel_format);
v4l2_format make_output_format(const VideoFormat& format, PackedFormat pixel_format, V4l2FieldMode mode);
v4l2_streamparm make_output_parm(const VideoFormat& format);
// Empty when the device can take frames on a video output queue (streaming or write()); else why not.
std::string check_output_caps(const v4l2_capability& caps);
// Empty when `caps` allow `io`; else why not.
std::string check_io(const v4l2_capability& caps, V4l2Io io);
// Empty when `offered` (VIDIOC_ENUM_FMT's pixel formats) has the format, or lists nothing
// (drivers without ENUM_FMT: S_FMT's answer decides); else which it offers.
std::string check_pixel_format_offered(const std::vector<std::uint32_t>& offered, PackedFormat pixel_format);
// Empty when the driver kept size, pixel format and field; else what it changed.
std::string check_output_format(const v4l2_format& wanted, const v4l2_format& got);
using drivers::v4l2_field_name;  // "NONE", "INTERLACED_TB", ... (shared with the capture input)

// Frames per second of DV timings, from the pixel clock and the total (blanking included) raster.
double dv_frame_rate(const v4l2_bt_timings& bt);
// The timings among `offered` (VIDIOC_ENUM_DV_TIMINGS) for `format`: same active width, height
// and scan, and a frame rate within 0.01 % of the format's, directly or (V4L2_DV_FL_CAN_REDUCE_FPS)
// by 1000/1001, in which case V4L2_DV_FL_REDUCED_FPS is set. CEA-861 timings are preferred.
// nullopt (and `why` says what was offered) when none match.
std::optional<v4l2_dv_timings> match_dv_timings(const VideoFormat& format, const std::vector<v4l2_dv_timings>& offered,
                                                std::string& why);
// The analogue standard of an SD format: V4L2_STD_PAL (576i50), V4L2_STD_NTSC_M (480i/486i59.94), else 0.
v4l2_std_id sd_standard(const VideoFormat& format);

class V4l2OutputSink final : public FrameSink {
public:
    V4l2OutputSink(SinkOptions options, V4l2Settings settings);
};

}  // namespace vset::sinks
