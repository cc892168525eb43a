// make_sink: one [[sink]] table to a sink. Every setting is checked here, before anything opens.
#include <string>

#include "config/reader.hpp"
#include "sinks/raw.hpp"
#include "sinks/sink.hpp"
#include "sinks/v4l2_output.hpp"
#include "sinks/y4m.hpp"

namespace vset::sinks {

namespace {

std::string require_path(config::Table& t, std::string_view key) {
    std::string p = t.require_string(key);
    if (p.empty()) {
        t.fail(key, "must not be empty (a file, a FIFO, or \"-\" for stdout)");
    }
    return p;
}

PackedFormat packed(const std::string& s) {
    return s == "uyvy" ? PackedFormat::uyvy : s == "nv12" ? PackedFormat::nv12 : PackedFormat::yuyv;
}

V4l2FieldMode field_mode(const std::string& s) {
    if (s == "progressive") {
        return V4l2FieldMode::progressive;
    }
    if (s == "interlaced") {
        return V4l2FieldMode::interlaced;
    }
    if (s == "sequential") {
        return V4l2FieldMode::sequential;
    }
    return s == "alternate" ? V4l2FieldMode::alternate : V4l2FieldMode::automatic;
}

}  // namespace

std::unique_ptr<Sink> make_sink(config::Table& settings) {
    const std::string type = settings.require_choice("type", {"y4m", "raw", "v4l2"});
    SinkOptions options;
    options.name = settings.string("name", type);
    if (options.name.empty()) {
        settings.fail("name", "must not be empty");
    }
    options.content = settings.choice("content", "program", {"program", "matte"}) == "matte" ? SinkContent::matte
                                                                                             : SinkContent::program;
    options.queue_frames = static_cast<int>(settings.integer("queue_frames", 4, 2, 64));

    std::unique_ptr<Sink> sink;
    if (type == "y4m") {
        std::string path = require_path(settings, "path");
        settings.finish();
        sink = std::make_unique<Y4mSink>(std::move(options), std::move(path));
    } else if (type == "raw") {
        std::string path = require_path(settings, "path");
        const PackedFormat pf = packed(settings.choice("pixel_format", "uyvy", {"uyvy", "yuyv"}));
        settings.finish();
        sink = std::make_unique<RawSink>(std::move(options), std::move(path), pf);
    } else {
        V4l2Settings v;
        v.device = settings.require_string("device");
        if (v.device.empty()) {
            settings.fail("device", "must not be empty (e.g. \"/dev/video9\")");
        }
        v.pixel_format = packed(settings.choice("pixel_format", "yuyv", {"yuyv", "uyvy", "nv12"}));
        v.field = field_mode(
            settings.choice("field", "auto", {"auto", "progressive", "interlaced", "sequential", "alternate"}));
        const std::string io = settings.choice("io", "auto", {"auto", "mmap", "write"});
        v.io = io == "mmap" ? V4l2Io::mmap : io == "write" ? V4l2Io::write : V4l2Io::automatic;
        v.set_signal = settings.choice("signal", "auto", {"auto", "keep"}) == "auto";
        v.connector = settings.string("connector", "");
        const std::string fill = settings.choice("fill", "repeat", {"repeat", "slate", "none"});
        options.fill = fill == "repeat" ? IdleFill::repeat : fill == "slate" ? IdleFill::slate : IdleFill::none;
        if (v.field == V4l2FieldMode::alternate && v.io == V4l2Io::write) {
            settings.fail("field",
                          "\"alternate\" needs mmap streaming (a write() carries no field flag), and io = "
                          "\"write\"");
        }
        if (v.field == V4l2FieldMode::sequential && v.pixel_format == PackedFormat::nv12) {
            settings.fail("field",
                          "\"sequential\" has no NV12 layout (pixel_format = \"nv12\"): use \"interlaced\" "
                          "or \"alternate\"");
        }
        settings.finish();
        sink = std::make_unique<V4l2OutputSink>(std::move(options), std::move(v));
    }
    return sink;
}

}  // namespace vset::sinks
