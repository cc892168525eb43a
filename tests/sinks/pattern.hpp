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

// One field of a woven picture (rows parity, parity + 2, ...), copied.
inline Image422 field_of(const Image422& frame, int parity) {
    Image422 f;
    f.create(frame.width(), frame.height() / 2);
    for (int r = 0; r < f.height(); ++r) {
        frame.y.row(2 * r + parity).copyTo(f.y.row(r));
        frame.cb.row(2 * r + parity).copyTo(f.cb.row(r));
        frame.cr.row(2 * r + parity).copyTo(f.cr.row(r));
    }
    return f;
}

// (wa * a + wb * b) / 4 rounded to nearest, ties to even (wa + wb = 4).
inline std::uint8_t weighted_round(int wa, int a, int wb, int b) {
    const int v = wa * a + wb * b;
    int q = v / 4;
    const int r = v % 4;
    if (r > 2 || (r == 2 && (q & 1))) {
        ++q;
    }
    return static_cast<std::uint8_t>(q);
}

// NV12 by the definition (sinks/packing.hpp's ChromaSiting), independently of sinks/packing.cpp:
// the Y plane, then per chroma row j the Cb Cr pairs weighted from two rows of one field.
// `siting`: 0 progressive (rows 2j, 2j+1 at 2:2), 1 interlaced (woven: field j % 2, its rows
// 2m, 2m+1 for m = j / 2, at 3:1 for the top field and 1:3 for the bottom), 2 top field alone
// (3:1), 3 bottom field alone (1:3).
inline std::vector<std::uint8_t> nv12_reference(const Image422& p, int siting) {
    std::vector<std::uint8_t> out;
    append_plane(out, p.y);
    for (int j = 0; j < p.height() / 2; ++j) {
        int ra = 2 * j, rb = 2 * j + 1, wa = 2, wb = 2;
        if (siting == 1) {
            const int parity = j % 2, m = j / 2;
            ra = parity + 4 * m;  // frame row of field row 2m
            rb = ra + 2;          // field row 2m + 1
            wa = parity == 0 ? 3 : 1;
        } else if (siting == 2) {
            wa = 3;
        } else if (siting == 3) {
            wa = 1;
        }
        wb = 4 - wa;
        for (int x = 0; x < p.width() / 2; ++x) {
            out.push_back(weighted_round(wa, p.cb.at<std::uint8_t>(ra, x), wb, p.cb.at<std::uint8_t>(rb, x)));
            out.push_back(weighted_round(wa, p.cr.at<std::uint8_t>(ra, x), wb, p.cr.at<std::uint8_t>(rb, x)));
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
