#include "config/reader.hpp"

#include <gtest/gtest.h>

namespace vset::config {
namespace {

std::shared_ptr<Document> doc(const char* text) {
    return Document::parse_string(text, "test.toml");
}

// Runs `f` and returns the ConfigError it throws (failing the test if it throws none).
template <class F>
ConfigError error_of(F&& f) {
    try {
        f();
    } catch (const ConfigError& e) {
        return e;
    }
    ADD_FAILURE() << "no ConfigError thrown";
    return ConfigError("", 0, 0, "", "");
}

TEST(ConfigReader, ReadsTypedValuesWithDefaults) {
    auto d = doc("a = 3\nb = 2.5\nc = \"x\"\nd = true\ne = [1, 2.5]\n[t]\nk = 7\n");
    auto root = d->root();
    EXPECT_EQ(root.integer("a", 0, 0, 10), 3);
    EXPECT_DOUBLE_EQ(root.number("b", 0, 0, 10), 2.5);
    EXPECT_DOUBLE_EQ(root.number("a", 0, 0, 10), 3.0);  // an integer is a valid number
    EXPECT_EQ(root.string("c", ""), "x");
    EXPECT_TRUE(root.boolean("d", false));
    EXPECT_EQ(root.numbers("e", 1, 4, 0, 10), (std::vector<double>{1, 2.5}));
    EXPECT_EQ(root.integer("missing", 42, 0, 100), 42);
    auto t = root.table("t");
    ASSERT_TRUE(t.has_value());
    EXPECT_EQ(t->path(), "t");
    EXPECT_EQ(t->integer("k", 0, 0, 10), 7);
    t->finish();
    root.finish();
}

TEST(ConfigReader, WrongTypeNamesFileLineColumnKeyAndExpectation) {
    auto d = doc("[video]\nformat = \"1080i59.94\"\n\n[timing]\nvideo_delay_fields = \"two\"\n");
    auto root = d->root();
    auto timing = root.table("timing");
    const auto e = error_of([&] { timing->integer("video_delay_fields", 2, 0, 16); });
    EXPECT_EQ(e.file, "test.toml");
    EXPECT_EQ(e.line, 5);
    EXPECT_EQ(e.column, 22);
    EXPECT_EQ(e.key, "timing.video_delay_fields");
    EXPECT_EQ(std::string(e.what()),
              "test.toml:5:22: 'timing.video_delay_fields': expected an integer from 0 to 16, got a string");
}

TEST(ConfigReader, OutOfRangeAndBadChoice) {
    auto d = doc("port = 70000\nmode = \"fast\"\nratio = inf\n");
    auto root = d->root();
    EXPECT_NE(std::string(error_of([&] { root.integer("port", 0, 1, 65535); }).what()).find("got 70000"),
              std::string::npos);
    const auto c = error_of([&] { root.choice("mode", "linear", {"linear", "nearest"}); });
    EXPECT_EQ(c.line, 2);
    EXPECT_NE(std::string(c.what()).find("expected one of \"linear\", \"nearest\", got \"fast\""), std::string::npos);
    EXPECT_EQ(error_of([&] { root.number("ratio", 0, 0, 10); }).key, "ratio");  // inf is never in range
}

TEST(ConfigReader, UnknownKeysAreRejectedWhereTheyStand) {
    auto d = doc("[[sink]]\ntype = \"y4m\"\npaht = \"x.y4m\"\n");
    auto root = d->root();
    auto sinks = root.tables("sink");
    ASSERT_EQ(sinks.size(), 1u);
    EXPECT_EQ(sinks[0].string("type", ""), "y4m");
    const auto e = error_of([&] { sinks[0].finish(); });
    EXPECT_EQ(e.line, 3);
    EXPECT_EQ(e.column, 1);
    EXPECT_EQ(e.key, "sink[0].paht");
    root.finish();  // the root itself only has "sink", which was read
}

TEST(ConfigReader, MissingRequiredKeyPointsAtItsTable) {
    auto d = doc("x = 1\n[source]\nname = \"a\"\n");
    auto root = d->root();
    root.integer("x", 0, 0, 5);
    auto s = root.table("source");
    const auto e = error_of([&] { s->require_string("type"); });
    EXPECT_EQ(e.key, "source.type");
    EXPECT_EQ(e.line, 2);  // the [source] header
    EXPECT_NE(std::string(e.what()).find("missing"), std::string::npos);
}

TEST(ConfigReader, ArrayErrors) {
    auto d = doc("a = [1, \"two\"]\nb = [1, 2, 3]\nc = 5\nd = [1, 2]\n");
    auto root = d->root();
    EXPECT_NE(std::string(error_of([&] { root.numbers("a", 1, 4, 0, 10); }).what()).find("a string"),
              std::string::npos);
    EXPECT_NE(std::string(error_of([&] { root.numbers("b", 1, 2, 0, 10); }).what()).find("3 elements"),
              std::string::npos);
    EXPECT_NE(std::string(error_of([&] { root.numbers("c", 1, 2, 0, 10); }).what()).find("an integer"),
              std::string::npos);
    EXPECT_NE(std::string(error_of([&] { root.tables("d"); }).what()).find("array of tables"), std::string::npos);
}

TEST(ConfigReader, SyntaxErrorsCarryTheParserLocation) {
    const auto e = error_of([] { doc("a = 1\nb = = 2\n"); });
    EXPECT_EQ(e.file, "test.toml");
    EXPECT_EQ(e.line, 2);
    EXPECT_GT(e.column, 0);
    const auto f = error_of([] { Document::parse_file("/nonexistent/vsetd.toml"); });
    EXPECT_NE(std::string(f.what()).find("cannot open"), std::string::npos);
}

}  // namespace
}  // namespace vset::config
