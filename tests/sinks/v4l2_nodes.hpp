// Finding and poking V4L2 device nodes in the kernel-tier tests (vivid, v4l2loopback).
#pragma once

#include <fcntl.h>
#include <linux/videodev2.h>
#include <sys/ioctl.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstring>
#include <string>

namespace vset::sinks::test {

inline int xioctl(int fd, unsigned long request, void* arg) {
    int r = 0;
    do {
        r = ::ioctl(fd, request, arg);
    } while (r < 0 && errno == EINTR);
    return r;
}

// An open node, closed on scope exit (fd < 0 when open failed; errno says why).
struct Fd {
    explicit Fd(const std::string& path) : fd(::open(path.c_str(), O_RDWR | O_NONBLOCK | O_CLOEXEC)) {}
    ~Fd() {
        if (fd >= 0) {
            ::close(fd);
        }
    }
    Fd(const Fd&) = delete;
    Fd& operator=(const Fd&) = delete;
    int fd;
};

// The node's own capabilities (device_caps where the driver reports them), or 0.
inline std::uint32_t node_caps(int fd, std::string* driver = nullptr) {
    v4l2_capability c{};
    if (fd < 0 || xioctl(fd, VIDIOC_QUERYCAP, &c) < 0) {
        return 0;
    }
    if (driver) {
        *driver = reinterpret_cast<const char*>(c.driver);
    }
    return (c.capabilities & V4L2_CAP_DEVICE_CAPS) ? c.device_caps : c.capabilities;
}

// The first /dev/videoN of `driver` ("vivid", "v4l2 loopback") with any of `caps`, or "".
inline std::string find_node(const std::string& driver, std::uint32_t caps) {
    for (int i = 0; i < 64; ++i) {
        const std::string path = "/dev/video" + std::to_string(i);
        const Fd f(path);
        std::string d;
        if ((node_caps(f.fd, &d) & caps) && d == driver) {
            return path;
        }
    }
    return "";
}

}  // namespace vset::sinks::test
