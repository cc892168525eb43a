#include "daemon/notify.hpp"

#include <systemd/sd-daemon.h>

#include <ctime>
#include <string>

namespace vset::daemon {

Notifier::Notifier() {
    std::uint64_t usec = 0;
    // 0 = do not unset the environment: a child or a test may want to read it too.
    if (sd_watchdog_enabled(0, &usec) > 0 && usec > 0) {
        watchdog_interval_ = Duration{static_cast<std::int64_t>(usec) * 1000 / 2};
    }
}

void Notifier::ready() {
    if (!ready_sent_) {
        sd_notify(0, "READY=1");
        ready_sent_ = true;
    }
}

void Notifier::status(const std::string& text) {
    sd_notify(0, ("STATUS=" + text).c_str());
}

void Notifier::stopping() {
    sd_notify(0, "STOPPING=1");
}

void Notifier::reloading() {
    timespec ts{};
    clock_gettime(CLOCK_MONOTONIC, &ts);
    const long long usec = static_cast<long long>(ts.tv_sec) * 1'000'000 + ts.tv_nsec / 1000;
    sd_notify(0, ("RELOADING=1\nMONOTONIC_USEC=" + std::to_string(usec)).c_str());
}

void Notifier::reloaded() {
    sd_notify(0, "READY=1");
}

void Notifier::watchdog(MonoInstant now) {
    if (watchdog_interval_.ns > 0 && now - last_ping_ >= watchdog_interval_) {
        sd_notify(0, "WATCHDOG=1");
        last_ping_ = now;
    }
}

}  // namespace vset::daemon
