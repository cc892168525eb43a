// The clean plate on disk: what `vsetd --capture-clean-plate` writes and `[render.keyer]
// clean_plate = "plate.png"` reads, so a plate captured once (the talent off the set) keys every
// later run of the same locked-off shot.
//
// Format: a 16-bit RGB PNG at the frame raster (width x height of the video format) holding
// linear light times 65535 (a step of 1.5e-5: far below the screen's sensor noise). An interlaced
// plate interleaves its two fields as the frame does (field row r of parity p is frame row
// 2r + p), so the file is a picture of the empty screen an engineer can look at (dark: linear).
// Values outside 0..1 are clamped (a green screen is never super-white).
#pragma once

#include <string>

#include "core/video_format.hpp"
#include "render/keyers.hpp"

namespace vset::render {

// Writes `plate` (its `even` field, and `odd` when it has one) for `format`. Throws
// std::runtime_error naming the file when it cannot be written, std::invalid_argument when the
// plate does not fit the format.
void save_clean_plate(const std::string& path, const CleanPlate& plate, const VideoFormat& format);

// Reads a plate saved by save_clean_plate for `format` (both parities for an interlaced format).
// Throws std::runtime_error naming the file and the problem: missing or unreadable, not a 16-bit
// RGB picture, or another raster than the format's.
CleanPlate load_clean_plate(const std::string& path, const VideoFormat& format);

}  // namespace vset::render
