// The daemon as the studio's tracking hub: every field's fused camera goes out as FreeD over UDP,
// and what another engine receives is the camera the daemon rendered with, field by field.
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cmath>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "drivers/freed.hpp"
#include "process.hpp"

namespace vset {
namespace {

TEST(TrackingHub, EveryFieldsCameraIsRepublishedAsFreeD) {
    const std::string dir = testing::make_temp_dir("hub");
    const int head_port = testing::free_udp_port();
    // The other engine: a plain UDP socket, bound before the daemon starts.
    const int sock = ::socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK, 0);
    ASSERT_GE(sock, 0);
    sockaddr_in addr{};
    addr.sin_family = AF_INET;
    addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    addr.sin_port = 0;
    ASSERT_EQ(::bind(sock, reinterpret_cast<sockaddr*>(&addr), sizeof addr), 0);
    socklen_t len = sizeof addr;
    ASSERT_EQ(::getsockname(sock, reinterpret_cast<sockaddr*>(&addr), &len), 0);
    const int engine_port = ntohs(addr.sin_port);

    const std::string cfg = dir + "/hub.toml";
    testing::write_file(cfg,
                        "[video]\nformat = \"720p59.94\"\n[run]\nfield_log = \"" + dir +
                            "/fields.jsonl\"\n"
                            "[[source]]\ntype = \"freed-udp\"\nname = \"head\"\nbind = \"127.0.0.1\"\nport = " +
                            std::to_string(head_port) +
                            "\nsample_rate = \"59.94\"\n"
                            "[[sim.freed]]\nport = " +
                            std::to_string(head_port) +
                            "\n"
                            "[[tracking_output]]\ntype = \"freed-udp\"\nname = \"engine\"\naddress = \"127.0.0.1\"\n"
                            "port = " +
                            std::to_string(engine_port) + "\ncamera_id = 7\n");
    const auto r = testing::run({testing::binary("daemon/vsetd"), "--config", cfg, "--duration", "3"}, 60);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.out.find("tracking output \"engine\""), std::string::npos) << r.out;

    // What the engine got: one D1 per field, the spare field carrying the field index mod 65536.
    std::map<int, drivers::freed::D1> received;
    std::uint8_t buf[64];
    for (;;) {
        const ssize_t n = ::recv(sock, buf, sizeof buf, 0);
        if (n < 0) {
            break;
        }
        const auto d = drivers::freed::decode_d1(std::span<const std::uint8_t>(buf, static_cast<std::size_t>(n)));
        ASSERT_TRUE(d.ok()) << drivers::freed::reject_reason(d.reject);
        EXPECT_EQ(d.message.camera, 7);
        received[d.message.spare] = d.message;
    }
    ::close(sock);

    std::ifstream in(dir + "/fields.jsonl");
    std::string line;
    std::size_t fields = 0;
    std::size_t matched = 0;
    while (std::getline(in, line)) {
        const auto f = nlohmann::json::parse(line);
        ++fields;
        const auto it = received.find(static_cast<int>(f["field"].get<std::int64_t>() & 0xFFFF));
        if (it == received.end()) {
            continue;
        }
        ++matched;
        // The wire's quantisation: 1/32768 degree, 1/64 mm.
        EXPECT_NEAR(it->second.pan_deg, f["pan_deg"].get<double>(), 1.0 / 32768.0);
        EXPECT_NEAR(it->second.tilt_deg, f["tilt_deg"].get<double>(), 1.0 / 32768.0);
        EXPECT_NEAR(it->second.z_mm, 1000.0 * f["z_m"].get<double>(), 1.0 / 64.0);
    }
    ASSERT_GE(fields, 150u);
    // Every field was published (the last few may still have been in flight at the stop).
    EXPECT_GE(matched + 3, fields);
}

}  // namespace
}  // namespace vset
