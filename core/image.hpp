// Picture buffers. Video travels as planar 8-bit Y'CbCr 4:2:2, limited range, with chroma
// co-sited with the even luma samples (the layout of SDI and of UYVY/YUYV, unpacked).
#pragma once

#include <cstdint>

#include <opencv2/core.hpp>

#include "core/time.hpp"

namespace vset {

struct Image422 {
    cv::Mat y;   // CV_8UC1, height x width
    cv::Mat cb;  // CV_8UC1, height x width/2
    cv::Mat cr;  // CV_8UC1, height x width/2

    // Allocates (only if the size changes) a width x height picture; width must be even.
    void create(int width, int height);
    int width() const { return y.cols; }
    int height() const { return y.rows; }
    bool empty() const { return y.empty(); }
    // Fills with one limited-range colour (e.g. black: 16, 128, 128).
    void fill(std::uint8_t yv, std::uint8_t cbv, std::uint8_t crv);
    void copy_to(Image422& dst) const;
};

// One video field (a whole frame for progressive formats) with its place on the field clock.
struct VideoField {
    std::int64_t index = 0;  // absolute field number n on the field clock
    int parity = 0;          // 0: top field (even frame lines), 1: bottom field; 0 when progressive
    bool interlaced = false;
    MonoInstant capture;  // the instant the camera captured this field
    Image422 image;       // width x field_height
};

// Sets every element of `m` (a CV_8U or CV_32F matrix, or a ROI of one; any channel count) to
// `v`, row by row (`m` is a header: its pixels are written). cv::Mat::setTo takes a heap buffer whenever a block
// exceeds about 1 KB: this never allocates, for the clears the field loop does every field.
void fill_rows(cv::Mat m, std::uint8_t v);
void fill_rows(cv::Mat m, float v);

// Weaves two fields into a frame (top field on even lines), or splits a frame into a field.
void weave_field(const Image422& field, int parity, Image422& frame);
void extract_field(const Image422& frame, int parity, Image422& field);

}  // namespace vset
