// Video out: every sink is a consumer called once per field, in field order (CasparCG-style).
#pragma once

#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>

#include <opencv2/core.hpp>

#include "core/image.hpp"
#include "core/video_format.hpp"

namespace vset::config {
class Table;
}

namespace vset::sinks {

// A sink that cannot be opened or written: the message names the path or device.
struct SinkError : std::runtime_error {
    using std::runtime_error::runtime_error;
};

// What a sink writes: the program composite or the key (matte) signal.
enum class SinkContent : std::uint8_t { program, matte };

struct SinkHealth {
    std::uint64_t frames_written = 0;
    std::uint64_t frames_dropped = 0;       // the writer could not keep up; counted and logged, never silent
    std::uint64_t frames_field_filled = 0;  // written with one field missing, its lines repeated from the other
    std::uint64_t fields_missing = 0;       // field indices that never arrived (gaps in the index)
    std::uint64_t fields_rejected = 0;      // out of order, repeated or of the wrong size; not written
    std::uint64_t frames_discarded = 0;     // complete, but nobody to write to (no FIFO reader) or write failed
    std::uint64_t reader_lost = 0;          // a pipe/FIFO reader went away mid-stream (EPIPE)
    std::uint64_t write_errors = 0;         // failed writes other than a vanished reader
    std::uint64_t frames_filled = 0;        // slate or repeated frames written to keep the cadence
    std::string state;
};

class Sink {
public:
    virtual ~Sink() = default;
    virtual const std::string& name() const = 0;
    virtual SinkContent content() const = 0;
    // Opens the file or device for `format`; throws SinkError naming it.
    virtual void open(const VideoFormat& format) = 0;
    // Called once per field, in order. `field` is the composite (program) field; `matte` is the
    // key signal of the same field (CV_8UC1, 0 = transparent, 255 = opaque). Must not block the
    // field loop: slow I/O belongs on the sink's own thread.
    virtual void consume(const VideoField& field, const cv::Mat& matte) = 0;
    // Flushes what is queued and closes; idempotent.
    virtual void close() = 0;
    virtual SinkHealth health() const = 0;
};

// Builds a sink from its [[sink]] config table (`type = "y4m" | "raw" | "v4l2"`); throws
// config::ConfigError on bad settings, before anything is opened.
std::unique_ptr<Sink> make_sink(config::Table& settings);

}  // namespace vset::sinks
