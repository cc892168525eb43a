// Several tracking drivers at once in one daemon, each fed by its simulated device over its real
// transport (UDP, pseudo-terminals, TCP): every source delivers samples, none stalls the field
// loop, and a source without a lens (the magnetic tracker) never breaks the render.
#include <gtest/gtest.h>

#include <regex>
#include <string>

#include "process.hpp"

namespace vset {
namespace {

TEST(AllDrivers, EverySimulatedDeviceFeedsItsSourceInOneDaemon) {
    const std::string dir = testing::make_temp_dir("drivers");
    const int freed_port = testing::free_udp_port();
    const int otrk_port = testing::free_udp_port();
    const int modbus_port = testing::free_tcp_port();
    const std::string cfg = dir + "/all.toml";
    const std::string map = "address = 0\nbits = 32\nsigned = true\ncounts_per_rev = 1048576\n";
    testing::write_file(cfg,
                        "[video]\nformat = \"720p59.94\"\n"
                        "[timing]\ncamera_source = \"bird\"\n"  // the lens-less tracker drives the camera
                        "[fusion]\nmethod = \"single\"\n"       // one driver at a time, as the config says
                        "[run]\nhealth_log_s = 1.0\n"
                        "[[source]]\ntype = \"freed-udp\"\nname = \"head\"\nport = " +
                            std::to_string(freed_port) +
                            "\n"
                            "[[source]]\ntype = \"flock-of-birds\"\nname = \"bird\"\ndevice = \"" +
                            dir +
                            "/flock\"\n"
                            "[[source]]\ntype = \"modbus-tcp\"\nname = \"pedestal\"\nhost = \"127.0.0.1\"\nport = " +
                            std::to_string(modbus_port) + "\npoll_rate_hz = 50\n[source.pan]\n" + map +
                            "[[source]]\ntype = \"canopen-slcan\"\nname = \"can\"\ndevice = \"" + dir +
                            "/can\"\n"
                            "[[source.node]]\naxis = \"pan\"\nid = 1\ncounts_per_rev = 16384\n"
                            "[[source.node]]\naxis = \"tilt\"\nid = 2\ncounts_per_rev = 16384\n"
                            "[[source]]\ntype = \"opentrackio\"\nname = \"optical\"\nbind = \"127.0.0.1\"\nport = " +
                            std::to_string(otrk_port) +
                            "\n"
                            "[[sim.freed]]\nport = " +
                            std::to_string(freed_port) +
                            "\n"
                            "[[sim.flock]]\nlink = \"" +
                            dir +
                            "/flock\"\n"
                            "[[sim.modbus]]\nport = " +
                            std::to_string(modbus_port) + "\n[sim.modbus.pan]\n" + map + "[[sim.canopen]]\nlink = \"" +
                            dir +
                            "/can\"\n"
                            "[[sim.canopen.node]]\naxis = \"pan\"\nid = 1\ncounts_per_rev = 16384\n"
                            "[[sim.canopen.node]]\naxis = \"tilt\"\nid = 2\ncounts_per_rev = 16384\n"
                            "[[sim.opentrackio]]\nport = " +
                            std::to_string(otrk_port) + "\n");
    const auto r = testing::run({testing::binary("daemon/vsetd"), "--config", cfg, "--duration", "3"}, 60);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    for (const char* name : {"head", "bird", "pedestal", "can", "optical"}) {
        // The end-of-run summary: `source "NAME": F frames, S samples, Q queue overflows; ...`
        const std::regex line(std::string("source \"") + name +
                              "\": ([0-9]+) frames, ([0-9]+) samples, ([0-9]+) queue");
        std::smatch m;
        ASSERT_TRUE(std::regex_search(r.out, m, line)) << name << "\n" << r.out;
        EXPECT_GT(std::stoull(m[2]), 20u) << name << " delivered too few samples:\n" << r.out << r.err;
        EXPECT_EQ(m[3], "0") << name;
        // And the health monitor saw it running.
        EXPECT_NE(r.err.find(std::string("source \"") + name + "\": running"), std::string::npos) << name << "\n"
                                                                                                  << r.err;
    }
    EXPECT_EQ(r.err.find("field loop stopped"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace vset
