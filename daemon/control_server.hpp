// The daemon's status interface ([control]): a small HTTP server (cpp-httplib) on its own
// threads, bound to loopback or a Unix socket by default, serving
//   GET /status   the StatusSnapshot as JSON (docs/status.md)
//   GET /metrics  the same in the Prometheus text format
//   POST /reload  a live reload (daemon/reload.hpp), with serve_reload(): its outcome as JSON,
//                 422 when the new config is refused
// from the latest status the field loop published (daemon/status_snapshot.hpp) and the devices'
// own health, never touching the field loop. Exposure beyond loopback needs `token`; with a
// token every request needs "Authorization: Bearer <token>" (401 otherwise).
#pragma once

#include <atomic>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "core/time.hpp"
#include "daemon/control_settings.hpp"
#include "daemon/status_snapshot.hpp"

namespace httplib {
class Server;
}

namespace vset::daemon {

struct Studio;
class LatencyMonitor;
class Reloader;

class ControlServer {
public:
    static constexpr double kSampleIntervalS = 0.25;  // sample counts for the rates taken this often
    static constexpr double kRateWindowS = 2.0;       // sample rates over this long

    // `studio`, `board` and `latency` (may be null) must outlive the server.
    ControlServer(const ControlSettings& settings, const Studio& studio, const StatusBoard& board,
                  const LatencyMonitor* latency);
    ~ControlServer();
    ControlServer(const ControlServer&) = delete;
    ControlServer& operator=(const ControlServer&) = delete;

    // Binds and starts serving; throws std::runtime_error naming the address when it cannot
    // (port in use, no such directory, a live daemon already on the socket).
    void start();
    // Stops serving, joins the threads and removes the Unix socket; idempotent.
    void stop();
    // Before start(): serve POST /reload through `reloader` (it must outlive the server) and
    // report its status in the snapshot.
    void serve_reload(Reloader* reloader) { reloader_ = reloader; }
    // Where it listens (the real port when 0 was asked for), once started.
    const ControlAddress& address() const { return bound_; }

    // The current snapshot (what GET /status renders).
    StatusSnapshot snapshot() const;

private:
    void sample_rates();
    void sampler_loop();
    void add_reload_routes(httplib::Server& s);

    ControlSettings settings_;
    const Studio& studio_;
    const StatusBoard& board_;
    const LatencyMonitor* latency_;
    Reloader* reloader_ = nullptr;
    MonoInstant started_;
    ControlAddress bound_;
    std::unique_ptr<httplib::Server> server_;
    std::thread listener_;
    std::thread sampler_;
    // Per source: (instant, samples accepted) over the last kRateWindowS, for the rates.
    mutable std::mutex history_mutex_;
    std::vector<std::vector<std::pair<MonoInstant, std::uint64_t>>> history_;
    std::mutex wake_mutex_;
    std::condition_variable wake_;
    bool stop_ = false;
};

}  // namespace vset::daemon
