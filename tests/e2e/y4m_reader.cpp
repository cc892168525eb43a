#include "y4m_reader.hpp"

#include <fstream>
#include <sstream>
#include <stdexcept>

namespace vset::testing {

Y4mFile read_y4m(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    if (!in) {
        throw std::runtime_error("cannot open " + path);
    }
    std::string header;
    std::getline(in, header);
    std::istringstream hs(header);
    std::string tok;
    hs >> tok;
    if (tok != "YUV4MPEG2") {
        throw std::runtime_error(path + ": not a Y4M file");
    }
    Y4mFile f;
    while (hs >> tok) {
        const char k = tok[0];
        const std::string v = tok.substr(1);
        if (k == 'W')
            f.width = std::stoi(v);
        if (k == 'H')
            f.height = std::stoi(v);
        if (k == 'I')
            f.interlace = v;
        if (k == 'C')
            f.colour = v;
        if (k == 'F')
            f.rate = v;
    }
    if (f.width <= 0 || f.height <= 0 || (f.colour != "422" && f.colour != "mono")) {
        throw std::runtime_error(path + ": unexpected header: " + header);
    }
    std::string frame_line;
    while (std::getline(in, frame_line)) {
        if (frame_line.rfind("FRAME", 0) != 0) {
            throw std::runtime_error(path + ": expected FRAME, got '" + frame_line.substr(0, 16) + "'");
        }
        auto read_plane = [&](int w, int h) {
            cv::Mat m(h, w, CV_8UC1);
            in.read(reinterpret_cast<char*>(m.data), static_cast<std::streamsize>(w) * h);
            if (!in) {
                throw std::runtime_error(path + ": truncated frame");
            }
            return m;
        };
        f.y.push_back(read_plane(f.width, f.height));
        if (f.colour == "422") {
            f.cb.push_back(read_plane(f.width / 2, f.height));
            f.cr.push_back(read_plane(f.width / 2, f.height));
        }
    }
    return f;
}

}  // namespace vset::testing
