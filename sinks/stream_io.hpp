// Byte-stream output for the file sinks (y4m, raw): a regular file, a FIFO, or stdout.
//
// FIFO policy: open() never waits for a reader. The FIFO is opened O_WRONLY|O_NONBLOCK; while no
// process has it open for reading (ENXIO) frames are discarded and counted, and the writer thread
// retries the (non-blocking) open with every frame, so a reader such as `ffplay` can attach at any
// time and gets a fresh stream header first. A reader that goes away (EPIPE) is counted as
// reader_lost and the sink goes back to waiting for the next one. SIGPIPE never kills the daemon:
// the writer thread blocks it and EPIPE is handled here.
#pragma once

#include <sys/uio.h>

#include <cstddef>
#include <cstdint>
#include <mutex>
#include <span>
#include <string>

#include "core/log.hpp"
#include "sinks/frame_sink.hpp"

namespace vset::sinks {

enum class IoStatus : std::uint8_t { ok, reader_gone, cancelled, error };
struct IoResult {
    IoStatus status = IoStatus::ok;
    int error = 0;  // errno for IoStatus::error
};

// Writes every byte of `parts` (writev, resuming after partial writes and EINTR). When the fd
// would block it waits in poll() for room, and returns `cancelled` as soon as `cancel_fd` is
// readable. EPIPE is reader_gone; a SIGPIPE queued for it on this thread is consumed.
IoResult write_all(int fd, std::span<const iovec> parts, int cancel_fd);
// Exactly one write() of the whole buffer (V4L2 takes one frame per call), waiting like write_all.
// A short write is an error (EIO).
IoResult write_once(int fd, const void* data, std::size_t size, int cancel_fd);
// Waits in poll() until `fd` can take more (or reports an error the next call will see); false
// as soon as `cancel_fd` is readable.
bool wait_writable(int fd, int cancel_fd);

class PathStream {
public:
    PathStream() = default;
    ~PathStream();
    PathStream(const PathStream&) = delete;
    PathStream& operator=(const PathStream&) = delete;

    // "-" is stdout. `header` is sent whenever a reader connects (once for a file or stdout, again
    // for every new FIFO reader). Throws SinkError naming the path. `who` prefixes log lines.
    void open(const std::string& path, std::string header, int cancel_fd, std::string who);
    // Writer thread, before the first frame: sends the header where a reader is already there.
    void begin();
    WriteOutcome write(std::span<const iovec> frame);
    void close();
    std::string state() const;

private:
    enum class Kind : std::uint8_t { file, fifo, standard_output };
    bool try_connect_fifo(bool from_open);
    WriteOutcome finish(IoResult r);
    void set_state(std::string s);

    Kind kind_ = Kind::file;
    std::string path_;
    std::string header_;
    std::string who_;
    int fd_ = -1;
    bool own_fd_ = false;
    bool header_due_ = false;
    int cancel_fd_ = -1;
    mutable std::mutex state_mutex_;
    std::string state_;
    log::RateLimit log_{Duration::from_seconds(1.0)};
};

}  // namespace vset::sinks
