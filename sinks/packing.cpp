#include "sinks/packing.hpp"

#include <array>
#include <stdexcept>

namespace vset::sinks {

std::string_view packed_format_name(PackedFormat f) {
    return f == PackedFormat::uyvy ? "uyvy" : "yuyv";
}

void pack_422(const Image422& src, PackedFormat f, std::uint8_t* dst, std::size_t stride) {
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

std::uint8_t key_level(std::uint8_t matte) {
    return static_cast<std::uint8_t>(16 + (matte * 219 + 127) / 255);
}

void pack_key(const cv::Mat& matte, PackedFormat f, std::uint8_t* dst, std::size_t stride) {
    if (matte.type() != CV_8UC1 || matte.cols % 2 != 0) {
        throw std::invalid_argument("pack_key: the matte must be CV_8UC1 with an even width");
    }
    if (stride < 2 * static_cast<std::size_t>(matte.cols)) {
        throw std::invalid_argument("pack_key: stride shorter than a packed row");
    }
    std::array<std::uint8_t, 256> lut{};
    for (int i = 0; i < 256; ++i) {
        lut[static_cast<std::size_t>(i)] = key_level(static_cast<std::uint8_t>(i));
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
