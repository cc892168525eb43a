// Test helper: a NOTIFY_SOCKET of the test's own, bound as systemd would, to read what a daemon
// says over the notify protocol (READY=1, STATUS=..., RELOADING=1, ...).
#pragma once

#include <poll.h>
#include <sys/socket.h>
#include <sys/un.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <chrono>
#include <string>
#include <vector>

namespace vset::testing {

class NotifySocket {
public:
    explicit NotifySocket(const std::string& path) : path_(path) {
        fd_ = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
        sockaddr_un a{};
        a.sun_family = AF_UNIX;
        path.copy(a.sun_path, sizeof a.sun_path - 1);
        if (bind(fd_, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) {
            ADD_FAILURE() << "cannot bind " << path;
        }
    }
    ~NotifySocket() {
        close(fd_);
        unlink(path_.c_str());
    }
    // Collects datagrams until `until` returns true or the timeout passes.
    template <class Pred>
    void read_until(std::vector<std::string>& got, double timeout_s, Pred until) {
        const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
        while (!until(got) && std::chrono::steady_clock::now() < end) {
            pollfd p{fd_, POLLIN, 0};
            if (poll(&p, 1, 50) == 1) {
                char buf[4096];
                const ssize_t n = recv(fd_, buf, sizeof buf, 0);
                if (n > 0) {
                    got.emplace_back(buf, static_cast<std::size_t>(n));
                }
            }
        }
    }

private:
    std::string path_;
    int fd_ = -1;
};

inline std::size_t index_of(const std::vector<std::string>& msgs, const std::string& prefix) {
    for (std::size_t i = 0; i < msgs.size(); ++i) {
        if (msgs[i].rfind(prefix, 0) == 0) {
            return i;
        }
    }
    return msgs.size();
}

inline std::size_t count_of(const std::vector<std::string>& msgs, const std::string& prefix) {
    std::size_t n = 0;
    for (const auto& m : msgs) {
        n += m.rfind(prefix, 0) == 0 ? 1 : 0;
    }
    return n;
}

}  // namespace vset::testing
