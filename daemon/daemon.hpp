// The daemon's lifecycle: load and validate, open and start everything, run the field loop,
// stop cleanly, print the summary.
#pragma once

#include <string>

#include "daemon/studio.hpp"

namespace vset::daemon {

// Exit codes (sysexits.h): the unit's RestartPreventExitStatus keeps systemd from looping on a
// config error.
inline constexpr int kExitUsage = 64;   // EX_USAGE: a bad command line
inline constexpr int kExitDevice = 69;  // EX_UNAVAILABLE: a device could not be opened or delivered nothing
inline constexpr int kExitConfig = 78;  // EX_CONFIG

struct Options {
    std::string config_file;       // empty: the built-in simulated studio
    double duration_s = 0.0;       // > 0 overrides run.duration_s
    std::string extra_y4m_output;  // adds a program Y4M sink
    std::string field_log;         // overrides run.field_log
    // Instead of running: average this many fields of the configured input (the empty screen)
    // into a clean plate file (render/clean_plate_file.hpp) and exit.
    std::string capture_clean_plate;
    int plate_fields = 32;
};

// Parses and builds (nothing opened); an empty path means the embedded default.
Studio load_config(const std::string& path, const LoadOptions& options = {});
// "1080i59.94, 1 source (freed-udp), 1 sink, ..." for --check-config.
std::string describe(const Studio& studio);
// Runs until SIGTERM/SIGINT or the duration; returns the process exit code.
int run_daemon(const Options& options);
// --capture-clean-plate: starts only the configured video input, averages options.plate_fields
// of its fields into options.capture_clean_plate, reports what it made and returns the exit code
// (kExitDevice when the input delivers nothing for 2 s).
int capture_clean_plate(const Options& options);

}  // namespace vset::daemon
