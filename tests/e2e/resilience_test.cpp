// Resilience (issue 8): every tracking device kind, simulated in this process and spoken to over
// its real transport (UDP, a pseudo-terminal, TCP), suffers the same scenario while vsetd runs
// the simulated studio at 59.94 (486i59.94, the smallest 59.94 format, so the loop holds its
// timing on a shared CI machine: the synthetic camera keyed and composited, a raw sink):
//   corrupt frames    exactly N bad frames        -> the reason's count rises by exactly N
//   garbage flood     UDP: 100k datagrams/s of random bytes for 1 s; serial: a byte flood
//   valid flood       UDP: 100k valid datagrams/s for 1 s (the queue overflows, counted)
//   silent            the device stops talking    -> degraded, then back when it talks again
//   unplugged         pty closed / socket gone    -> degraded, then back after the replug
// and the daemon must deliver every field (none skipped, the field span unbroken), mark the
// source degraded within 100 ms of its last sample and back within 1 s of its return, read off
// the daemon's own field-stamped health (/status sources[].field_health, daemon/source_watch.hpp),
// and hold its resident set (/status daemon.rss_kb) within a stated tolerance. The figures (how
// many fields each detection took, the flood rates reached) are printed for the README.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <pthread.h>
#include <sched.h>
#include <signal.h>
#include <sys/socket.h>
#include <unistd.h>

#include <gtest/gtest.h>
#include <httplib.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <random>
#include <span>
#include <string>
#include <thread>
#include <vector>

#include "config/reader.hpp"
#include "core/time.hpp"
#include "process.hpp"
#include "sim/camera_script.hpp"
#include "sim/can_encoder_device.hpp"
#include "sim/flock_device.hpp"
#include "sim/freed_sender.hpp"
#include "sim/freed_serial_device.hpp"
#include "sim/modbus_device.hpp"
#include "sim/opentrackio_sender.hpp"
#include "sim/sim_device.hpp"

namespace vset {
namespace {

using json = nlohmann::json;

constexpr double kStaleMs = 80.0;            // [timing] starve_after_ms: degraded past this
constexpr std::int64_t kDegradeFields = 6;   // 100 ms at 59.94: 80 ms plus at most one field, and a late wake
constexpr std::int64_t kRecoverFields = 60;  // 1 s at 59.94
constexpr long kRssToleranceKb = 4096;       // over ~200k flood datagrams: 20 bytes each would show
constexpr int kCorruptFrames = 20;
constexpr double kFloodRate = 100'000.0;  // datagrams per second
constexpr double kPeriodNs = 1e9 * 1001.0 / 60000.0;

std::int64_t mono_ns() {
    return now_monotonic().ns;
}

// The sample tick of a 59.94 Hz sender now: floods of valid datagrams carry current samples.
std::int64_t tick_now() {
    return static_cast<std::int64_t>(static_cast<double>(mono_ns()) / kPeriodNs);
}

std::int64_t tai_minus_monotonic_ns() {
    timespec tai{}, mono{};
    clock_gettime(CLOCK_TAI, &tai);
    clock_gettime(CLOCK_MONOTONIC, &mono);
    return (tai.tv_sec - mono.tv_sec) * 1'000'000'000LL + (tai.tv_nsec - mono.tv_nsec);
}

void sleep_ms(int ms) {
    std::this_thread::sleep_for(std::chrono::milliseconds(ms));
}

std::vector<std::uint8_t> random_bytes(std::mt19937& rng, std::size_t n, const std::function<bool(std::uint8_t)>& ok) {
    std::vector<std::uint8_t> out;
    out.reserve(n);
    std::uniform_int_distribution<int> byte(0, 255);
    while (out.size() < n) {
        const auto b = static_cast<std::uint8_t>(byte(rng));
        if (ok(b)) {
            out.push_back(b);
        }
    }
    return out;
}

sockaddr_in loopback_address(int port) {
    sockaddr_in to{};
    to.sin_family = AF_INET;
    to.sin_port = htons(static_cast<std::uint16_t>(port));
    to.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    return to;
}

// Sends datagram(0) .. datagram(count - 1) to 127.0.0.1:port, 2 ms apart.
void send_udp(int port, int count, const std::function<std::vector<std::uint8_t>(int)>& datagram) {
    const int fd = socket(AF_INET, SOCK_DGRAM, 0);
    sockaddr_in to = loopback_address(port);
    for (int i = 0; i < count; ++i) {
        const std::vector<std::uint8_t> d = datagram(i);
        sendto(fd, d.data(), d.size(), 0, reinterpret_cast<sockaddr*>(&to), sizeof to);
        sleep_ms(2);
    }
    close(fd);
}

// Sends datagrams to 127.0.0.1:port at `rate` per second for `seconds` (sendmmsg batches of one
// millisecond's worth, on an absolute schedule); returns how many the kernel took.
std::uint64_t flood_udp(int port, double rate, double seconds,
                        const std::function<std::vector<std::uint8_t>(std::uint64_t)>& datagram) {
    const int fd = socket(AF_INET, SOCK_DGRAM, 0);
    sockaddr_in to = loopback_address(port);
    constexpr std::size_t kBatch = 100;
    std::vector<std::vector<std::uint8_t>> pool;
    for (std::uint64_t i = 0; i < 256; ++i) {  // a pool, so the flood costs the sender no building
        pool.push_back(datagram(i));
    }
    std::vector<iovec> iov(kBatch);
    std::vector<mmsghdr> msgs(kBatch);
    const std::int64_t start = mono_ns();
    const auto end = start + static_cast<std::int64_t>(seconds * 1e9);
    std::uint64_t sent = 0, due = 0;
    std::uint64_t next = 0;
    while (mono_ns() < end) {
        due = static_cast<std::uint64_t>(static_cast<double>(mono_ns() - start) * 1e-9 * rate);
        while (sent < due) {
            const std::size_t n = static_cast<std::size_t>(std::min<std::uint64_t>(kBatch, due - sent));
            for (std::size_t i = 0; i < n; ++i) {
                auto& d = pool[next++ % pool.size()];
                iov[i] = {d.data(), d.size()};
                msgs[i] = {};
                msgs[i].msg_hdr.msg_name = &to;
                msgs[i].msg_hdr.msg_namelen = sizeof to;
                msgs[i].msg_hdr.msg_iov = &iov[i];
                msgs[i].msg_hdr.msg_iovlen = 1;
            }
            const int r = sendmmsg(fd, msgs.data(), static_cast<unsigned>(n), 0);
            if (r <= 0) {
                break;
            }
            sent += static_cast<std::uint64_t>(r);
        }
        std::this_thread::sleep_for(std::chrono::microseconds(500));
    }
    close(fd);
    return sent;
}

// One device kind: its simulated device, the daemon's [[source]] table for it, and its faults.
class Rig {
public:
    virtual ~Rig() = default;
    virtual std::string source_toml() const = 0;  // a [[source]] table named "dev"
    virtual void start() = 0;
    virtual void silence(bool on) = 0;
    virtual void unplug() = 0;
    virtual void replug() = 0;
    // Sends frames that fail one check; returns the rejection reason that must count them and
    // sets `device_count` to how many were spoiled (kCorruptFrames, or for a polled device the
    // answers it spoiled while the fault was on).
    virtual std::string corrupt(std::uint64_t& device_count) = 0;
    // A garbage flood for about one second; returns the datagrams or bytes sent.
    virtual std::uint64_t flood_garbage() = 0;
    // UDP only: a flood of valid datagrams (0 and nothing sent: not applicable).
    virtual std::uint64_t flood_valid() { return 0; }
    virtual bool udp() const { return false; }

protected:
    std::string dir_ = testing::make_temp_dir("rig");
    sim::CameraScript script_ = sim::CameraScript::default_move();
    std::mt19937 rng_{7};
};

// The byte flood every serial rig shares: `chunk` bytes every 2 ms for one second, through the
// device's inject() (written ahead of its next write, so never inside one of its frames).
std::uint64_t byte_flood(const std::function<void(std::span<const std::uint8_t>)>& inject, std::mt19937& rng,
                         const std::function<bool(std::uint8_t)>& ok, std::size_t chunk = 512) {
    std::uint64_t n = 0;
    const std::int64_t end = mono_ns() + 1'000'000'000;
    while (mono_ns() < end) {
        const auto bytes = random_bytes(rng, chunk, ok);
        inject(bytes);
        n += bytes.size();
        sleep_ms(2);
    }
    return n;
}

// ---- FreeD over UDP

class FreedUdpRig : public Rig {
public:
    std::string source_toml() const override {
        return "[[source]]\ntype = \"freed-udp\"\nname = \"dev\"\nbind = \"127.0.0.1\"\nport = " +
               std::to_string(port_) + "\nsample_rate = \"59.94\"\n";
    }
    void start() override { replug(); }
    void silence(bool on) override { on ? sender_->stop() : sender_->start(); }
    void unplug() override { sender_.reset(); }  // the socket closes with it
    void replug() override {
        sim::FreedSenderSettings s;
        s.port = static_cast<std::uint16_t>(port_);
        s.rate = Rational{60000, 1001};
        sender_ = std::make_unique<sim::FreedSender>(script_, s);
        sender_->start();
    }
    std::string corrupt(std::uint64_t& device_count) override {
        device_count = kCorruptFrames;
        send_udp(port_, kCorruptFrames, [this](int i) {
            const auto b = sender_->sample(1000 + i).bytes;
            std::vector<std::uint8_t> d(b.begin(), b.end());
            d.back() ^= 0x5A;  // the checksum byte
            return d;
        });
        return "bad checksum";
    }
    std::uint64_t flood_garbage() override {
        return flood_udp(port_, kFloodRate, 1.0, [this](std::uint64_t i) {
            return random_bytes(rng_, 1 + i % 64, [](std::uint8_t) { return true; });
        });
    }
    std::uint64_t flood_valid() override {
        const std::int64_t k0 = tick_now();
        return flood_udp(port_, kFloodRate, 1.0, [this, k0](std::uint64_t i) {
            const auto b = sender_->sample(k0 + static_cast<std::int64_t>(i)).bytes;
            return std::vector<std::uint8_t>(b.begin(), b.end());
        });
    }
    bool udp() const override { return true; }

private:
    int port_ = testing::free_udp_port();
    std::unique_ptr<sim::FreedSender> sender_;
};

// ---- OpenTrackIO over UDP

class OpenTrackioRig : public Rig {
public:
    std::string source_toml() const override {
        return "[[source]]\ntype = \"opentrackio\"\nname = \"dev\"\nbind = \"127.0.0.1\"\nport = " +
               std::to_string(port_) + "\n";
    }
    void start() override { replug(); }
    void silence(bool on) override { on ? sender_->stop() : sender_->start(); }
    void unplug() override { sender_.reset(); }
    void replug() override {
        sim::OpenTrackioSenderSettings s;
        s.port = static_cast<std::uint16_t>(port_);
        sender_ = std::make_unique<sim::OpenTrackioSender>(script_, s);
        sender_->start();
    }
    std::string corrupt(std::uint64_t& device_count) override {
        device_count = kCorruptFrames;
        send_udp(port_, kCorruptFrames, [this](int i) {
            auto d = sender_->sample(tick_now() + i, false, tai_minus_monotonic_ns()).datagrams.at(0);
            d.back() ^= 0x01;  // a payload byte: the Fletcher-16 no longer matches
            return d;
        });
        return "bad checksum";
    }
    std::uint64_t flood_garbage() override {
        return flood_udp(port_, kFloodRate, 1.0, [this](std::uint64_t i) {
            return random_bytes(rng_, 1 + i % 200, [](std::uint8_t) { return true; });
        });
    }
    std::uint64_t flood_valid() override {
        const std::int64_t k0 = tick_now();
        const std::int64_t tai = tai_minus_monotonic_ns();
        return flood_udp(port_, kFloodRate, 1.0, [this, k0, tai](std::uint64_t i) {
            return sender_->sample(k0 + static_cast<std::int64_t>(i), false, tai).datagrams.at(0);
        });
    }
    bool udp() const override { return true; }

private:
    int port_ = testing::free_udp_port();
    std::unique_ptr<sim::OpenTrackioSender> sender_;
};

// ---- FreeD over a serial line (a pty behind a by-id style link)

class FreedSerialRig : public Rig {
public:
    FreedSerialRig() : sender_(script_, {}) {
        sim::FreedSerialDeviceOptions o;
        o.link = dir_ + "/freed";
        device_ = std::make_unique<sim::FreedSerialDevice>(sender_, o);
    }
    std::string source_toml() const override {
        return "[[source]]\ntype = \"freed-serial\"\nname = \"dev\"\ndevice = \"" + dir_ + "/freed\"\n";
    }
    void start() override { device_->start(); }
    void silence(bool on) override { on ? device_->stop() : device_->start(); }  // the pty stays open
    void unplug() override { device_->unplug(); }
    void replug() override { device_->replug(); }
    std::string corrupt(std::uint64_t& device_count) override {
        device_count = kCorruptFrames;
        // A frame whose only 0xD1 is its first byte, even with its checksum spoiled, so each bad
        // candidate is counted once.
        auto frame = sender_.sample(100).bytes;
        for (std::int64_t k = 101;
             std::count(frame.begin() + 1, frame.end(), 0xD1) != 0 || frame.back() == (0xD1 ^ 0x33); ++k) {
            frame = sender_.sample(k).bytes;
        }
        frame.back() ^= 0x33;
        for (int i = 0; i < kCorruptFrames; ++i) {
            device_->inject(frame);
            sleep_ms(40);  // more than a frame period: one bad frame between two good ones
        }
        return "bad checksum";
    }
    std::uint64_t flood_garbage() override {
        return byte_flood([this](std::span<const std::uint8_t> b) { device_->inject(b); }, rng_,
                          [](std::uint8_t b) { return b != 0xD1; });
    }

private:
    sim::FreedSender sender_;  // frames only; its UDP side never starts
    std::unique_ptr<sim::FreedSerialDevice> device_;
};

// ---- Modbus over TCP and RTU

std::string modbus_map() {
    return "address = 0\nbits = 32\nsigned = true\ncounts_per_rev = 1048576\n";
}

class ModbusRig : public Rig {
public:
    explicit ModbusRig(bool rtu) : rtu_(rtu) {
        const std::string t = rtu ? "transport = \"rtu\"\nlink = \"" + dir_ + "/modbus\"\n"
                                  : "transport = \"tcp\"\nhost = \"127.0.0.1\"\nport = 0\n";
        auto doc = config::Document::parse_string(t + "[pan]\n" + modbus_map(), "modbus rig");
        config::Table root = doc->root();
        device_ = std::make_unique<sim::ModbusDevice>(script_, sim::modbus_device_settings_from(root));
    }
    std::string source_toml() const override {
        const std::string where =
            rtu_ ? "type = \"modbus-rtu\"\ndevice = \"" + dir_ + "/modbus\"\n"
                 : "type = \"modbus-tcp\"\nhost = \"127.0.0.1\"\nport = " + std::to_string(device_->port()) + "\n";
        return "[[source]]\nname = \"dev\"\n" + where + "poll_rate_hz = 50\n[source.pan]\n" + modbus_map();
    }
    void start() override { device_->start(); }
    void silence(bool on) override { device_->set_silent(on); }
    void unplug() override { device_->unplug(); }
    void replug() override { device_->replug(); }
    std::string corrupt(std::uint64_t& device_count) override {
        // A polled device spoils its answers while the fault is on: the daemon must count every
        // one the device spoiled.
        const sim::ModbusDeviceCounters before = device_->counters();
        rtu_ ? device_->set_corrupt_crc(true) : device_->set_exception(6);
        sleep_ms(300);
        rtu_ ? device_->set_corrupt_crc(false) : device_->set_exception(0);
        sleep_ms(100);
        const sim::ModbusDeviceCounters after = device_->counters();
        device_count = rtu_ ? after.corrupted - before.corrupted : after.exceptions - before.exceptions;
        return rtu_ ? "bad crc" : "exception response";
    }
    std::uint64_t flood_garbage() override {
        if (!rtu_) {
            return 0;  // a TCP server cannot flood a client that only reads answers
        }
        return byte_flood([this](std::span<const std::uint8_t> b) { device_->inject(b); }, rng_,
                          [](std::uint8_t) { return true; });
    }

private:
    bool rtu_;
    std::unique_ptr<sim::ModbusDevice> device_;
};

// ---- CANopen encoders through an slcan adapter

class SlcanRig : public Rig {
public:
    SlcanRig() {
        auto doc = config::Document::parse_string("link = \"" + dir_ + "/can\"\n" + nodes("node"), "slcan rig");
        config::Table root = doc->root();
        device_ = std::make_unique<sim::CanEncoderDevice>(script_, sim::can_encoder_device_settings_from(root));
    }
    static std::string nodes(const std::string& table) {
        return "[[" + table + "]]\naxis = \"pan\"\nid = 1\ncounts_per_rev = 16384\n[[" + table +
               "]]\naxis = \"tilt\"\nid = 2\ncounts_per_rev = 16384\n";
    }
    std::string source_toml() const override {
        return "[[source]]\ntype = \"canopen-slcan\"\nname = \"dev\"\ndevice = \"" + dir_ + "/can\"\n" +
               nodes("source.node");
    }
    void start() override { device_->start(); }
    void silence(bool on) override { device_->set_silent(on); }
    void unplug() override { device_->unplug(); }
    void replug() override { device_->replug(); }
    std::string corrupt(std::uint64_t& device_count) override {
        device_count = kCorruptFrames;
        const std::string line = "t1814XX000000\r";  // a TPDO line with a data byte that is no hex
        for (int i = 0; i < kCorruptFrames; ++i) {
            device_->inject(std::span(reinterpret_cast<const std::uint8_t*>(line.data()), line.size()));
            sleep_ms(20);
        }
        return "bad hex";
    }
    std::uint64_t flood_garbage() override {
        return byte_flood([this](std::span<const std::uint8_t> b) { device_->inject(b); }, rng_,
                          [](std::uint8_t) { return true; });
    }

private:
    std::unique_ptr<sim::CanEncoderDevice> device_;
};

// ---- Flock of Birds

class FlockRig : public Rig {
public:
    FlockRig() {
        sim::FlockDeviceSettings s;
        s.link = dir_ + "/flock";
        device_ = std::make_unique<sim::FlockDevice>(script_, s);
    }
    std::string source_toml() const override {
        return "[[source]]\ntype = \"flock-of-birds\"\nname = \"dev\"\ndevice = \"" + dir_ + "/flock\"\n";
    }
    void start() override { device_->start(); }
    void silence(bool on) override { device_->set_silent(on); }
    void unplug() override { device_->unplug(); }
    void replug() override { device_->replug(); }
    std::string corrupt(std::uint64_t& device_count) override {
        device_count = kCorruptFrames;
        // A stray phasing bit between two records: a record that is cut short by the next one.
        const std::uint8_t stray[] = {0x80, 0x01, 0x02};
        for (int i = 0; i < kCorruptFrames; ++i) {
            device_->inject(stray);
            sleep_ms(30);  // three measurement cycles: one stray record per gap
        }
        return "phasing errors";
    }
    std::uint64_t flood_garbage() override {
        // MSB clear: bytes a receiver hunting for the phasing bit discards.
        return byte_flood([this](std::span<const std::uint8_t> b) { device_->inject(b); }, rng_,
                          [](std::uint8_t b) { return (b & 0x80) == 0; });
    }

private:
    std::unique_ptr<sim::FlockDevice> device_;
};

// ---- the daemon and its status

struct Source {
    json j;
    std::string state() const { return j["field_health"]["state"]; }
    std::uint64_t rejected(const std::string& reason) const {
        return j["rejected"].contains(reason) ? j["rejected"][reason].get<std::uint64_t>() : 0;
    }
    std::uint64_t count(const char* key) const { return j[key].get<std::uint64_t>(); }
    std::uint64_t kernel_drops() const {
        return j["events"].contains("receive buffer overflows")
                   ? j["events"]["receive buffer overflows"].get<std::uint64_t>()
                   : 0;
    }
    std::uint64_t rejected_total() const {
        std::uint64_t n = 0;
        for (const auto& [k, v] : j["rejected"].items()) {
            n += v.get<std::uint64_t>();
        }
        return n;
    }
};

// Whether this process may make a thread SCHED_FIFO (root with CAP_SYS_NICE, or an RLIMIT_RTPRIO):
// then the daemon's field loop runs real-time, as a studio machine runs it ([run]
// realtime_priority), so the other work on a shared machine cannot delay its wake-ups past
// max_lag_fields and only the faults are judged. Probed on a thread of its own.
bool may_run_realtime() {
    bool ok = false;
    std::thread([&ok] {
        sched_param p{};
        p.sched_priority = 1;
        ok = pthread_setschedparam(pthread_self(), SCHED_FIFO, &p) == 0;
    }).join();
    return ok;
}

class Daemon {
public:
    Daemon(const Rig& rig, const std::string& dir) : port_(testing::free_tcp_port()), client_("127.0.0.1", port_) {
        const std::string cfg = dir + "/vsetd.toml";
        testing::write_file(cfg,
                            "[video]\nformat = \"486i59.94\"\n[input]\ntype = \"sim\"\n[timing]\nstarve_after_ms = " +
                                std::to_string(kStaleMs) +
                                "\n[[sink]]\ntype = \"raw\"\nname = \"program\"\npath = \"/dev/null\"\n"
                                "[run]\nhealth_log_s = 0\nrealtime_priority = " +
                                std::string(may_run_realtime() ? "10" : "0") + "\n[control]\nlisten = \"127.0.0.1:" +
                                std::to_string(port_) + "\"\npublish_ms = 20\n" + rig.source_toml());
        client_.set_read_timeout(2, 0);
        process_ = std::make_unique<testing::Process>(
            std::vector<std::string>{testing::binary("daemon/vsetd"), "--config", cfg});
    }
    json status() {
        for (int i = 0; i < 300; ++i) {
            if (auto r = client_.Get("/status"); r && r->status == 200) {
                return json::parse(r->body);
            }
            sleep_ms(50);
        }
        ADD_FAILURE() << "vsetd did not answer /status";
        return json::object();
    }
    Source source() { return {status()["sources"][0]}; }
    // Polls until the source's field health is `state`; false after timeout_s.
    bool wait_for(const std::string& state, double timeout_s) {
        const std::int64_t end = mono_ns() + static_cast<std::int64_t>(timeout_s * 1e9);
        while (mono_ns() < end) {
            const json s = status()["sources"][0];
            if (s["field_health"].is_object() && s["field_health"]["state"] == state) {
                return true;
            }
            sleep_ms(25);  // the daemon stamps the changes itself: polling faster only loads the machine
        }
        return false;
    }
    testing::ProcessResult stop() {
        process_->send_signal(SIGTERM);
        return process_->wait(20);
    }

private:
    int port_;
    httplib::Client client_;
    std::unique_ptr<testing::Process> process_;
};

struct Kind {
    const char* name;
    std::function<std::unique_ptr<Rig>()> make;
};

class Resilience : public ::testing::TestWithParam<Kind> {};

// One outage (silent or unplugged): degraded within kDegradeFields of the last sample, back
// within kRecoverFields of the device's return. `what` names it in messages and figures.
void outage(Daemon& d, const std::function<void()>& go, const std::function<void()>& back, const char* what,
            const char* kind) {
    const std::uint64_t degradations = d.source().j["field_health"]["degradations"];
    const std::int64_t gone_ns = mono_ns();
    go();
    ASSERT_TRUE(d.wait_for("degraded", 5.0)) << what << ": never marked degraded";
    sleep_ms(300);
    const std::int64_t back_ns = mono_ns();
    back();
    ASSERT_TRUE(d.wait_for("ok", 5.0)) << what << ": never recovered";
    const json h = d.source().j["field_health"];
    EXPECT_EQ(h["degradations"].get<std::uint64_t>(), degradations + 1) << what << ": " << h.dump();
    const json& deg = h["last_degraded"];
    const json& rec = h["last_recovered"];
    const std::int64_t detect_fields =
        deg["field"].get<std::int64_t>() - deg["newest_sample_field"].get<std::int64_t>();
    EXPECT_GE(detect_fields, 1) << h.dump();
    EXPECT_LE(detect_fields, kDegradeFields) << what << ": degraded too late: " << h.dump();
    // The return happened at back_ns on the same CLOCK_MONOTONIC the daemon stamps with.
    const double recover_fields = static_cast<double>(rec["at_ns"].get<std::int64_t>() - back_ns) / kPeriodNs;
    EXPECT_GT(recover_fields, 0.0) << h.dump();
    EXPECT_LE(recover_fields, static_cast<double>(kRecoverFields)) << what << ": recovered too late: " << h.dump();
    std::printf(
        "[figure] %s %s: degraded %lld fields (%.1f ms) after the last sample, %.1f ms after the fault; "
        "recovered %.1f fields (%.1f ms) after the return\n",
        kind, what, static_cast<long long>(detect_fields), deg["sample_age_ms"].get<double>(),
        static_cast<double>(deg["at_ns"].get<std::int64_t>() - gone_ns) / 1e6, recover_fields,
        recover_fields * kPeriodNs / 1e6);
}

TEST_P(Resilience, FaultsAreCountedAndSurvivedWithoutAMissedField) {
    const Kind& kind = GetParam();
    std::unique_ptr<Rig> rig = kind.make();
    rig->start();
    const std::string dir = testing::make_temp_dir("resilience");
    Daemon d(*rig, dir);
    ASSERT_TRUE(d.wait_for("ok", 15.0)) << kind.name << ": the source never came up: " << d.status().dump();
    sleep_ms(500);  // warmed up: the memory baseline
    const long rss_before = d.status()["daemon"]["rss_kb"];
    // Which field each phase began at, for a failure message that says where fields were skipped.
    std::string phases;
    const auto phase = [&](const char* name) {
        phases +=
            std::string(" ") + name + " " + std::to_string(d.status()["fields"]["last_index"].get<std::int64_t>());
    };

    phase("corrupt");
    {  // corrupt frames: each counted under its reason
        const Source before = d.source();
        std::uint64_t spoiled = 0;
        const std::string reason = rig->corrupt(spoiled);
        sleep_ms(200);
        const Source after = d.source();
        EXPECT_GT(spoiled, 0u);
        EXPECT_EQ(after.rejected(reason) - before.rejected(reason), spoiled) << kind.name << ": '" << reason << "'\n"
                                                                             << before.j.dump() << "\n"
                                                                             << after.j.dump();
        std::printf("[figure] %s corrupt: %llu frames spoiled, %llu counted as '%s'\n", kind.name,
                    static_cast<unsigned long long>(spoiled),
                    static_cast<unsigned long long>(after.rejected(reason) - before.rejected(reason)), reason.c_str());
        ASSERT_TRUE(d.wait_for("ok", 3.0));
    }
    phase("garbage flood");
    {  // garbage flood
        const Source before = d.source();
        const std::int64_t t0 = mono_ns();
        const std::uint64_t sent = rig->flood_garbage();
        const double s = static_cast<double>(mono_ns() - t0) * 1e-9;
        sleep_ms(200);
        const Source after = d.source();
        if (sent > 0) {
            const std::uint64_t counted = after.rejected_total() - before.rejected_total();
            EXPECT_GT(counted, 0u) << kind.name << "\n" << after.j.dump();
            EXPECT_LE(counted, sent + 200) << kind.name;  // no more rejections than what was sent
            if (rig->udp()) {
                // Every datagram is accounted for: read (and then rejected, or a sample of the
                // regular sender's, about 60/s) or dropped by the kernel with the buffer full.
                const std::uint64_t read = after.count("frames_received") - before.count("frames_received");
                const std::uint64_t dropped = after.kernel_drops() - before.kernel_drops();
                EXPECT_GE(read + dropped, sent) << after.j.dump();
                EXPECT_LE(read + dropped, sent + 200) << after.j.dump();
                const std::uint64_t accepted = after.count("samples_accepted") - before.count("samples_accepted");
                EXPECT_LE(counted, read) << after.j.dump();
                EXPECT_GE(counted + 2 * accepted, read) << after.j.dump();  // a sample is at most two datagrams
                std::printf("[figure] %s garbage flood: %llu read, %llu dropped by the kernel (receive buffer full)\n",
                            kind.name, static_cast<unsigned long long>(read), static_cast<unsigned long long>(dropped));
            }
            std::printf(
                "[figure] %s garbage flood: %llu %s in %.2f s (%.0f/s), %llu rejections counted, "
                "%llu degradations\n",
                kind.name, static_cast<unsigned long long>(sent), rig->udp() ? "datagrams" : "bytes", s,
                static_cast<double>(sent) / s, static_cast<unsigned long long>(counted),
                static_cast<unsigned long long>(after.j["field_health"]["degradations"].get<std::uint64_t>() -
                                                before.j["field_health"]["degradations"].get<std::uint64_t>()));
        }
        EXPECT_TRUE(d.wait_for("ok", 3.0)) << kind.name << ": not back after the garbage flood";
    }
    phase("valid flood");
    if (rig->udp()) {  // valid flood: more than the queue takes per field, the excess counted
        const Source before = d.source();
        const std::int64_t t0 = mono_ns();
        const std::uint64_t sent = rig->flood_valid();
        const double s = static_cast<double>(mono_ns() - t0) * 1e-9;
        sleep_ms(200);
        const Source after = d.source();
        const auto delta = [&](const char* key) {
            return after.j[key].get<std::uint64_t>() - before.j[key].get<std::uint64_t>();
        };
        const std::uint64_t dropped = after.kernel_drops() - before.kernel_drops();
        EXPECT_GE(delta("frames_received") + dropped, sent) << after.j.dump();
        EXPECT_LE(delta("frames_received") + dropped, sent + 200) << after.j.dump();
        std::printf(
            "[figure] %s valid flood: %llu datagrams in %.2f s (%.0f/s): %llu frames received, %llu dropped "
            "by the kernel, %llu samples accepted, %llu queue overflows, %llu rejected\n",
            kind.name, static_cast<unsigned long long>(sent), s, static_cast<double>(sent) / s,
            static_cast<unsigned long long>(delta("frames_received")), static_cast<unsigned long long>(dropped),
            static_cast<unsigned long long>(delta("samples_accepted")),
            static_cast<unsigned long long>(delta("queue_overflows")),
            static_cast<unsigned long long>(after.rejected_total() - before.rejected_total()));
        EXPECT_TRUE(d.wait_for("ok", 3.0));
    }
    phase("silent");
    outage(
        d, [&] { rig->silence(true); }, [&] { rig->silence(false); }, "silent", kind.name);
    phase("unplugged");
    outage(
        d, [&] { rig->unplug(); }, [&] { rig->replug(); }, "unplugged", kind.name);

    const json end = d.status();
    const long rss_after = end["daemon"]["rss_kb"];
    const json& f = end["fields"];
    const testing::ProcessResult r = d.stop();
    // Where the loop fell behind, if it did: the daemon logs each skip with the field it resumed at.
    std::string skips;
    for (std::size_t at = r.err.find("field loop fell"); at != std::string::npos;
         at = r.err.find("field loop fell", at + 1)) {
        skips += r.err.substr(at, r.err.find('\n', at) - at) + "\n";
    }
    EXPECT_EQ(f["skipped"].get<std::uint64_t>(), 0u) << kind.name << ": " << f.dump() << "\n"
                                                     << skips << "phases began at fields:" << phases;
    EXPECT_EQ(f["delivered"].get<std::int64_t>(),
              f["last_index"].get<std::int64_t>() - f["first_index"].get<std::int64_t>() + 1)
        << f.dump();
    EXPECT_LE(rss_after - rss_before, kRssToleranceKb) << kind.name << ": RSS " << rss_before << " -> " << rss_after;
    std::printf("[figure] %s: %llu fields delivered, %llu late, 0 skipped expected (%llu); RSS %ld -> %ld kB\n",
                kind.name, static_cast<unsigned long long>(f["delivered"].get<std::uint64_t>()),
                static_cast<unsigned long long>(f["late"].get<std::uint64_t>()),
                static_cast<unsigned long long>(f["skipped"].get<std::uint64_t>()), rss_before, rss_after);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_NE(r.err.find("source \"dev\": degraded at field"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("source \"dev\": recovered at field"), std::string::npos) << r.err;
}

INSTANTIATE_TEST_SUITE_P(EveryDeviceKind, Resilience,
                         ::testing::Values(Kind{"FreedUdp", [] { return std::unique_ptr<Rig>(new FreedUdpRig); }},
                                           Kind{"OpenTrackio", [] { return std::unique_ptr<Rig>(new OpenTrackioRig); }},
                                           Kind{"FreedSerial", [] { return std::unique_ptr<Rig>(new FreedSerialRig); }},
                                           Kind{"ModbusTcp", [] { return std::unique_ptr<Rig>(new ModbusRig(false)); }},
                                           Kind{"ModbusRtu", [] { return std::unique_ptr<Rig>(new ModbusRig(true)); }},
                                           Kind{"Slcan", [] { return std::unique_ptr<Rig>(new SlcanRig); }},
                                           Kind{"Flock", [] { return std::unique_ptr<Rig>(new FlockRig); }}),
                         [](const ::testing::TestParamInfo<Kind>& i) { return std::string(i.param.name); });

}  // namespace
}  // namespace vset
