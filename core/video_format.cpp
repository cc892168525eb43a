#include "core/video_format.hpp"

namespace vset {

namespace {

VideoFormat fmt(const char* name, int w, int h, std::int64_t num, std::int64_t den, Scan scan, FieldOrder order,
                Matrix m, Rational par = Rational{1, 1}) {
    return VideoFormat{name, w, h, Rational::make(num, den), scan, order, m, par};
}

}  // namespace

const std::vector<VideoFormat>& known_formats() {
    using enum Scan;
    using enum FieldOrder;
    static const std::vector<VideoFormat> table = {
        fmt("1080i59.94", 1920, 1080, 30000, 1001, interlaced, top_first, Matrix::bt709),
        fmt("1080i50", 1920, 1080, 25, 1, interlaced, top_first, Matrix::bt709),
        fmt("1080p59.94", 1920, 1080, 60000, 1001, progressive, none, Matrix::bt709),
        fmt("1080p50", 1920, 1080, 50, 1, progressive, none, Matrix::bt709),
        fmt("1080p29.97", 1920, 1080, 30000, 1001, progressive, none, Matrix::bt709),
        fmt("1080p25", 1920, 1080, 25, 1, progressive, none, Matrix::bt709),
        fmt("1080p23.98", 1920, 1080, 24000, 1001, progressive, none, Matrix::bt709),
        fmt("720p59.94", 1280, 720, 60000, 1001, progressive, none, Matrix::bt709),
        fmt("720p50", 1280, 720, 50, 1, progressive, none, Matrix::bt709),
        // NTSC: 720x486, bottom field first, BT.601, 10:11 pixels.
        fmt("486i59.94", 720, 486, 30000, 1001, interlaced, bottom_first, Matrix::bt601, Rational{10, 11}),
        fmt("576i50", 720, 576, 25, 1, interlaced, top_first, Matrix::bt601, Rational{12, 11}),
        fmt("2160p59.94", 3840, 2160, 60000, 1001, progressive, none, Matrix::bt709),
        fmt("2160p50", 3840, 2160, 50, 1, progressive, none, Matrix::bt709),
    };
    return table;
}

std::optional<VideoFormat> find_format(const std::string& name) {
    for (const auto& f : known_formats()) {
        if (f.name == name) {
            return f;
        }
    }
    return std::nullopt;
}

std::string known_format_names() {
    std::string out;
    for (const auto& f : known_formats()) {
        out += (out.empty() ? "" : ", ") + f.name;
    }
    return out;
}

}  // namespace vset
