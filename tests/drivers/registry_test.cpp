#include <string>

#include <gtest/gtest.h>

#include "config/reader.hpp"
#include "drivers/freed_udp.hpp"
#include "drivers/source.hpp"
#include "tests/support/source_table.hpp"
#include "tracking/camera.hpp"

namespace vset::drivers {
namespace {

using test_support::source_table;

TEST(DriverRegistry, FindsFreedUdp) {
    const DriverInfo* d = find_driver("freed-udp");
    ASSERT_NE(d, nullptr);
    EXPECT_EQ(d->type, "freed-udp");
    EXPECT_EQ(d->description, "FreeD D1 over UDP");
    EXPECT_NE(find_driver("freed-serial"), nullptr);
    EXPECT_EQ(find_driver("freed-smoke-signals"), nullptr);
    EXPECT_EQ(find_driver(""), nullptr);
    EXPECT_FALSE(drivers().empty());
}

TEST(DriverRegistry, FactoryBuildsAnUnstartedNamedSource) {
    auto doc = config::Document::parse_string("[[source]]\ntype = \"freed-udp\"\nname = \"crane\"\nport = 40001\n",
                                              "test.toml");
    config::Table t = source_table(doc);
    auto src = find_driver("freed-udp")->make("crane", t);
    ASSERT_NE(src, nullptr);
    EXPECT_EQ(src->name(), "crane");
    EXPECT_EQ(src->health().state, "stopped");
}

TEST(FreedUdpConfig, DefaultsAndLensTable) {
    auto doc = config::Document::parse_string(
        "[[source]]\n"
        "type = \"freed-udp\"\n"
        "name = \"a\"\n"
        "bind = \"0.0.0.0\"\n"
        "port = 6301\n"
        "camera_id = 3\n"
        "latency_ms = 12.5\n"
        "[source.lens]\n"
        "zoom = [0, 1000, 4000]\n"
        "hfov_deg = [50, 20, 4]\n",
        "test.toml");
    config::Table t = source_table(doc);
    const FreedUdpSettings s = freed_udp_settings_from(t);
    EXPECT_EQ(s.bind, "0.0.0.0");
    EXPECT_EQ(s.port, 6301);
    EXPECT_EQ(s.camera_id, 3);
    EXPECT_EQ(s.latency.ns, 12'500'000);
    EXPECT_DOUBLE_EQ(s.lens.hfov_for_zoom(500), tracking::deg_to_rad(35.0));
    EXPECT_DOUBLE_EQ(s.lens.hfov_for_zoom(4000), tracking::deg_to_rad(4.0));

    auto bare = config::Document::parse_string("[[source]]\ntype = \"freed-udp\"\n", "bare.toml");
    config::Table b = source_table(bare);
    const FreedUdpSettings d = freed_udp_settings_from(b);
    EXPECT_EQ(d.bind, "127.0.0.1");
    EXPECT_EQ(d.port, 40000);
    EXPECT_EQ(d.camera_id, freed::kAnyCamera);
    EXPECT_EQ(d.latency.ns, 0);
    EXPECT_DOUBLE_EQ(d.lens.hfov_for_zoom(0), tracking::deg_to_rad(60.0));
    EXPECT_DOUBLE_EQ(d.lens.hfov_for_zoom(65536), tracking::deg_to_rad(5.0));

    auto odd = config::Document::parse_string("[[source]]\ntype = \"freed-udp\"\nlatency_ms = 4.35\n", "odd.toml");
    config::Table o = source_table(odd);
    EXPECT_EQ(freed_udp_settings_from(o).latency.ns, 4'350'000);

    auto allow = config::Document::parse_string(
        "[[source]]\ntype = \"freed-udp\"\nallowed_senders = [\"127.0.0.1\", \"192.0.2.7\"]\n", "allow.toml");
    config::Table a = source_table(allow);
    EXPECT_EQ(freed_udp_settings_from(a).allowed_senders, (std::vector<std::string>{"127.0.0.1", "192.0.2.7"}));
}

// Parses `body` as the one [[source]] table and expects a ConfigError at `line` naming `key`.
void expect_config_error(const std::string& body, int line, const std::string& key) {
    auto doc = config::Document::parse_string("[[source]]\ntype = \"freed-udp\"\n" + body, "bad.toml");
    config::Table t = source_table(doc);
    try {
        (void)freed_udp_settings_from(t);
        ADD_FAILURE() << "no error for:\n" << body;
    } catch (const config::ConfigError& e) {
        EXPECT_EQ(e.file, "bad.toml");
        EXPECT_EQ(e.line, line) << e.what();
        EXPECT_EQ(e.key, key) << e.what();
    }
}

TEST(FreedUdpConfig, ErrorsAreLocated) {
    expect_config_error("port = 0\n", 3, "source[0].port");
    expect_config_error("port = 70000\n", 3, "source[0].port");
    expect_config_error("camera_id = 256\n", 3, "source[0].camera_id");
    expect_config_error("latency_ms = -1\n", 3, "source[0].latency_ms");
    expect_config_error("bind = \"localhost\"\n", 3, "source[0].bind");
    expect_config_error("prot = 40000\n", 3, "source[0].prot");
    expect_config_error("allowed_senders = [\"127.0.0.1\", \"10.0.0.300\"]\n", 3, "source[0].allowed_senders");
    expect_config_error("allowed_senders = \"127.0.0.1\"\n", 3, "source[0].allowed_senders");
    expect_config_error("[source.lens]\nzoom = [0, 10]\nhfov_deg = [40, 40]\n", 5, "source[0].lens.hfov_deg");
    expect_config_error("[source.lens]\nzoom = [0, 10]\nhfov_deg = [40, 30]\nfocus = [1, 2]\n", 6,
                        "source[0].lens.focus");
}

}  // namespace
}  // namespace vset::drivers
