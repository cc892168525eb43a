// A low-rate preview of the program and of the matte for the operator page (GET /, the control
// server's /preview/*.jpg), with the matte's statistics for the status.
//
// The field loop only copies: at most `rate_hz` times a second, after the sinks, it copies the
// composite field and its matte into a staging buffer (same size every time: no allocation) when
// the preview thread is not still busy with the last one, taking the staging lock with try_lock
// (it never waits). The preview thread swaps the copy out, scales it down (cv::resize), converts
// Y'CbCr to R'G'B' with the format's own codec, encodes JPEG (cv::imencode) and measures the matte.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <thread>
#include <vector>

#include <opencv2/core.hpp>

#include "core/image.hpp"
#include "core/time.hpp"
#include "core/video_format.hpp"

namespace vset::daemon {

struct PreviewStats {
    double rate_hz = 0.0;       // configured
    std::uint64_t frames = 0;   // previews made
    std::int64_t field = -1;    // the field index of the newest
    MonoInstant made;           // when it was made (0: none yet)
    int width = 0, height = 0;  // of the JPEGs
    // The matte of that field: the mean opacity (0..1), the shares of fully opaque and fully clear
    // pixels (the rest is partial: edges, hair, shadows, a badly set keyer).
    double matte_mean = 0.0, matte_opaque = 0.0, matte_clear = 0.0;
};

class Preview {
public:
    // `width`: the JPEGs' width (the height keeps the frame's aspect); `rate_hz` > 0.
    Preview(const VideoFormat& format, double rate_hz, int width = 480);
    ~Preview();
    Preview(const Preview&) = delete;
    Preview& operator=(const Preview&) = delete;
    void start();
    void stop();  // idempotent

    // Field loop, after the sinks: copies `out` and `matte` when a preview is due and the thread
    // has taken the last copy. No allocation, no wait.
    void offer(const VideoField& out, const cv::Mat& matte, MonoInstant now);

    // Any thread: the newest JPEGs (false until the first).
    bool composite_jpeg(std::vector<unsigned char>& jpeg) const;
    bool matte_jpeg(std::vector<unsigned char>& jpeg) const;
    PreviewStats stats() const;

    // The preview thread's work on one copy (tests call it directly).
    void make(const Image422& field, const cv::Mat& matte, std::int64_t index);

private:
    void run();

    VideoFormat format_;
    Duration period_;
    int width_;
    int height_;
    MonoInstant next_;                // field loop only
    std::mutex stage_mutex_;          // staged_*
    std::atomic<bool> fresh_{false};  // a copy waits for the thread
    Image422 staged_;
    cv::Mat staged_matte_;
    std::int64_t staged_index_ = -1;
    Image422 work_;  // the thread's
    cv::Mat work_matte_;
    mutable std::mutex result_mutex_;  // below
    std::vector<unsigned char> composite_;
    std::vector<unsigned char> matte_;
    PreviewStats stats_;
    std::mutex wake_mutex_;
    std::condition_variable wake_;
    bool stop_ = false;
    std::thread thread_;
};

}  // namespace vset::daemon
