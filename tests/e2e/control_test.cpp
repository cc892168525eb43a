// The status interface of a running daemon ([control]): vsetd with the simulated studio (a
// FreeD head inside the daemon) serves /status and /metrics on a free loopback port or a Unix
// socket; the counts grow between fetches, the source is listed with its health, vsetctl reads
// the same, and a token, when configured, is required.
#include <signal.h>
#include <sys/stat.h>

#include <gtest/gtest.h>

#include <chrono>
#include <cstdlib>
#include <string>
#include <thread>

#include <httplib.h>
#include <nlohmann/json.hpp>

#include "process.hpp"

namespace vset {
namespace {

using nlohmann::json;

std::string studio_config(int udp_port, const std::string& control) {
    return "[video]\nformat = \"720p59.94\"\n[input]\ntype = \"sim\"\n"
           "[[source]]\nname = \"head\"\ntype = \"freed-udp\"\nbind = \"127.0.0.1\"\nport = " +
           std::to_string(udp_port) +
           "\nsample_rate = \"59.94\"\n[[sim.freed]]\nhost = \"127.0.0.1\"\nport = " + std::to_string(udp_port) +
           "\nrate = \"59.94\"\n[[sink]]\ntype = \"raw\"\nname = \"program\"\npath = \"" + "/dev/null\"\n[control]\n" +
           control;
}

// GET until the daemon answers (it binds after opening its devices); null result on timeout.
httplib::Result get_when_up(httplib::Client& c, const std::string& path, const httplib::Headers& h = {},
                            double timeout_s = 30.0) {
    const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    for (;;) {
        httplib::Result r = c.Get(path, h);
        if (r || std::chrono::steady_clock::now() > end) {
            return r;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
}

double metric(const std::string& text, const std::string& sample) {
    const std::size_t at = text.find("\n" + sample + " ");
    if (at == std::string::npos) {
        ADD_FAILURE() << "no sample " << sample << " in\n" << text;
        return -1;
    }
    return std::stod(text.substr(at + sample.size() + 2));
}

TEST(Control, StatusMetricsAndVsetctlOnALoopbackPort) {
    const std::string dir = testing::make_temp_dir("control");
    const int tcp = testing::free_tcp_port();
    const std::string addr = "127.0.0.1:" + std::to_string(tcp);
    const std::string cfg = dir + "/control.toml";
    testing::write_file(cfg, studio_config(testing::free_udp_port(), "listen = \"" + addr + "\"\n"));
    testing::Process daemon({testing::binary("daemon/vsetd"), "--config", cfg}, {"NOTIFY_SOCKET="});
    httplib::Client c("127.0.0.1", tcp);
    c.set_read_timeout(5, 0);

    ASSERT_TRUE(get_when_up(c, "/status")) << "vsetd never answered on " << addr;
    std::uint64_t delivered = 0;
    bool head_ok = false;
    for (int i = 0; i < 4; ++i) {
        std::this_thread::sleep_for(std::chrono::milliseconds(400));
        const auto r = c.Get("/status");
        ASSERT_TRUE(r);
        ASSERT_EQ(r->status, 200);
        const json j = json::parse(r->body);
        const std::uint64_t now = j["fields"]["delivered"];
        EXPECT_GT(now, delivered) << "fields did not advance between fetches";
        delivered = now;
        EXPECT_GE(j["fields"]["last_index"].get<std::int64_t>(), j["fields"]["first_index"].get<std::int64_t>());
        EXPECT_EQ(j["video"]["format"], "720p59.94");
        EXPECT_EQ(j["daemon"]["config"], cfg);
        EXPECT_EQ(j["daemon"]["pid"], daemon.pid());
        ASSERT_EQ(j["sources"].size(), 1u);
        const json& head = j["sources"][0];
        EXPECT_EQ(head["name"], "head");
        EXPECT_EQ(head["state"], "running");
        EXPECT_TRUE(head["health"] == "ok" || head["health"] == "degraded") << head;
        head_ok = head_ok || head["health"] == "ok";
        EXPECT_GT(head["samples_accepted"].get<std::uint64_t>(), 0u);
        EXPECT_EQ(j["input"]["name"], "sim-camera");
        EXPECT_EQ(j["sinks"][0]["name"], "program");
        EXPECT_EQ(j["fusion"]["drives"]["orientation"], json::array({"head"}));
        EXPECT_EQ(j["genlock"]["reference"], "free-run");
    }
    EXPECT_TRUE(head_ok) << "the simulated head was never reported healthy";
    EXPECT_GT(json::parse(c.Get("/status")->body)["sources"][0]["rate_hz"].get<double>(), 0.0);

    const auto m1 = c.Get("/metrics");
    ASSERT_TRUE(m1);
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    const auto m2 = c.Get("/metrics");
    ASSERT_TRUE(m2);
    EXPECT_GT(metric(m2->body, "vset_fields_delivered_total"), metric(m1->body, "vset_fields_delivered_total"));
    EXPECT_GT(metric(m2->body, "vset_source_samples_total{source=\"head\"}"),
              metric(m1->body, "vset_source_samples_total{source=\"head\"}"));
    EXPECT_EQ(metric(m2->body, "vset_source_up{source=\"head\"}"), 1.0);
    EXPECT_EQ(metric(m2->body, "vset_fusion_drives{source=\"head\",axis=\"orientation\"}"), 1.0);
    // The live exposition reads back with the Prometheus client's own parser, where installed.
    if (std::system("/usr/bin/python3 -c 'import prometheus_client' > /dev/null 2>&1") == 0) {
        testing::write_file(dir + "/metrics.txt", m2->body);
        const auto p = testing::run({"/bin/sh", "-c",
                                     std::string("/usr/bin/python3 ") + VSET_SOURCE_DIR +
                                         "/tests/daemon/parse_metrics.py < " + dir + "/metrics.txt"});
        EXPECT_EQ(p.exit_code, 0) << p.err;
        EXPECT_NE(p.out.find("\"name\": \"vset_fields_delivered_total\""), std::string::npos) << p.out;
    }

    // vsetctl against the same daemon.
    auto r = testing::run({testing::binary("tools/vsetctl"), "--connect", addr, "status"});
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.out.find("fields:"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("orientation <- head"), std::string::npos) << r.out;
    EXPECT_NE(r.out.find("\nhead "), std::string::npos) << r.out;
    r = testing::run({testing::binary("tools/vsetctl"), "--connect", addr, "get", "fields.delivered"});
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_GE(std::stoull(r.out), delivered);
    r = testing::run({testing::binary("tools/vsetctl"), "--connect", addr, "get", "sources.head.state"});
    EXPECT_EQ(r.out, "running\n");
    r = testing::run({testing::binary("tools/vsetctl"), "get", "sources.0.name"}, 60.0, {"VSET_CONNECT=" + addr});
    EXPECT_EQ(r.out, "head\n") << r.err;
    r = testing::run({testing::binary("tools/vsetctl"), "--connect", addr, "--json", "sources"});
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_EQ(json::parse(r.out)[0]["name"], "head");
    r = testing::run({testing::binary("tools/vsetctl"), "--connect", addr, "get", "sources.crane.state"});
    EXPECT_EQ(r.exit_code, 1);
    EXPECT_NE(r.err.find("no \"sources.crane.state\""), std::string::npos) << r.err;

    daemon.send_signal(SIGTERM);
    const testing::ProcessResult d = daemon.wait(20.0);
    EXPECT_EQ(d.exit_code, 0) << d.err;
    EXPECT_NE(d.err.find("control: serving /status and /metrics on " + addr), std::string::npos) << d.err;
    // Gone: vsetctl says so clearly.
    r = testing::run({testing::binary("tools/vsetctl"), "--connect", addr, "status"});
    EXPECT_EQ(r.exit_code, 69);
    EXPECT_NE(r.err.find("cannot reach vsetd at " + addr), std::string::npos) << r.err;
}

TEST(Control, UnixSocketWithTokenRequiresIt) {
    const std::string dir = testing::make_temp_dir("control");
    const std::string sock = dir + "/vsetd.sock";
    const std::string token = "studio-token-0123456789";
    const std::string cfg = dir + "/control.toml";
    // A scene with colour matching and a white probe: the realism report is in the status.
    testing::write_file(dir + "/scene.toml",
                        "[scene]\neffects = [\"colour_match\"]\n[colour]\nlive_black = [0.03, 0.025, 0.04]\n"
                        "live_white = [0.85, 0.8, 0.7]\nset_black = [0.01, 0.012, 0.008]\n"
                        "set_white = [0.9, 0.88, 0.86]\nwhite_point = [0.0, 3.4, 1.2]\n");
    testing::write_file(
        cfg, studio_config(testing::free_udp_port(), "listen = \"unix:" + sock + "\"\ntoken = \"" + token + "\"\n") +
                 "[render]\nscene = \"scene.toml\"\n");
    testing::Process daemon({testing::binary("daemon/vsetd"), "--config", cfg}, {"NOTIFY_SOCKET="});
    httplib::Client c(sock);
    c.set_address_family(AF_UNIX);
    const httplib::Headers auth{{"Authorization", "Bearer " + token}};
    const auto first = get_when_up(c, "/status", auth);
    ASSERT_TRUE(first) << "vsetd never answered on " << sock;
    EXPECT_EQ(first->status, 200);
    struct stat st {};
    ASSERT_EQ(lstat(sock.c_str(), &st), 0);
    EXPECT_EQ(st.st_mode & 0777, 0660u);

    for (const char* path : {"/status", "/metrics"}) {
        const auto r = c.Get(path);
        ASSERT_TRUE(r);
        EXPECT_EQ(r->status, 401) << path;
        EXPECT_EQ(r->body.find("vset_fields"), std::string::npos);
    }
    // The server is up before the first field: wait for fields to flow.
    for (int i = 0; i < 100 && json::parse(c.Get("/status", auth)->body)["fields"]["delivered"] == 0; ++i) {
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    // The colour match's realism counts fields: judged, or unmeasured with a reason.
    for (int i = 0; i < 30; ++i) {
        const json j = json::parse(c.Get("/status", auth)->body);
        const json& rz = j["render"]["realism"];
        ASSERT_TRUE(rz.is_object()) << j["render"];
        EXPECT_EQ(j["render"]["passes"][0]["name"], "colour_match");
        if (rz["judged"].get<int>() + rz["unmeasured"].get<int>() + rz["no_live_white"].get<int>() > 0) {
            EXPECT_NE(j["render"]["passes"][0]["status"].get<std::string>().find("realism:"), std::string::npos);
            break;
        }
        ASSERT_LT(i, 29) << "the realism report counted no field: " << rz;
        std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    const auto m = c.Get("/metrics", auth);
    ASSERT_TRUE(m);
    EXPECT_EQ(m->status, 200);
    EXPECT_GT(metric(m->body, "vset_fields_delivered_total"), 0.0);
    EXPECT_NE(m->body.find("\nvset_realism_fields_total{outcome=\"judged\"} "), std::string::npos);

    const std::string addr = "unix:" + sock;
    auto r = testing::run({testing::binary("tools/vsetctl"), "--connect", addr, "status"});
    EXPECT_EQ(r.exit_code, 77);
    EXPECT_NE(r.err.find("wants its token"), std::string::npos) << r.err;
    r = testing::run(
        {testing::binary("tools/vsetctl"), "--connect", addr, "--token", "wrong-token-0123456789", "sources"});
    EXPECT_EQ(r.exit_code, 77);
    r = testing::run(
        {testing::binary("tools/vsetctl"), "--connect", addr, "--token", token, "get", "sources.head.name"});
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_EQ(r.out, "head\n");
    r = testing::run({testing::binary("tools/vsetctl"), "--connect", addr, "sources"}, 60.0, {"VSET_TOKEN=" + token});
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.out.find("head"), std::string::npos) << r.out;

    daemon.send_signal(SIGTERM);
    const testing::ProcessResult d = daemon.wait(20.0);
    EXPECT_EQ(d.exit_code, 0) << d.err;
    EXPECT_NE(lstat(sock.c_str(), &st), 0) << "the socket was left behind";
}

// Live adjustments: vsetctl changes the running daemon's keyer and a source's latency; /status
// shows the values, the field loop's acknowledgement and the effect on the matte the daemon makes
// (the preview's statistics, measured on the full-resolution matte of a field keyed after the
// change); a refused value changes nothing; save writes the file and keeps its comments.
json status_of(httplib::Client& c) {
    const auto r = c.Get("/status");
    return r && r->status == 200 ? json::parse(r->body) : json();
}

// Waits until the preview shows a field the loop keyed after every accepted change; its matte.
json matte_after_changes(httplib::Client& c) {
    std::int64_t field_at_change = -1;
    for (int i = 0; i < 200; ++i) {
        const json j = status_of(c);
        const bool applied = j["control"]["applied"] == j["control"]["accepted"];
        if (applied && field_at_change < 0) {
            field_at_change = j["fields"]["last_index"];
        }
        if (field_at_change >= 0 && j["preview"]["field"].get<std::int64_t>() > field_at_change) {
            return j["preview"]["matte"];
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    ADD_FAILURE() << "no preview of a field after the change: " << status_of(c)["preview"];
    return json();
}

TEST(Control, LiveKeyerAndLatencyChangesThroughVsetctl) {
    const std::string dir = testing::make_temp_dir("control-live");
    const int tcp = testing::free_tcp_port();
    const std::string addr = "127.0.0.1:" + std::to_string(tcp);
    const std::string cfg = dir + "/live.toml";
    // The simulated backing, as config/examples/studio-sim.toml keys it.
    const std::string keyer = "[render.keyer]\nbacking = [0.06, 0.42, 0.09]\ngain = 1.2   # the darker corners\n";
    const std::string text =
        studio_config(testing::free_udp_port(), "listen = \"" + addr + "\"\npreview_hz = 5\n") + keyer;
    testing::write_file(cfg, text);
    testing::Process daemon({testing::binary("daemon/vsetd"), "--config", cfg}, {"NOTIFY_SOCKET="});
    httplib::Client c("127.0.0.1", tcp);
    c.set_read_timeout(5, 0);
    ASSERT_TRUE(get_when_up(c, "/status")) << "vsetd never answered on " << addr;
    const auto ctl = [&](std::vector<std::string> args) {
        args.insert(args.begin(), {testing::binary("tools/vsetctl"), "--connect", addr});
        return testing::run(args);
    };

    const json keyed = matte_after_changes(c);
    ASSERT_TRUE(keyed.is_object());
    // The talent on a cleared screen: most of the picture is clear.
    EXPECT_LT(keyed["mean"].get<double>(), 0.5) << keyed;
    EXPECT_GT(keyed["clear"].get<double>(), 0.5) << keyed;
    auto r = ctl({"get", "render.keyer.gain"});
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_EQ(r.out, "1.2\n");

    // A gain of 0.1 leaves the screen nine tenths opaque: the matte is mostly opaque, wherever
    // the camera looks.
    r = ctl({"set", "render.keyer.gain", "0.1"});
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.out.find("render.keyer.gain = 0.1"), std::string::npos) << r.out;
    r = ctl({"set", "source.head.latency_ms", "3.5"});
    EXPECT_EQ(r.exit_code, 0) << r.err;
    const json flooded = matte_after_changes(c);
    ASSERT_TRUE(flooded.is_object());
    EXPECT_GT(flooded["mean"].get<double>(), 0.8) << flooded;
    EXPECT_LT(flooded["clear"].get<double>(), 0.05) << flooded;
    json j = status_of(c);
    EXPECT_EQ(j["control"]["values"]["render.keyer.gain"], 0.1);
    EXPECT_EQ(j["control"]["values"]["source.head.latency_ms"], 3.5);
    EXPECT_EQ(j["control"]["applied"], 2);
    EXPECT_EQ(j["control"]["unsaved"], json::array({"render.keyer.gain", "source.head.latency_ms"}));

    // Refused, with the key and the range; nothing changes.
    r = ctl({"set", "render.keyer.gain", "50"});
    EXPECT_EQ(r.exit_code, 65);
    EXPECT_NE(r.err.find("render.keyer.gain: expected a number from 0.1 to 10, got 50"), std::string::npos) << r.err;
    r = ctl({"set", "render.keyer.clean_plate", "/etc/passwd"});
    EXPECT_EQ(r.exit_code, 1);
    EXPECT_NE(r.err.find("not adjustable live"), std::string::npos) << r.err;
    j = status_of(c);
    EXPECT_EQ(j["control"]["values"]["render.keyer.gain"], 0.1);
    EXPECT_EQ(j["control"]["accepted"], 2);

    // Back to the config's gain: the screen clears again.
    r = ctl({"set", "render.keyer.gain", "1.2"});
    EXPECT_EQ(r.exit_code, 0) << r.err;
    const json again = matte_after_changes(c);
    ASSERT_TRUE(again.is_object());
    EXPECT_LT(again["mean"].get<double>(), 0.5) << again;

    // A quality knob: with the panorama's lookup grid at 32 the field budget has nothing left to
    // give up; the loop rebuilt its ladder.
    EXPECT_EQ(status_of(c)["render"]["budget"]["max_level"], 2);
    r = ctl({"set", "render.background.map_step", "32"});
    EXPECT_EQ(r.exit_code, 0) << r.err;
    for (int i = 0; i < 100 && status_of(c)["render"]["budget"]["max_level"] != 0; ++i) {
        std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    EXPECT_EQ(status_of(c)["render"]["budget"]["max_level"], 0);
    EXPECT_EQ(status_of(c)["control"]["applied"], 4);

    // Save: the latency's line changes, the gain's is rewritten as it was (comment kept), the
    // grid's table is new at the end.
    EXPECT_EQ(testing::read_file(cfg), text) << "nothing is written before save";
    r = ctl({"save"});
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.out.find("saved"), std::string::npos) << r.out;
    const std::string saved = testing::read_file(cfg);
    EXPECT_NE(saved.find("gain = 1.2   # the darker corners\n"), std::string::npos) << saved;
    EXPECT_NE(saved.find("latency_ms = 3.5\n"), std::string::npos) << saved;
    EXPECT_NE(saved.find("\n[render.background]\nmap_step = 32\n"), std::string::npos) << saved;
    const auto check = testing::run({testing::binary("daemon/vsetd"), "--check-config", cfg});
    EXPECT_EQ(check.exit_code, 0) << check.err;
    EXPECT_TRUE(status_of(c)["control"]["unsaved"].empty());

    // The operator page and its previews.
    auto page = c.Get("/");
    ASSERT_TRUE(page);
    EXPECT_EQ(page->status, 200);
    EXPECT_NE(page->body.find("/control/"), std::string::npos);
    auto jpeg = c.Get("/preview/matte.jpg");
    ASSERT_TRUE(jpeg);
    EXPECT_EQ(jpeg->get_header_value("Content-Type"), "image/jpeg");
    ASSERT_GT(jpeg->body.size(), 4u);
    EXPECT_EQ(static_cast<unsigned char>(jpeg->body[0]), 0xFF);  // JPEG SOI
    EXPECT_EQ(static_cast<unsigned char>(jpeg->body[1]), 0xD8);

    daemon.send_signal(SIGTERM);
    const testing::ProcessResult d = daemon.wait(20.0);
    EXPECT_EQ(d.exit_code, 0) << d.err;
    EXPECT_NE(d.err.find("control: render.keyer.gain = 0.1"), std::string::npos) << d.err;
}

TEST(Control, NetworkAddressWithoutTokenIsRefusedBeforeAnything) {
    const std::string dir = testing::make_temp_dir("control");
    const std::string cfg = dir + "/exposed.toml";
    testing::write_file(cfg, studio_config(testing::free_udp_port(), "listen = \"0.0.0.0:8787\"\n"));
    auto r = testing::run({testing::binary("daemon/vsetd"), "--check-config", cfg});
    EXPECT_EQ(r.exit_code, 78) << r.out << r.err;
    EXPECT_NE(r.err.find("control.listen"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("needs a token"), std::string::npos) << r.err;
    r = testing::run({testing::binary("daemon/vsetd"), "--config", cfg, "--duration", "1"});
    EXPECT_EQ(r.exit_code, 78) << r.out << r.err;
    EXPECT_EQ(r.out.find("fields delivered"), std::string::npos);
}

}  // namespace
}  // namespace vset
