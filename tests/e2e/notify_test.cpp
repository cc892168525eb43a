// vsetd speaks the systemd notify protocol: the test binds its own NOTIFY_SOCKET, as systemd
// would, and reads what the daemon says over a run that ends with SIGTERM.
#include <signal.h>

#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "notify_socket.hpp"
#include "process.hpp"

namespace vset {
namespace {

using testing::count_of;
using testing::index_of;
using testing::NotifySocket;

TEST(Notify, ReadyStatusWatchdogAndStoppingOnSigterm) {
    const std::string dir = testing::make_temp_dir("notify");
    const int port = testing::free_udp_port();
    const std::string cfg = dir + "/notify.toml";
    // A small simulated studio in one process, on a port of its own.
    testing::write_file(cfg,
                        "[video]\nformat = \"720p59.94\"\n[input]\ntype = \"sim\"\n"
                        "[[source]]\ntype = \"freed-udp\"\nport = " +
                            std::to_string(port) + "\n[[sim.freed]]\nport = " + std::to_string(port) +
                            "\n[run]\nstatus_interval_s = 0.2\n");
    NotifySocket sock(dir + "/notify.sock");
    testing::Process daemon({testing::binary("daemon/vsetd"), "--config", cfg},
                            {"NOTIFY_SOCKET=" + dir + "/notify.sock", "WATCHDOG_USEC=200000"});
    std::vector<std::string> got;
    sock.read_until(got, 30.0, [](const std::vector<std::string>& m) {
        return index_of(m, "READY=1") < m.size() && count_of(m, "WATCHDOG=1") >= 3 && count_of(m, "STATUS=") >= 2;
    });
    daemon.send_signal(SIGTERM);
    sock.read_until(got, 10.0, [](const std::vector<std::string>& m) { return index_of(m, "STOPPING=1") < m.size(); });
    const testing::ProcessResult r = daemon.wait(15.0);

    EXPECT_EQ(r.exit_code, 0) << r.err;
    const std::size_t ready = index_of(got, "READY=1");
    ASSERT_LT(ready, got.size()) << "no READY=1; stderr: " << r.err;
    EXPECT_EQ(count_of(got, "READY=1"), 1u);
    // The watchdog is only fed by the field loop, after fields flow.
    const std::size_t first_ping = index_of(got, "WATCHDOG=1");
    ASSERT_LT(first_ping, got.size());
    EXPECT_GT(first_ping, ready);
    EXPECT_GE(count_of(got, "WATCHDOG=1"), 3u);
    const std::size_t status = index_of(got, "STATUS=fields ");
    ASSERT_LT(status, got.size());
    EXPECT_NE(got[status].find("late"), std::string::npos);
    const std::size_t stopping = index_of(got, "STOPPING=1");
    ASSERT_LT(stopping, got.size());
    EXPECT_GT(stopping, ready);
    // SIGTERM ended the run cleanly after the current field: the summary was printed.
    EXPECT_NE(r.out.find("fields delivered"), std::string::npos) << r.out;
}

TEST(Notify, WithoutNotifySocketTheDaemonRunsTheSame) {
    const std::string dir = testing::make_temp_dir("nonotify");
    const int port = testing::free_udp_port();
    const std::string cfg = dir + "/plain.toml";
    testing::write_file(cfg, "[video]\nformat = \"720p59.94\"\n[[source]]\ntype = \"freed-udp\"\nport = " +
                                 std::to_string(port) + "\n");
    const auto r =
        testing::run({testing::binary("daemon/vsetd"), "--config", cfg, "--duration", "0.5"}, 30.0, {"NOTIFY_SOCKET="});
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.out.find("fields delivered"), std::string::npos);
}

TEST(Lifecycle, BusyPortIsAClearDeviceErrorBeforeAnyField) {
    const std::string dir = testing::make_temp_dir("busy");
    const int port = testing::free_udp_port();
    const std::string cfg = dir + "/busy.toml";
    testing::write_file(
        cfg, "[[source]]\ntype = \"freed-udp\"\nname = \"crane\"\nport = " + std::to_string(port) +
                 "\n[[source]]\ntype = \"freed-udp\"\nname = \"again\"\nport = " + std::to_string(port) + "\n");
    const auto r = testing::run({testing::binary("daemon/vsetd"), "--config", cfg, "--duration", "1"}, 30.0);
    EXPECT_EQ(r.exit_code, 69) << r.out << r.err;  // EX_UNAVAILABLE
    EXPECT_NE(r.err.find("127.0.0.1:" + std::to_string(port)), std::string::npos) << r.err;
    EXPECT_EQ(r.out.find("fields delivered"), std::string::npos);
}

TEST(Lifecycle, MissingV4l2DeviceIsNamed) {
    const std::string dir = testing::make_temp_dir("v4l2");
    const std::string cfg = dir + "/v4l2.toml";
    testing::write_file(cfg, "[[sink]]\ntype = \"v4l2\"\ndevice = \"/dev/video-vset-missing\"\n");
    const auto r = testing::run({testing::binary("daemon/vsetd"), "--config", cfg, "--duration", "1"}, 30.0);
    EXPECT_EQ(r.exit_code, 69);
    EXPECT_NE(r.err.find("/dev/video-vset-missing"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("No such file or directory"), std::string::npos) << r.err;
}

}  // namespace
}  // namespace vset
