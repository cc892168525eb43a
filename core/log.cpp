#include "core/log.hpp"

#include <unistd.h>

#include <cstdlib>
#include <mutex>
#include <string>

namespace vset::log {

namespace {

std::mutex g_mutex;
std::string g_program = "vset";
std::atomic<int> g_threshold{static_cast<int>(Level::info)};

bool journal_attached() {
    static const bool attached = std::getenv("JOURNAL_STREAM") != nullptr;
    return attached;
}

const char* level_word(Level l) {
    switch (l) {
        case Level::error:
            return "error: ";
        case Level::warning:
            return "warning: ";
        case Level::notice:
            return "";
        case Level::info:
            return "";
        case Level::debug:
            return "debug: ";
    }
    return "";
}

}  // namespace

void set_program_name(std::string_view name) {
    const std::lock_guard lock(g_mutex);
    g_program = std::string(name);
}

void set_threshold(Level level) {
    g_threshold = static_cast<int>(level);
}

void write(Level level, std::string_view message) {
    if (static_cast<int>(level) > g_threshold.load()) {
        return;
    }
    std::string line;
    line.reserve(message.size() + 32);
    if (journal_attached()) {
        line += '<';
        line += static_cast<char>('0' + static_cast<int>(level));
        line += '>';
    } else {
        const std::lock_guard lock(g_mutex);
        line += g_program;
        line += ": ";
        line += level_word(level);
    }
    line += message;
    line += '\n';
    // One write() per line keeps lines from several threads whole.
    const ssize_t ignored = ::write(STDERR_FILENO, line.data(), line.size());
    static_cast<void>(ignored);
}

bool RateLimit::allow(std::uint64_t& suppressed) {
    const std::int64_t now = now_monotonic().ns;
    std::int64_t next = next_ns_.load();
    if (now >= next && next_ns_.compare_exchange_strong(next, now + interval_ns_)) {
        suppressed = suppressed_.exchange(0);
        return true;
    }
    suppressed_.fetch_add(1);
    return false;
}

}  // namespace vset::log
