// vsetctl's text against a known status: an in-process HTTP server (the daemon's own JSON
// rendering of a hand-made snapshot) stands in for vsetd, so every printed line is known.
#include <gtest/gtest.h>

#include <string>
#include <thread>

#include <httplib.h>
#include <nlohmann/json.hpp>

#include "daemon/status_snapshot.hpp"
#include "process.hpp"

namespace vset {
namespace {

daemon::StatusSnapshot snapshot() {
    daemon::StatusSnapshot s;
    s.version = "0.1.0";
    s.pid = 42;
    s.uptime_s = 12.34;
    daemon::FieldLoopStatus& l = s.loop;
    l.format = "720p59.94";
    l.field_period_ms = 16.683;
    l.delivered = 740;
    l.late = 2;
    l.cost.p50_ms = 5.25;
    l.cost.p99_ms = 7.5;
    l.cost.max_ms = 9.0;
    l.pan_deg = 12.5;
    l.tilt_deg = -5.0;
    l.hfov_deg = 40.0;
    l.z_m = 1.5;
    l.tracking_held = 3;
    l.filter = true;
    daemon::FusionSourceView head{"head", 0, {}};
    head.status.degraded = false;
    daemon::FusionSourceView grid{"grid", 0, {}};
    grid.status.degraded = true;
    grid.status.degraded_reason = "stale";
    l.fusion_sources = {head, grid};
    l.orientation_sources = 1;
    l.position_sources = 1;
    l.hfov_sources = 1;
    l.budget_ms = 13.35;
    l.levels = 3;
    l.level_name = "as configured";
    l.passes = {{"shadow", "shadow: 700 of 740 fields cast"}};
    daemon::SourceView h;
    h.name = "head";
    h.verdict = "ok";
    h.health.state = "running";
    h.health.samples_accepted = 735;
    h.health.rejected = {{"bad checksum", 2}};
    h.rate_hz = 59.94;
    h.last_sample_age_ms = 4.0;
    daemon::SourceView g;
    g.name = "grid";
    g.verdict = "down";
    g.health.state = "waiting for video";
    s.sources = {h, g};
    daemon::SinkView k{"program", {}};
    k.health.state = "running";
    k.health.frames_written = 370;
    s.sinks = {k};
    return s;
}

class FakeDaemon {
public:
    FakeDaemon() {
        server_.Get("/status", [](const httplib::Request&, httplib::Response& res) {
            res.set_content(daemon::status_json(snapshot()).dump(), "application/json");
        });
        port_ = server_.bind_to_any_port("127.0.0.1");
        thread_ = std::thread([this] { server_.listen_after_bind(); });
        while (!server_.is_running()) {
            std::this_thread::sleep_for(std::chrono::milliseconds(1));
        }
    }
    ~FakeDaemon() {
        server_.stop();
        thread_.join();
    }
    std::string address() const { return "127.0.0.1:" + std::to_string(port_); }

private:
    httplib::Server server_;
    int port_ = 0;
    std::thread thread_;
};

testing::ProcessResult vsetctl(const std::vector<std::string>& args) {
    std::vector<std::string> argv{testing::binary("tools/vsetctl")};
    argv.insert(argv.end(), args.begin(), args.end());
    return testing::run(argv, 30.0, {"VSET_CONNECT=", "VSET_TOKEN="});
}

TEST(Vsetctl, StatusText) {
    FakeDaemon d;
    const auto r = vsetctl({"--connect", d.address(), "status"});
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_EQ(r.out,
              "vsetd 0.1.0, pid 42, up 12.3 s, config (built in)\n"
              "fields:   740 delivered, 2 late, 0 skipped, 0 without live video (720p59.94)\n"
              "timing:   per field median 5.25 ms, p99 7.50 ms, max 9.00 ms; period 16.68 ms\n"
              "genlock:  free-run, free run, phase 0.0 us, 0.00 ppm\n"
              "camera:   pan 12.500, tilt -5.000, roll 0.000 deg, hfov 40.000 deg, at (0.000, 0.000, 1.500) m; 3 "
              "held, 0 starved\n"
              "fusion:   orientation <- head, position <- head, hfov <- head, focus <- none; grid degraded (stale)\n"
              "budget:   13.35 ms (governor off), level 0 of 2 (as configured), 0 down, 0 up\n"
              "pass:     shadow: 700 of 740 fields cast\n"
              "sink:     program: running, 370 frames written, 0 dropped\n"
              "\n"
              "SOURCE           HEALTH    STATE                      RATE/s  LAST SAMPLE    SAMPLES  REJECTED / "
              "LATENCY\n"
              "head             ok        running                     59.94         4 ms        735  rejected: bad "
              "checksum 2\n"
              "grid             down      waiting for video            0.00         none          0  rejected: none\n");
}

TEST(Vsetctl, GetAndJson) {
    FakeDaemon d;
    auto r = vsetctl({"--connect", d.address(), "get", "fields.delivered"});
    EXPECT_EQ(r.out, "740\n");
    r = vsetctl({"--connect", d.address(), "get", "sources.grid.health"});
    EXPECT_EQ(r.out, "down\n");
    r = vsetctl({"--connect", d.address(), "get", "sources.1.name"});
    EXPECT_EQ(r.out, "grid\n");
    r = vsetctl({"--connect", d.address(), "get", "fusion.drives.orientation"});
    EXPECT_EQ(nlohmann::json::parse(r.out), nlohmann::json::array({"head"}));
    r = vsetctl({"--connect", d.address(), "--json", "get", "sources.head.state"});
    EXPECT_EQ(r.out, "\"running\"\n");
    r = vsetctl({"--connect", d.address(), "--json", "status"});
    ASSERT_EQ(r.exit_code, 0);
    EXPECT_EQ(nlohmann::json::parse(r.out), nlohmann::json::parse(daemon::status_json(snapshot()).dump()));
    for (const char* missing : {"fields.nothing", "sources.crane", "sources.9", "fields.delivered.x"}) {
        r = vsetctl({"--connect", d.address(), "get", missing});
        EXPECT_EQ(r.exit_code, 1) << missing;
        EXPECT_NE(r.err.find(std::string("no \"") + missing + "\""), std::string::npos) << r.err;
    }
}

TEST(Vsetctl, UsageAndUnreachable) {
    EXPECT_EQ(vsetctl({}).exit_code, 64);
    EXPECT_EQ(vsetctl({"frobnicate"}).exit_code, 64);
    EXPECT_EQ(vsetctl({"get"}).exit_code, 64);
    EXPECT_EQ(vsetctl({"--bogus", "status"}).exit_code, 64);
    auto r = vsetctl({"--connect", "studio:80", "status"});
    EXPECT_EQ(r.exit_code, 64);
    EXPECT_NE(r.err.find("not a numeric IPv4 address"), std::string::npos) << r.err;
    const int port = testing::free_tcp_port();  // nobody listens there
    r = vsetctl({"--connect", "127.0.0.1:" + std::to_string(port), "status"});
    EXPECT_EQ(r.exit_code, 69);
    EXPECT_NE(r.err.find("cannot reach vsetd at 127.0.0.1:" + std::to_string(port)), std::string::npos) << r.err;
    r = vsetctl({"--connect", "unix:/nonexistent/vsetd.sock", "sources"});
    EXPECT_EQ(r.exit_code, 69);
    EXPECT_NE(r.err.find("cannot reach vsetd at unix:/nonexistent/vsetd.sock"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace vset
