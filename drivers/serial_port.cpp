#include "drivers/serial_port.hpp"

#include <cerrno>
#include <cstring>
#include <string>

#include <fcntl.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <unistd.h>

#include "drivers/source.hpp"

namespace vset::drivers {
namespace {

speed_t speed_for(int baud) {
    switch (baud) {
        case 9600:
            return B9600;
        case 19200:
            return B19200;
        case 38400:
            return B38400;
        case 57600:
            return B57600;
        case 115200:
            return B115200;
        case 230400:
            return B230400;
        default:
            return B0;
    }
}

[[noreturn]] void fail(const std::string& path, const char* step, int err) {
    throw DeviceError("serial device " + path + ": " + step + " failed: " + std::strerror(err));
}

}  // namespace

bool baud_supported(int baud) {
    return speed_for(baud) != B0;
}

SerialPort::SerialPort(const SerialSettings& s) : path_(s.path) {
    if (!baud_supported(s.baud)) {
        throw DeviceError("serial device " + path_ + ": unsupported baud rate " + std::to_string(s.baud));
    }
    if (s.data_bits != 7 && s.data_bits != 8) {
        throw DeviceError("serial device " + path_ + ": unsupported data bits " + std::to_string(s.data_bits));
    }
    if (s.stop_bits != 1 && s.stop_bits != 2) {
        throw DeviceError("serial device " + path_ + ": unsupported stop bits " + std::to_string(s.stop_bits));
    }
    fd_ = ::open(path_.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (fd_ < 0) {
        fail(path_, "open", errno);
    }
    try {
        if (::isatty(fd_) == 0) {
            fail(path_, "isatty", errno);
        }
        if (::ioctl(fd_, TIOCEXCL) != 0) {
            fail(path_, "TIOCEXCL (exclusive access)", errno);
        }
        termios tio{};
        if (::tcgetattr(fd_, &tio) != 0) {
            fail(path_, "tcgetattr", errno);
        }
        ::cfmakeraw(&tio);
        tio.c_cflag &= ~static_cast<tcflag_t>(CSIZE | PARENB | PARODD | CSTOPB | CRTSCTS);
        tio.c_cflag |= CREAD | CLOCAL | (s.data_bits == 7 ? CS7 : CS8);
        if (s.parity != Parity::none) {
            tio.c_cflag |= PARENB;
            if (s.parity == Parity::odd) {
                tio.c_cflag |= PARODD;
            }
        }
        if (s.stop_bits == 2) {
            tio.c_cflag |= CSTOPB;
        }
        tio.c_iflag &= ~static_cast<tcflag_t>(IXON | IXOFF | IXANY);
        // Non-blocking fd plus poll(): VMIN/VTIME only matter for a blocking read.
        tio.c_cc[VMIN] = 0;
        tio.c_cc[VTIME] = 0;
        const speed_t speed = speed_for(s.baud);
        if (::cfsetispeed(&tio, speed) != 0 || ::cfsetospeed(&tio, speed) != 0) {
            fail(path_, "cfsetspeed", errno);
        }
        if (::tcsetattr(fd_, TCSANOW, &tio) != 0) {
            fail(path_, "tcsetattr", errno);
        }
        // Whatever the device sent before we configured it is noise at the wrong settings.
        (void)::tcflush(fd_, TCIFLUSH);
    } catch (...) {
        ::close(fd_);
        fd_ = -1;
        throw;
    }
}

SerialPort::~SerialPort() {
    if (fd_ >= 0) {
        ::close(fd_);
    }
}

SerialRead SerialPort::read(std::span<std::uint8_t> buffer, std::size_t& n, int timeout_ms) {
    n = 0;
    pollfd p{fd_, POLLIN, 0};
    const int rc = ::poll(&p, 1, timeout_ms);
    if (rc < 0) {
        if (errno == EINTR) {
            return SerialRead::timeout;
        }
        last_errno_ = errno;
        return SerialRead::error;
    }
    if (rc == 0) {
        return SerialRead::timeout;
    }
    const ssize_t got = ::read(fd_, buffer.data(), buffer.size());
    if (got > 0) {
        n = static_cast<std::size_t>(got);
        return SerialRead::data;
    }
    if (got == 0) {
        last_errno_ = 0;
        return SerialRead::closed;
    }
    const int e = errno;
    if (e == EAGAIN || e == EINTR) {
        // POLLHUP without data on a tty that still reads EAGAIN: a hang-up.
        if ((p.revents & (POLLHUP | POLLERR | POLLNVAL)) != 0) {
            last_errno_ = EIO;
            return SerialRead::closed;
        }
        return SerialRead::timeout;
    }
    last_errno_ = e;
    if (e == EIO || e == ENXIO || e == ENODEV) {
        return SerialRead::closed;
    }
    return SerialRead::error;
}

bool SerialPort::write(std::span<const std::uint8_t> bytes) {
    std::size_t done = 0;
    while (done < bytes.size()) {
        const ssize_t w = ::write(fd_, bytes.data() + done, bytes.size() - done);
        if (w < 0) {
            if (errno == EINTR) {
                continue;
            }
            last_errno_ = errno;
            return false;
        }
        done += static_cast<std::size_t>(w);
    }
    return true;
}

}  // namespace vset::drivers
