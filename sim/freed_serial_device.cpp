#include "sim/freed_serial_device.hpp"

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <stdexcept>

#include <fcntl.h>
#include <poll.h>
#include <termios.h>
#include <unistd.h>

namespace vset::sim {
namespace {

constexpr std::uint8_t kD0 = 0xD0;

[[noreturn]] void fail(const char* call) {
    throw std::runtime_error(std::string("simulated serial FreeD head: ") + call + " failed: " + std::strerror(errno));
}

}  // namespace

FreedSerialDevice::FreedSerialDevice(const FreedSender& sender, FreedSerialDeviceOptions options)
    : sender_(sender), options_(options) {
    std::lock_guard<std::mutex> lock(mutex_);
    open_pty();
}

FreedSerialDevice::~FreedSerialDevice() {
    stop();
    std::lock_guard<std::mutex> lock(mutex_);
    close_pty();
}

void FreedSerialDevice::open_pty() {
    const int m = ::posix_openpt(O_RDWR | O_NOCTTY | O_CLOEXEC);
    if (m < 0) {
        fail("posix_openpt");
    }
    if (::grantpt(m) != 0 || ::unlockpt(m) != 0) {
        const int e = errno;
        ::close(m);
        errno = e;
        fail("grantpt/unlockpt");
    }
    char name[128] = {};
    if (::ptsname_r(m, name, sizeof name) != 0) {
        const int e = errno;
        ::close(m);
        errno = e;
        fail("ptsname");
    }
    const int s = ::open(name, O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (s < 0) {
        const int e = errno;
        ::close(m);
        errno = e;
        fail("open pty slave");
    }
    // Raw from the start, so no line discipline ever touches a byte (CR/LF, echo, ^C).
    termios tio{};
    if (::tcgetattr(s, &tio) == 0) {
        ::cfmakeraw(&tio);
        (void)::tcsetattr(s, TCSANOW, &tio);
    }
    const int flags = ::fcntl(m, F_GETFL);
    (void)::fcntl(m, F_SETFL, flags | O_NONBLOCK);
    master_ = m;
    slave_hold_ = s;
    slave_path_ = name;
    input_.clear();
}

void FreedSerialDevice::close_pty() {
    if (slave_hold_ >= 0) {
        ::close(slave_hold_);
        slave_hold_ = -1;
    }
    if (master_ >= 0) {
        ::close(master_);
        master_ = -1;
    }
    streaming_.store(false, std::memory_order_relaxed);
}

std::string FreedSerialDevice::slave_path() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return slave_path_;
}

bool FreedSerialDevice::plugged() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return master_ >= 0;
}

void FreedSerialDevice::start() {
    if (thread_.joinable()) {
        return;
    }
    stop_.store(false, std::memory_order_relaxed);
    thread_ = std::thread([this] { run(); });
}

void FreedSerialDevice::stop() {
    if (!thread_.joinable()) {
        return;
    }
    stop_.store(true, std::memory_order_relaxed);
    thread_.join();
}

void FreedSerialDevice::inject(std::span<const std::uint8_t> bytes) {
    std::lock_guard<std::mutex> lock(mutex_);
    injected_.insert(injected_.end(), bytes.begin(), bytes.end());
}

void FreedSerialDevice::unplug() {
    std::lock_guard<std::mutex> lock(mutex_);
    close_pty();
}

void FreedSerialDevice::replug() {
    std::lock_guard<std::mutex> lock(mutex_);
    close_pty();
    open_pty();
}

FreedSerialDeviceCounters FreedSerialDevice::counters() const {
    FreedSerialDeviceCounters c;
    c.commands = commands_.load(std::memory_order_relaxed);
    c.bad_commands = bad_commands_.load(std::memory_order_relaxed);
    c.frames = frames_.load(std::memory_order_relaxed);
    c.garbage = garbage_.load(std::memory_order_relaxed);
    c.write_errors = write_errors_.load(std::memory_order_relaxed);
    return c;
}

std::vector<std::int64_t> FreedSerialDevice::sent() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return sent_;
}

bool FreedSerialDevice::write_bytes(std::span<const std::uint8_t> bytes) {
    std::size_t done = 0;
    while (done < bytes.size()) {
        const ssize_t w = ::write(master_, bytes.data() + done, bytes.size() - done);
        if (w < 0) {
            if (errno == EINTR) {
                continue;
            }
            write_errors_.fetch_add(1, std::memory_order_relaxed);
            return false;
        }
        done += static_cast<std::size_t>(w);
    }
    return true;
}

// Called with mutex_ held and the pty open.
void FreedSerialDevice::send_frame() {
    if (!injected_.empty()) {
        (void)write_bytes(injected_);
        injected_.clear();
    }
    if (options_.garbage_bytes > 0) {
        std::vector<std::uint8_t> noise(options_.garbage_bytes);
        for (std::size_t i = 0; i < noise.size(); ++i) {
            const auto b = static_cast<std::uint8_t>((next_k_ * 37 + static_cast<std::int64_t>(i) * 11 + 5) & 0xFF);
            noise[i] = b == drivers::freed::kD1Type ? 0x00 : b;
        }
        if (write_bytes(noise)) {
            garbage_.fetch_add(noise.size(), std::memory_order_relaxed);
        }
    }
    const FreedSample s = sender_.sample(next_k_);
    if (write_bytes(s.bytes)) {
        frames_.fetch_add(1, std::memory_order_relaxed);
        sent_.push_back(next_k_);
    }
    ++next_k_;
}

// Called with mutex_ held and the pty open: parses D0 commands out of what the daemon wrote.
void FreedSerialDevice::handle_input() {
    std::uint8_t buf[256];
    for (;;) {
        const ssize_t n = ::read(master_, buf, sizeof buf);
        if (n <= 0) {
            break;
        }
        input_.insert(input_.end(), buf, buf + n);
    }
    std::size_t pos = 0;
    const std::uint8_t my_camera = sender_.settings().camera_id;
    while (pos < input_.size()) {
        if (input_[pos] != kD0) {
            ++pos;
            continue;
        }
        if (input_.size() - pos < 4) {
            break;
        }
        const std::span<const std::uint8_t> cmd(input_.data() + pos, 4);
        if (drivers::freed::checksum(cmd.first(3)) != cmd[3]) {
            bad_commands_.fetch_add(1, std::memory_order_relaxed);
            ++pos;
            continue;
        }
        pos += 4;
        commands_.fetch_add(1, std::memory_order_relaxed);
        if (cmd[1] != my_camera && cmd[1] != drivers::freed::kAnyCamera) {
            continue;
        }
        switch (cmd[2]) {
            case 0x00:
                streaming_.store(false, std::memory_order_relaxed);
                break;
            case 0x01:
                if (!streaming_.load(std::memory_order_relaxed)) {
                    next_k_ = 0;
                }
                streaming_.store(true, std::memory_order_relaxed);
                break;
            case drivers::freed::kD1Type:
                send_frame();
                break;
            default:
                break;
        }
    }
    input_.erase(input_.begin(), input_.begin() + static_cast<std::ptrdiff_t>(pos));
}

void FreedSerialDevice::run() {
    const std::int64_t period_ns = options_.rate.den * 1'000'000'000 / options_.rate.num;
    MonoInstant next_send = now_monotonic();
    while (!stop_.load(std::memory_order_relaxed)) {
        int fd = -1;
        {
            std::lock_guard<std::mutex> lock(mutex_);
            fd = master_;
        }
        if (fd < 0) {
            std::this_thread::sleep_for(std::chrono::milliseconds(5));
            continue;
        }
        const std::int64_t wait_ms = streaming_.load(std::memory_order_relaxed)
                                         ? std::max<std::int64_t>(0, (next_send - now_monotonic()).ns / 1'000'000)
                                         : 10;
        pollfd p{fd, POLLIN, 0};
        (void)::poll(&p, 1, static_cast<int>(std::min<std::int64_t>(wait_ms, 10)));
        std::lock_guard<std::mutex> lock(mutex_);
        if (master_ != fd) {
            continue;  // unplugged or replugged meanwhile
        }
        if ((p.revents & POLLIN) != 0) {
            handle_input();
        }
        if (streaming_.load(std::memory_order_relaxed)) {
            const MonoInstant now = now_monotonic();
            if (now >= next_send) {
                send_frame();
                next_send = next_send + Duration{period_ns};
                if (next_send < now) {
                    next_send = now + Duration{period_ns};
                }
            }
        } else {
            next_send = now_monotonic();
        }
    }
}

}  // namespace vset::sim
