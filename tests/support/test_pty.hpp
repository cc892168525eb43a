// A pseudo-terminal pair for driver tests: the source under test opens slave() as its serial
// device; the test plays the device on the master side, byte by byte. Raw mode from the start,
// non-blocking master, and the slave held open so the line never hangs up before the source
// opens it.
#pragma once

#include <fcntl.h>
#include <termios.h>
#include <unistd.h>

#include <cstdint>
#include <cstdlib>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include <gtest/gtest.h>

namespace vset::test_support {

class TestPty {
public:
    TestPty() {
        master_ = ::posix_openpt(O_RDWR | O_NOCTTY | O_CLOEXEC);
        EXPECT_GE(master_, 0);
        EXPECT_EQ(::grantpt(master_), 0);
        EXPECT_EQ(::unlockpt(master_), 0);
        char name[128] = {};
        EXPECT_EQ(::ptsname_r(master_, name, sizeof name), 0);
        slave_ = name;
        hold_ = ::open(name, O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
        EXPECT_GE(hold_, 0);
        termios tio{};
        EXPECT_EQ(::tcgetattr(hold_, &tio), 0);
        ::cfmakeraw(&tio);
        EXPECT_EQ(::tcsetattr(hold_, TCSANOW, &tio), 0);
        ::fcntl(master_, F_SETFL, ::fcntl(master_, F_GETFL) | O_NONBLOCK);
    }
    ~TestPty() { close(); }
    TestPty(const TestPty&) = delete;
    TestPty& operator=(const TestPty&) = delete;

    const std::string& slave() const { return slave_; }
    // The device's bytes to the source, all of them.
    void write(std::span<const std::uint8_t> b) {
        EXPECT_EQ(::write(master_, b.data(), b.size()), static_cast<ssize_t>(b.size()));
    }
    void write(std::string_view s) { EXPECT_EQ(::write(master_, s.data(), s.size()), static_cast<ssize_t>(s.size())); }
    // Everything the source wrote since the last call (non-blocking).
    std::vector<std::uint8_t> read_all() {
        std::vector<std::uint8_t> out;
        std::uint8_t buf[512];
        ssize_t n = 0;
        while ((n = ::read(master_, buf, sizeof buf)) > 0) {
            out.insert(out.end(), buf, buf + n);
        }
        return out;
    }
    // The device goes away: the source's reads fail with EIO.
    void close() {
        if (hold_ >= 0) {
            ::close(hold_);
            hold_ = -1;
        }
        if (master_ >= 0) {
            ::close(master_);
            master_ = -1;
        }
    }

private:
    int master_ = -1;
    int hold_ = -1;
    std::string slave_;
};

}  // namespace vset::test_support
