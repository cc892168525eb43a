// Test helpers: run the built programs as real processes, find free ports, make temp dirs.
#pragma once

#include <string>
#include <vector>

namespace vset::testing {

std::string binary(const std::string& relative);  // VSET_BINARY_DIR + "/" + relative
std::string make_temp_dir(const std::string& tag, const std::string& parent = "/tmp");
std::string read_file(const std::string& path);
void write_file(const std::string& path, const std::string& text);
// A UDP port on 127.0.0.1 that was free a moment ago.
int free_udp_port();
// A TCP port on 127.0.0.1 that was free a moment ago.
int free_tcp_port();

struct ProcessResult {
    int exit_code = -1;  // -1: killed by a signal (see signal)
    int signal = 0;
    std::string out;
    std::string err;
};

class Process {
public:
    // Starts argv[0] with argv; `env` entries ("K=V") are added to the current environment.
    Process(std::vector<std::string> argv, std::vector<std::string> env = {});
    ~Process();
    Process(const Process&) = delete;
    Process& operator=(const Process&) = delete;
    int pid() const { return pid_; }
    void send_signal(int sig);
    // Waits up to timeout_s (then kills with SIGKILL and reports it) and collects output.
    ProcessResult wait(double timeout_s);

private:
    int pid_ = -1;
    std::string out_path_;
    std::string err_path_;
    bool waited_ = false;
};

// Runs to completion (with a timeout) and returns what it printed.
ProcessResult run(std::vector<std::string> argv, double timeout_s = 60.0, std::vector<std::string> env = {});

}  // namespace vset::testing
