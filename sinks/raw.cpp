#include "sinks/raw.hpp"

#include <vector>

#include "sinks/stream_io.hpp"

namespace vset::sinks {

namespace {

class RawOutput final : public FrameOutput {
public:
    RawOutput(std::string path, PackedFormat pf, std::string who)
        : path_(std::move(path)), pixel_format_(pf), who_(std::move(who)) {}

    void open(const VideoFormat& format, SinkContent content, int cancel_fd) override {
        content_ = content;
        stride_ = 2 * static_cast<std::size_t>(format.width);
        packed_.assign(stride_ * static_cast<std::size_t>(format.height), 0);  // once, not per frame
        stream_.open(path_, {}, cancel_fd, who_);
    }
    WriteOutcome write(const Frame& frame) override {
        // Packing here, on the writer thread, keeps the field loop's share to a plain copy.
        if (content_ == SinkContent::matte) {
            pack_key(frame.matte, pixel_format_, packed_.data(), stride_);
        } else {
            pack_422(frame.picture, pixel_format_, packed_.data(), stride_);
        }
        const iovec part{packed_.data(), packed_.size()};
        return stream_.write(std::span(&part, 1));
    }
    void close() override { stream_.close(); }
    std::string state() const override { return stream_.state(); }

private:
    std::string path_;
    PackedFormat pixel_format_;
    std::string who_;
    SinkContent content_ = SinkContent::program;
    std::size_t stride_ = 0;
    std::vector<std::uint8_t> packed_;
    PathStream stream_;
};

}  // namespace

RawSink::RawSink(SinkOptions options, std::string path, PackedFormat pixel_format)
    : FrameSink(options, std::make_unique<RawOutput>(std::move(path), pixel_format, "sink '" + options.name + "'")) {}

RawSink::RawSink(std::string name, std::string path, PackedFormat pixel_format, SinkContent content, int queue_frames)
    : RawSink(SinkOptions{std::move(name), content, queue_frames}, std::move(path), pixel_format) {}

}  // namespace vset::sinks
