#include "sinks/stream_io.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <cstring>
#include <ctime>
#include <optional>

namespace vset::sinks {

namespace {

// Consumes the SIGPIPE that the failed write queued on this thread (where it is blocked), so it
// is not delivered later to a thread that has it unblocked.
void consume_pending_sigpipe() {
    sigset_t set;
    sigemptyset(&set);
    sigaddset(&set, SIGPIPE);
    const timespec zero{0, 0};
    while (sigtimedwait(&set, nullptr, &zero) == SIGPIPE) {
    }
}

bool cancelled(int cancel_fd) {
    if (cancel_fd < 0) {
        return false;
    }
    pollfd p{cancel_fd, POLLIN, 0};
    return ::poll(&p, 1, 0) > 0 && (p.revents & POLLIN);
}

// What a failed write() or writev() means, from errno: nullopt when the caller should simply try
// again (interrupted, or the output became writable again).
std::optional<IoResult> after_failed_write(int fd, int cancel_fd) {
    const int e = errno;
    if (e == EINTR) {
        return std::nullopt;
    }
    if (e == EAGAIN) {
        return wait_writable(fd, cancel_fd) ? std::nullopt : std::optional<IoResult>(IoResult{IoStatus::cancelled, 0});
    }
    if (e == EPIPE) {
        consume_pending_sigpipe();
        return IoResult{IoStatus::reader_gone, EPIPE};
    }
    return IoResult{IoStatus::error, e};
}

}  // namespace

bool wait_writable(int fd, int cancel_fd) {
    std::array<pollfd, 2> p{{{fd, POLLOUT, 0}, {cancel_fd, POLLIN, 0}}};
    const nfds_t n = cancel_fd >= 0 ? 2 : 1;
    for (;;) {
        const int r = ::poll(p.data(), n, -1);
        if (r < 0 && errno == EINTR) {
            continue;
        }
        if (n == 2 && (p[1].revents & POLLIN)) {
            return false;
        }
        return true;  // writable, or an error/hang-up that the next write() reports
    }
}

IoResult write_all(int fd, std::span<const iovec> parts, int cancel_fd) {
    constexpr std::size_t kMaxParts = 8;
    if (parts.size() > kMaxParts) {
        return {IoStatus::error, EINVAL};
    }
    std::array<iovec, kMaxParts> iov{};
    std::size_t count = 0;
    for (const iovec& v : parts) {
        if (v.iov_len > 0) {
            iov[count++] = v;
        }
    }
    std::size_t first = 0;
    while (first < count) {
        if (cancelled(cancel_fd)) {
            return {IoStatus::cancelled, 0};
        }
        const ssize_t w = ::writev(fd, &iov[first], static_cast<int>(count - first));
        if (w < 0) {
            if (const auto r = after_failed_write(fd, cancel_fd)) {
                return *r;
            }
            continue;
        }
        auto left = static_cast<std::size_t>(w);
        while (first < count && left >= iov[first].iov_len) {
            left -= iov[first].iov_len;
            ++first;
        }
        if (first < count) {
            iov[first].iov_base = static_cast<char*>(iov[first].iov_base) + left;
            iov[first].iov_len -= left;
        }
    }
    return {};
}

IoResult write_once(int fd, const void* data, std::size_t size, int cancel_fd) {
    for (;;) {
        const ssize_t w = ::write(fd, data, size);
        if (w >= 0) {
            return static_cast<std::size_t>(w) == size ? IoResult{} : IoResult{IoStatus::error, EIO};
        }
        if (const auto r = after_failed_write(fd, cancel_fd)) {
            return *r;
        }
    }
}

PathStream::~PathStream() {
    close();
}

void PathStream::set_state(std::string s) {
    const std::lock_guard lock(state_mutex_);
    state_ = std::move(s);
}

std::string PathStream::state() const {
    const std::lock_guard lock(state_mutex_);
    return state_;
}

void PathStream::open(const std::string& path, std::string header, int cancel_fd, std::string who) {
    close();
    path_ = path;
    header_ = std::move(header);
    who_ = std::move(who);
    cancel_fd_ = cancel_fd;
    if (path == "-") {
        kind_ = Kind::standard_output;
        struct stat st {};
        if (::fstat(STDOUT_FILENO, &st) != 0) {
            throw SinkError("cannot write to stdout: " + std::string(std::strerror(errno)));
        }
        // A private open file description of the pipe, so O_NONBLOCK (needed to give up on a
        // stalled reader at close) does not leak into the shell that shares our stdout.
        fd_ = S_ISFIFO(st.st_mode) ? ::open("/proc/self/fd/1", O_WRONLY | O_NONBLOCK | O_CLOEXEC) : -1;
        own_fd_ = fd_ >= 0;
        if (fd_ < 0) {
            fd_ = STDOUT_FILENO;
        }
        header_due_ = true;
        set_state("writing to stdout");
        return;
    }
    struct stat st {};
    if (::stat(path.c_str(), &st) == 0 && S_ISFIFO(st.st_mode)) {
        kind_ = Kind::fifo;
        if (!try_connect_fifo(true)) {
            log::notice(who_ + ": no reader on FIFO " + path_ +
                        "; frames are discarded until a reader opens it (checked every frame)");
        }
        return;
    }
    kind_ = Kind::file;
    fd_ = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    if (fd_ < 0) {
        throw SinkError("cannot open " + path + " for writing: " + std::strerror(errno));
    }
    own_fd_ = true;
    header_due_ = true;
    set_state("writing " + path_);
}

bool PathStream::try_connect_fifo(bool from_open) {
    const int fd = ::open(path_.c_str(), O_WRONLY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) {
        if (errno == ENXIO) {
            set_state("no reader on FIFO " + path_);
            return false;
        }
        const std::string why = std::strerror(errno);
        if (from_open) {
            // A FIFO we may not write (EACCES, ...) is a configuration error, not a missing reader.
            throw SinkError("cannot open FIFO " + path_ + ": " + why);
        }
        set_state("cannot open FIFO " + path_ + ": " + why);
        return false;
    }
    fd_ = fd;
    own_fd_ = true;
    header_due_ = true;
    set_state("writing to FIFO " + path_);
    return true;
}

void PathStream::begin() {
    if (fd_ >= 0 && header_due_ && !header_.empty()) {
        const iovec h{header_.data(), header_.size()};
        const IoResult r = write_all(fd_, std::span(&h, 1), cancel_fd_);
        if (r.status == IoStatus::ok) {
            header_due_ = false;
        } else {
            finish(r);
        }
    }
}

WriteOutcome PathStream::write(std::span<const iovec> frame) {
    if (fd_ < 0) {
        if (kind_ != Kind::fifo || !try_connect_fifo(false)) {
            return WriteOutcome::discarded;
        }
    }
    if (header_due_ && !header_.empty()) {
        const iovec h{header_.data(), header_.size()};
        const IoResult r = write_all(fd_, std::span(&h, 1), cancel_fd_);
        if (r.status != IoStatus::ok) {
            return finish(r);
        }
        header_due_ = false;
    }
    return finish(write_all(fd_, frame, cancel_fd_));
}

WriteOutcome PathStream::finish(IoResult r) {
    switch (r.status) {
        case IoStatus::ok:
            return WriteOutcome::written;
        case IoStatus::cancelled:
            return WriteOutcome::cancelled;
        case IoStatus::reader_gone: {
            if (own_fd_) {
                ::close(fd_);
            }
            fd_ = -1;
            own_fd_ = false;
            const std::string what = kind_ == Kind::fifo ? "FIFO " + path_ : (kind_ == Kind::file ? path_ : "stdout");
            if (kind_ == Kind::fifo) {
                set_state("reader of FIFO " + path_ + " went away; waiting for a new one");
            } else {
                set_state("reader of " + what + " went away");
            }
            std::uint64_t suppressed = 0;
            if (log_.allow(suppressed)) {
                log::warning(who_ + ": the reader of " + what + " went away (broken pipe)" +
                             (kind_ == Kind::fifo ? "; waiting for a new reader" : "; frames are discarded") +
                             (suppressed ? " (" + std::to_string(suppressed) + " similar messages suppressed)" : ""));
            }
            return WriteOutcome::reader_lost;
        }
        case IoStatus::error:
            break;
    }
    const std::string why = std::strerror(r.error);
    set_state("write error on " + (kind_ == Kind::standard_output ? std::string("stdout") : path_) + ": " + why);
    std::uint64_t suppressed = 0;
    if (log_.allow(suppressed)) {
        log::error(who_ + ": cannot write " + (kind_ == Kind::standard_output ? std::string("stdout") : path_) + ": " +
                   why + (suppressed ? " (" + std::to_string(suppressed) + " similar messages suppressed)" : ""));
    }
    return WriteOutcome::failed;
}

void PathStream::close() {
    if (fd_ >= 0 && own_fd_) {
        ::close(fd_);
    }
    fd_ = -1;
    own_fd_ = false;
    set_state("closed");
}

}  // namespace vset::sinks
