// Live reload of a running daemon, as `systemctl reload vsetd` does it: vsetd with the simulated
// studio (a FreeD head inside the daemon) and a NOTIFY_SOCKET of the test's own; the config is
// rewritten (a source latency and a scene effect, both live) and SIGHUP applies them, seen in
// /status; a broken config is refused with the loader's message while the daemon keeps running
// the old one; `vsetctl reload` says which keys need a restart. The run ends with no field
// skipped.
#include <signal.h>

#include <gtest/gtest.h>

#include <chrono>
#include <string>
#include <thread>

#include <httplib.h>
#include <nlohmann/json.hpp>

#include "notify_socket.hpp"
#include "process.hpp"

namespace vset {
namespace {

using nlohmann::json;

std::string studio(int udp_port, int tcp_port, const std::string& latency_ms, const std::string& format = "576i50") {
    return "[video]\nformat = \"" + format +
           "\"\n[input]\ntype = \"sim\"\n"
           "[[source]]\nname = \"head\"\ntype = \"freed-udp\"\nbind = \"127.0.0.1\"\nport = " +
           std::to_string(udp_port) + "\nsample_rate = \"50\"\nlatency_ms = " + latency_ms +
           "\n[[sim.freed]]\nhost = \"127.0.0.1\"\nport = " + std::to_string(udp_port) +
           "\nrate = \"50\"\n[[sink]]\ntype = \"raw\"\nname = \"program\"\npath = \"/dev/null\"\n"
           "[control]\nlisten = \"127.0.0.1:" +
           std::to_string(tcp_port) + "\"\n[render]\nscene = \"scene.toml\"\n";
}

const std::string kColour =
    "[colour]\nlive_black = [0.03, 0.025, 0.04]\nlive_white = [0.85, 0.8, 0.7]\nset_black = [0.01, 0.012, 0.008]\n"
    "set_white = [0.9, 0.88, 0.86]\n";

json status(httplib::Client& c) {
    const auto r = c.Get("/status");
    return r && r->status == 200 ? json::parse(r->body) : json();
}

// Polls /status until `done` holds (or 20 s pass); the last status.
template <class Pred>
json status_when(httplib::Client& c, Pred done) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    json j;
    while (std::chrono::steady_clock::now() < end) {
        j = status(c);
        if (!j.is_null() && done(j)) {
            break;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    return j;
}

TEST(Reload, SighupAppliesLiveKeysRefusesABrokenConfigAndNamesRestartKeys) {
    const std::string dir = testing::make_temp_dir("reload");
    const int udp = testing::free_udp_port();
    const int tcp = testing::free_tcp_port();
    const std::string cfg = dir + "/vsetd.toml";
    testing::write_file(dir + "/scene.toml", "[scene]\neffects = []\n" + kColour);
    testing::write_file(cfg, studio(udp, tcp, "0"));
    testing::NotifySocket sock(dir + "/notify.sock");
    testing::Process daemon({testing::binary("daemon/vsetd"), "--config", cfg},
                            {"NOTIFY_SOCKET=" + dir + "/notify.sock"});
    httplib::Client c("127.0.0.1", tcp);
    c.set_read_timeout(30, 0);

    json j = status_when(c, [](const json& s) { return s["fields"]["delivered"].get<std::uint64_t>() > 10; });
    ASSERT_FALSE(j.is_null()) << "vsetd never answered on port " << tcp;
    EXPECT_EQ(j["reload"]["requests"], 0);
    EXPECT_EQ(j["reload"]["in_effect"]["source_latency_ms"]["head"], 0.0);
    EXPECT_TRUE(j["render"]["passes"].empty());
    std::vector<std::string> said;
    sock.read_until(said, 20.0, [](const auto& m) { return testing::index_of(m, "READY=1") < m.size(); });
    said.clear();

    // Live: the head's latency and an effect of the scene.
    testing::write_file(dir + "/scene.toml", "[scene]\neffects = [\"colour_match\"]\n" + kColour);
    testing::write_file(cfg, studio(udp, tcp, "15"));
    daemon.send_signal(SIGHUP);
    j = status_when(c, [](const json& s) { return s["reload"]["requests"] == 1 && !s["render"]["passes"].empty(); });
    const json& last = j["reload"]["last"];
    EXPECT_EQ(last["result"], "applied") << j["reload"];
    EXPECT_EQ(last["applied"], json::array({"source[0].latency_ms", "scene:scene.effects"}));
    EXPECT_TRUE(last["needs_restart"].empty());
    EXPECT_GT(last["field"].get<std::int64_t>(), 0);
    EXPECT_EQ(j["reload"]["in_effect"]["source_latency_ms"]["head"], 15.0);
    ASSERT_EQ(j["render"]["passes"].size(), 1u);
    EXPECT_EQ(j["render"]["passes"][0]["name"], "colour_match");
    // systemd hears the reload begin and end.
    sock.read_until(said, 10.0, [](const auto& m) {
        const std::size_t reloading = testing::index_of(m, "RELOADING=1");
        for (std::size_t i = reloading + 1; i < m.size(); ++i) {
            if (m[i].rfind("READY=1", 0) == 0) {
                return true;
            }
        }
        return false;
    });
    const std::size_t reloading = testing::index_of(said, "RELOADING=1");
    ASSERT_LT(reloading, said.size()) << "no RELOADING=1";
    EXPECT_NE(said[reloading].find("\nMONOTONIC_USEC="), std::string::npos) << said[reloading];
    EXPECT_LT(testing::index_of(said, "READY=1"), said.size());

    // Broken: refused with the loader's message; the running config stays, fields keep flowing.
    testing::write_file(cfg, studio(udp, tcp, "\"fast\""));
    const std::uint64_t before = j["fields"]["delivered"];
    daemon.send_signal(SIGHUP);
    j = status_when(c, [](const json& s) { return s["reload"]["requests"] == 2; });
    EXPECT_EQ(j["reload"]["last"]["result"], "refused") << j["reload"];
    const std::string why = j["reload"]["last"]["message"];
    EXPECT_NE(why.find(cfg + ":"), std::string::npos) << why;
    EXPECT_NE(why.find("'source[0].latency_ms'"), std::string::npos) << why;
    EXPECT_EQ(j["reload"]["refused"], 1);
    EXPECT_EQ(j["reload"]["in_effect"]["source_latency_ms"]["head"], 15.0);
    EXPECT_EQ(j["render"]["passes"][0]["name"], "colour_match");
    j = status_when(c, [&](const json& s) { return s["fields"]["delivered"].get<std::uint64_t>() > before + 25; });
    EXPECT_GT(j["fields"]["delivered"].get<std::uint64_t>(), before + 25) << "fields stopped after the refusal";
    EXPECT_EQ(j["sources"][0]["state"], "running") << j["sources"][0];
    const auto m = c.Get("/metrics");
    ASSERT_TRUE(m);
    EXPECT_NE(m->body.find("\nvset_reloads_total{result=\"applied\"} 1\n"), std::string::npos) << m->body;
    EXPECT_NE(m->body.find("\nvset_reloads_total{result=\"refused\"} 1\n"), std::string::npos) << m->body;

    // vsetctl reload: refused (78), then a format change that needs a restart beside a live key (3).
    auto r =
        testing::run({testing::binary("tools/vsetctl"), "--connect", "127.0.0.1:" + std::to_string(tcp), "reload"});
    EXPECT_EQ(r.exit_code, 78) << r.out << r.err;
    EXPECT_NE(r.err.find("'source[0].latency_ms'"), std::string::npos) << r.err;
    // A live latency, not saved: the reload replaces it with the file's (vsetctl get shows that).
    r = testing::run({testing::binary("tools/vsetctl"), "--connect", "127.0.0.1:" + std::to_string(tcp), "set",
                      "source.head.latency_ms", "9"});
    EXPECT_EQ(r.exit_code, 0) << r.out << r.err;
    EXPECT_EQ(status(c)["control"]["values"]["source.head.latency_ms"], 9.0);
    testing::write_file(cfg, studio(udp, tcp, "20", "720p50"));
    r = testing::run({testing::binary("tools/vsetctl"), "--connect", "127.0.0.1:" + std::to_string(tcp), "reload"});
    EXPECT_EQ(r.exit_code, 3) << r.out << r.err;
    EXPECT_NE(r.out.find("applied source[0].latency_ms"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("needs a restart: video.format"), std::string::npos) << r.out;
    j = status(c);
    EXPECT_EQ(j["reload"]["in_effect"]["source_latency_ms"]["head"], 20.0);
    EXPECT_EQ(j["video"]["format"], "576i50");
    EXPECT_EQ(j["control"]["values"]["source.head.latency_ms"], 20.0) << j["control"];
    EXPECT_TRUE(j["control"]["unsaved"].empty()) << j["control"];
    r = testing::run({testing::binary("tools/vsetctl"), "--connect", "127.0.0.1:" + std::to_string(tcp), "get",
                      "source.head.latency_ms"});
    EXPECT_EQ(r.out.rfind("20", 0), 0u) << r.out << r.err;  // not the 9 set live
    EXPECT_EQ(j["reload"]["requests"], 4);

    daemon.send_signal(SIGTERM);
    const testing::ProcessResult d = daemon.wait(20.0);
    EXPECT_EQ(d.exit_code, 0) << d.err;
    EXPECT_NE(d.out.find("0 skipped"), std::string::npos) << d.out << d.err;
    EXPECT_NE(d.err.find("SIGHUP: reloading " + cfg), std::string::npos) << d.err;
    EXPECT_NE(d.err.find("reload refused, the running config is unchanged: " + cfg), std::string::npos) << d.err;
    EXPECT_NE(d.err.find("needs a restart: video.format"), std::string::npos) << d.err;
    EXPECT_NE(d.err.find("the reload replaced the unsaved changes of source.head.latency_ms"), std::string::npos)
        << d.err;
}

}  // namespace
}  // namespace vset
