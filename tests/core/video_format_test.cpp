#include "core/video_format.hpp"

#include <gtest/gtest.h>

#include "core/image.hpp"

namespace vset {
namespace {

TEST(VideoFormat, TableHasTheStudioFormats) {
    for (const char* name : {"1080i59.94", "1080i50", "1080p59.94", "1080p50", "720p59.94", "486i59.94"}) {
        EXPECT_TRUE(find_format(name).has_value()) << name;
    }
    EXPECT_FALSE(find_format("1080i60").has_value());
}

TEST(VideoFormat, InterlacedFieldsTickAtTwiceTheFrameRate) {
    const auto f = *find_format("1080i59.94");
    EXPECT_EQ(f.field_rate(), (Rational{60000, 1001}));
    EXPECT_EQ(f.field_height(), 540);
    EXPECT_EQ(f.parity_of_field(0), 0);  // top first
    EXPECT_EQ(f.parity_of_field(1), 1);
    const auto p = *find_format("1080p50");
    EXPECT_EQ(p.field_rate(), (Rational{50, 1}));
    EXPECT_EQ(p.field_height(), 1080);
}

TEST(VideoFormat, NtscIsBottomFieldFirst) {
    const auto f = *find_format("486i59.94");
    EXPECT_EQ(f.width, 720);
    EXPECT_EQ(f.height, 486);
    EXPECT_EQ(f.field_height(), 243);
    EXPECT_EQ(f.matrix, Matrix::bt601);
    EXPECT_EQ(f.parity_of_field(0), 1);  // the first field of each frame is the bottom one
    EXPECT_EQ(f.parity_of_field(1), 0);
    EXPECT_EQ(f.field_rate(), (Rational{60000, 1001}));
}

TEST(Image422, WeaveAndExtractAreInverse) {
    Image422 frame;
    frame.create(8, 6);
    for (int r = 0; r < 6; ++r) {
        frame.y.row(r).setTo(r * 10);
        frame.cb.row(r).setTo(100 + r);
        frame.cr.row(r).setTo(200 + r);
    }
    Image422 top;
    Image422 bottom;
    extract_field(frame, 0, top);
    extract_field(frame, 1, bottom);
    EXPECT_EQ(top.height(), 3);
    EXPECT_EQ(top.y.at<std::uint8_t>(1, 0), 20);
    EXPECT_EQ(bottom.y.at<std::uint8_t>(1, 0), 30);
    EXPECT_EQ(bottom.cb.at<std::uint8_t>(2, 3), 105);
    Image422 rebuilt;
    rebuilt.create(8, 6);
    rebuilt.fill(0, 0, 0);
    weave_field(top, 0, rebuilt);
    weave_field(bottom, 1, rebuilt);
    EXPECT_EQ(cv::norm(rebuilt.y, frame.y, cv::NORM_INF), 0);
    EXPECT_EQ(cv::norm(rebuilt.cr, frame.cr, cv::NORM_INF), 0);
    EXPECT_THROW(frame.create(7, 2), std::invalid_argument);
}

}  // namespace
}  // namespace vset
