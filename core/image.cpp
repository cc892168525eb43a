#include "core/image.hpp"

#include <algorithm>
#include <cstddef>
#include <stdexcept>

namespace vset {

void Image422::create(int width, int height) {
    if (width <= 0 || height <= 0 || width % 2 != 0) {
        throw std::invalid_argument("4:2:2 picture needs a positive, even width and a positive height");
    }
    y.create(height, width, CV_8UC1);
    cb.create(height, width / 2, CV_8UC1);
    cr.create(height, width / 2, CV_8UC1);
}

void Image422::fill(std::uint8_t yv, std::uint8_t cbv, std::uint8_t crv) {
    fill_rows(y, yv);
    fill_rows(cb, cbv);
    fill_rows(cr, crv);
}

void Image422::copy_to(Image422& dst) const {
    dst.create(width(), height());
    y.copyTo(dst.y);
    cb.copyTo(dst.cb);
    cr.copyTo(dst.cr);
}

namespace {

void weave_plane(const cv::Mat& field, int parity, cv::Mat& frame) {
    for (int r = 0; r < field.rows; ++r) {
        const int fr = 2 * r + parity;
        if (fr < frame.rows) {
            field.row(r).copyTo(frame.row(fr));
        }
    }
}

void extract_plane(const cv::Mat& frame, int parity, cv::Mat& field) {
    for (int r = 0; r < field.rows; ++r) {
        frame.row(2 * r + parity).copyTo(field.row(r));
    }
}

}  // namespace

void weave_field(const Image422& field, int parity, Image422& frame) {
    if (frame.width() != field.width()) {
        throw std::invalid_argument("weave_field: field and frame widths differ");
    }
    weave_plane(field.y, parity, frame.y);
    weave_plane(field.cb, parity, frame.cb);
    weave_plane(field.cr, parity, frame.cr);
}

void extract_field(const Image422& frame, int parity, Image422& field) {
    field.create(frame.width(), frame.height() / 2);
    extract_plane(frame.y, parity, field.y);
    extract_plane(frame.cb, parity, field.cb);
    extract_plane(frame.cr, parity, field.cr);
}

namespace {
template <class T>
void fill_rows_of(cv::Mat& m, int depth, T v) {
    CV_Assert(m.depth() == depth);
    const auto n = static_cast<std::size_t>(m.cols) * static_cast<std::size_t>(m.channels());
    for (int r = 0; r < m.rows; ++r) {
        T* p = m.ptr<T>(r);
        std::fill(p, p + n, v);
    }
}
}  // namespace

void fill_rows(cv::Mat m, std::uint8_t v) {
    fill_rows_of(m, CV_8U, v);
}

void fill_rows(cv::Mat m, float v) {
    fill_rows_of(m, CV_32F, v);
}

}  // namespace vset
