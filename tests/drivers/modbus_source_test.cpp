// ModbusSource against servers the test controls: a small libmodbus TCP server whose registers
// the test sets by hand (and which records every request it is sent), and a pseudo-terminal on
// which the test reads the RTU requests and writes hand-made answers byte by byte. The simulated
// head (sim/modbus_device) is exercised in tests/sim.
#include "drivers/modbus_source.hpp"

#include <fcntl.h>
#include <modbus.h>
#include <netinet/in.h>
#include <poll.h>
#include <sys/socket.h>
#include <termios.h>
#include <unistd.h>

#include <array>
#include <atomic>
#include <chrono>
#include <cstdlib>
#include <mutex>
#include <span>
#include <string>
#include <thread>
#include <tuple>
#include <vector>

#include <gtest/gtest.h>

#include "config/reader.hpp"
#include "core/time.hpp"
#include "drivers/modbus_map.hpp"
#include "drivers/source.hpp"
#include "tests/support/test_pty.hpp"
#include "tests/support/wait_until.hpp"
#include "tracking/camera.hpp"

namespace vset::drivers {
namespace {

using tracking::TrackingSample;
namespace mb = modbus;

using test_support::wait_until;

std::uint64_t count_of(const std::map<std::string, std::uint64_t>& m, const std::string& k) {
    const auto it = m.find(k);
    return it == m.end() ? 0 : it->second;
}

tracking::PanTiltRoll ptr_deg(const TrackingSample& s) {
    tracking::PanTiltRoll a = tracking::ptr_from_orientation(s.pose.orientation);
    a.pan = tracking::rad_to_deg(a.pan);
    a.tilt = tracking::rad_to_deg(a.tilt);
    a.roll = tracking::rad_to_deg(a.roll);
    return a;
}

// A libmodbus TCP server on 127.0.0.1 with hand-set registers, run by the test.
class TestServer {
public:
    enum class Mode { answer, silent, exception, hang_up };
    struct Request {
        int function;
        int address;
        int count;
        bool operator==(const Request&) const = default;
    };

    explicit TestServer(std::uint16_t port = 0) {
        mapping_ = modbus_mapping_new(0, 0, 16, 16);
        ctx_ = modbus_new_tcp("127.0.0.1", 502);
        listen_fd_ = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
        const int one = 1;
        ::setsockopt(listen_fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one);
        sockaddr_in a{};
        a.sin_family = AF_INET;
        a.sin_port = htons(port);
        a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
        EXPECT_EQ(::bind(listen_fd_, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
        EXPECT_EQ(::listen(listen_fd_, 4), 0);
        socklen_t len = sizeof a;
        ::getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&a), &len);
        port_ = ntohs(a.sin_port);
        thread_ = std::thread([this] { run(); });
    }
    ~TestServer() {
        stop_ = true;
        thread_.join();
        if (client_ >= 0) {
            ::close(client_);
        }
        ::close(listen_fd_);
        modbus_free(ctx_);
        modbus_mapping_free(mapping_);
    }
    std::uint16_t port() const { return port_; }
    void set_holding(int address, std::uint16_t v) {
        std::lock_guard<std::mutex> lock(mutex_);
        mapping_->tab_registers[address] = v;
    }
    void set_input(int address, std::uint16_t v) {
        std::lock_guard<std::mutex> lock(mutex_);
        mapping_->tab_input_registers[address] = v;
    }
    void set_mode(Mode m, int exception = 0) {
        std::lock_guard<std::mutex> lock(mutex_);
        mode_ = m;
        exception_ = exception;
    }
    std::vector<Request> requests() const {
        std::lock_guard<std::mutex> lock(mutex_);
        return requests_;
    }
    int accepted() const { return accepted_.load(); }

private:
    void run() {
        while (!stop_) {
            pollfd p[2] = {{listen_fd_, POLLIN, 0}, {client_, POLLIN, 0}};
            const int n = client_ >= 0 ? 2 : 1;
            if (::poll(p, static_cast<nfds_t>(n), 10) <= 0) {
                continue;
            }
            if ((p[0].revents & POLLIN) != 0) {
                const int c = ::accept4(listen_fd_, nullptr, nullptr, SOCK_CLOEXEC);
                if (c >= 0) {
                    if (client_ >= 0) {
                        ::close(client_);  // one client at a time: the newest
                    }
                    client_ = c;
                    ++accepted_;
                }
                continue;
            }
            if (n < 2 || p[1].revents == 0) {
                continue;
            }
            modbus_set_socket(ctx_, client_);
            std::uint8_t q[MODBUS_TCP_MAX_ADU_LENGTH];
            const int rc = modbus_receive(ctx_, q);
            if (rc <= 0) {
                ::close(client_);
                client_ = -1;
                continue;
            }
            std::lock_guard<std::mutex> lock(mutex_);
            requests_.push_back({q[7], q[8] << 8 | q[9], q[10] << 8 | q[11]});
            switch (mode_) {
                case Mode::answer:
                    modbus_reply(ctx_, q, rc, mapping_);
                    break;
                case Mode::silent:
                    break;
                case Mode::exception:
                    modbus_reply_exception(ctx_, q, static_cast<unsigned>(exception_));
                    break;
                case Mode::hang_up:
                    ::close(client_);
                    client_ = -1;
                    break;
            }
        }
    }

    modbus_t* ctx_ = nullptr;
    modbus_mapping_t* mapping_ = nullptr;
    int listen_fd_ = -1;
    int client_ = -1;
    std::uint16_t port_ = 0;
    std::thread thread_;
    std::atomic<bool> stop_{false};
    std::atomic<int> accepted_{0};
    mutable std::mutex mutex_;
    Mode mode_ = Mode::answer;
    int exception_ = 0;
    std::vector<Request> requests_;
};

// The hand-made map of these tests:
//   pan    holding 0..1, 32-bit signed high-first, 2^20 counts per turn
//   tilt   holding 2, 16-bit signed, 36000 counts per turn (0.01 degree)
//   zoom   holding 3, 16-bit unsigned raw counts
//   height input 0, 16-bit unsigned, 1000 counts per metre
const char* kMapToml =
    "[source.pan]\naddress = 0\nbits = 32\nsigned = true\ncounts_per_rev = 1048576\n"
    "[source.tilt]\naddress = 2\nsigned = true\ncounts_per_rev = 36000\n"
    "[source.zoom]\naddress = 3\n"
    "[source.height]\naddress = 0\nfunction = \"input\"\ncounts_per_metre = 1000\n";

// A generous response timeout keeps a loaded machine from timing out where a test does not want
// it to; the silence tests use a short one (timeout_ms).
ModbusSettings tcp_settings(std::uint16_t port, const std::string& extra = "", int timeout_ms = 1000) {
    const std::string text = "[[source]]\ntype = \"modbus-tcp\"\nhost = \"127.0.0.1\"\nport = " + std::to_string(port) +
                             "\npoll_rate_hz = 200\nresponse_timeout_ms = " + std::to_string(timeout_ms) + "\n" +
                             extra + kMapToml;
    auto doc = config::Document::parse_string(text, "test.toml");
    config::Table t = doc->root().tables("source").at(0);
    return modbus_tcp_settings_from(t);
}

void load_hand_registers(TestServer& server) {
    // pan +90 degrees = 2^18 counts = 0x0004 0000; tilt -30.00 = -3000 = 0xF448; zoom 0x8000;
    // height 1.5 m = 1500 counts.
    server.set_holding(0, 0x0004);
    server.set_holding(1, 0x0000);
    server.set_holding(2, 0xF448);
    server.set_holding(3, 0x8000);
    server.set_input(0, 1500);
}

TEST(ModbusSource, TcpReadsHandSetRegistersInTwoBlocks) {
    TestServer server;
    load_hand_registers(server);
    ModbusSettings s = tcp_settings(server.port(), "latency_ms = 3\n");
    ModbusSource src("head", s);
    EXPECT_EQ(src.health().state, "stopped");
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return got.size() >= 5;
    }));
    src.stop();
    EXPECT_EQ(src.health().state, "stopped");
    for (const TrackingSample& g : got) {
        const tracking::PanTiltRoll a = ptr_deg(g);
        EXPECT_NEAR(a.pan, 90.0, 1e-9);
        EXPECT_NEAR(a.tilt, -30.0, 1e-9);
        EXPECT_NEAR(a.roll, 0.0, 1e-9);
        EXPECT_DOUBLE_EQ(g.pose.position.z, 1.5);
        EXPECT_DOUBLE_EQ(g.pose.position.x, 0.0);
        EXPECT_DOUBLE_EQ(g.zoom_raw, 32768.0);
        // The default lens: 0..65536 -> 60..5 degrees, so half way is 32.5.
        EXPECT_NEAR(tracking::rad_to_deg(g.hfov), 32.5, 1e-9);
        // Stamped at the middle of the round trip minus the latency: never after the response.
        EXPECT_GE((g.received - g.t).ns, 3'000'000);
    }
    for (std::size_t i = 1; i < got.size(); ++i) {
        EXPECT_EQ(got[i].sequence, got[i - 1].sequence + 1);
        EXPECT_GT(got[i].t, got[i - 1].t);
    }
    // Each poll: holding 0..3 in one request, input 0 in another; nothing else.
    const auto reqs = server.requests();
    ASSERT_GE(reqs.size(), 10u);
    for (std::size_t i = 0; i + 1 < reqs.size(); i += 2) {
        EXPECT_EQ(reqs[i], (TestServer::Request{3, 0, 4})) << i;
        EXPECT_EQ(reqs[i + 1], (TestServer::Request{4, 0, 1})) << i;
    }
    const SourceHealth h = src.health();
    EXPECT_TRUE(h.rejected.empty()) << h.rejected.begin()->first << ": " << src.device_error();
    EXPECT_EQ(h.samples_accepted, got.size());
    EXPECT_GE(h.frames_received, 2 * got.size());
}

TEST(ModbusSource, TcpNegativeAndWrappedValues) {
    TestServer server;
    // pan 0xFFF0 0000 = -2^20 = one whole turn back: 0; tilt 0x2328 = 9000 = +90; zoom 0.
    server.set_holding(0, 0xFFF0);
    server.set_holding(1, 0x0000);
    server.set_holding(2, 0x2328 - 1);  // 89.99: stay off the pole
    server.set_holding(3, 0);
    server.set_input(0, 0);
    ModbusSource src("head", tcp_settings(server.port()));
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return !got.empty();
    }));
    src.stop();
    const tracking::PanTiltRoll a = ptr_deg(got[0]);
    EXPECT_NEAR(a.pan, 0.0, 1e-7);
    EXPECT_NEAR(a.tilt, 89.99, 1e-7);
    EXPECT_NEAR(tracking::rad_to_deg(got[0].hfov), 60.0, 1e-9);
    // -2^20 + 2^18 counts: -0.75 turn = +90 degrees.
    TestServer server2;
    server2.set_holding(0, 0xFFF4);  // 0xFFF40000 = -786432
    server2.set_holding(2, 0);
    ModbusSource src2("head", tcp_settings(server2.port()));
    src2.start();
    got.clear();
    ASSERT_TRUE(wait_until([&] {
        src2.drain(got);
        return !got.empty();
    }));
    src2.stop();
    EXPECT_NEAR(ptr_deg(got[0]).pan, 90.0, 1e-9);
}

TEST(ModbusSource, TcpExceptionResponsesAreCountedAndNamed) {
    TestServer server;
    load_hand_registers(server);
    server.set_mode(TestServer::Mode::exception, MODBUS_EXCEPTION_ILLEGAL_DATA_ADDRESS);
    ModbusSource src("head", tcp_settings(server.port()));
    src.start();
    ASSERT_TRUE(wait_until([&] { return count_of(src.health().rejected, "exception response") >= 3; }));
    EXPECT_EQ(src.health().state, "not answering");
    EXPECT_NE(src.device_error().find("Illegal data address"), std::string::npos) << src.device_error();
    EXPECT_NE(src.device_error().find("holding registers 0..3"), std::string::npos) << src.device_error();
    std::vector<TrackingSample> got;
    src.drain(got);
    EXPECT_TRUE(got.empty());
    // Exceptions are answers: no reconnect.
    EXPECT_EQ(count_of(src.health().events, "disconnects"), 0u);
    server.set_mode(TestServer::Mode::answer);
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return !got.empty();
    }));
    EXPECT_EQ(src.health().state, "running");
    src.stop();
}

TEST(ModbusSource, TcpRegistersTheDeviceDoesNotHave) {
    TestServer server;  // 16 registers of each kind
    ModbusSettings s = tcp_settings(server.port());
    s.map.axes[0].address = 200;  // pan: beyond the device's registers
    s.map.blocks = mb::plan_blocks(s.map.axes, 0);
    ModbusSource src("head", s);
    src.start();
    // libmodbus's own server answers illegal data address.
    ASSERT_TRUE(wait_until([&] { return count_of(src.health().rejected, "exception response") >= 2; }));
    EXPECT_NE(src.device_error().find("Illegal data address"), std::string::npos) << src.device_error();
    src.stop();
}

TEST(ModbusSource, TcpSilenceTimesOutThenReconnects) {
    TestServer server;
    load_hand_registers(server);
    ModbusSource src("head", tcp_settings(server.port(), "", 50));
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return !got.empty();
    }));
    server.set_mode(TestServer::Mode::silent);
    ASSERT_TRUE(wait_until([&] {
        const SourceHealth h = src.health();
        return count_of(h.rejected, "timeout") >= ModbusSource::kTimeoutsBeforeReconnect &&
               count_of(h.events, "reconnects") >= 1;
    }));
    EXPECT_GE(count_of(src.health().events, "disconnects"), 1u);
    EXPECT_TRUE(wait_until([&] { return server.accepted() >= 2; }));  // the kernel completes connects first
    EXPECT_NE(src.device_error().find("timed out"), std::string::npos) << src.device_error();
    server.set_mode(TestServer::Mode::answer);
    got.clear();
    src.drain(got);
    got.clear();
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return !got.empty();
    }));
    EXPECT_NEAR(ptr_deg(got.back()).pan, 90.0, 1e-9);
    src.stop();
}

TEST(ModbusSource, TcpConnectionDroppedByTheDevice) {
    TestServer server;
    load_hand_registers(server);
    ModbusSource src("head", tcp_settings(server.port()));
    src.start();
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return !got.empty();
    }));
    server.set_mode(TestServer::Mode::hang_up);
    ASSERT_TRUE(wait_until([&] { return count_of(src.health().rejected, "connection lost") >= 1; }));
    server.set_mode(TestServer::Mode::answer);
    got.clear();
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return count_of(src.health().events, "reconnects") >= 1 && !got.empty();
    }));
    EXPECT_GE(count_of(src.health().events, "disconnects"), 1u);
    src.stop();
}

TEST(ModbusSource, TcpWaitsForADeviceThatIsNotThereYet) {
    // A free port: bind, read it, close.
    std::uint16_t port = 0;
    {
        TestServer probe;
        port = probe.port();
    }
    ModbusSource src("head", tcp_settings(port));
    src.start();
    ASSERT_TRUE(wait_until([&] { return count_of(src.health().events, "connect failures") >= 2; }));
    EXPECT_EQ(src.health().state, "connecting");
    EXPECT_NE(src.device_error().find("127.0.0.1:" + std::to_string(port)), std::string::npos) << src.device_error();
    TestServer server(port);
    load_hand_registers(server);
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return !got.empty();
    }));
    EXPECT_EQ(src.health().state, "running");
    // The first connection is no reconnect.
    EXPECT_EQ(count_of(src.health().events, "reconnects"), 0u);
    src.stop();
    src.stop();
    EXPECT_EQ(src.health().state, "stopped");
}

// ------------------------------------------------------------------------------------------------
// RTU on a pseudo-terminal: the test is the slave.

// The test plays the RTU slave on the master side.
class Pty : public test_support::TestPty {
public:
    // The next complete 8-byte request, or empty after `seconds`.
    std::vector<std::uint8_t> next_request(double seconds = 5.0) {
        (void)wait_until(
            [&] {
                const std::vector<std::uint8_t> got = read_all();
                in_.insert(in_.end(), got.begin(), got.end());
                return in_.size() >= 8;
            },
            seconds);
        if (in_.size() < 8) {
            return {};
        }
        std::vector<std::uint8_t> r(in_.begin(), in_.begin() + 8);
        in_.erase(in_.begin(), in_.begin() + 8);
        return r;
    }

private:
    std::vector<std::uint8_t> in_;
};

std::vector<std::uint8_t> hex(std::initializer_list<int> v) {
    std::vector<std::uint8_t> b;
    for (const int x : v) {
        b.push_back(static_cast<std::uint8_t>(x));
    }
    return b;
}

ModbusSettings rtu_settings(const std::string& device) {
    const std::string text = "[[source]]\ntype = \"modbus-rtu\"\ndevice = \"" + device +
                             "\"\npoll_rate_hz = 100\nresponse_timeout_ms = 1000\n"
                             "[source.pan]\naddress = 0\ncounts_per_rev = 65536\n"
                             "[source.tilt]\naddress = 1\nsigned = true\ncounts_per_rev = 36000\n";
    auto doc = config::Document::parse_string(text, "test.toml");
    config::Table t = doc->root().tables("source").at(0);
    return modbus_rtu_settings_from(t);
}

// Registers 0x4000 (pan 90) and 0xF448 (tilt -30) from slave 1; CRC computed by hand (the
// published algorithm, checked against "11 03 00 6B 00 03 76 87").
const std::vector<std::uint8_t> kRequest = hex({0x01, 0x03, 0x00, 0x00, 0x00, 0x02, 0xC4, 0x0B});
const std::vector<std::uint8_t> kResponse = hex({0x01, 0x03, 0x04, 0x40, 0x00, 0xF4, 0x48, 0xA9, 0x05});

TEST(ModbusSource, RtuRequestBytesAndHandMadeAnswers) {
    Pty pty;
    ModbusSource src("rtu", rtu_settings(pty.slave()));
    src.start();
    std::vector<TrackingSample> got;

    // 1. A good answer.
    ASSERT_EQ(pty.next_request(), kRequest);
    pty.write(kResponse);
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return !got.empty();
    }));
    EXPECT_NEAR(ptr_deg(got[0]).pan, 90.0, 1e-9);
    EXPECT_NEAR(ptr_deg(got[0]).tilt, -30.0, 1e-9);
    EXPECT_EQ(got[0].hfov, 0.0);  // no zoom axis: not reported
    EXPECT_EQ(src.health().state, "running");

    // 2. A corrupted CRC.
    ASSERT_EQ(pty.next_request(), kRequest);
    auto bad = kResponse;
    bad.back() ^= 0x01;
    pty.write(bad);
    ASSERT_TRUE(wait_until([&] { return count_of(src.health().rejected, "bad crc") == 1; }));

    // 3. An exception: 01 83 02 C0 F1 (illegal data address).
    ASSERT_EQ(pty.next_request(), kRequest);
    pty.write(hex({0x01, 0x83, 0x02, 0xC0, 0xF1}));
    ASSERT_TRUE(wait_until([&] { return count_of(src.health().rejected, "exception response") == 1; }));
    EXPECT_NE(src.device_error().find("Illegal data address"), std::string::npos) << src.device_error();

    // 4. Another slave's answer (slave 2, CRC valid).
    ASSERT_EQ(pty.next_request(), kRequest);
    auto other = hex({0x02, 0x03, 0x04, 0x40, 0x00, 0xF4, 0x48});
    mb::append_crc(other);
    pty.write(other);
    ASSERT_TRUE(wait_until([&] { return count_of(src.health().rejected, "bad response") == 1; }));

    // 5. Half an answer, then nothing: a timeout.
    ASSERT_EQ(pty.next_request(), kRequest);
    pty.write(std::span<const std::uint8_t>(kResponse).first(4));
    ASSERT_TRUE(wait_until([&] { return count_of(src.health().rejected, "timeout") >= 1; }));
    EXPECT_EQ(src.health().state, "not answering");

    // 6. Garbage in front of an answer, then a clean one: the stale bytes are flushed before the
    // next request, so the clean answer is read.
    got.clear();
    src.drain(got);
    got.clear();
    bool answered = false;
    for (int i = 0; i < 20 && !answered; ++i) {
        const auto req = pty.next_request();
        ASSERT_EQ(req, kRequest);
        if (i == 0) {
            pty.write(hex({0x55, 0xAA}));
        }
        pty.write(kResponse);
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
        src.drain(got);
        answered = !got.empty();
    }
    EXPECT_TRUE(answered);
    EXPECT_NEAR(ptr_deg(got.back()).pan, 90.0, 1e-9);
    src.stop();
    // RTU never reconnects on silence or bad answers: the line is still there.
    EXPECT_EQ(count_of(src.health().events, "disconnects"), 0u);
}

TEST(ModbusSource, RtuDeviceThatVanishesIsReopened) {
    const std::string link = ::testing::TempDir() + "vset-modbus-rtu-" + std::to_string(::getpid());
    auto pty = std::make_unique<Pty>();
    ASSERT_EQ(::symlink(pty->slave().c_str(), link.c_str()), 0);
    ModbusSource src("rtu", rtu_settings(link));
    src.start();
    ASSERT_EQ(pty->next_request(), kRequest);
    pty->write(kResponse);
    std::vector<TrackingSample> got;
    ASSERT_TRUE(wait_until([&] {
        src.drain(got);
        return !got.empty();
    }));
    // Unplugged: the pty goes away, and so does the by-id style link.
    pty->close();
    ::unlink(link.c_str());
    ASSERT_TRUE(wait_until([&] {
        const SourceHealth h = src.health();
        return count_of(h.rejected, "connection lost") >= 1 && count_of(h.events, "connect failures") >= 1;
    }));
    EXPECT_EQ(src.health().state, "waiting for device");
    // Plugged in again: a new pty behind the same link.
    pty = std::make_unique<Pty>();
    ASSERT_EQ(::symlink(pty->slave().c_str(), link.c_str()), 0);
    got.clear();
    ASSERT_TRUE(wait_until([&] {
        const auto req = pty->next_request(0.2);
        if (req == kRequest) {
            pty->write(kResponse);
        }
        src.drain(got);
        return !got.empty();
    }));
    EXPECT_GE(count_of(src.health().events, "reconnects"), 1u);
    src.stop();
    ::unlink(link.c_str());
}

// ------------------------------------------------------------------------------------------------

std::string settings_error(const std::string& type, const std::string& body) {
    try {
        auto doc = config::Document::parse_string("[[source]]\ntype = \"" + type + "\"\n" + body, "test.toml");
        config::Table t = doc->root().tables("source").at(0);
        if (type == "modbus-tcp") {
            (void)modbus_tcp_settings_from(t);
        } else {
            (void)modbus_rtu_settings_from(t);
        }
    } catch (const config::ConfigError& e) {
        return e.key + ": " + e.what_expected;
    }
    return "";
}

TEST(ModbusConfig, Defaults) {
    auto doc = config::Document::parse_string(
        "[[source]]\ntype = \"modbus-rtu\"\nname = \"crane\"\ndevice = \"/dev/ttyUSB0\"\n"
        "[source.pan]\naddress = 0\ncounts_per_rev = 4096\n",
        "test.toml");
    config::Table t = doc->root().tables("source").at(0);
    const ModbusSettings s = modbus_rtu_settings_from(t);
    EXPECT_EQ(s.transport, ModbusTransport::rtu);
    EXPECT_EQ(s.serial.path, "/dev/ttyUSB0");
    EXPECT_EQ(s.serial.baud, 19200);  // the Modbus default line: 19200 8E1
    EXPECT_EQ(s.serial.parity, Parity::even);
    EXPECT_EQ(s.serial.data_bits, 8);
    EXPECT_EQ(s.serial.stop_bits, 1);
    EXPECT_EQ(s.unit_id, 1);
    EXPECT_DOUBLE_EQ(s.poll_rate_hz, 50.0);
    EXPECT_EQ(s.response_timeout.ns, 100'000'000);
    EXPECT_EQ(s.latency.ns, 0);
    EXPECT_TRUE(s.lens.empty());  // no zoom axis
    EXPECT_TRUE(s.mount.is_identity());

    auto tdoc = config::Document::parse_string(
        "[[source]]\ntype = \"modbus-tcp\"\nhost = \"head.local\"\nunit_id = 255\nmax_gap_registers = 4\n"
        "[source.pan]\naddress = 0\ncounts_per_rev = 4096\n[source.zoom]\naddress = 5\n"
        "[source.lens]\nzoom = [0, 1000]\nhfov_deg = [50, 5]\n[source.mount]\nposition = [1.0, 2.0, 1.5]\n",
        "test.toml");
    config::Table tt = tdoc->root().tables("source").at(0);
    const ModbusSettings ts = modbus_tcp_settings_from(tt);
    EXPECT_EQ(ts.host, "head.local");
    EXPECT_EQ(ts.port, 502);
    EXPECT_EQ(ts.unit_id, 255);
    // Registers 1..4 are bridged (a gap of 4): one request for 0..5.
    EXPECT_EQ(ts.map.blocks, (std::vector<mb::Block>{{mb::Function::holding, 0, 6}}));
    EXPECT_DOUBLE_EQ(tracking::rad_to_deg(ts.lens.hfov_for_zoom(500)), 27.5);
    EXPECT_FALSE(ts.mount.is_identity());
}

TEST(ModbusConfig, Rejections) {
    const std::string pan = "[source.pan]\naddress = 0\ncounts_per_rev = 4096\n";
    EXPECT_NE(settings_error("modbus-tcp", pan).find("host"), std::string::npos);
    EXPECT_NE(settings_error("modbus-tcp", "host = \"\"\n" + pan).find("host"), std::string::npos);
    EXPECT_NE(settings_error("modbus-rtu", pan).find("device"), std::string::npos);
    EXPECT_NE(settings_error("modbus-tcp", "host = \"h\"\n").find("register map"), std::string::npos);
    EXPECT_NE(settings_error("modbus-tcp", "host = \"h\"\nsample_rate = \"50\"\n" + pan).find("sample_rate"),
              std::string::npos);
    EXPECT_NE(
        settings_error("modbus-tcp", "host = \"h\"\n" + pan + "[source.lens]\nzoom = [0, 1]\nhfov_deg = [50, 5]\n")
            .find("zoom axis"),
        std::string::npos);
    EXPECT_NE(settings_error("modbus-rtu", "device = \"/dev/x\"\nunit_id = 0\n" + pan).find("unit_id"),
              std::string::npos);
    EXPECT_NE(settings_error("modbus-rtu", "device = \"/dev/x\"\nunit_id = 248\n" + pan).find("unit_id"),
              std::string::npos);
    EXPECT_NE(settings_error("modbus-tcp", "host = \"h\"\npoll_rate_hz = 0\n" + pan).find("poll_rate_hz"),
              std::string::npos);
    EXPECT_NE(settings_error("modbus-tcp", "host = \"h\"\nresponse_timeout_ms = 0\n" + pan).find("response_timeout"),
              std::string::npos);
    EXPECT_NE(settings_error("modbus-tcp", "host = \"h\"\nport = 0\n" + pan).find("port"), std::string::npos);
    EXPECT_NE(settings_error("modbus-tcp", "host = \"h\"\nbaud = 9600\n" + pan).find("baud"), std::string::npos);
    EXPECT_NE(settings_error("modbus-rtu", "device = \"/dev/x\"\nbaud = 1200\n" + pan).find("baud"), std::string::npos);
    EXPECT_EQ(settings_error("modbus-tcp", "host = \"h\"\nname = \"x\"\n" + pan), "");
}

TEST(ModbusConfig, ErrnoReasons) {
    EXPECT_EQ(ModbusSource::classify(ETIMEDOUT), ModbusSource::Reason::timeout);
    EXPECT_EQ(ModbusSource::classify(EMBXILADD), ModbusSource::Reason::exception);
    EXPECT_EQ(ModbusSource::classify(EMBXILFUN), ModbusSource::Reason::exception);
    EXPECT_EQ(ModbusSource::classify(EMBXGTAR), ModbusSource::Reason::exception);
    EXPECT_EQ(ModbusSource::classify(EMBBADCRC), ModbusSource::Reason::bad_crc);
    EXPECT_EQ(ModbusSource::classify(EMBBADSLAVE), ModbusSource::Reason::bad_response);
    EXPECT_EQ(ModbusSource::classify(EMBBADDATA), ModbusSource::Reason::bad_response);
    EXPECT_EQ(ModbusSource::classify(ECONNRESET), ModbusSource::Reason::connection_lost);
    EXPECT_EQ(ModbusSource::classify(EIO), ModbusSource::Reason::connection_lost);
    EXPECT_EQ(ModbusSource::classify(EINVAL), ModbusSource::Reason::other);
}

}  // namespace
}  // namespace vset::drivers
