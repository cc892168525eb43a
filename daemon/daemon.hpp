// The daemon's lifecycle: load and validate, open and start everything, run the field loop,
// stop cleanly, print the summary.
#pragma once

#include <string>

#include "daemon/studio.hpp"

namespace vset::daemon {

struct Options {
    std::string config_file;       // empty: the built-in simulated studio
    double duration_s = 0.0;       // > 0 overrides run.duration_s
    std::string extra_y4m_output;  // adds a program Y4M sink
    std::string field_log;         // overrides run.field_log
};

// Parses and builds (nothing opened); an empty path means the embedded default.
Studio load_config(const std::string& path);
// "1080i59.94, 1 source (freed-udp), 1 sink, ..." for --check-config.
std::string describe(const Studio& studio);
// Runs until SIGTERM/SIGINT or the duration; returns the process exit code.
int run_daemon(const Options& options);

}  // namespace vset::daemon
