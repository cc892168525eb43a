#include "sinks/y4m.hpp"

#include <array>

#include "sinks/stream_io.hpp"

namespace vset::sinks {

namespace {

constexpr char kFrameTag[] = "FRAME\n";

iovec plane(const cv::Mat& m) {
    // Pool buffers come from Mat::create, so every plane is one continuous block.
    return {const_cast<unsigned char*>(m.ptr()), m.total() * m.elemSize()};
}

class Y4mOutput final : public FrameOutput {
public:
    explicit Y4mOutput(std::string path, std::string who) : path_(std::move(path)), who_(std::move(who)) {}

    void open(const VideoFormat& format, SinkContent content, int cancel_fd) override {
        content_ = content;
        stream_.open(path_, y4m_header(format, content), cancel_fd, who_);
    }
    void begin() override { stream_.begin(); }
    WriteOutcome write(const Frame& frame) override {
        const iovec tag{const_cast<char*>(kFrameTag), sizeof kFrameTag - 1};
        if (content_ == SinkContent::matte) {
            const std::array<iovec, 2> parts{tag, plane(frame.matte)};
            return stream_.write(parts);
        }
        const std::array<iovec, 4> parts{tag, plane(frame.picture.y), plane(frame.picture.cb), plane(frame.picture.cr)};
        return stream_.write(parts);
    }
    void close() override { stream_.close(); }
    std::string state() const override { return stream_.state(); }

private:
    std::string path_;
    std::string who_;
    SinkContent content_ = SinkContent::program;
    PathStream stream_;
};

}  // namespace

std::string y4m_header(const VideoFormat& format, SinkContent content) {
    char scan = 'p';
    if (format.interlaced()) {
        scan = format.field_order == FieldOrder::bottom_first ? 'b' : 't';
    }
    std::string h = "YUV4MPEG2 W" + std::to_string(format.width) + " H" + std::to_string(format.height) + " F" +
                    std::to_string(format.frame_rate.num) + ":" + std::to_string(format.frame_rate.den) + " I" + scan +
                    " A" + std::to_string(format.pixel_aspect.num) + ":" + std::to_string(format.pixel_aspect.den);
    h += content == SinkContent::matte ? " Cmono XCOLORRANGE=FULL\n" : " C422 XCOLORRANGE=LIMITED\n";
    return h;
}

Y4mSink::Y4mSink(SinkOptions options, std::string path)
    : FrameSink(options, std::make_unique<Y4mOutput>(std::move(path), "sink '" + options.name + "'")) {}

Y4mSink::Y4mSink(std::string name, std::string path, SinkContent content, int queue_frames)
    : Y4mSink(SinkOptions{std::move(name), content, queue_frames}, std::move(path)) {}

}  // namespace vset::sinks
