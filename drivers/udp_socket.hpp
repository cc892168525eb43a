// IPv4 UDP: a receiver with kernel receive timestamps and sender filtering, and a small sender.
//
// The receiver is owned by one I/O thread. receive() waits at most `timeout_ms`, so that thread
// can notice a stop request promptly without signals or a self-pipe.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "core/time.hpp"

namespace vset::drivers {

struct UdpReceiverOptions {
    std::string bind_address = "127.0.0.1";  // IPv4 dotted quad; "0.0.0.0" for every interface
    std::uint16_t port = 0;                  // 0: the kernel picks one (see UdpReceiver::port())
    // Only datagrams from these IPv4 addresses are delivered; empty: every sender.
    std::vector<std::string> allowed_senders;
    std::size_t buffer_size = 2048;  // larger datagrams are reported as truncated
    int receive_buffer_bytes = 0;    // SO_RCVBUF; 0 keeps the system default
    // IPv4 multicast: when set (224.0.0.0/4), the socket joins this group (IP_ADD_MEMBERSHIP with
    // an ip_mreqn) and is told to deliver only the groups it joined (IP_MULTICAST_ALL off);
    // bind_address must then be "0.0.0.0" or the group itself.
    std::string multicast_group;
    // The interface to join the group on, by name ("eth0", "lo"; if_nametoindex); empty: the one
    // the kernel routes the group to. Only with multicast_group.
    std::string interface_name;
};

enum class ReceiveStatus : std::uint8_t {
    datagram,            // `out` holds a datagram
    timeout,             // nothing arrived within the timeout (or the wait was interrupted)
    truncated,           // a datagram larger than the buffer arrived and was discarded
    sender_not_allowed,  // a datagram from a sender not in allowed_senders was discarded
    error,               // recvmsg failed; see last_error()
};

struct Datagram {
    std::span<const std::uint8_t> bytes;  // valid until the next receive()
    std::size_t wire_size = 0;            // the datagram's real size (> bytes.size() when truncated)
    MonoInstant received;                 // kernel receive timestamp, on CLOCK_MONOTONIC
    bool kernel_timestamp = false;        // false: `received` is a user-space read after recvmsg
    std::uint32_t sender_address = 0;     // IPv4, host byte order
    std::uint16_t sender_port = 0;
};

struct UdpReceiverCounters {
    std::uint64_t datagrams = 0;  // every datagram read, delivered or not
    std::uint64_t truncated = 0;
    std::uint64_t sender_not_allowed = 0;
    std::uint64_t timestamp_fallbacks = 0;  // no usable kernel timestamp: user-space time used
    // Datagrams the kernel dropped because the socket's receive buffer was full (SO_RXQ_OVFL:
    // the count as of the newest datagram read): a flood the thread could not keep up with.
    std::uint64_t kernel_drops = 0;
    std::uint64_t errors = 0;
};

class UdpReceiver {
public:
    // Creates and binds the socket; throws DeviceError naming address:port and the system error.
    explicit UdpReceiver(const UdpReceiverOptions& options);
    ~UdpReceiver();
    UdpReceiver(const UdpReceiver&) = delete;
    UdpReceiver& operator=(const UdpReceiver&) = delete;

    // Reads one datagram, waiting up to timeout_ms (0: do not wait) when none is queued.
    ReceiveStatus receive(Datagram& out, int timeout_ms);

    std::uint16_t port() const { return port_; }               // the bound port (the kernel's pick for port 0)
    const std::string& endpoint() const { return endpoint_; }  // "127.0.0.1:40000"
    const UdpReceiverCounters& counters() const { return counters_; }
    int last_error() const { return last_errno_; }  // errno of the last ReceiveStatus::error
    int fd() const { return fd_; }

private:
    int fd_ = -1;
    std::uint16_t port_ = 0;
    std::string endpoint_;
    std::vector<std::uint32_t> allowed_;  // host byte order
    std::vector<std::uint8_t> buffer_;
    alignas(8) std::uint8_t control_[128] = {};
    UdpReceiverCounters counters_;
    int last_errno_ = 0;
};

struct UdpSenderOptions {
    std::string address;  // IPv4 destination, unicast or multicast
    std::uint16_t port = 0;
    std::string local_address;  // optional: bind the sending side first, e.g. to send from 127.0.0.2
    // Connected (the default): send() uses send(); a receiver that is not listening yet shows up as
    // ECONNREFUSED on a later send. Unconnected: every send() is a sendto(), and such ICMP errors
    // are ignored, as a device sending into the network would.
    bool connect = true;
    // Multicast destinations only:
    int multicast_ttl = 1;           // IP_MULTICAST_TTL 0..255 (1: stay on the local network)
    bool multicast_loopback = true;  // IP_MULTICAST_LOOP: deliver to receivers on this host too
    std::string interface_name;      // IP_MULTICAST_IF by index (if_nametoindex); empty: routing
};

// A UDP socket, for the simulator and tests.
class UdpSender {
public:
    // `local_address` (optional) binds the sending side first, e.g. to send from 127.0.0.2.
    // Throws DeviceError naming the addresses on failure.
    UdpSender(const std::string& address, std::uint16_t port, const std::string& local_address = "");
    explicit UdpSender(const UdpSenderOptions& options);
    ~UdpSender();
    UdpSender(const UdpSender&) = delete;
    UdpSender& operator=(const UdpSender&) = delete;

    // False when the send failed (e.g. ECONNREFUSED while nobody listens); see last_error().
    // A simulator keeps sending through such failures instead of dying.
    bool send(std::span<const std::uint8_t> bytes);

    const std::string& endpoint() const { return endpoint_; }
    int last_error() const { return last_errno_; }
    std::uint64_t errors() const { return errors_; }

private:
    int fd_ = -1;
    std::string endpoint_;
    bool connected_ = true;
    std::uint32_t dest_ip_ = 0;  // host order, for sendto()
    std::uint16_t dest_port_ = 0;
    int last_errno_ = 0;
    std::uint64_t errors_ = 0;
};

// "a.b.c.d" -> host-order IPv4; false when `text` is not a dotted quad.
bool parse_ipv4(const std::string& text, std::uint32_t& out);
// 224.0.0.0/4 (host order).
constexpr bool is_ipv4_multicast(std::uint32_t host_order) {
    return (host_order & 0xF0000000u) == 0xE0000000u;
}
// The index of a network interface by name (if_nametoindex); 0 when there is none.
unsigned interface_index(const std::string& name);
std::string format_ipv4(std::uint32_t host_order);

}  // namespace vset::drivers
