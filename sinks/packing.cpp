#include "sinks/packing.hpp"

#include <array>
#include <stdexcept>

#include <opencv2/core.hpp>

namespace vset::sinks {

namespace {

// Rows first, first + step, ... of `m` as a view (no copy).
cv::Mat every_nth_row(const cv::Mat& m, int first, int step) {
    const int rows = m.rows > first ? (m.rows - first + step - 1) / step : 0;
    return cv::Mat(rows, m.cols, m.type(), const_cast<std::uint8_t*>(m.ptr<std::uint8_t>(first)),
                   m.step[0] * static_cast<std::size_t>(step));
}

// Chroma rows of one field: out row m = wa * row (first + 2m * step) + wb * the next row of the
// same field (first + (2m + 1) * step), Cb and Cr interleaved into `uv` (CV_8UC2).
void subsample_field(const Image422& src, int first, int step, double wa, double wb, cv::Mat& uv,
                     Nv12Scratch& scratch) {
    const cv::Mat cb_a = every_nth_row(src.cb, first, 2 * step), cb_b = every_nth_row(src.cb, first + step, 2 * step);
    const cv::Mat cr_a = every_nth_row(src.cr, first, 2 * step), cr_b = every_nth_row(src.cr, first + step, 2 * step);
    cv::addWeighted(cb_a, wa, cb_b, wb, 0.0, scratch.cb);
    cv::addWeighted(cr_a, wa, cr_b, wb, 0.0, scratch.cr);
    const std::array<cv::Mat, 2> planes{scratch.cb, scratch.cr};
    cv::merge(planes.data(), planes.size(), uv);  // uv has the size and type already: writes in place
}

}  // namespace

std::string_view packed_format_name(PackedFormat f) {
    switch (f) {
        case PackedFormat::uyvy:
            return "uyvy";
        case PackedFormat::yuyv:
            return "yuyv";
        case PackedFormat::nv12:
            return "nv12";
    }
    return "?";
}

std::size_t packed_row_bytes(PackedFormat f, int width) {
    return static_cast<std::size_t>(width) * (f == PackedFormat::nv12 ? 1 : 2);
}

std::size_t packed_image_bytes(PackedFormat f, int height, std::size_t stride) {
    const auto h = static_cast<std::size_t>(height);
    return f == PackedFormat::nv12 ? stride * (h + h / 2) : stride * h;
}

Image422 field_rows(const Image422& frame, int parity) {
    Image422 f;
    f.y = every_nth_row(frame.y, parity, 2);
    f.cb = every_nth_row(frame.cb, parity, 2);
    f.cr = every_nth_row(frame.cr, parity, 2);
    return f;
}

cv::Mat field_rows(const cv::Mat& frame, int parity) {
    return every_nth_row(frame, parity, 2);
}

void pack_422(const Image422& src, PackedFormat f, std::uint8_t* dst, std::size_t stride) {
    if (f == PackedFormat::nv12) {
        throw std::invalid_argument("pack_422: NV12 is not a packed 4:2:2 layout (pack_nv12)");
    }
    const int w = src.width();
    if (stride < 2 * static_cast<std::size_t>(w)) {
        throw std::invalid_argument("pack_422: stride shorter than a packed row");
    }
    // Offsets of Y0, Cb, Y1, Cr inside a 4-byte group.
    const bool uyvy = f == PackedFormat::uyvy;
    const int oy0 = uyvy ? 1 : 0, ocb = uyvy ? 0 : 1, oy1 = uyvy ? 3 : 2, ocr = uyvy ? 2 : 3;
    for (int r = 0; r < src.height(); ++r) {
        const std::uint8_t* y = src.y.ptr<std::uint8_t>(r);
        const std::uint8_t* cb = src.cb.ptr<std::uint8_t>(r);
        const std::uint8_t* cr = src.cr.ptr<std::uint8_t>(r);
        std::uint8_t* out = dst + static_cast<std::size_t>(r) * stride;
        for (int x = 0; x < w / 2; ++x, out += 4) {
            out[oy0] = y[2 * x];
            out[ocb] = cb[x];
            out[oy1] = y[2 * x + 1];
            out[ocr] = cr[x];
        }
    }
}

void pack_nv12(const Image422& src, ChromaSiting siting, std::uint8_t* dst, std::size_t stride, Nv12Scratch& scratch) {
    const int w = src.width(), h = src.height();
    const int rows_per_chroma_row = siting == ChromaSiting::interlaced ? 4 : 2;
    if (h % rows_per_chroma_row != 0) {
        throw std::invalid_argument("pack_nv12: height " + std::to_string(h) + " is not a multiple of " +
                                    std::to_string(rows_per_chroma_row));
    }
    if (stride < static_cast<std::size_t>(w)) {
        throw std::invalid_argument("pack_nv12: stride shorter than a row");
    }
    cv::Mat y_plane(h, w, CV_8UC1, dst, stride);
    src.y.copyTo(y_plane);
    std::uint8_t* uv_base = dst + stride * static_cast<std::size_t>(h);
    cv::Mat uv(h / 2, w / 2, CV_8UC2, uv_base, stride);
    switch (siting) {
        case ChromaSiting::progressive:
            subsample_field(src, 0, 1, 0.5, 0.5, uv, scratch);
            break;
        case ChromaSiting::top_field:
            subsample_field(src, 0, 1, 0.75, 0.25, uv, scratch);
            break;
        case ChromaSiting::bottom_field:
            subsample_field(src, 0, 1, 0.25, 0.75, uv, scratch);
            break;
        case ChromaSiting::interlaced:
            for (int parity = 0; parity < 2; ++parity) {
                // This field's chroma rows are the frame's chroma rows parity, parity + 2, ...
                cv::Mat uv_field = every_nth_row(uv, parity, 2);
                subsample_field(src, parity, 2, parity == 0 ? 0.75 : 0.25, parity == 0 ? 0.25 : 0.75, uv_field,
                                scratch);
            }
            break;
    }
}

std::uint8_t key_level(std::uint8_t matte) {
    return static_cast<std::uint8_t>(16 + (matte * 219 + 127) / 255);
}

void pack_key(const cv::Mat& matte, PackedFormat f, std::uint8_t* dst, std::size_t stride) {
    if (matte.type() != CV_8UC1 || matte.cols % 2 != 0) {
        throw std::invalid_argument("pack_key: the matte must be CV_8UC1 with an even width");
    }
    if (stride < packed_row_bytes(f, matte.cols)) {
        throw std::invalid_argument("pack_key: stride shorter than a packed row");
    }
    std::array<std::uint8_t, 256> lut{};
    for (int i = 0; i < 256; ++i) {
        lut[static_cast<std::size_t>(i)] = key_level(static_cast<std::uint8_t>(i));
    }
    if (f == PackedFormat::nv12) {
        if (matte.rows % 2 != 0) {
            throw std::invalid_argument("pack_key: NV12 needs an even height");
        }
        cv::Mat y_plane(matte.rows, matte.cols, CV_8UC1, dst, stride);
        cv::LUT(matte, cv::Mat(1, 256, CV_8UC1, lut.data()), y_plane);
        cv::Mat uv(matte.rows / 2, matte.cols, CV_8UC1, dst + stride * static_cast<std::size_t>(matte.rows), stride);
        uv.setTo(128);
        return;
    }
    const bool uyvy = f == PackedFormat::uyvy;
    const int oy0 = uyvy ? 1 : 0, oc0 = uyvy ? 0 : 1, oy1 = uyvy ? 3 : 2, oc1 = uyvy ? 2 : 3;
    for (int r = 0; r < matte.rows; ++r) {
        const std::uint8_t* m = matte.ptr<std::uint8_t>(r);
        std::uint8_t* out = dst + static_cast<std::size_t>(r) * stride;
        for (int x = 0; x < matte.cols / 2; ++x, out += 4) {
            out[oy0] = lut[m[2 * x]];
            out[oc0] = 128;
            out[oy1] = lut[m[2 * x + 1]];
            out[oc1] = 128;
        }
    }
}

}  // namespace vset::sinks
