// NV12 from the daemon's 4:2:2: against the definition (tests/sinks/pattern.hpp's nv12_reference,
// written from the siting rules, not from sinks/packing.cpp) and against ffmpeg's swscale with
// the chroma position given explicitly (an independent implementation).
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <stdexcept>
#include <string>
#include <vector>

#include "pattern.hpp"
#include "sinks/packing.hpp"
#include "tests/support/run_tool.hpp"

namespace vset::sinks {
namespace {

std::vector<std::uint8_t> pack(const Image422& p, ChromaSiting s, std::size_t stride = 0) {
    if (stride == 0) {
        stride = static_cast<std::size_t>(p.width());
    }
    std::vector<std::uint8_t> out(packed_image_bytes(PackedFormat::nv12, p.height(), stride), 0xEE);
    Nv12Scratch scratch;
    pack_nv12(p, s, out.data(), stride, scratch);
    return out;
}

TEST(Nv12Packing, MatchesTheDefinitionForEverySiting) {
    const VideoFormat il = test::small_format(Scan::interlaced, FieldOrder::top_first, 32, 12);
    const Image422 frame = test::expected_frame(il, 3).picture;
    EXPECT_EQ(pack(frame, ChromaSiting::progressive), test::nv12_reference(frame, 0));
    EXPECT_EQ(pack(frame, ChromaSiting::interlaced), test::nv12_reference(frame, 1));
    const Image422 top = test::field_of(frame, 0), bottom = test::field_of(frame, 1);
    EXPECT_EQ(pack(top, ChromaSiting::top_field), test::nv12_reference(top, 2));
    EXPECT_EQ(pack(bottom, ChromaSiting::bottom_field), test::nv12_reference(bottom, 3));
    // A field taken as a view of the woven frame (how the V4L2 sink packs ALTERNATE buffers).
    EXPECT_EQ(pack(field_rows(frame, 1), ChromaSiting::bottom_field), test::nv12_reference(bottom, 3));
}

TEST(Nv12Packing, InterlacedChromaNeverMixesTheFields) {
    // Flat fields of very different chroma: any cross-field average lands in between.
    Image422 p;
    p.create(16, 8);
    p.fill(100, 0, 0);
    for (int r = 0; r < 8; ++r) {
        p.cb.row(r).setTo(r % 2 == 0 ? 40 : 220);
        p.cr.row(r).setTo(r % 2 == 0 ? 200 : 30);
    }
    const std::vector<std::uint8_t> out = pack(p, ChromaSiting::interlaced);
    for (int j = 0; j < 4; ++j) {
        const std::uint8_t* row = out.data() + 16 * 8 + 16 * j;
        EXPECT_EQ(row[0], j % 2 == 0 ? 40 : 220) << "chroma row " << j << " Cb";
        EXPECT_EQ(row[1], j % 2 == 0 ? 200 : 30) << "chroma row " << j << " Cr";
    }
    // Progressive siting of the same frame mixes them: the interlaced siting is what keeps them apart.
    EXPECT_EQ(pack(p, ChromaSiting::progressive)[16 * 8], 130);
}

TEST(Nv12Packing, PaddedRowsKeepTheirPadding) {
    const VideoFormat f = test::small_format(Scan::progressive, FieldOrder::none, 16, 6);
    const Image422 frame = test::expected_frame(f, 1).picture;
    const std::vector<std::uint8_t> out = pack(frame, ChromaSiting::progressive, 24);
    const std::vector<std::uint8_t> want = test::nv12_reference(frame, 0);
    for (int r = 0; r < 9; ++r) {  // 6 luma rows, 3 chroma rows
        for (int b = 0; b < 24; ++b) {
            const std::uint8_t got = out[static_cast<std::size_t>(r * 24 + b)];
            if (b < 16) {
                EXPECT_EQ(got, want[static_cast<std::size_t>(r * 16 + b)]) << "row " << r << " byte " << b;
            } else {
                EXPECT_EQ(got, 0xEE) << "padding of row " << r << " written";
            }
        }
    }
}

TEST(Nv12Packing, RefusesHeightsWithoutWholeChromaRows) {
    Image422 p;
    p.create(16, 10);  // even, but 5 rows a field: no whole chroma rows per field
    std::vector<std::uint8_t> out(16 * 15);
    Nv12Scratch s;
    EXPECT_THROW(pack_nv12(p, ChromaSiting::interlaced, out.data(), 16, s), std::invalid_argument);
    EXPECT_NO_THROW(pack_nv12(p, ChromaSiting::progressive, out.data(), 16, s));
    p.create(16, 7);
    EXPECT_THROW(pack_nv12(p, ChromaSiting::progressive, out.data(), 16, s), std::invalid_argument);
    p.create(16, 8);
    EXPECT_THROW(pack_nv12(p, ChromaSiting::progressive, out.data(), 8, s), std::invalid_argument);
    EXPECT_THROW(pack_422(p, PackedFormat::nv12, out.data(), 32), std::invalid_argument);
}

TEST(Nv12Packing, KeySignalHasNeutralChroma) {
    cv::Mat m(4, 8, CV_8UC1);
    for (int i = 0; i < 32; ++i) {
        m.at<std::uint8_t>(i / 8, i % 8) = static_cast<std::uint8_t>(i * 8);
    }
    std::vector<std::uint8_t> out(8 * 6, 0);
    pack_key(m, PackedFormat::nv12, out.data(), 8);
    for (int i = 0; i < 32; ++i) {
        EXPECT_EQ(out[static_cast<std::size_t>(i)], key_level(static_cast<std::uint8_t>(i * 8)));
    }
    for (std::size_t i = 32; i < out.size(); ++i) {
        EXPECT_EQ(out[i], 128);
    }
}

// swscale with the output chroma row placed explicitly (out_v_chr_pos, in 1/256 of a row: 64 a
// quarter of the way down, 128 midway, 192 three quarters), 4:2:2 input co-sited (0).
std::vector<std::uint8_t> ffmpeg_nv12(const Image422& p, int out_v_chr_pos, bool& ok) {
    const std::string dir = test::temp_dir();
    {
        std::vector<std::uint8_t> planar;
        test::append_plane(planar, p.y);
        test::append_plane(planar, p.cb);
        test::append_plane(planar, p.cr);
        std::ofstream(dir + "/in.yuv", std::ios::binary)
            .write(reinterpret_cast<const char*>(planar.data()), static_cast<std::streamsize>(planar.size()));
    }
    const std::string size = std::to_string(p.width()) + "x" + std::to_string(p.height());
    test_support::run("ffmpeg -nostdin -v error -y -f rawvideo -pix_fmt yuv422p -s " + size + " -i " + dir +
                          "/in.yuv -vf scale=in_v_chr_pos=0:out_v_chr_pos=" + std::to_string(out_v_chr_pos) +
                          ":flags=bilinear+accurate_rnd+full_chroma_int -pix_fmt nv12 -f rawvideo " + dir + "/out.yuv",
                      ok);
    std::ifstream in(dir + "/out.yuv", std::ios::binary);
    std::vector<std::uint8_t> out((std::istreambuf_iterator<char>(in)), {});
    std::filesystem::remove_all(dir);
    return out;
}

TEST(Nv12Packing, FieldSitingAgreesWithFfmpeg) {
    if (!test_support::have_tool("ffmpeg")) {
        GTEST_SKIP() << "ffmpeg is not installed";
    }
    // A smooth vertical ramp (swscale's filter and a two-tap mean agree on it up to rounding),
    // steep enough that the three sitings are 3 levels apart.
    Image422 field;
    field.create(16, 16);
    field.y.setTo(120);
    for (int r = 0; r < 16; ++r) {
        field.cb.row(r).setTo(30 + 12 * r);
        field.cr.row(r).setTo(225 - 12 * r);
    }
    const struct {
        ChromaSiting siting;
        int pos;
    } cases[] = {{ChromaSiting::top_field, 64}, {ChromaSiting::progressive, 128}, {ChromaSiting::bottom_field, 192}};
    for (const auto& c : cases) {
        bool ok = false;
        const std::vector<std::uint8_t> want = ffmpeg_nv12(field, c.pos, ok);
        ASSERT_TRUE(ok);
        const std::vector<std::uint8_t> got = pack(field, c.siting);
        ASSERT_EQ(got.size(), want.size());
        // Luma exactly; chroma within one level, except the first and last chroma rows, where
        // swscale's filter reaches past the picture's edge.
        for (std::size_t i = 0; i < 16 * 16; ++i) {
            ASSERT_EQ(got[i], want[i]) << "luma byte " << i;
        }
        for (int j = 1; j < 7; ++j) {
            for (int b = 0; b < 16; ++b) {
                const std::size_t i = 16 * 16 + static_cast<std::size_t>(16 * j + b);
                EXPECT_LE(std::abs(int{got[i]} - int{want[i]}), 1)
                    << "chroma row " << j << " byte " << b << " at out_v_chr_pos " << c.pos;
            }
        }
    }
}

}  // namespace
}  // namespace vset::sinks
