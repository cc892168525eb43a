// Reads a YUV4MPEG2 file as the daemon's Y4M sink writes it (C422 planar or Cmono), for tests.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace vset::testing {

struct Y4mFile {
    int width = 0;
    int height = 0;
    std::string interlace;   // "t", "b" or "p"
    std::string colour;      // "422" or "mono"
    std::string rate;        // "30000:1001"
    std::vector<cv::Mat> y;  // per frame: luma (or the mono plane)
    std::vector<cv::Mat> cb;
    std::vector<cv::Mat> cr;
};

// Throws std::runtime_error on anything malformed.
Y4mFile read_y4m(const std::string& path);

}  // namespace vset::testing
