// The systemd notify protocol (Type=notify), through libsystemd. Without NOTIFY_SOCKET every
// call is a cheap no-op, so the daemon behaves the same on a terminal.
#pragma once

#include <string>

#include "core/time.hpp"

namespace vset::daemon {

class Notifier {
public:
    Notifier();

    void ready();                          // READY=1, once fields flow
    void status(const std::string& text);  // STATUS=...
    void stopping();                       // STOPPING=1
    // A live reload (daemon/reload.hpp): RELOADING=1 with MONOTONIC_USEC (what systemd >= 253
    // wants to match the reload to the request), then READY=1 when it is done, applied or
    // refused. Stateless, so the reloader's thread may call them.
    void reloading();
    void reloaded();
    // Sends WATCHDOG=1 when half the watchdog interval has passed since the last ping. Only the
    // field loop calls this, and only after a healthy field, so a stalled loop stops the pings.
    void watchdog(MonoInstant now);
    bool watchdog_enabled() const { return watchdog_interval_.ns > 0; }

private:
    Duration watchdog_interval_{0};  // half of WATCHDOG_USEC
    MonoInstant last_ping_{0};
    bool ready_sent_ = false;
};

}  // namespace vset::daemon
