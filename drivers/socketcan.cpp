#include "drivers/socketcan.hpp"

#include <linux/can.h>
#include <linux/can/error.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <ctime>
#include <system_error>

#include "drivers/source.hpp"

namespace vset::drivers {
namespace {

std::string errno_text(int e) {
    return std::error_code(e, std::system_category()).message();
}

std::int64_t clock_ns(clockid_t id) {
    timespec ts{};
    clock_gettime(id, &ts);
    return static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
}

// As in udp_socket.cpp: stamps further from the read than this cannot be trusted to map.
constexpr std::int64_t kMaxQueuedNs = 10'000'000'000;
constexpr std::int64_t kMaxFutureNs = 1'000'000;

bool is_gone(int e) {
    return e == ENETDOWN || e == ENODEV || e == ENXIO || e == EBADF;
}

}  // namespace

bool SocketCan::kernel_supports_can() {
    const int fd = ::socket(PF_CAN, SOCK_RAW | SOCK_CLOEXEC, CAN_RAW);
    if (fd < 0) {
        return false;
    }
    ::close(fd);
    return true;
}

bool SocketCan::interface_exists(const std::string& name) {
    return !name.empty() && name.size() < IFNAMSIZ && ::if_nametoindex(name.c_str()) != 0;
}

SocketCan::SocketCan(const SocketCanOptions& options) : interface_(options.interface) {
    const std::string who = "CAN interface " + interface_;
    if (interface_.empty() || interface_.size() >= IFNAMSIZ) {
        throw DeviceError(who + ": expected an interface name of 1.." + std::to_string(IFNAMSIZ - 1) + " characters");
    }
    fd_ = ::socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
    if (fd_ < 0) {
        const int e = errno;
        if (e == EAFNOSUPPORT || e == EPROTONOSUPPORT) {
            throw DeviceError(who + ": this kernel has no CAN support (PF_CAN socket: " + errno_text(e) +
                              "); load the can and can_raw modules");
        }
        throw DeviceError(who + ": cannot create a CAN_RAW socket: " + errno_text(e));
    }
    auto fail = [&](const std::string& what, int e) {
        ::close(fd_);
        fd_ = -1;
        throw DeviceError(who + ": " + what + ": " + errno_text(e));
    };
    const unsigned index = ::if_nametoindex(interface_.c_str());
    if (index == 0) {
        fail("no such CAN interface", errno);
    }
    if (!options.filters.empty()) {
        std::vector<can_filter> f;
        f.reserve(options.filters.size());
        for (const CanFilter& c : options.filters) {
            can_filter k{};
            if (c.extended) {
                k.can_id = (c.id & CAN_EFF_MASK) | CAN_EFF_FLAG;
                k.can_mask = (c.mask & CAN_EFF_MASK) | CAN_EFF_FLAG;
            } else {
                k.can_id = c.id & CAN_SFF_MASK;
                // EFF in the mask: an extended frame with the same low bits does not pass.
                k.can_mask = (c.mask & CAN_SFF_MASK) | CAN_EFF_FLAG;
            }
            f.push_back(k);
        }
        if (::setsockopt(fd_, SOL_CAN_RAW, CAN_RAW_FILTER, f.data(),
                         static_cast<socklen_t>(f.size() * sizeof(can_filter))) != 0) {
            fail("cannot set CAN_RAW_FILTER", errno);
        }
    }
    if (options.error_frames) {
        const can_err_mask_t mask =
            CAN_ERR_TX_TIMEOUT | CAN_ERR_CRTL | CAN_ERR_BUSOFF | CAN_ERR_RESTARTED | CAN_ERR_PROT | CAN_ERR_ACK;
        if (::setsockopt(fd_, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &mask, sizeof mask) != 0) {
            fail("cannot set CAN_RAW_ERR_FILTER", errno);
        }
    }
    const int one = 1;
    if (::setsockopt(fd_, SOL_SOCKET, SO_TIMESTAMPNS, &one, sizeof one) != 0 &&
        ::setsockopt(fd_, SOL_SOCKET, SO_TIMESTAMP, &one, sizeof one) != 0) {
        fail("cannot enable SO_TIMESTAMPNS or SO_TIMESTAMP", errno);
    }
    if (options.receive_buffer_bytes > 0 && ::setsockopt(fd_, SOL_SOCKET, SO_RCVBUF, &options.receive_buffer_bytes,
                                                         sizeof options.receive_buffer_bytes) != 0) {
        fail("cannot set SO_RCVBUF", errno);
    }
    sockaddr_can addr{};
    addr.can_family = AF_CAN;
    addr.can_ifindex = static_cast<int>(index);
    if (::bind(fd_, reinterpret_cast<const sockaddr*>(&addr), sizeof addr) != 0) {
        fail("cannot bind", errno);
    }
}

SocketCan::~SocketCan() {
    if (fd_ >= 0) {
        ::close(fd_);
    }
}

CanReadStatus SocketCan::read(CanRead& out, int timeout_ms) {
    can_frame raw{};
    iovec iov{&raw, sizeof raw};
    msghdr msg{};
    msg.msg_iov = &iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control_;
    msg.msg_controllen = sizeof control_;
    ssize_t n = ::recvmsg(fd_, &msg, MSG_DONTWAIT);
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK) && timeout_ms > 0) {
        pollfd p{fd_, POLLIN, 0};
        const int r = ::poll(&p, 1, timeout_ms);
        if (r <= 0) {
            return CanReadStatus::timeout;
        }
        msg.msg_controllen = sizeof control_;
        msg.msg_flags = 0;
        n = ::recvmsg(fd_, &msg, MSG_DONTWAIT);
    }
    if (n < 0) {
        if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) {
            return CanReadStatus::timeout;
        }
        last_errno_ = errno;
        return is_gone(errno) ? CanReadStatus::closed : CanReadStatus::error;
    }
    const std::int64_t mono_before = clock_ns(CLOCK_MONOTONIC);
    const std::int64_t real_now = clock_ns(CLOCK_REALTIME);
    const std::int64_t mono_after = clock_ns(CLOCK_MONOTONIC);
    if (n != static_cast<ssize_t>(sizeof raw)) {
        last_errno_ = EPROTO;  // not a classic CAN frame (CAN FD is not enabled on this socket)
        return CanReadStatus::error;
    }

    out.kernel_timestamp = false;
    out.received = MonoInstant{mono_before};
    for (cmsghdr* c = CMSG_FIRSTHDR(&msg); c != nullptr; c = CMSG_NXTHDR(&msg, c)) {
        if (c->cmsg_level != SOL_SOCKET) {
            continue;
        }
        std::int64_t kernel_real = 0;
        if (c->cmsg_type == SCM_TIMESTAMPNS && c->cmsg_len >= CMSG_LEN(sizeof(timespec))) {
            timespec ts{};
            std::memcpy(&ts, CMSG_DATA(c), sizeof ts);
            kernel_real = static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
        } else if (c->cmsg_type == SCM_TIMESTAMP && c->cmsg_len >= CMSG_LEN(sizeof(timeval))) {
            timeval tv{};
            std::memcpy(&tv, CMSG_DATA(c), sizeof tv);
            kernel_real = static_cast<std::int64_t>(tv.tv_sec) * 1'000'000'000 + tv.tv_usec * 1000;
        } else {
            continue;
        }
        const std::int64_t offset = real_now - (mono_before + (mono_after - mono_before) / 2);
        const std::int64_t mono = kernel_real - offset;
        if (mono <= mono_before + kMaxFutureNs && mono >= mono_before - kMaxQueuedNs) {
            out.received = MonoInstant{std::min(mono, mono_before)};
            out.kernel_timestamp = true;
        }
        break;
    }
    if (!out.kernel_timestamp) {
        ++timestamp_fallbacks_;
    }

    CanFrame f;
    f.extended = (raw.can_id & CAN_EFF_FLAG) != 0;
    f.remote = (raw.can_id & CAN_RTR_FLAG) != 0;
    f.id = raw.can_id & (f.extended ? CAN_EFF_MASK : CAN_SFF_MASK);
    f.length = std::min<std::uint8_t>(raw.len, CanFrame::kMaxLength);
    std::memcpy(f.data.data(), raw.data, CanFrame::kMaxLength);
    if (f.remote) {
        f.data.fill(0);
    } else {
        for (std::size_t i = f.length; i < CanFrame::kMaxLength; ++i) {
            f.data[i] = 0;
        }
    }
    if ((raw.can_id & CAN_ERR_FLAG) != 0) {
        out.error_class = raw.can_id & CAN_ERR_MASK;
        std::memcpy(f.data.data(), raw.data, CanFrame::kMaxLength);
        f.length = CanFrame::kMaxLength;
        f.id = 0;
        f.extended = false;
        f.remote = false;
        out.frame = f;
        return CanReadStatus::error_frame;
    }
    out.error_class = 0;
    out.frame = f;
    return CanReadStatus::frame;
}

bool SocketCan::write(const CanFrame& f) {
    can_frame raw{};
    raw.can_id = f.id & (f.extended ? CAN_EFF_MASK : CAN_SFF_MASK);
    if (f.extended) {
        raw.can_id |= CAN_EFF_FLAG;
    }
    if (f.remote) {
        raw.can_id |= CAN_RTR_FLAG;
    }
    raw.len = std::min<std::uint8_t>(f.length, CanFrame::kMaxLength);
    if (!f.remote) {
        std::memcpy(raw.data, f.data.data(), raw.len);
    }
    const ssize_t n = ::send(fd_, &raw, sizeof raw, MSG_DONTWAIT | MSG_NOSIGNAL);
    if (n != static_cast<ssize_t>(sizeof raw)) {
        last_errno_ = n < 0 ? errno : EMSGSIZE;
        return false;
    }
    return true;
}

}  // namespace vset::drivers
