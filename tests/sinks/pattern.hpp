// Known test content: every plane of every field of every frame differs, so a field woven into
// the wrong lines, a frame out of order or a swapped chroma byte changes the bytes.
#pragma once

#include <cstdint>
#include <cstdlib>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "core/image.hpp"
#include "core/video_format.hpp"
#include "sinks/packing.hpp"

namespace vset::sinks::test {

inline std::uint8_t y_at(std::int64_t frame, int parity, int row, int col) {
    return static_cast<std::uint8_t>(16 + (frame * 29 + parity * 71 + row * 7 + col * 3) % 220);
}
inline std::uint8_t cb_at(std::int64_t frame, int parity, int row, int col) {
    return static_cast<std::uint8_t>(16 + (frame * 13 + parity * 37 + row * 5 + col * 11) % 225);
}
inline std::uint8_t cr_at(std::int64_t frame, int parity, int row, int col) {
    return static_cast<std::uint8_t>(16 + (frame * 17 + parity * 43 + row * 3 + col * 7) % 225);
}
inline std::uint8_t matte_at(std::int64_t frame, int parity, int row, int col) {
    return static_cast<std::uint8_t>((frame * 31 + parity * 97 + row * 5 + col) % 256);
}

inline std::int64_t frame_of(const VideoFormat& f, std::int64_t index) {
    return index / f.fields_per_frame();
}

// Field `index` of the stream, as the field loop hands it over.
inline VideoField make_field(const VideoFormat& f, std::int64_t index) {
    VideoField v;
    v.index = index;
    v.parity = f.parity_of_field(index);
    v.interlaced = f.interlaced();
    v.image.create(f.width, f.field_height());
    const std::int64_t fr = frame_of(f, index);
    for (int r = 0; r < f.field_height(); ++r) {
        for (int c = 0; c < f.width; ++c) {
            v.image.y.at<std::uint8_t>(r, c) = y_at(fr, v.parity, r, c);
        }
        for (int c = 0; c < f.width / 2; ++c) {
            v.image.cb.at<std::uint8_t>(r, c) = cb_at(fr, v.parity, r, c);
            v.image.cr.at<std::uint8_t>(r, c) = cr_at(fr, v.parity, r, c);
        }
    }
    return v;
}

inline cv::Mat make_matte(const VideoFormat& f, std::int64_t index) {
    cv::Mat m(f.field_height(), f.width, CV_8UC1);
    const std::int64_t fr = frame_of(f, index);
    const int parity = f.parity_of_field(index);
    for (int r = 0; r < m.rows; ++r) {
        for (int c = 0; c < m.cols; ++c) {
            m.at<std::uint8_t>(r, c) = matte_at(fr, parity, r, c);
        }
    }
    return m;
}

// The frame a correct sink writes for frame `frame`. `missing_parity` (0 top, 1 bottom, -1 none)
// is a field that never arrived: its lines repeat the line of the other field in the same pair.
struct Expected {
    Image422 picture;
    cv::Mat matte;
};

inline Expected expected_frame(const VideoFormat& f, std::int64_t frame, int missing_parity = -1) {
    Expected e;
    e.picture.create(f.width, f.height);
    e.matte.create(f.height, f.width, CV_8UC1);
    for (int fr = 0; fr < f.height; ++fr) {
        int parity = f.interlaced() ? fr % 2 : 0;
        int row = f.interlaced() ? fr / 2 : fr;
        if (parity == missing_parity) {
            parity = 1 - parity;  // the line of the field that did arrive, same field row
        }
        for (int c = 0; c < f.width; ++c) {
            e.picture.y.at<std::uint8_t>(fr, c) = y_at(frame, parity, row, c);
            e.matte.at<std::uint8_t>(fr, c) = matte_at(frame, parity, row, c);
        }
        for (int c = 0; c < f.width / 2; ++c) {
            e.picture.cb.at<std::uint8_t>(fr, c) = cb_at(frame, parity, row, c);
            e.picture.cr.at<std::uint8_t>(fr, c) = cr_at(frame, parity, row, c);
        }
    }
    return e;
}

inline void append_plane(std::vector<std::uint8_t>& out, const cv::Mat& m) {
    for (int r = 0; r < m.rows; ++r) {
        out.insert(out.end(), m.ptr<std::uint8_t>(r), m.ptr<std::uint8_t>(r) + m.cols);
    }
}

// Packs by the definition of the byte order, independently of sinks/packing.cpp.
inline std::vector<std::uint8_t> packed_reference(const Image422& p, PackedFormat pf) {
    std::vector<std::uint8_t> out;
    for (int r = 0; r < p.height(); ++r) {
        for (int x = 0; x < p.width() / 2; ++x) {
            const std::uint8_t y0 = p.y.at<std::uint8_t>(r, 2 * x), y1 = p.y.at<std::uint8_t>(r, 2 * x + 1);
            const std::uint8_t u = p.cb.at<std::uint8_t>(r, x), v = p.cr.at<std::uint8_t>(r, x);
            if (pf == PackedFormat::uyvy) {
                out.insert(out.end(), {u, y0, v, y1});
            } else {
                out.insert(out.end(), {y0, u, y1, v});
            }
        }
    }
    return out;
}

// A small format for fast tests (the sinks do not care about the raster).
inline VideoFormat small_format(Scan scan, FieldOrder order, int width = 32, int height = 12) {
    VideoFormat f;
    f.name = "test";
    f.width = width;
    f.height = height;
    f.frame_rate = Rational{30000, 1001};
    f.scan = scan;
    f.field_order = order;
    return f;
}

// A fresh directory under /tmp for one test.
inline std::string temp_dir() {
    std::string t = "/tmp/vset-sinks-XXXXXX";
    if (::mkdtemp(t.data()) == nullptr) {
        std::abort();
    }
    return t;
}

}  // namespace vset::sinks::test
