#include "daemon/source_monitor.hpp"

#include <cstdio>

#include "core/log.hpp"

namespace vset::daemon {
namespace {

std::string differences(const std::map<std::string, std::uint64_t>& now,
                        const std::map<std::string, std::uint64_t>& before) {
    std::string out;
    for (const auto& [what, n] : now) {
        const auto it = before.find(what);
        const std::uint64_t d = n - (it == before.end() ? 0 : it->second);
        if (d != 0) {
            out += (out.empty() ? "" : ", ") + what + " " + std::to_string(d);
        }
    }
    return out;
}

}  // namespace

std::string health_line(const std::string& name, const drivers::SourceHealth& now, const drivers::SourceHealth& before,
                        Duration dt, MonoInstant at) {
    char rate[64];
    const double seconds = dt.seconds();
    const double r =
        seconds > 0.0 ? static_cast<double>(now.samples_accepted - before.samples_accepted) / seconds : 0.0;
    std::snprintf(rate, sizeof rate, "%.2f samples/s", r);
    std::string line = "source \"" + name + "\": " + now.state + ", " + rate;
    if (now.last_sample.ns == 0) {
        line += ", no sample yet";
    } else {
        char age[64];
        std::snprintf(age, sizeof age, ", last sample %.0f ms ago", (at - now.last_sample).ms());
        line += age;
    }
    if (const std::string rej = differences(now.rejected, before.rejected); !rej.empty()) {
        line += ", rejected: " + rej;
    }
    if (const std::string ev = differences(now.events, before.events); !ev.empty()) {
        line += ", events: " + ev;
    }
    if (now.queue_overflows != before.queue_overflows) {
        line += ", queue overflows " + std::to_string(now.queue_overflows - before.queue_overflows);
    }
    return line;
}

SourceMonitor::SourceMonitor(const std::vector<std::unique_ptr<drivers::TrackingSource>>& sources, double interval_s)
    : sources_(sources), interval_s_(interval_s) {}

SourceMonitor::~SourceMonitor() {
    stop();
}

void SourceMonitor::start() {
    if (thread_.joinable() || sources_.empty()) {
        return;
    }
    stop_ = false;
    thread_ = std::thread([this] { run(); });
}

void SourceMonitor::stop() {
    if (!thread_.joinable()) {
        return;
    }
    {
        std::lock_guard<std::mutex> lock(mutex_);
        stop_ = true;
    }
    wake_.notify_all();
    thread_.join();
}

void SourceMonitor::run() {
    std::vector<drivers::SourceHealth> last_line(sources_.size());
    std::vector<std::string> last_state(sources_.size());
    MonoInstant line_at = now_monotonic();
    for (std::size_t i = 0; i < sources_.size(); ++i) {
        last_line[i] = sources_[i]->health();
        last_state[i] = last_line[i].state;
    }
    std::unique_lock<std::mutex> lock(mutex_);
    while (!wake_.wait_for(lock, std::chrono::milliseconds(static_cast<int>(kCheckIntervalS * 1000)),
                           [this] { return stop_; })) {
        const MonoInstant now = now_monotonic();
        const bool line_due = interval_s_ > 0.0 && (now - line_at).seconds() >= interval_s_;
        for (std::size_t i = 0; i < sources_.size(); ++i) {
            const drivers::SourceHealth h = sources_[i]->health();
            if (h.state != last_state[i]) {
                const std::string m =
                    "source \"" + sources_[i]->name() + "\": " + h.state + " (was " + last_state[i] + ")";
                h.state == "running" ? log::notice(m) : log::warning(m);
                last_state[i] = h.state;
            }
            if (line_due) {
                log::info(health_line(sources_[i]->name(), h, last_line[i], now - line_at, now));
                last_line[i] = h;
            }
        }
        if (line_due) {
            line_at = now;
        }
    }
}

}  // namespace vset::daemon
