// Planar 4:2:2 to packed 8-bit 4:2:2 (UYVY / YUYV), the layout pipes and V4L2 consumers take.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string_view>

#include <opencv2/core.hpp>

#include "core/image.hpp"

namespace vset::sinks {

// Byte order of one 2-pixel group: UYVY = Cb Y0 Cr Y1, YUYV = Y0 Cb Y1 Cr.
enum class PackedFormat : std::uint8_t { uyvy, yuyv };

std::string_view packed_format_name(PackedFormat f);  // "uyvy", "yuyv"

// Packs `src` into rows of `stride` bytes (stride >= 2 * width; padding bytes are left alone).
void pack_422(const Image422& src, PackedFormat f, std::uint8_t* dst, std::size_t stride);

// A matte sent as video is a key signal, as on an SDI key output: luma carries the matte scaled
// to limited range (0 -> 16, 255 -> 235), chroma is neutral (128).
std::uint8_t key_level(std::uint8_t matte);
void pack_key(const cv::Mat& matte, PackedFormat f, std::uint8_t* dst, std::size_t stride);

}  // namespace vset::sinks
