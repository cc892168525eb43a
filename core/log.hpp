// Logging to stderr, which systemd forwards to the journal. Under systemd (JOURNAL_STREAM set)
// each line carries a "<N>" syslog priority prefix that journald turns into the entry's
// priority; on a terminal it reads "vsetd: warning: ...". Repeats of one message are limited by
// the caller's RateLimit, so a flood of bad packets cannot flood the journal.
#pragma once

#include <atomic>
#include <cstdint>
#include <string_view>

#include "core/time.hpp"

namespace vset::log {

enum class Level : std::uint8_t { error = 3, warning = 4, notice = 5, info = 6, debug = 7 };

// The program name in terminal output (default "vset").
void set_program_name(std::string_view name);
// Lines below this level are not written (default: info).
void set_threshold(Level level);

void write(Level level, std::string_view message);
inline void error(std::string_view m) {
    write(Level::error, m);
}
inline void warning(std::string_view m) {
    write(Level::warning, m);
}
inline void notice(std::string_view m) {
    write(Level::notice, m);
}
inline void info(std::string_view m) {
    write(Level::info, m);
}

// Allows one message per interval; counts what it suppressed so the next message can say so.
// Safe to share between threads.
class RateLimit {
public:
    explicit RateLimit(Duration interval = Duration::from_seconds(5.0)) : interval_ns_(interval.ns) {}
    // True when a message may be written now; `suppressed` gets the count held back since the last one.
    bool allow(std::uint64_t& suppressed);

private:
    std::int64_t interval_ns_;
    std::atomic<std::int64_t> next_ns_{0};
    std::atomic<std::uint64_t> suppressed_{0};
};

}  // namespace vset::log
