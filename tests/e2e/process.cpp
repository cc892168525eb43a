#include "process.hpp"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <thread>

extern char** environ;

namespace vset::testing {

std::string binary(const std::string& relative) {
    return std::string(VSET_BINARY_DIR) + "/" + relative;
}

std::string make_temp_dir(const std::string& tag, const std::string& parent) {
    std::string templ = parent + "/vset-" + tag + "-XXXXXX";
    if (!mkdtemp(templ.data())) {
        throw std::runtime_error("mkdtemp failed");
    }
    return templ;
}

std::string read_file(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    std::ostringstream ss;
    ss << in.rdbuf();
    return ss.str();
}

void write_file(const std::string& path, const std::string& text) {
    std::ofstream out(path, std::ios::binary);
    out << text;
}

namespace {
int free_port(int type) {
    const int fd = socket(AF_INET, type, 0);
    sockaddr_in a{};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    a.sin_port = 0;
    bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a);
    socklen_t len = sizeof a;
    getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
    close(fd);
    return ntohs(a.sin_port);
}
}  // namespace

int free_udp_port() {
    return free_port(SOCK_DGRAM);
}

int free_tcp_port() {
    return free_port(SOCK_STREAM);
}

Process::Process(std::vector<std::string> argv, std::vector<std::string> env) {
    static int counter = 0;
    const std::string dir = make_temp_dir("proc" + std::to_string(++counter));
    out_path_ = dir + "/stdout";
    err_path_ = dir + "/stderr";
    std::vector<std::string> envs;
    for (char** e = environ; *e; ++e) {
        envs.emplace_back(*e);
    }
    for (auto& e : env) {
        envs.push_back(e);
    }
    pid_ = fork();
    if (pid_ < 0) {
        throw std::runtime_error("fork failed");
    }
    if (pid_ == 0) {
        const int o = open(out_path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
        const int r = open(err_path_.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
        dup2(o, 1);
        dup2(r, 2);
        std::vector<char*> av;
        for (auto& a : argv) {
            av.push_back(a.data());
        }
        av.push_back(nullptr);
        std::vector<char*> ev;
        for (auto& e : envs) {
            ev.push_back(e.data());
        }
        ev.push_back(nullptr);
        execve(av[0], av.data(), ev.data());
        _exit(127);
    }
}

Process::~Process() {
    if (!waited_ && pid_ > 0) {
        kill(pid_, SIGKILL);
        waitpid(pid_, nullptr, 0);
    }
}

void Process::send_signal(int sig) {
    kill(pid_, sig);
}

ProcessResult Process::wait(double timeout_s) {
    ProcessResult r;
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
    int status = 0;
    for (;;) {
        const pid_t w = waitpid(pid_, &status, WNOHANG);
        if (w == pid_) {
            break;
        }
        if (std::chrono::steady_clock::now() > deadline) {
            kill(pid_, SIGKILL);
            waitpid(pid_, &status, 0);
            r.err = "[test harness: killed after timeout]\n";
            break;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    waited_ = true;
    if (WIFEXITED(status)) {
        r.exit_code = WEXITSTATUS(status);
    } else if (WIFSIGNALED(status)) {
        r.signal = WTERMSIG(status);
    }
    r.out = read_file(out_path_);
    r.err += read_file(err_path_);
    return r;
}

ProcessResult run(std::vector<std::string> argv, double timeout_s, std::vector<std::string> env) {
    Process p(std::move(argv), std::move(env));
    return p.wait(timeout_s);
}

}  // namespace vset::testing
