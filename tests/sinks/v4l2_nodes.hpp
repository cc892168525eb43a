// Finding and poking V4L2 device nodes in the kernel-tier tests (vivid, v4l2loopback).
#pragma once

#include <fcntl.h>
#include <linux/videodev2.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <sys/mman.h>
#include <unistd.h>

#include <cerrno>
#include <cstdint>
#include <cstring>
#include <string>
#include <utility>
#include <vector>

#include "sinks/v4l2_output.hpp"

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

// mmap streaming capture (the buffers carry their field flag, which read() does not say).
class MmapCapture {
public:
    struct Buffer {
        const std::uint8_t* data = nullptr;
        std::size_t bytes = 0;
        std::uint32_t field = 0;
    };
    MmapCapture(const MmapCapture&) = delete;
    MmapCapture& operator=(const MmapCapture&) = delete;
    explicit MmapCapture(int fd) : fd_(fd) {}
    ~MmapCapture() {
        if (streaming_) {
            int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
            xioctl(fd_, VIDIOC_STREAMOFF, &type);
        }
        for (const auto& m : maps_) {
            ::munmap(m.first, m.second);
        }
    }
    // "" or what failed.
    std::string start(std::uint32_t count = 4) {
        v4l2_requestbuffers req{};
        req.count = count;
        req.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        req.memory = V4L2_MEMORY_MMAP;
        if (xioctl(fd_, VIDIOC_REQBUFS, &req) < 0 || req.count == 0) {
            return std::string("VIDIOC_REQBUFS: ") + std::strerror(errno);
        }
        for (std::uint32_t i = 0; i < req.count; ++i) {
            v4l2_buffer b{};
            b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
            b.memory = V4L2_MEMORY_MMAP;
            b.index = i;
            if (xioctl(fd_, VIDIOC_QUERYBUF, &b) < 0) {
                return std::string("VIDIOC_QUERYBUF: ") + std::strerror(errno);
            }
            void* p = ::mmap(nullptr, b.length, PROT_READ | PROT_WRITE, MAP_SHARED, fd_, b.m.offset);
            if (p == MAP_FAILED) {
                return std::string("mmap: ") + std::strerror(errno);
            }
            maps_.emplace_back(p, b.length);
            if (xioctl(fd_, VIDIOC_QBUF, &b) < 0) {
                return std::string("VIDIOC_QBUF: ") + std::strerror(errno);
            }
        }
        int type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        if (xioctl(fd_, VIDIOC_STREAMON, &type) < 0) {
            return std::string("VIDIOC_STREAMON: ") + std::strerror(errno);
        }
        streaming_ = true;
        return "";
    }
    // The next filled buffer within `timeout_ms`, requeueing the one before; false if none.
    bool next(Buffer& out, int timeout_ms) {
        requeue();
        pollfd p{fd_, POLLIN, 0};
        if (::poll(&p, 1, timeout_ms) <= 0) {
            return false;
        }
        v4l2_buffer b{};
        b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
        b.memory = V4L2_MEMORY_MMAP;
        if (xioctl(fd_, VIDIOC_DQBUF, &b) < 0) {
            return false;
        }
        held_ = static_cast<int>(b.index);
        out.data = static_cast<const std::uint8_t*>(maps_[b.index].first);
        out.bytes = b.bytesused;
        out.field = b.field;
        return true;
    }

private:
    void requeue() {
        if (held_ >= 0) {
            v4l2_buffer b{};
            b.type = V4L2_BUF_TYPE_VIDEO_CAPTURE;
            b.memory = V4L2_MEMORY_MMAP;
            b.index = static_cast<std::uint32_t>(held_);
            xioctl(fd_, VIDIOC_QBUF, &b);
            held_ = -1;
        }
    }
    int fd_;
    std::vector<std::pair<void*, std::size_t>> maps_;
    bool streaming_ = false;
    int held_ = -1;
};

// Sink settings for a test: everything else at its default (signal set, current connector).
inline V4l2Settings settings(const std::string& device, PackedFormat pf = PackedFormat::yuyv,
                             V4l2FieldMode field = V4l2FieldMode::automatic, V4l2Io io = V4l2Io::automatic) {
    V4l2Settings s;
    s.device = device;
    s.pixel_format = pf;
    s.field = field;
    s.io = io;
    return s;
}

// Sets the control named `name` (vivid's own controls have no public ids); for a menu control,
// to the item named `item`. Returns what went wrong, or "".
inline std::string set_control(int fd, const std::string& name, std::int32_t value, const std::string& item = "") {
    v4l2_queryctrl q{};
    q.id = V4L2_CTRL_FLAG_NEXT_CTRL;
    while (xioctl(fd, VIDIOC_QUERYCTRL, &q) == 0) {
        if (name == reinterpret_cast<const char*>(q.name)) {
            if (!item.empty()) {
                value = -1;
                for (std::int32_t i = q.minimum; i <= q.maximum; ++i) {
                    v4l2_querymenu m{};
                    m.id = q.id;
                    m.index = static_cast<std::uint32_t>(i);
                    if (xioctl(fd, VIDIOC_QUERYMENU, &m) == 0 && item == reinterpret_cast<const char*>(m.name)) {
                        value = i;
                    }
                }
                if (value < 0) {
                    return "control '" + name + "' has no item '" + item + "'";
                }
            }
            v4l2_control c{q.id, value};
            return xioctl(fd, VIDIOC_S_CTRL, &c) == 0 ? "" : "VIDIOC_S_CTRL " + name + ": " + std::strerror(errno);
        }
        q.id |= V4L2_CTRL_FLAG_NEXT_CTRL;
    }
    return "no control named '" + name + "'";
}

}  // namespace vset::sinks::test
