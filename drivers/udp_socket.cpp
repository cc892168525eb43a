#include "drivers/udp_socket.hpp"

#include <arpa/inet.h>
#include <net/if.h>
#include <netinet/in.h>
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

sockaddr_in make_addr(std::uint32_t host_order, std::uint16_t port) {
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(host_order);
    a.sin_port = htons(port);
    return a;
}

// The sockets API takes sockaddr*; this is the one sanctioned cast.
const sockaddr* as_sockaddr(const sockaddr_in* a) {
    return reinterpret_cast<const sockaddr*>(a);
}
sockaddr* as_sockaddr(sockaddr_in* a) {
    return reinterpret_cast<sockaddr*>(a);
}

// A kernel stamp more than this far in the past, or later than "now" by more than the
// conversion noise, means CLOCK_REALTIME was stepped between arrival and read: it cannot be
// mapped to CLOCK_MONOTONIC, so the user-space read is used instead.
constexpr std::int64_t kMaxQueuedNs = 10'000'000'000;
constexpr std::int64_t kMaxFutureNs = 1'000'000;

}  // namespace

unsigned interface_index(const std::string& name) {
    if (name.empty() || name.size() >= IF_NAMESIZE) {
        return 0;
    }
    return ::if_nametoindex(name.c_str());
}

bool parse_ipv4(const std::string& text, std::uint32_t& out) {
    in_addr a{};
    if (inet_pton(AF_INET, text.c_str(), &a) != 1) {
        return false;
    }
    out = ntohl(a.s_addr);
    return true;
}

std::string format_ipv4(std::uint32_t host_order) {
    in_addr a{};
    a.s_addr = htonl(host_order);
    char buf[INET_ADDRSTRLEN] = {};
    inet_ntop(AF_INET, &a, buf, sizeof buf);
    return buf;
}

UdpReceiver::UdpReceiver(const UdpReceiverOptions& options)
    : endpoint_(options.bind_address + ":" + std::to_string(options.port)),
      buffer_(std::max<std::size_t>(options.buffer_size, 1)) {
    const std::string who = "udp " + endpoint_;
    std::uint32_t bind_ip = 0;
    if (!parse_ipv4(options.bind_address, bind_ip)) {
        throw DeviceError(who + ": '" + options.bind_address + "' is not an IPv4 address");
    }
    for (const auto& s : options.allowed_senders) {
        std::uint32_t ip = 0;
        if (!parse_ipv4(s, ip)) {
            throw DeviceError(who + ": allowed sender '" + s + "' is not an IPv4 address");
        }
        allowed_.push_back(ip);
    }
    std::uint32_t group = 0;
    unsigned ifindex = 0;
    const std::string& group_text = options.multicast_group;
    const std::string on = options.interface_name.empty() ? "" : " on " + options.interface_name;
    if (!group_text.empty()) {
        if (!parse_ipv4(group_text, group) || !is_ipv4_multicast(group)) {
            throw DeviceError(who + ": multicast group '" + group_text +
                              "' is not an IPv4 multicast address (224.0.0.0 to 239.255.255.255)");
        }
        if (bind_ip != 0 && bind_ip != group) {
            throw DeviceError(who + ": to receive multicast group " + group_text +
                              " bind to 0.0.0.0 or to the group itself, not " + options.bind_address);
        }
        if (!options.interface_name.empty()) {
            ifindex = interface_index(options.interface_name);
            if (ifindex == 0) {
                throw DeviceError(who + ": no network interface '" + options.interface_name + "'");
            }
        }
    } else if (!options.interface_name.empty()) {
        throw DeviceError(who + ": interface '" + options.interface_name + "' given without a multicast group");
    }
    fd_ = ::socket(AF_INET, SOCK_DGRAM | SOCK_NONBLOCK | SOCK_CLOEXEC, 0);
    if (fd_ < 0) {
        throw DeviceError(who + ": cannot create socket: " + errno_text(errno));
    }
    auto fail = [&](const std::string& what) {
        const int e = errno;
        ::close(fd_);
        fd_ = -1;
        throw DeviceError(who + ": " + what + ": " + errno_text(e));
    };
    const int one = 1;
    if (::setsockopt(fd_, SOL_SOCKET, SO_TIMESTAMPNS, &one, sizeof one) != 0) {
        fail("cannot enable SO_TIMESTAMPNS");
    }
    if (::setsockopt(fd_, SOL_SOCKET, SO_RXQ_OVFL, &one, sizeof one) != 0) {
        fail("cannot enable SO_RXQ_OVFL");
    }
    if (options.receive_buffer_bytes > 0 && ::setsockopt(fd_, SOL_SOCKET, SO_RCVBUF, &options.receive_buffer_bytes,
                                                         sizeof options.receive_buffer_bytes) != 0) {
        fail("cannot set SO_RCVBUF");
    }
    // A unicast port is exclusive: a second daemon on it must fail loudly, not share the stream.
    // A multicast group is shared: each daemon on the machine that joins it (one per camera,
    // vsetd@.service) gets every datagram, which SO_REUSEADDR allows on Linux.
    if (!group_text.empty() && ::setsockopt(fd_, SOL_SOCKET, SO_REUSEADDR, &one, sizeof one) != 0) {
        fail("cannot set SO_REUSEADDR");
    }
    const sockaddr_in addr = make_addr(bind_ip, options.port);
    if (::bind(fd_, as_sockaddr(&addr), sizeof addr) != 0) {
        fail("cannot bind");
    }
    sockaddr_in bound{};
    socklen_t len = sizeof bound;
    if (::getsockname(fd_, as_sockaddr(&bound), &len) != 0) {
        fail("getsockname failed");
    }
    port_ = ntohs(bound.sin_port);
    endpoint_ = options.bind_address + ":" + std::to_string(port_);
    if (!group_text.empty()) {
        ip_mreqn m{};
        m.imr_multiaddr.s_addr = htonl(group);
        m.imr_address.s_addr = htonl(INADDR_ANY);
        m.imr_ifindex = static_cast<int>(ifindex);
        if (::setsockopt(fd_, IPPROTO_IP, IP_ADD_MEMBERSHIP, &m, sizeof m) != 0) {
            fail("cannot join multicast group " + group_text + on);
        }
        // Only the joined group: by default Linux delivers every group any socket on the host
        // joined to every socket bound to 0.0.0.0 on the port. Best effort (Linux only).
        const int zero = 0;
        (void)::setsockopt(fd_, IPPROTO_IP, IP_MULTICAST_ALL, &zero, sizeof zero);
    }
}

UdpReceiver::~UdpReceiver() {
    if (fd_ >= 0) {
        ::close(fd_);
    }
}

ReceiveStatus UdpReceiver::receive(Datagram& out, int timeout_ms) {
    sockaddr_in from{};
    iovec iov{buffer_.data(), buffer_.size()};
    msghdr msg{};
    msg.msg_name = &from;
    msg.msg_namelen = sizeof from;
    msg.msg_iov = &iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control_;
    msg.msg_controllen = sizeof control_;

    // MSG_TRUNC makes recvmsg return the datagram's real size, so oversize ones are measurable.
    ssize_t n = ::recvmsg(fd_, &msg, MSG_DONTWAIT | MSG_TRUNC);
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK) && timeout_ms > 0) {
        pollfd p{fd_, POLLIN, 0};
        const int r = ::poll(&p, 1, timeout_ms);
        if (r <= 0) {
            return ReceiveStatus::timeout;  // r < 0 is EINTR in practice: the caller loops anyway
        }
        msg.msg_namelen = sizeof from;
        msg.msg_controllen = sizeof control_;
        msg.msg_flags = 0;
        n = ::recvmsg(fd_, &msg, MSG_DONTWAIT | MSG_TRUNC);
    }
    if (n < 0) {
        if (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) {
            return ReceiveStatus::timeout;
        }
        last_errno_ = errno;
        ++counters_.errors;
        return ReceiveStatus::error;
    }
    // Sample the clocks straight away: the realtime-monotonic offset must be taken as close to the
    // kernel stamp as possible; bracketing the realtime read halves the read-to-read error.
    const std::int64_t mono_before = clock_ns(CLOCK_MONOTONIC);
    const std::int64_t real_now = clock_ns(CLOCK_REALTIME);
    const std::int64_t mono_after = clock_ns(CLOCK_MONOTONIC);
    ++counters_.datagrams;

    out.wire_size = static_cast<std::size_t>(n);
    out.sender_address = ntohl(from.sin_addr.s_addr);
    out.sender_port = ntohs(from.sin_port);
    out.bytes = std::span<const std::uint8_t>(buffer_.data(), std::min(out.wire_size, buffer_.size()));

    out.kernel_timestamp = false;
    out.received = MonoInstant{mono_before};
    for (cmsghdr* c = CMSG_FIRSTHDR(&msg); c != nullptr; c = CMSG_NXTHDR(&msg, c)) {
        if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_RXQ_OVFL &&
            c->cmsg_len >= CMSG_LEN(sizeof(std::uint32_t))) {
            std::uint32_t drops = 0;  // cumulative for the socket, wrapping at 2^32
            std::memcpy(&drops, CMSG_DATA(c), sizeof drops);
            const auto low = static_cast<std::uint32_t>(counters_.kernel_drops);
            counters_.kernel_drops += static_cast<std::uint32_t>(drops - low);
            continue;
        }
        if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SCM_TIMESTAMPNS &&
            c->cmsg_len >= CMSG_LEN(sizeof(timespec))) {
            timespec ts{};
            std::memcpy(&ts, CMSG_DATA(c), sizeof ts);
            const std::int64_t kernel_real = static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec;
            const std::int64_t offset = real_now - (mono_before + (mono_after - mono_before) / 2);
            std::int64_t mono = kernel_real - offset;
            if (mono <= mono_before + kMaxFutureNs && mono >= mono_before - kMaxQueuedNs) {
                // Clamp the conversion noise: the packet cannot have arrived after we read it.
                out.received = MonoInstant{std::min(mono, mono_before)};
                out.kernel_timestamp = true;
            }
            continue;
        }
    }
    if (!out.kernel_timestamp) {
        ++counters_.timestamp_fallbacks;
    }

    if (!allowed_.empty() && std::find(allowed_.begin(), allowed_.end(), out.sender_address) == allowed_.end()) {
        ++counters_.sender_not_allowed;
        return ReceiveStatus::sender_not_allowed;
    }
    if ((msg.msg_flags & MSG_TRUNC) != 0 || out.wire_size > buffer_.size()) {
        ++counters_.truncated;
        return ReceiveStatus::truncated;
    }
    return ReceiveStatus::datagram;
}

UdpSender::UdpSender(const std::string& address, std::uint16_t port, const std::string& local_address)
    : UdpSender([&] {
          UdpSenderOptions o;
          o.address = address;
          o.port = port;
          o.local_address = local_address;
          return o;
      }()) {}

UdpSender::UdpSender(const UdpSenderOptions& options)
    : endpoint_(options.address + ":" + std::to_string(options.port)), connected_(options.connect) {
    const std::string& address = options.address;
    const std::string& local_address = options.local_address;
    const std::string who = "udp sender to " + endpoint_;
    std::uint32_t ip = 0;
    if (!parse_ipv4(address, ip)) {
        throw DeviceError(who + ": '" + address + "' is not an IPv4 address");
    }
    std::uint32_t local_ip = 0;
    if (!local_address.empty() && !parse_ipv4(local_address, local_ip)) {
        throw DeviceError(who + ": local address '" + local_address + "' is not an IPv4 address");
    }
    const bool multicast = is_ipv4_multicast(ip);
    unsigned ifindex = 0;
    if (multicast) {
        if (options.multicast_ttl < 0 || options.multicast_ttl > 255) {
            throw DeviceError(who + ": multicast TTL " + std::to_string(options.multicast_ttl) + " is not 0..255");
        }
        if (!options.interface_name.empty()) {
            ifindex = interface_index(options.interface_name);
            if (ifindex == 0) {
                throw DeviceError(who + ": no network interface '" + options.interface_name + "'");
            }
        }
    }
    dest_ip_ = ip;
    dest_port_ = options.port;
    fd_ = ::socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    if (fd_ < 0) {
        throw DeviceError(who + ": cannot create socket: " + errno_text(errno));
    }
    auto fail = [&](const std::string& what) {
        const int e = errno;
        ::close(fd_);
        fd_ = -1;
        throw DeviceError(who + ": " + what + ": " + errno_text(e));
    };
    if (!local_address.empty()) {
        const sockaddr_in local = make_addr(local_ip, 0);
        if (::bind(fd_, as_sockaddr(&local), sizeof local) != 0) {
            fail("cannot bind to local address " + local_address);
        }
    }
    if (multicast) {
        const int ttl = options.multicast_ttl;
        const int loop = options.multicast_loopback ? 1 : 0;
        if (::setsockopt(fd_, IPPROTO_IP, IP_MULTICAST_TTL, &ttl, sizeof ttl) != 0) {
            fail("cannot set the multicast TTL");
        }
        if (::setsockopt(fd_, IPPROTO_IP, IP_MULTICAST_LOOP, &loop, sizeof loop) != 0) {
            fail("cannot set multicast loopback");
        }
        if (ifindex != 0) {
            ip_mreqn m{};
            m.imr_ifindex = static_cast<int>(ifindex);
            if (::setsockopt(fd_, IPPROTO_IP, IP_MULTICAST_IF, &m, sizeof m) != 0) {
                fail("cannot send multicast on " + options.interface_name);
            }
        }
    }
    if (connected_) {
        const sockaddr_in dest = make_addr(ip, options.port);
        if (::connect(fd_, as_sockaddr(&dest), sizeof dest) != 0) {
            fail("cannot connect");
        }
    }
}

UdpSender::~UdpSender() {
    if (fd_ >= 0) {
        ::close(fd_);
    }
}

bool UdpSender::send(std::span<const std::uint8_t> bytes) {
    ssize_t n = 0;
    if (connected_) {
        n = ::send(fd_, bytes.data(), bytes.size(), MSG_NOSIGNAL);
    } else {
        const sockaddr_in dest = make_addr(dest_ip_, dest_port_);
        n = ::sendto(fd_, bytes.data(), bytes.size(), MSG_NOSIGNAL, as_sockaddr(&dest), sizeof dest);
    }
    if (n < 0 || static_cast<std::size_t>(n) != bytes.size()) {
        last_errno_ = n < 0 ? errno : EMSGSIZE;
        ++errors_;
        return false;
    }
    return true;
}

}  // namespace vset::drivers
