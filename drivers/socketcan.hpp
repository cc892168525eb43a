// SocketCAN: a CAN_RAW socket bound to one named interface (can0, vcan0, slcan0 made by slcand),
// with kernel receive timestamps and kernel-side filters for the CAN ids of interest.
//
// Receive stamps: SO_TIMESTAMPNS (SO_TIMESTAMP where the kernel refuses it) gives the instant
// the kernel queued the frame on CLOCK_REALTIME; it is mapped to CLOCK_MONOTONIC with the offset
// sampled right after the read, as drivers/udp_socket.hpp does. A stamp that cannot be mapped
// (the realtime clock stepped) falls back to the user-space read time, and is counted.
//
// Error frames (bus-off, controller problems, restarts, TX timeouts) are delivered when
// `error_frames` is set; a socket in a kernel without CAN (no PF_CAN) or for a missing interface
// fails to open with a DeviceError that says so.
//
// Owned by one I/O thread: read() waits at most `timeout_ms`.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "core/time.hpp"
#include "drivers/can_frame.hpp"

namespace vset::drivers {

// Passes a frame when (frame id & mask) == (id & mask); base-format data frames only unless
// `extended` (then extended data frames only).
struct CanFilter {
    std::uint32_t id = 0;
    std::uint32_t mask = CanFrame::kMaxBaseId;
    bool extended = false;
};

struct SocketCanOptions {
    std::string interface;           // "can0"
    std::vector<CanFilter> filters;  // empty: every frame
    bool error_frames = true;        // deliver bus-off / controller / restart error frames
    int receive_buffer_bytes = 0;    // SO_RCVBUF; 0 keeps the system default
};

enum class CanReadStatus : std::uint8_t {
    frame,        // `out.frame` holds a data or remote frame
    error_frame,  // `out.error_class` holds CAN_ERR_* bits, `out.frame.data` the details
    timeout,      // nothing within the timeout (or interrupted)
    closed,       // the interface went down or away (ENETDOWN, ENODEV, ENXIO): close and reopen
    error,        // another error; see last_error()
};

struct CanRead {
    CanFrame frame;
    MonoInstant received;           // kernel receive stamp on CLOCK_MONOTONIC
    bool kernel_timestamp = false;  // false: `received` is the user-space read time
    std::uint32_t error_class = 0;  // error frames: CAN_ERR_* class bits
};

class SocketCan {
public:
    // Creates, filters and binds the socket; throws DeviceError naming the interface and the step
    // ("kernel has no CAN support (PF_CAN)", "no such CAN interface", ...).
    explicit SocketCan(const SocketCanOptions& options);
    ~SocketCan();
    SocketCan(const SocketCan&) = delete;
    SocketCan& operator=(const SocketCan&) = delete;

    CanReadStatus read(CanRead& out, int timeout_ms);
    // Sends one frame without blocking; false (see last_error()) when the interface's queue is
    // full (ENOBUFS) or it is down.
    bool write(const CanFrame& frame);

    const std::string& interface() const { return interface_; }
    int fd() const { return fd_; }
    int last_error() const { return last_errno_; }
    std::uint64_t timestamp_fallbacks() const { return timestamp_fallbacks_; }

    // True when this kernel can create a CAN_RAW socket at all.
    static bool kernel_supports_can();
    // True when a network interface of that name exists (any type).
    static bool interface_exists(const std::string& name);

private:
    int fd_ = -1;
    std::string interface_;
    int last_errno_ = 0;
    std::uint64_t timestamp_fallbacks_ = 0;
    alignas(8) std::uint8_t control_[128] = {};
};

}  // namespace vset::drivers
