// make_sink: [[sink]] tables to sinks, and config errors that point at the right line.
#include <gtest/gtest.h>

#include "config/reader.hpp"
#include "sinks/sink.hpp"

namespace vset::sinks {
namespace {

std::unique_ptr<Sink> build(const std::string& toml, std::size_t which = 0) {
    auto doc = config::Document::parse_string(toml, "vset.toml");
    auto sinks = doc->root().tables("sink");
    return make_sink(sinks.at(which));
}

// The error make_sink throws, as "file:line:col: 'key': what".
config::ConfigError error_of(const std::string& toml) {
    try {
        build(toml);
    } catch (const config::ConfigError& e) {
        return e;
    }
    ADD_FAILURE() << "no ConfigError for:\n" << toml;
    return config::ConfigError("", 0, 0, "", "");
}

TEST(MakeSink, BuildsEachType) {
    const std::string toml = R"([[sink]]
type = "y4m"
path = "/tmp/program.y4m"

[[sink]]
type = "raw"
name = "key-pipe"
content = "matte"
path = "/tmp/key.fifo"
pixel_format = "yuyv"
queue_frames = 8

[[sink]]
type = "v4l2"
device = "/dev/video9"
pixel_format = "uyvy"
field = "progressive"
)";
    auto y4m = build(toml, 0);
    EXPECT_EQ(y4m->name(), "y4m");
    EXPECT_EQ(y4m->content(), SinkContent::program);
    auto raw = build(toml, 1);
    EXPECT_EQ(raw->name(), "key-pipe");
    EXPECT_EQ(raw->content(), SinkContent::matte);
    auto v4l2 = build(toml, 2);
    EXPECT_EQ(v4l2->name(), "v4l2");
    EXPECT_EQ(v4l2->health().state, "closed");  // nothing is opened by make_sink
}

TEST(MakeSink, UnknownTypeIsReportedAtItsLine) {
    const auto e = error_of("[[sink]]\nname = \"a\"\ntype = \"ndi\"\npath = \"x\"\n");
    EXPECT_EQ(e.line, 3);
    EXPECT_EQ(e.key, "sink[0].type");
    EXPECT_NE(std::string(e.what()).find("expected one of \"y4m\", \"raw\", \"v4l2\", got \"ndi\""), std::string::npos)
        << e.what();
}

TEST(MakeSink, UnknownKeyIsReportedAtItsLine) {
    const auto e = error_of("[[sink]]\ntype = \"y4m\"\npath = \"a.y4m\"\n\ndevice = \"/dev/video9\"\n");
    EXPECT_EQ(e.line, 5);
    EXPECT_EQ(e.key, "sink[0].device");
    EXPECT_NE(std::string(e.what()).find("unknown key"), std::string::npos);
    // A v4l2-only key on a raw sink, and a misspelling.
    EXPECT_EQ(error_of("[[sink]]\ntype = \"raw\"\npath = \"p\"\nfield = \"auto\"\n").line, 4);
    EXPECT_EQ(error_of("[[sink]]\ntype = \"raw\"\npaht = \"p\"\npath = \"p\"\n").key, "sink[0].paht");
}

TEST(MakeSink, MissingPathIsReportedAtTheTable) {
    const auto e = error_of("# sinks\n\n[[sink]]\ntype = \"raw\"\npixel_format = \"uyvy\"\n");
    EXPECT_EQ(e.line, 3);  // the [[sink]] header: the key is not there to point at
    EXPECT_EQ(e.key, "sink[0].path");
    EXPECT_NE(std::string(e.what()).find("missing"), std::string::npos);
    EXPECT_EQ(error_of("[[sink]]\ntype = \"y4m\"\npath = \"\"\n").line, 3);
    EXPECT_EQ(error_of("[[sink]]\ntype = \"v4l2\"\n").key, "sink[0].device");
}

TEST(MakeSink, BadValuesAreReportedAtTheirLine) {
    EXPECT_EQ(error_of("[[sink]]\ntype = \"raw\"\npath = \"p\"\nqueue_frames = 1\n").line, 4);
    EXPECT_EQ(error_of("[[sink]]\ntype = \"raw\"\npath = \"p\"\npixel_format = \"v210\"\n").line, 4);
    EXPECT_EQ(error_of("[[sink]]\ntype = \"y4m\"\npath = \"p\"\ncontent = \"fill\"\n").line, 4);
    EXPECT_EQ(error_of("[[sink]]\ntype = \"v4l2\"\ndevice = \"/dev/video9\"\nfield = \"tff\"\n").line, 4);
    EXPECT_EQ(error_of("[[sink]]\ntype = \"y4m\"\nname = \"\"\npath = \"p\"\n").key, "sink[0].name");
}

TEST(MakeSink, V4l2KeysOfThisVersion) {
    const std::string toml = R"([[sink]]
type = "v4l2"
device = "/dev/video1"
pixel_format = "nv12"
field = "alternate"
io = "mmap"
signal = "keep"
connector = "HDMI"
fill = "slate"
)";
    EXPECT_EQ(build(toml)->health().state, "closed");
    for (const char* field : {"auto", "progressive", "interlaced", "sequential", "alternate"}) {
        EXPECT_NO_THROW(
            build(std::string("[[sink]]\ntype = \"v4l2\"\ndevice = \"/dev/video1\"\nfield = \"") + field + "\"\n"))
            << field;
    }
}

TEST(MakeSink, V4l2BadSettingsAreReportedAtTheirLine) {
    const std::string head = "[[sink]]\ntype = \"v4l2\"\ndevice = \"/dev/video1\"\n";
    EXPECT_EQ(error_of(head + "io = \"userptr\"\n").line, 4);
    EXPECT_EQ(error_of(head + "io = \"userptr\"\n").key, "sink[0].io");
    EXPECT_EQ(error_of(head + "signal = \"ntsc\"\n").key, "sink[0].signal");
    EXPECT_EQ(error_of(head + "fill = \"black\"\n").key, "sink[0].fill");
    EXPECT_EQ(error_of(head + "pixel_format = \"nv21\"\n").key, "sink[0].pixel_format");
    EXPECT_EQ(error_of(head + "connector = 3\n").key, "sink[0].connector");
    // Combinations no device can carry, refused before anything is opened.
    const auto alt = error_of(head + "io = \"write\"\nfield = \"alternate\"\n");
    EXPECT_EQ(alt.key, "sink[0].field");
    EXPECT_NE(std::string(alt.what()).find("needs mmap streaming"), std::string::npos) << alt.what();
    const auto seq = error_of(head + "pixel_format = \"nv12\"\nfield = \"sequential\"\n");
    EXPECT_EQ(seq.key, "sink[0].field");
    EXPECT_NE(std::string(seq.what()).find("no NV12 layout"), std::string::npos) << seq.what();
    // The cadence keys belong to V4L2 sinks only.
    EXPECT_EQ(error_of("[[sink]]\ntype = \"raw\"\npath = \"p\"\nfill = \"slate\"\n").key, "sink[0].fill");
}

}  // namespace
}  // namespace vset::sinks
