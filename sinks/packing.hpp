// Planar 4:2:2 to the byte layouts pipes and V4L2 consumers take: packed 8-bit 4:2:2 (UYVY /
// YUYV) and semi-planar 4:2:0 (NV12).
#pragma once

#include <cstddef>
#include <cstdint>
#include <string_view>

#include <opencv2/core.hpp>

#include "core/image.hpp"

namespace vset::sinks {

// UYVY = Cb Y0 Cr Y1 and YUYV = Y0 Cb Y1 Cr per 2-pixel group; NV12 = the Y plane, then one
// plane of interleaved Cb Cr pairs with one chroma row per two picture rows, same stride.
enum class PackedFormat : std::uint8_t { uyvy, yuyv, nv12 };

std::string_view packed_format_name(PackedFormat f);  // "uyvy", "yuyv", "nv12"

// Bytes of the shortest row of a `width`-pixel picture (2 * width packed, width for NV12).
std::size_t packed_row_bytes(PackedFormat f, int width);
// Bytes of a whole `height`-row picture with rows of `stride` bytes (NV12: both planes).
std::size_t packed_image_bytes(PackedFormat f, int height, std::size_t stride);

// Rows `parity`, parity + 2, ... of a woven frame, as a view (no copy): one field of it.
Image422 field_rows(const Image422& frame, int parity);
cv::Mat field_rows(const cv::Mat& frame, int parity);

// Packs `src` into rows of `stride` bytes (stride >= 2 * width; padding bytes are left alone).
// UYVY and YUYV only (std::invalid_argument for NV12).
void pack_422(const Image422& src, PackedFormat f, std::uint8_t* dst, std::size_t stride);

// How NV12's chroma rows sit vertically (4:2:2 has one chroma row per luma row; 4:2:0 one per
// two, so each is a weighted mean of two rows of the same field, never of both fields):
//   progressive   chroma midway between rows 2m and 2m+1: (a + b) / 2;
//   interlaced    `src` is a woven frame, each field subsampled on its own and the chroma rows
//                 interleaved by field (MPEG-2 / H.262 interlaced 4:2:0): the top field's chroma
//                 sits a quarter of the way from its row 2m to 2m+1, (3a + b) / 4, the bottom
//                 field's three quarters, (a + 3b) / 4, so the frame's chroma rows stay evenly spaced;
//   top_field, bottom_field   `src` is one field on its own (V4L2_FIELD_ALTERNATE buffers),
//                 with that field's siting.
enum class ChromaSiting : std::uint8_t { progressive, interlaced, top_field, bottom_field };

// Reused between calls so packing allocates once per raster, not per frame.
struct Nv12Scratch {
    cv::Mat cb, cr;
};

// NV12 from 4:2:2: `src`'s height must be even (a multiple of 4 for `interlaced`), stride >= width.
// Rounded to nearest (OpenCV's addWeighted).
void pack_nv12(const Image422& src, ChromaSiting siting, std::uint8_t* dst, std::size_t stride, Nv12Scratch& scratch);

// A matte sent as video is a key signal, as on an SDI key output: luma carries the matte scaled
// to limited range (0 -> 16, 255 -> 235), chroma is neutral (128). Any of the three layouts.
std::uint8_t key_level(std::uint8_t matte);
void pack_key(const cv::Mat& matte, PackedFormat f, std::uint8_t* dst, std::size_t stride);

}  // namespace vset::sinks
