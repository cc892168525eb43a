// Raw packed 4:2:2 sink: one UYVY or YUYV frame after another, no header, to a file, a FIFO
// (see stream_io.hpp for how a missing or vanishing reader is handled) or "-" for stdout.
// A matte sink sends the matte as a key signal (pack_key: luma 16..235, chroma 128).
// Read it with e.g. `ffmpeg -f rawvideo -pix_fmt uyvy422 -s 1920x1080 -r 30000/1001 -i fifo`.
#pragma once

#include <memory>
#include <string>

#include "sinks/frame_sink.hpp"
#include "sinks/packing.hpp"
#include "sinks/sink.hpp"

namespace vset::sinks {

class RawSink final : public FrameSink {
public:
    RawSink(SinkOptions options, std::string path, PackedFormat pixel_format = PackedFormat::uyvy);
    RawSink(std::string name, std::string path, PackedFormat pixel_format = PackedFormat::uyvy,
            SinkContent content = SinkContent::program, int queue_frames = 4);
};

}  // namespace vset::sinks
