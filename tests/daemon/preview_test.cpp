// The operator page's preview (daemon/preview.hpp): what the field loop hands over and what the
// preview thread makes of it, against a field and a matte of known content.
#include "daemon/preview.hpp"

#include <gtest/gtest.h>

#include <chrono>
#include <thread>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "core/colour.hpp"
#include "tests/alloc/counting_malloc.hpp"

namespace vset::daemon {
namespace {

VideoFormat fmt(const char* name) {
    return *find_format(name);
}

// Left half one linear colour, right half another.
VideoField two_colours(const VideoFormat& f, const Rgb& left, const Rgb& right) {
    VideoField v;
    v.index = 77;
    v.image.create(f.width, f.field_height());
    const ColourCodec codec(f.matrix);
    std::vector<float> rgb(3 * static_cast<std::size_t>(f.width));
    for (int c = 0; c < f.width; ++c) {
        const Rgb& p = c < f.width / 2 ? left : right;
        rgb[3 * c] = p.r;
        rgb[3 * c + 1] = p.g;
        rgb[3 * c + 2] = p.b;
    }
    for (int r = 0; r < f.field_height(); ++r) {
        codec.encode_row(rgb.data(), f.width, v.image.y.ptr<std::uint8_t>(r), v.image.cb.ptr<std::uint8_t>(r),
                         v.image.cr.ptr<std::uint8_t>(r));
    }
    return v;
}

// A quarter of the pixels opaque, a quarter half transparent, half clear.
cv::Mat quarters(const VideoFormat& f) {
    cv::Mat m(f.field_height(), f.width, CV_8UC1, cv::Scalar(0));
    m.colRange(0, f.width / 4).setTo(255);
    m.colRange(f.width / 4, f.width / 2).setTo(128);
    return m;
}

TEST(Preview, MakesJpegsOfTheFramesShapeAndMeasuresTheMatte) {
    const VideoFormat f = fmt("1080i59.94");
    Preview p(f, 4.0);
    std::vector<unsigned char> none;
    EXPECT_FALSE(p.composite_jpeg(none));
    const Rgb red{0.6f, 0.05f, 0.05f};
    const Rgb green{0.06f, 0.42f, 0.09f};
    p.make(two_colours(f, red, green).image, quarters(f), 77);
    const PreviewStats s = p.stats();
    EXPECT_EQ(s.frames, 1u);
    EXPECT_EQ(s.field, 77);
    // An interlaced field is half the frame's height; the preview has the frame's 16:9.
    EXPECT_EQ(s.width, 480);
    EXPECT_EQ(s.height, 270);
    EXPECT_NEAR(s.matte_mean, 0.25 + 0.25 * 128.0 / 255.0, 1e-9);
    EXPECT_DOUBLE_EQ(s.matte_opaque, 0.25);
    EXPECT_DOUBLE_EQ(s.matte_clear, 0.5);

    std::vector<unsigned char> jpeg;
    ASSERT_TRUE(p.composite_jpeg(jpeg));
    const cv::Mat bgr = cv::imdecode(jpeg, cv::IMREAD_COLOR);
    ASSERT_EQ(bgr.cols, 480);
    ASSERT_EQ(bgr.rows, 270);
    // The camera's R'G'B' signal of each colour (what a monitor shows), within JPEG's error.
    for (const auto& [col, c] : {std::pair{120, red}, std::pair{360, green}}) {
        const cv::Vec3b px = bgr.at<cv::Vec3b>(135, col);
        EXPECT_NEAR(px[2], 255.f * oetf_709(c.r), 6) << col;
        EXPECT_NEAR(px[1], 255.f * oetf_709(c.g), 6) << col;
        EXPECT_NEAR(px[0], 255.f * oetf_709(c.b), 6) << col;
    }
    ASSERT_TRUE(p.matte_jpeg(jpeg));
    const cv::Mat m = cv::imdecode(jpeg, cv::IMREAD_GRAYSCALE);
    ASSERT_EQ(m.cols, 480);
    EXPECT_NEAR(m.at<std::uint8_t>(135, 60), 255, 4);
    EXPECT_NEAR(m.at<std::uint8_t>(135, 180), 128, 4);
    EXPECT_NEAR(m.at<std::uint8_t>(135, 400), 0, 4);
}

// The field loop's side: a copy only when due and when the thread took the last one; after the
// first, no allocation.
TEST(Preview, TheLoopCopiesOnlyWhenDueAndNeverAllocates) {
    const VideoFormat f = fmt("720p59.94");
    Preview p(f, 4.0);  // every 250 ms; the thread is not started, so nothing is taken
    const VideoField field = two_colours(f, {0.5f, 0.5f, 0.5f}, {0.1f, 0.1f, 0.1f});
    const cv::Mat matte = quarters(f);
    const MonoInstant t0{1'000'000'000};
    {
        const testing::CountingScope scope;
        p.offer(field, matte, t0);  // due: copied
        for (int i = 1; i < 60; ++i) {
            p.offer(field, matte, t0 + Duration::from_ms(16.7 * i));  // waits for the thread: ignored
        }
        if (testing::allocation_counting_available()) {
            EXPECT_EQ(scope.allocations(), 0u);
        }
    }
    p.start();  // takes the copy and makes the preview
    for (int i = 0; i < 200 && p.stats().frames == 0; ++i) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    EXPECT_EQ(p.stats().frames, 1u);
    EXPECT_EQ(p.stats().field, 77);
    // Not due yet (under 250 ms after the first copy): nothing new however long we wait.
    p.offer(field, matte, t0 + Duration::from_ms(200));
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    EXPECT_EQ(p.stats().frames, 1u);
    // Due: the thread makes another.
    VideoField later = field;
    later.index = 78;
    p.offer(later, matte, t0 + Duration::from_ms(260));
    for (int i = 0; i < 200 && p.stats().frames < 2; ++i) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    EXPECT_EQ(p.stats().frames, 2u);
    EXPECT_EQ(p.stats().field, 78);
    p.stop();
}

TEST(Preview, AFieldOfAnotherSizeIsNotCopied) {
    const VideoFormat f = fmt("720p59.94");
    Preview p(f, 10.0);
    const VideoFormat other = fmt("1080i59.94");
    p.offer(two_colours(other, {0.5f, 0.5f, 0.5f}, {0.5f, 0.5f, 0.5f}), quarters(other), MonoInstant{1});
    p.start();
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    EXPECT_EQ(p.stats().frames, 0u);
    p.stop();
}

}  // namespace
}  // namespace vset::daemon
