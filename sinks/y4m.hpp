// YUV4MPEG2 file sink: what ffmpeg, ffplay, mpv and x264 read without options.
//
// Program: "C422 XCOLORRANGE=LIMITED", planar 4:2:2 as vset carries it. Matte: "Cmono
// XCOLORRANGE=FULL", the matte (0 transparent .. 255 opaque) as one 8-bit plane. Interlaced
// formats are written as woven frames flagged It (top first) or Ib (bottom first).
#pragma once

#include <memory>
#include <string>

#include "core/video_format.hpp"
#include "sinks/frame_sink.hpp"
#include "sinks/sink.hpp"

namespace vset::sinks {

// The stream header line, newline included.
std::string y4m_header(const VideoFormat& format, SinkContent content);

// `path` is a file (created or truncated), a FIFO (see stream_io.hpp) or "-" for stdout.
class Y4mSink final : public FrameSink {
public:
    Y4mSink(SinkOptions options, std::string path);
    Y4mSink(std::string name, std::string path, SinkContent content = SinkContent::program, int queue_frames = 4);
};

}  // namespace vset::sinks
