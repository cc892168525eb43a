// The daemon's status interface ([control]): a small HTTP server (cpp-httplib) on its own
// threads, bound to loopback or a Unix socket by default, serving
//   GET /status   the StatusSnapshot as JSON (docs/status.md)
//   GET /metrics  the same in the Prometheus text format
// and, with a LiveControl (daemon/live_control.hpp), the live adjustments:
//   GET  /control        every adjustable key, its value, whether it is saved
//   GET  /control/KEY    one key ("render.keyer.gain")
//   POST /control/KEY    {"value": 1.2}: validated as the config validates it (400 with the key and
//                        the allowed range, 404 for a key that is not adjustable), applied by the
//                        field loop from the next field
//   POST /save           write the changes back to the config (and scene) file (409: built in)
// with serve_reload(), a live reload (daemon/reload.hpp):
//   POST /reload         its outcome as JSON, 422 when the new config is refused
// the operator page (daemon/operator_page.html, compiled in):
//   GET  /               the page: it reads the token, if any, from its URL's #token=...
//   GET  /preview/composite.jpg, /preview/matte.jpg   the newest preview (503 before the first)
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
#include "daemon/live_control.hpp"
#include "daemon/status_snapshot.hpp"

namespace httplib {
class Server;
}

namespace vset::daemon {

struct Studio;
class LatencyMonitor;
class Reloader;

// The operator page's HTML (daemon/operator_page.html, compiled in).
std::string_view operator_page();

class ControlServer {
public:
    static constexpr double kSampleIntervalS = 0.25;  // sample counts for the rates taken this often
    static constexpr double kRateWindowS = 2.0;       // sample rates over this long

    // `studio`, `board`, `latency`, `live` and `preview` (the last three may be null) must outlive
    // the server.
    ControlServer(const ControlSettings& settings, const Studio& studio, const StatusBoard& board,
                  const LatencyMonitor* latency, LiveControl* live = nullptr, const Preview* preview = nullptr);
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
    // The live-adjustment endpoints (none without a LiveControl).
    void register_control_routes(httplib::Server& s);
    // The operator page (GET /) and its previews (none without a Preview).
    void register_page_routes(httplib::Server& s);
    void sample_rates();
    // POST /reload (none without serve_reload()).
    void register_reload_routes(httplib::Server& s);
    void sampler_loop();

    ControlSettings settings_;
    const Studio& studio_;
    const StatusBoard& board_;
    const LatencyMonitor* latency_;
    LiveControl* live_;
    const Preview* preview_;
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
