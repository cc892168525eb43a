// What the V4L2 output sink (sinks/v4l2_output) and the capture input (drivers/v4l2_capture)
// share: an ioctl that survives signals, and names of pixel formats and field orders for the
// messages an engineer reads.
#pragma once

#include <sys/ioctl.h>

#include <cerrno>
#include <cstdint>
#include <string>

namespace vset::drivers {

// ioctl() retried on EINTR: a signal (SIGTERM, the watchdog) must not fail a set-up step.
inline int xioctl(int fd, unsigned long request, void* arg) {
    int r = 0;
    do {
        r = ::ioctl(fd, request, arg);
    } while (r < 0 && errno == EINTR);
    return r;
}

// A capture node's crop back to its default: one left behind by another program would scale the
// picture. Drivers without selection ignore it.
void reset_capture_crop(int fd);
// A capture node's compose target over the whole width x height buffer: drivers that compose
// (vivid, scalers) may keep a smaller one from an earlier format and leave the rest of each
// buffer unwritten. Empty when it covers the buffer (or the driver does not compose), else why not.
std::string compose_whole_buffer(int fd, std::uint32_t width, std::uint32_t height);

std::string fourcc(std::uint32_t pixelformat);     // "UYVY", "YUYV", ...
std::string v4l2_field_name(std::uint32_t field);  // "NONE", "INTERLACED_TB", ...

}  // namespace vset::drivers
