#include "render/clean_plate_file.hpp"

#include <filesystem>
#include <stdexcept>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace vset::render {

namespace {

constexpr double kScale = 65535.0;

std::string raster(int w, int h) {
    return std::to_string(w) + " x " + std::to_string(h);
}

}  // namespace

void save_clean_plate(const std::string& path, const CleanPlate& plate, const VideoFormat& format) {
    const int rows = format.field_height();
    const bool two = format.interlaced();
    const auto fits = [&](const cv::Mat& m) {
        return m.type() == CV_32FC3 && m.cols == format.width && m.rows == rows;
    };
    if (!fits(plate.even) || (!plate.odd.empty() && !fits(plate.odd))) {
        throw std::invalid_argument("clean plate " + path + ": the plate is not a " + raster(format.width, rows) +
                                    " linear RGB field of " + format.name);
    }
    // The fields interleaved into the frame, then OpenCV's conversions: scaled, rounded and
    // clamped to 16 bits, and RGB to the BGR imwrite writes.
    cv::Mat linear(format.height, format.width, CV_32FC3);
    for (int y = 0; y < format.height; ++y) {
        const cv::Mat& field = two && y % 2 == 1 && !plate.odd.empty() ? plate.odd : plate.even;
        field.row(two ? y / 2 : y).copyTo(linear.row(y));
    }
    cv::Mat frame;
    linear.convertTo(frame, CV_16UC3, kScale);
    cv::cvtColor(frame, frame, cv::COLOR_RGB2BGR);
    bool ok = false;
    try {
        ok = cv::imwrite(path, frame, {cv::IMWRITE_PNG_COMPRESSION, 3});
    } catch (const cv::Exception& e) {
        throw std::runtime_error("clean plate " + path + ": cannot write it: " + e.what());
    }
    if (!ok) {
        throw std::runtime_error("clean plate " + path + ": cannot write it (does the folder exist? a .png name?)");
    }
}

CleanPlate load_clean_plate(const std::string& path, const VideoFormat& format) {
    std::error_code ec;
    if (!std::filesystem::is_regular_file(path, ec)) {
        throw std::runtime_error("clean plate " + path +
                                 ": no such file (capture one with vsetd --capture-clean-plate " + path + ")");
    }
    const cv::Mat frame = cv::imread(path, cv::IMREAD_UNCHANGED);
    if (frame.empty()) {
        throw std::runtime_error("clean plate " + path + ": not a picture OpenCV can read");
    }
    if (frame.type() != CV_16UC3) {
        throw std::runtime_error("clean plate " + path +
                                 ": not a 16-bit RGB picture (a plate holds linear light; capture it with "
                                 "vsetd --capture-clean-plate)");
    }
    if (frame.cols != format.width || frame.rows != format.height) {
        throw std::runtime_error("clean plate " + path + ": " + raster(frame.cols, frame.rows) + ", but " +
                                 format.name + " is " + raster(format.width, format.height));
    }
    cv::Mat linear;
    cv::cvtColor(frame, linear, cv::COLOR_BGR2RGB);
    linear.convertTo(linear, CV_32FC3, 1.0 / kScale);
    if (!format.interlaced()) {
        return CleanPlate{linear, {}};
    }
    // Frame row 2r + p is field row r of parity p.
    CleanPlate plate;
    plate.even.create(format.field_height(), format.width, CV_32FC3);
    plate.odd.create(format.field_height(), format.width, CV_32FC3);
    for (int y = 0; y < format.height; ++y) {
        linear.row(y).copyTo((y % 2 == 1 ? plate.odd : plate.even).row(y / 2));
    }
    return plate;
}

}  // namespace vset::render
