// V4L2 video output sink (v4l2loopback, vivid, output cards): one frame per mmap buffer where
// the driver streams, else one write() per frame.
//
// Set-up, in the order drivers expect: open, VIDIOC_QUERYCAP (video output + streaming or
// read/write I/O), VIDIOC_S_FMT (size, YUYV/UYVY, field, colorimetry, limited range), check what
// the driver kept, VIDIOC_S_PARM (timeperframe = 1 / frame rate), then VIDIOC_REQBUFS and mmap of
// a few buffers (streaming). Each queued buffer carries the frame's capture instant as its
// timestamp. The structs are built by pure functions so they are tested without a kernel; the
// kernel tier (tests/kernel) drives vivid.
#pragma once

#include <linux/videodev2.h>

#include <cstdint>
#include <memory>
#include <string>

#include "core/video_format.hpp"
#include "drivers/v4l2_common.hpp"
#include "sinks/frame_sink.hpp"
#include "sinks/packing.hpp"
#include "sinks/sink.hpp"

namespace vset::sinks {

// "auto": interlaced formats go out as woven frames flagged V4L2_FIELD_INTERLACED_TB/_BT.
// "progressive": every frame is flagged V4L2_FIELD_NONE (v4l2loopback takes nothing else).
enum class V4l2FieldMode : std::uint8_t { automatic, progressive };

std::uint32_t v4l2_pixelformat(PackedFormat f);
std::uint32_t v4l2_field_code(const VideoFormat& format, V4l2FieldMode mode);
v4l2_format make_output_format(const VideoFormat& format, PackedFormat pixel_format, V4l2FieldMode mode);
v4l2_streamparm make_output_parm(const VideoFormat& format);
// Empty when the device can take frames on a video output queue (streaming or write()); else why not.
std::string check_output_caps(const v4l2_capability& caps);
// Empty when the driver kept size, pixel format and field; else what it changed.
std::string check_output_format(const v4l2_format& wanted, const v4l2_format& got);
using drivers::v4l2_field_name;  // "NONE", "INTERLACED_TB", ... (shared with the capture input)

class V4l2OutputSink final : public FrameSink {
public:
    V4l2OutputSink(SinkOptions options, std::string device, PackedFormat pixel_format = PackedFormat::yuyv,
                   V4l2FieldMode field_mode = V4l2FieldMode::automatic);
};

}  // namespace vset::sinks
