// [control]: addresses, the refusal of network exposure without a token, the bearer check, and
// the server itself in-process (TCP on a free loopback port, a Unix socket in a temp dir) serving
// what the board holds.
#include "daemon/control_server.hpp"

#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <string>

#include <httplib.h>
#include <nlohmann/json.hpp>

#include "config/reader.hpp"
#include "daemon/studio.hpp"
#include "process.hpp"

namespace vset::daemon {
namespace {

using nlohmann::json;

ControlSettings settings_of(const std::string& toml) {
    const auto doc = config::Document::parse_string(toml, "control.toml");
    config::Table root = doc->root();
    auto t = root.table("control");
    return control_settings_from(*t);
}

std::string config_error(const std::string& toml) {
    try {
        settings_of(toml);
    } catch (const config::ConfigError& e) {
        return e.what();
    }
    return "no error";
}

TEST(ControlAddress, ParsesTheThreeForms) {
    std::string why;
    auto a = parse_control_address("127.0.0.1:8787", why);
    ASSERT_TRUE(a) << why;
    EXPECT_FALSE(a->unix_socket);
    EXPECT_EQ(a->host, "127.0.0.1");
    EXPECT_EQ(a->port, 8787);
    EXPECT_TRUE(a->loopback());
    EXPECT_EQ(a->text(), "127.0.0.1:8787");
    a = parse_control_address("[::1]:9000", why);
    ASSERT_TRUE(a) << why;
    EXPECT_EQ(a->host, "::1");
    EXPECT_TRUE(a->loopback());
    EXPECT_EQ(a->text(), "[::1]:9000");
    a = parse_control_address("unix:/run/vset/vsetd.sock", why);
    ASSERT_TRUE(a) << why;
    EXPECT_TRUE(a->unix_socket);
    EXPECT_EQ(a->path, "/run/vset/vsetd.sock");
    EXPECT_TRUE(a->loopback());
    EXPECT_TRUE(parse_control_address("localhost:0", why)->loopback());
    EXPECT_TRUE(parse_control_address("127.3.2.1:80", why)->loopback());  // all of 127/8
    EXPECT_FALSE(parse_control_address("0.0.0.0:8787", why)->loopback());
    EXPECT_FALSE(parse_control_address("192.168.1.20:8787", why)->loopback());
    EXPECT_FALSE(parse_control_address("[::]:8787", why)->loopback());
    EXPECT_FALSE(parse_control_address("[::ffff:10.0.0.1]:8787", why)->loopback());
}

TEST(ControlAddress, RefusesWhatIsNoAddress) {
    std::string why;
    for (const char* bad : {"8787", "127.0.0.1", "127.0.0.1:", "127.0.0.1:65536", "127.0.0.1:-1", "127.0.0.1:80x",
                            "studio-host:8787", "[::1:8787", "[nonsense]:1", "unix:", "unix:relative/path", ""}) {
        why.clear();
        EXPECT_FALSE(parse_control_address(bad, why)) << bad;
        EXPECT_FALSE(why.empty()) << bad;
    }
    EXPECT_FALSE(parse_control_address("unix:/" + std::string(200, 'a'), why));
    EXPECT_NE(why.find("at most"), std::string::npos) << why;
}

TEST(ControlSettings, DefaultsAndKeys) {
    const ControlSettings c = settings_of("[control]\n");
    EXPECT_TRUE(c.enabled);
    EXPECT_EQ(c.listen.text(), kDefaultControlAddress);
    EXPECT_TRUE(c.token.empty());
    EXPECT_DOUBLE_EQ(c.publish_interval_s, 0.1);
    const ControlSettings d =
        settings_of("[control]\nenabled = false\nlisten = \"unix:/tmp/x.sock\"\npublish_ms = 250\n");
    EXPECT_FALSE(d.enabled);
    EXPECT_TRUE(d.listen.unix_socket);
    EXPECT_DOUBLE_EQ(d.publish_interval_s, 0.25);
}

TEST(ControlSettings, NetworkExposureNeedsAToken) {
    const std::string e = config_error("[control]\nlisten = \"0.0.0.0:8787\"\n");
    EXPECT_NE(e.find("control.toml:2"), std::string::npos) << e;
    EXPECT_NE(e.find("control.listen"), std::string::npos) << e;
    EXPECT_NE(e.find("not a loopback address"), std::string::npos) << e;
    EXPECT_NE(e.find("token"), std::string::npos) << e;
    const ControlSettings c = settings_of("[control]\nlisten = \"0.0.0.0:8787\"\ntoken = \"0123456789abcdef\"\n");
    EXPECT_EQ(c.token, "0123456789abcdef");
    // Off, it exposes nothing: no token needed.
    EXPECT_FALSE(settings_of("[control]\nenabled = false\nlisten = \"0.0.0.0:8787\"\n").enabled);
}

TEST(ControlSettings, BadValuesAreNamed) {
    EXPECT_NE(config_error("[control]\ntoken = \"short\"\n").find("control.token"), std::string::npos);
    EXPECT_NE(config_error("[control]\ntoken = \"has a space in it 12345\"\n").find("printable"), std::string::npos);
    EXPECT_NE(config_error("[control]\nlisten = \"studio:80\"\n").find("control.listen"), std::string::npos);
    EXPECT_NE(config_error("[control]\npublish_ms = 1\n").find("control.publish_ms"), std::string::npos);
    EXPECT_NE(config_error("[control]\nlisten = 8787\n").find("control.listen"), std::string::npos);
    EXPECT_NE(config_error("[control]\nport = 8787\n").find("port"), std::string::npos);  // unknown key
}

TEST(ControlSettings, BearerComparison) {
    const std::string token = "0123456789abcdef";
    EXPECT_TRUE(authorized("Bearer 0123456789abcdef", token));
    EXPECT_FALSE(authorized("Bearer 0123456789abcdeF", token));
    EXPECT_FALSE(authorized("Bearer 0123456789abcde", token));
    EXPECT_FALSE(authorized("Bearer 0123456789abcdef0", token));
    EXPECT_FALSE(authorized("0123456789abcdef", token));
    EXPECT_FALSE(authorized("Basic 0123456789abcdef", token));
    EXPECT_FALSE(authorized("", token));
}

// A studio with nothing in it: the server serves the board and the (absent) devices.
struct Fixture {
    Studio studio;
    StatusBoard board;
    explicit Fixture(std::uint64_t delivered) {
        studio.config_name = "fixture.toml";
        board.staging().delivered = delivered;
        board.staging().format = "720p59.94";
        EXPECT_TRUE(board.try_publish());
    }
};

ControlSettings tcp_settings(const std::string& token = "") {
    ControlSettings c;
    c.enabled = true;
    std::string why;
    c.listen = *parse_control_address("127.0.0.1:0", why);
    c.token = token;
    return c;
}

TEST(ControlServer, ServesStatusAndMetricsOnAFreeLoopbackPort) {
    Fixture f(321);
    ControlServer server(tcp_settings(), f.studio, f.board, nullptr);
    server.start();
    ASSERT_GT(server.address().port, 0);
    httplib::Client c("127.0.0.1", server.address().port);
    auto r = c.Get("/status");
    ASSERT_TRUE(r) << httplib::to_string(r.error());
    EXPECT_EQ(r->status, 200);
    EXPECT_EQ(r->get_header_value("Content-Type"), "application/json");
    const json j = json::parse(r->body);
    EXPECT_EQ(j["fields"]["delivered"], 321);
    EXPECT_EQ(j["video"]["format"], "720p59.94");
    EXPECT_EQ(j["daemon"]["config"], "fixture.toml");
    EXPECT_EQ(j["daemon"]["pid"], getpid());
    // A newer publication is what the next request sees.
    f.board.staging().delivered = 322;
    ASSERT_TRUE(f.board.try_publish());
    EXPECT_EQ(json::parse(c.Get("/status")->body)["fields"]["delivered"], 322);
    r = c.Get("/metrics");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 200);
    EXPECT_EQ(r->get_header_value("Content-Type"), "text/plain; version=0.0.4; charset=utf-8");
    EXPECT_NE(r->body.find("\nvset_fields_delivered_total 322\n"), std::string::npos) << r->body;
    r = c.Get("/nothing-here");
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 404);
    server.stop();
    EXPECT_FALSE(httplib::Client("127.0.0.1", server.address().port).Get("/status"));
}

TEST(ControlServer, TokenIsRequiredWhenSet) {
    Fixture f(5);
    const std::string token = "s3cret-token-0123456789";
    ControlServer server(tcp_settings(token), f.studio, f.board, nullptr);
    server.start();
    httplib::Client c("127.0.0.1", server.address().port);
    for (const char* path : {"/status", "/metrics", "/nothing-here"}) {
        auto r = c.Get(path);
        ASSERT_TRUE(r);
        EXPECT_EQ(r->status, 401) << path;
        EXPECT_EQ(r->get_header_value("WWW-Authenticate"), "Bearer realm=\"vsetd\"");
        EXPECT_EQ(r->body.find("delivered"), std::string::npos);
        r = c.Get(path, {{"Authorization", "Bearer wrong-token-0123456789"}});
        ASSERT_TRUE(r);
        EXPECT_EQ(r->status, 401) << path;
    }
    auto r = c.Get("/status", {{"Authorization", "Bearer " + token}});
    ASSERT_TRUE(r);
    EXPECT_EQ(r->status, 200);
    EXPECT_EQ(json::parse(r->body)["fields"]["delivered"], 5);
}

TEST(ControlServer, BusyPortIsANamedError) {
    Fixture f(0);
    ControlServer first(tcp_settings(), f.studio, f.board, nullptr);
    first.start();
    ControlSettings same = tcp_settings();
    same.listen.port = first.address().port;
    ControlServer second(same, f.studio, f.board, nullptr);
    try {
        second.start();
        ADD_FAILURE() << "a second server on the same port started";
    } catch (const std::runtime_error& e) {
        EXPECT_NE(std::string(e.what()).find("cannot listen on 127.0.0.1:" + std::to_string(same.listen.port)),
                  std::string::npos)
            << e.what();
    }
}

ControlSettings unix_settings(const std::string& path) {
    ControlSettings c;
    c.enabled = true;
    c.listen.unix_socket = true;
    c.listen.path = path;
    return c;
}

TEST(ControlServer, UnixSocketIs0660AndRemovedAtStop) {
    Fixture f(77);
    const std::string path = testing::make_temp_dir("control") + "/vsetd.sock";
    {
        ControlServer server(unix_settings(path), f.studio, f.board, nullptr);
        server.start();
        struct stat st {};
        ASSERT_EQ(lstat(path.c_str(), &st), 0);
        EXPECT_TRUE(S_ISSOCK(st.st_mode));
        EXPECT_EQ(st.st_mode & 0777, 0660u);
        httplib::Client c(path);
        c.set_address_family(AF_UNIX);
        auto r = c.Get("/status");
        ASSERT_TRUE(r) << httplib::to_string(r.error());
        EXPECT_EQ(json::parse(r->body)["fields"]["delivered"], 77);
        // A second daemon on the same socket is refused, and the first keeps it.
        ControlServer second(unix_settings(path), f.studio, f.board, nullptr);
        EXPECT_THROW(second.start(), std::runtime_error);
        EXPECT_TRUE(c.Get("/status"));
    }
    struct stat st {};
    EXPECT_NE(lstat(path.c_str(), &st), 0) << "the socket was left behind";
}

TEST(ControlServer, StaleSocketIsReplacedOtherFilesAreNot) {
    Fixture f(1);
    const std::string dir = testing::make_temp_dir("control");
    // A socket nobody listens on: what a daemon killed with SIGKILL leaves.
    const std::string stale = dir + "/stale.sock";
    {
        const int fd = socket(AF_UNIX, SOCK_STREAM, 0);
        sockaddr_un a{};
        a.sun_family = AF_UNIX;
        stale.copy(a.sun_path, sizeof a.sun_path - 1);
        ASSERT_EQ(bind(fd, reinterpret_cast<const sockaddr*>(&a), sizeof a), 0);
        close(fd);
    }
    ControlServer server(unix_settings(stale), f.studio, f.board, nullptr);
    EXPECT_NO_THROW(server.start());
    server.stop();
    const std::string plain = dir + "/notes.txt";
    testing::write_file(plain, "not a socket");
    ControlServer other(unix_settings(plain), f.studio, f.board, nullptr);
    try {
        other.start();
        ADD_FAILURE() << "listened over a regular file";
    } catch (const std::runtime_error& e) {
        EXPECT_NE(std::string(e.what()).find("exists and is not a socket"), std::string::npos) << e.what();
    }
    EXPECT_EQ(testing::read_file(plain), "not a socket");
    ControlServer nodir(unix_settings(dir + "/no/such/dir.sock"), f.studio, f.board, nullptr);
    EXPECT_THROW(nodir.start(), std::runtime_error);
}

}  // namespace
}  // namespace vset::daemon
