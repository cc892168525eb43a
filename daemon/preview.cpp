#include "daemon/preview.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "core/colour.hpp"

namespace vset::daemon {

Preview::Preview(const VideoFormat& format, double rate_hz, int width)
    : format_(format),
      period_(Duration::from_seconds(1.0 / rate_hz)),
      width_(std::max(2, width / 2 * 2)),
      // The frame's shape (an interlaced field is half its height), square pixels on the page.
      height_(std::max(2, static_cast<int>(std::lround(static_cast<double>(width_) * format.height /
                                                       (format.width * format.pixel_aspect.value()))))) {
    staged_.create(format.width, format.field_height());
    work_.create(format.width, format.field_height());
    staged_matte_.create(format.field_height(), format.width, CV_8UC1);
    work_matte_.create(format.field_height(), format.width, CV_8UC1);
    stats_.rate_hz = rate_hz;
    stats_.width = width_;
    stats_.height = height_;
}

Preview::~Preview() {
    stop();
}

void Preview::start() {
    if (thread_.joinable()) {
        return;
    }
    stop_ = false;
    thread_ = std::thread([this] { run(); });
}

void Preview::stop() {
    {
        const std::lock_guard lock(wake_mutex_);
        stop_ = true;
    }
    wake_.notify_all();
    if (thread_.joinable()) {
        thread_.join();
    }
}

void Preview::offer(const VideoField& out, const cv::Mat& matte, MonoInstant now) {
    if (now < next_ || fresh_.load(std::memory_order_acquire)) {
        return;  // not due, or the thread still has the last copy to take
    }
    std::unique_lock lock(stage_mutex_, std::try_to_lock);
    if (!lock.owns_lock() || out.image.width() != staged_.width() || out.image.height() != staged_.height() ||
        matte.size() != staged_matte_.size()) {
        return;
    }
    // Same sizes as staged: copyTo reuses the buffers.
    out.image.y.copyTo(staged_.y);
    out.image.cb.copyTo(staged_.cb);
    out.image.cr.copyTo(staged_.cr);
    matte.copyTo(staged_matte_);
    staged_index_ = out.index;
    fresh_.store(true, std::memory_order_release);
    next_ = now + period_;
    lock.unlock();
    wake_.notify_one();  // the thread also looks every period: a lost wake-up costs one period
}

void Preview::run() {
    std::unique_lock lock(wake_mutex_);
    for (;;) {
        wake_.wait_for(lock, std::chrono::nanoseconds(period_.ns),
                       [this] { return stop_ || fresh_.load(std::memory_order_acquire); });
        if (stop_) {
            return;
        }
        if (!fresh_.load(std::memory_order_acquire)) {
            continue;
        }
        std::int64_t index = -1;
        {
            const std::lock_guard stage(stage_mutex_);
            std::swap(staged_, work_);
            std::swap(staged_matte_, work_matte_);
            index = staged_index_;
            fresh_.store(false, std::memory_order_release);
        }
        lock.unlock();
        make(work_, work_matte_, index);
        lock.lock();
    }
}

void Preview::make(const Image422& field, const cv::Mat& matte, std::int64_t index) {
    // Scaled down first (area averaging), then Y'CbCr -> linear RGB by the format's codec and back
    // to the camera's R'G'B' signal, which is what a monitor shows.
    cv::Mat y, cb, cr;
    cv::resize(field.y, y, cv::Size(width_, height_), 0, 0, cv::INTER_AREA);
    cv::resize(field.cb, cb, cv::Size(width_ / 2, height_), 0, 0, cv::INTER_AREA);
    cv::resize(field.cr, cr, cv::Size(width_ / 2, height_), 0, 0, cv::INTER_AREA);
    const ColourCodec codec(format_.matrix);
    cv::Mat bgr(height_, width_, CV_8UC3);
    std::vector<float> rgb(3 * static_cast<std::size_t>(width_));
    for (int r = 0; r < height_; ++r) {
        codec.decode_row(y.ptr<std::uint8_t>(r), cb.ptr<std::uint8_t>(r), cr.ptr<std::uint8_t>(r), width_, rgb.data());
        auto* o = bgr.ptr<std::uint8_t>(r);
        for (int c = 0; c < width_; ++c) {
            for (int k = 0; k < 3; ++k) {
                const float v = oetf_709(std::clamp(rgb[3 * static_cast<std::size_t>(c) + 2 - k], 0.f, 1.f));
                o[3 * c + k] = static_cast<std::uint8_t>(std::lround(255.f * v));
            }
        }
    }
    cv::Mat small_matte;
    cv::resize(matte, small_matte, cv::Size(width_, height_), 0, 0, cv::INTER_AREA);
    std::vector<unsigned char> composite, matte_jpeg;
    const std::vector<int> quality{cv::IMWRITE_JPEG_QUALITY, 80};
    cv::imencode(".jpg", bgr, composite, quality);
    cv::imencode(".jpg", small_matte, matte_jpeg, quality);
    // On the full-resolution matte: the statistics do not depend on the preview's size.
    const double pixels = static_cast<double>(matte.total());
    const double mean = cv::mean(matte)[0] / 255.0;
    const double opaque = cv::countNonZero(matte == 255) / pixels;
    const double clear = 1.0 - cv::countNonZero(matte) / pixels;

    const std::lock_guard lock(result_mutex_);
    composite_.swap(composite);
    matte_.swap(matte_jpeg);
    ++stats_.frames;
    stats_.field = index;
    stats_.made = now_monotonic();
    stats_.matte_mean = mean;
    stats_.matte_opaque = opaque;
    stats_.matte_clear = clear;
}

bool Preview::composite_jpeg(std::vector<unsigned char>& jpeg) const {
    const std::lock_guard lock(result_mutex_);
    jpeg = composite_;
    return !jpeg.empty();
}

bool Preview::matte_jpeg(std::vector<unsigned char>& jpeg) const {
    const std::lock_guard lock(result_mutex_);
    jpeg = matte_;
    return !jpeg.empty();
}

PreviewStats Preview::stats() const {
    const std::lock_guard lock(result_mutex_);
    return stats_;
}

}  // namespace vset::daemon
