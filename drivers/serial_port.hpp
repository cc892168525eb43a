// A serial device (tty) in raw mode, for drivers of serial tracking heads.
//
// Thin and careful termios: opened O_RDWR | O_NOCTTY | O_NONBLOCK, claimed exclusively
// (TIOCEXCL: a second open by another process fails with EBUSY), raw (cfmakeraw: no echo, no line
// editing, no CR/LF translation), the configured baud, data bits, parity and stop bits, no flow
// control (neither RTS/CTS nor XON/XOFF), CLOCAL so a missing DCD line never blocks. On a
// pseudo-terminal some settings (parity, baud) are accepted but have no meaning; that is fine.
//
// Owned by one I/O thread: read() waits at most `timeout_ms` so that thread can notice a stop
// request without signals.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>

namespace vset::drivers {

enum class Parity : std::uint8_t { none, odd, even };

struct SerialSettings {
    std::string path;   // "/dev/ttyUSB0", "/dev/serial/by-id/...", a pty slave
    int baud = 38400;   // one of the standard rates 9600..230400 (see baud_supported)
    int data_bits = 8;  // 7 or 8
    Parity parity = Parity::odd;
    int stop_bits = 1;  // 1 or 2
};

// True for 9600, 19200, 38400, 57600, 115200, 230400.
bool baud_supported(int baud);

enum class SerialRead : std::uint8_t {
    data,     // `n` bytes were read
    timeout,  // nothing within the timeout (or the wait was interrupted)
    closed,   // the device went away (hang-up, EOF, EIO, ENXIO, ENODEV): close and reopen
    error,    // another read error; see last_error()
};

class SerialPort {
public:
    // Opens and configures the device; throws DeviceError naming the path, the step and strerror.
    explicit SerialPort(const SerialSettings& settings);
    ~SerialPort();
    SerialPort(const SerialPort&) = delete;
    SerialPort& operator=(const SerialPort&) = delete;

    // Reads what is available into `buffer`, waiting up to timeout_ms (0: do not wait).
    SerialRead read(std::span<std::uint8_t> buffer, std::size_t& n, int timeout_ms);
    // Writes all of `bytes` (short commands; a full output buffer counts as failure); false on
    // failure, see last_error().
    bool write(std::span<const std::uint8_t> bytes);

    const std::string& path() const { return path_; }
    int last_error() const { return last_errno_; }
    int fd() const { return fd_; }

private:
    int fd_ = -1;
    std::string path_;
    int last_errno_ = 0;
};

}  // namespace vset::drivers
