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
    cv::Mat frame(format.height, format.width, CV_16UC3);
    for (int y = 0; y < format.height; ++y) {
        const int parity = two ? y % 2 : 0;
        const cv::Mat& field = parity == 1 && !plate.odd.empty() ? plate.odd : plate.even;
        const int row = two ? y / 2 : y;
        // OpenCV writes BGR: swap while scaling, clamped (saturate_cast) to 0..65535.
        const auto* in = field.ptr<cv::Vec3f>(row);
        auto* out = frame.ptr<cv::Vec3w>(y);
        for (int x = 0; x < format.width; ++x) {
            out[x] = cv::Vec3w(cv::saturate_cast<std::uint16_t>(in[x][2] * kScale),
                               cv::saturate_cast<std::uint16_t>(in[x][1] * kScale),
                               cv::saturate_cast<std::uint16_t>(in[x][0] * kScale));
        }
    }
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
    const bool two = format.interlaced();
    const int rows = format.field_height();
    CleanPlate plate;
    plate.even.create(rows, format.width, CV_32FC3);
    if (two) {
        plate.odd.create(rows, format.width, CV_32FC3);
    }
    for (int y = 0; y < format.height; ++y) {
        cv::Mat& field = two && y % 2 == 1 ? plate.odd : plate.even;
        const auto* in = frame.ptr<cv::Vec3w>(y);
        auto* out = field.ptr<cv::Vec3f>(two ? y / 2 : y);
        for (int x = 0; x < format.width; ++x) {
            out[x] = cv::Vec3f(static_cast<float>(in[x][2] / kScale), static_cast<float>(in[x][1] / kScale),
                               static_cast<float>(in[x][0] / kScale));
        }
    }
    return plate;
}

}  // namespace vset::render
