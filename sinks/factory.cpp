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
    return s == "uyvy" ? PackedFormat::uyvy : PackedFormat::yuyv;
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
        std::string device = settings.require_string("device");
        if (device.empty()) {
            settings.fail("device", "must not be empty (e.g. \"/dev/video9\")");
        }
        const PackedFormat pf = packed(settings.choice("pixel_format", "yuyv", {"yuyv", "uyvy"}));
        const V4l2FieldMode mode = settings.choice("field", "auto", {"auto", "progressive"}) == "progressive"
                                       ? V4l2FieldMode::progressive
                                       : V4l2FieldMode::automatic;
        settings.finish();
        sink = std::make_unique<V4l2OutputSink>(std::move(options), std::move(device), pf, mode);
    }
    return sink;
}

}  // namespace vset::sinks
