#include "sim/pty_device.hpp"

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

PtyDevice::PtyDevice(std::string what, PtyBehaviour& behaviour, std::string link)
    : what_(std::move(what)), behaviour_(behaviour), link_(std::move(link)) {
    std::lock_guard<std::mutex> lock(mutex_);
    open_pty();
}

PtyDevice::~PtyDevice() {
    stop();
    std::lock_guard<std::mutex> lock(mutex_);
    close_pty();
}

void PtyDevice::open_pty() {
    const auto fail = [this](const char* call) {
        throw std::runtime_error(what_ + ": " + call + " failed: " + std::strerror(errno));
    };
    const int m = ::posix_openpt(O_RDWR | O_NOCTTY | O_CLOEXEC);
    if (m < 0) {
        fail("posix_openpt");
    }
    const auto fail_closing = [&](const char* call) {
        const int e = errno;
        ::close(m);
        errno = e;
        fail(call);
    };
    if (::grantpt(m) != 0 || ::unlockpt(m) != 0) {
        fail_closing("grantpt/unlockpt");
    }
    char name[128] = {};
    if (::ptsname_r(m, name, sizeof name) != 0) {
        fail_closing("ptsname");
    }
    const int s = ::open(name, O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (s < 0) {
        fail_closing("open pty slave");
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
    if (!link_.empty()) {
        // Replaced atomically: a reader never sees the link missing or half made.
        const std::string tmp = link_ + ".new";
        (void)::unlink(tmp.c_str());
        if (::symlink(name, tmp.c_str()) != 0 || ::rename(tmp.c_str(), link_.c_str()) != 0) {
            const int e = errno;
            close_pty();
            errno = e;
            fail(("symlink " + link_).c_str());
        }
    }
    behaviour_.on_plug();
}

void PtyDevice::close_pty() {
    if (!link_.empty() && master_ >= 0) {
        (void)::unlink(link_.c_str());
    }
    if (slave_hold_ >= 0) {
        ::close(slave_hold_);
        slave_hold_ = -1;
    }
    if (master_ >= 0) {
        ::close(master_);
        master_ = -1;
    }
}

std::string PtyDevice::slave_path() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return slave_path_;
}

bool PtyDevice::plugged() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return master_ >= 0;
}

void PtyDevice::start() {
    if (thread_.joinable()) {
        return;
    }
    stop_.store(false, std::memory_order_relaxed);
    thread_ = std::thread([this] { run(); });
}

void PtyDevice::stop() {
    if (!thread_.joinable()) {
        return;
    }
    stop_.store(true, std::memory_order_relaxed);
    thread_.join();
}

void PtyDevice::inject(std::span<const std::uint8_t> bytes) {
    std::lock_guard<std::mutex> lock(mutex_);
    injected_.insert(injected_.end(), bytes.begin(), bytes.end());
}

void PtyDevice::unplug() {
    std::lock_guard<std::mutex> lock(mutex_);
    close_pty();
}

void PtyDevice::replug() {
    std::lock_guard<std::mutex> lock(mutex_);
    close_pty();
    open_pty();
}

bool PtyDevice::write_all(std::span<const std::uint8_t> bytes) {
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

// Called with mutex_ held.
bool PtyDevice::write(std::span<const std::uint8_t> bytes) {
    if (master_ < 0) {
        write_errors_.fetch_add(1, std::memory_order_relaxed);
        return false;
    }
    if (!injected_.empty()) {
        (void)write_all(injected_);
        injected_.clear();
    }
    return write_all(bytes);
}

void PtyDevice::run() {
    MonoInstant next_tick = now_monotonic();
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
        const std::int64_t wait_ms = std::max<std::int64_t>(0, (next_tick - now_monotonic()).ns / 1'000'000);
        pollfd p{fd, POLLIN, 0};
        (void)::poll(&p, 1, static_cast<int>(std::min<std::int64_t>(wait_ms, 10)));
        std::lock_guard<std::mutex> lock(mutex_);
        if (master_ != fd) {
            continue;  // unplugged or replugged meanwhile
        }
        const bool input = (p.revents & POLLIN) != 0;
        if (input) {
            std::uint8_t buf[256];
            for (;;) {
                const ssize_t n = ::read(master_, buf, sizeof buf);
                if (n <= 0) {
                    break;
                }
                behaviour_.on_input(std::span<const std::uint8_t>(buf, static_cast<std::size_t>(n)), *this);
            }
        }
        const MonoInstant now = now_monotonic();
        if (input || now >= next_tick) {
            next_tick = behaviour_.on_tick(now, *this);
        }
    }
}

}  // namespace vset::sim
