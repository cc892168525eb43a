#include "daemon/control_server.hpp"

#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <stdexcept>

#include <httplib.h>
#include <nlohmann/json.hpp>

#include "core/log.hpp"
#include "daemon/latency_monitor.hpp"
#include "daemon/reload.hpp"
#include "daemon/studio.hpp"

namespace vset::daemon {

// ---------------------------------------------------------------------------------------------
// The server

namespace {

// VmRSS and VmHWM (kB) from /proc/self/status: the memory figure /status reports, so a soak or
// a resilience test can watch it without reading /proc itself.
void read_memory(long& rss_kb, long& peak_kb) {
    std::ifstream in("/proc/self/status");
    std::string line;
    while (std::getline(in, line)) {
        if (line.rfind("VmRSS:", 0) == 0) {
            rss_kb = std::strtol(line.c_str() + 6, nullptr, 10);
        } else if (line.rfind("VmHWM:", 0) == 0) {
            peak_kb = std::strtol(line.c_str() + 6, nullptr, 10);
        }
    }
}

// A path that exists: a stale socket of a daemon that died is removed; a live daemon, or
// anything that is not a socket, is an error.
void clear_stale_socket(const std::string& path) {
    struct stat st {};
    if (lstat(path.c_str(), &st) != 0) {
        return;
    }
    if (!S_ISSOCK(st.st_mode)) {
        throw std::runtime_error("control: " + path + " exists and is not a socket");
    }
    const int fd = socket(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0);
    sockaddr_un a{};
    a.sun_family = AF_UNIX;
    path.copy(a.sun_path, sizeof a.sun_path - 1);
    const bool live = connect(fd, reinterpret_cast<const sockaddr*>(&a), sizeof a) == 0;
    close(fd);
    if (live) {
        throw std::runtime_error("control: another daemon is already listening on unix:" + path);
    }
    unlink(path.c_str());
}

// The answer of the JSON endpoints (/control, /save, /reload).
void reply_json(httplib::Response& res, int status, const nlohmann::ordered_json& body) {
    res.status = status;
    res.set_content(body.dump(2) + "\n", "application/json");
}

}  // namespace

ControlServer::ControlServer(const ControlSettings& settings, const Studio& studio, const StatusBoard& board,
                             const LatencyMonitor* latency, LiveControl* live, const Preview* preview)
    : settings_(settings),
      studio_(studio),
      board_(board),
      latency_(latency),
      live_(live),
      preview_(preview),
      started_(now_monotonic()) {
    history_.resize(studio_.sources.size());
}

ControlServer::~ControlServer() {
    stop();
}

void ControlServer::start() {
    if (server_) {
        return;
    }
    sample_rates();
    server_ = std::make_unique<httplib::Server>();
    httplib::Server& s = *server_;
    // Four workers: an operator page (it keeps two keep-alive connections busy: the status and
    // the previews), a Prometheus scrape and vsetctl at once; more clients wait their turn.
    s.new_task_queue = [] { return new httplib::ThreadPool(4); };
    s.set_keep_alive_max_count(16);
    s.set_keep_alive_timeout(2);  // an idle client holds a worker no longer than this
    s.set_read_timeout(5, 0);
    s.set_write_timeout(5, 0);
    s.set_payload_max_length(64 * 1024);
    if (!settings_.token.empty()) {
        s.set_pre_routing_handler([this](const httplib::Request& req, httplib::Response& res) {
            // The page itself holds no data: a browser gets it without a header and sends the
            // token (from the URL's #token=...) with each of its requests.
            if ((req.method == "GET" && req.path == "/") ||
                authorized(req.get_header_value("Authorization"), settings_.token)) {
                return httplib::Server::HandlerResponse::Unhandled;
            }
            res.status = 401;
            res.set_header("WWW-Authenticate", "Bearer realm=\"vsetd\"");
            res.set_content("{\"error\":\"a valid bearer token is required\"}\n", "application/json");
            return httplib::Server::HandlerResponse::Handled;
        });
    }
    s.Get("/status", [this](const httplib::Request&, httplib::Response& res) {
        res.set_content(status_json(snapshot()).dump(2) + "\n", "application/json");
    });
    s.Get("/metrics", [this](const httplib::Request&, httplib::Response& res) {
        res.set_content(prometheus_text(snapshot()), "text/plain; version=0.0.4; charset=utf-8");
    });
    register_control_routes(s);
    register_reload_routes(s);
    register_page_routes(s);
    s.set_error_handler([](const httplib::Request&, httplib::Response& res) {
        if (res.body.empty()) {
            res.set_content(
                "{\"error\":\"" + std::to_string(res.status) + "\",\"endpoints\":[\"/status\",\"/metrics\"]}\n",
                "application/json");
        }
    });

    bound_ = settings_.listen;
    bool ok = false;
    // SO_REUSEADDR only: httplib's default adds SO_REUSEPORT, which would let a second daemon
    // bind the same port and take half the requests.
    const auto reuse_addr = [](socket_t sock) {
        const int yes = 1;
        setsockopt(sock, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof yes);
    };
    s.set_socket_options(reuse_addr);
    if (bound_.unix_socket) {
        clear_stale_socket(bound_.path);
        s.set_address_family(AF_UNIX);
        // The mode is set on the socket before bind (Linux gives the file the socket inode's
        // mode), so the file never exists with wider permissions; chmod below makes it exact.
        s.set_socket_options([](socket_t sock) { fchmod(sock, 0660); });
        ok = s.bind_to_port(bound_.path, 80);
        if (ok && chmod(bound_.path.c_str(), 0660) != 0) {
            const std::string why = std::strerror(errno);
            throw std::runtime_error("control: cannot set the permissions of " + bound_.path + ": " + why);
        }
    } else if (bound_.port == 0) {
        const int port = s.bind_to_any_port(bound_.host);
        ok = port > 0;
        bound_.port = port;
    } else {
        ok = s.bind_to_port(bound_.host, bound_.port);
    }
    if (!ok) {
        const std::string why = std::strerror(errno);
        server_.reset();
        throw std::runtime_error("control: cannot listen on " + settings_.listen.text() + ": " + why);
    }
    listener_ = std::thread([this] { server_->listen_after_bind(); });
    // stop() before the listener runs would be lost: wait until it accepts.
    while (!server_->is_running()) {
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
    stop_ = false;
    sampler_ = std::thread([this] { sampler_loop(); });
    log::notice("control: serving /status and /metrics on " + bound_.text() +
                (settings_.token.empty() ? "" : " (bearer token required)"));
    if (live_ || preview_) {
        log::notice(std::string("control: the operator page at /") + (live_ ? ", live adjustments at /control" : ""));
    }
}

// ---------------------------------------------------------------------------------------------
// Live adjustments (daemon/live_control.hpp)

void ControlServer::register_control_routes(httplib::Server& s) {
    if (!live_) {
        return;
    }
    const auto reply = [](httplib::Response& res, const LiveResult& r) { reply_json(res, r.status, r.body); };
    s.Get("/control", [this, reply](const httplib::Request&, httplib::Response& res) { reply(res, live_->list()); });
    s.Get(R"(/control/([^/]+))", [this, reply](const httplib::Request& req, httplib::Response& res) {
        reply(res, live_->get(req.matches[1]));
    });
    // The body: {"value": V} or V alone, V a JSON number or array of numbers.
    s.Post(R"(/control/([^/]+))", [this, reply](const httplib::Request& req, httplib::Response& res) {
        const std::string key = req.matches[1];
        nlohmann::json body = nlohmann::json::parse(req.body, nullptr, false);
        if (body.is_discarded()) {
            reply(res, {400, {{"error", key + ": the body is not JSON (send {\"value\": 1.2})"}}});
            return;
        }
        if (body.is_object()) {
            if (!body.contains("value")) {
                reply(res, {400, {{"error", key + ": the body has no \"value\""}}});
                return;
            }
            body = body.at("value");
        }
        reply(res, live_->set(key, body));
    });
    s.Post("/save", [this, reply](const httplib::Request&, httplib::Response& res) { reply(res, live_->save()); });
}

// ---------------------------------------------------------------------------------------------
// The operator page (daemon/operator_page.html)

void ControlServer::register_page_routes(httplib::Server& s) {
    s.Get("/", [](const httplib::Request&, httplib::Response& res) {
        res.set_header("Cache-Control", "no-store");
        res.set_content(std::string(operator_page()), "text/html; charset=utf-8");
    });
    if (!preview_) {
        return;
    }
    const auto jpeg = [this](bool matte) {
        return [this, matte](const httplib::Request&, httplib::Response& res) {
            std::vector<unsigned char> bytes;
            if (!(matte ? preview_->matte_jpeg(bytes) : preview_->composite_jpeg(bytes))) {
                res.status = 503;
                res.set_content("{\"error\":\"no preview yet\"}\n", "application/json");
                return;
            }
            res.set_header("Cache-Control", "no-store");
            res.set_content(std::string(bytes.begin(), bytes.end()), "image/jpeg");
        };
    };
    s.Get("/preview/composite.jpg", jpeg(false));
    s.Get("/preview/matte.jpg", jpeg(true));
}

void ControlServer::stop() {
    if (!server_) {
        return;
    }
    {
        const std::lock_guard lock(wake_mutex_);
        stop_ = true;
    }
    wake_.notify_all();
    if (sampler_.joinable()) {
        sampler_.join();
    }
    server_->stop();
    if (listener_.joinable()) {
        listener_.join();
    }
    server_.reset();
    if (bound_.unix_socket) {
        unlink(bound_.path.c_str());
    }
}

void ControlServer::register_reload_routes(httplib::Server& s) {
    if (!reloader_) {
        return;
    }
    // Synchronous: the answer is the outcome (a reload takes as long as building the new scene).
    s.Post("/reload", [this](const httplib::Request&, httplib::Response& res) {
        log::notice("control: reload requested");
        const ReloadOutcome o = reloader_->reload();
        const nlohmann::ordered_json j = {{"result", o.result},
                                          {"message", o.message},
                                          {"applied", o.applied},
                                          {"needs_restart", o.needs_restart},
                                          {"field", o.field >= 0 ? nlohmann::ordered_json(o.field) : nullptr}};
        reply_json(res, o.result == "refused" ? 422 : 200, j);
    });
}

void ControlServer::sampler_loop() {
    std::unique_lock lock(wake_mutex_);
    while (!wake_.wait_for(lock, std::chrono::milliseconds(static_cast<int>(kSampleIntervalS * 1000)),
                           [this] { return stop_; })) {
        sample_rates();
    }
}

void ControlServer::sample_rates() {
    const MonoInstant now = now_monotonic();
    const std::lock_guard lock(history_mutex_);
    for (std::size_t i = 0; i < studio_.sources.size(); ++i) {
        auto& h = history_[i];
        h.emplace_back(now, studio_.sources[i]->health().samples_accepted);
        while (h.size() > 2 && (now - h[1].first).seconds() >= kRateWindowS) {
            h.erase(h.begin());
        }
    }
}

StatusSnapshot ControlServer::snapshot() const {
    StatusSnapshot s;
    s.version = VSET_VERSION;
    s.config = studio_.config_name;
    s.pid = static_cast<long>(getpid());
    s.loop = board_.latest();
    // The devices' health now (each health() is thread-safe and cheap), so ages are current.
    const std::vector<LatencyReport> reports = latency_ ? latency_->reports() : std::vector<LatencyReport>{};
    const MonoInstant now = now_monotonic();
    s.uptime_s = (now - started_).seconds();
    s.snapshot_age_ms = s.loop.published.ns > 0 ? (now - s.loop.published).ms() : -1.0;
    if (reloader_) {
        s.reload = reloader_->status();
    }
    // A reload may have changed it (daemon/reload.hpp).
    const double starve_after_ms = s.reload ? s.reload->starve_after_ms : studio_.timing.starve_after_ms;
    read_memory(s.rss_kb, s.rss_peak_kb);
    s.sources.resize(studio_.sources.size());
    for (std::size_t i = 0; i < studio_.sources.size(); ++i) {
        SourceView& v = s.sources[i];
        v.name = studio_.sources[i]->name();
        v.health = studio_.sources[i]->health();
        v.last_sample_age_ms = v.health.last_sample.ns > 0 ? (now - v.health.last_sample).ms() : -1.0;
        const bool degraded =
            s.loop.filter && i < s.loop.fusion_sources.size() && s.loop.fusion_sources[i].status.degraded;
        v.verdict = source_verdict(v.health, v.last_sample_age_ms, starve_after_ms, degraded);
        {
            const std::lock_guard lock(history_mutex_);
            const auto& h = history_[i];
            const double dt = h.empty() ? 0.0 : (h.back().first - h.front().first).seconds();
            v.rate_hz = dt > 0.1 ? static_cast<double>(h.back().second - h.front().second) / dt : 0.0;
        }
        for (const LatencyReport& r : reports) {
            if (r.source == v.name) {
                v.latency = r;
            }
        }
        if (i < s.loop.source_health.size()) {
            v.field_health = s.loop.source_health[i];
        }
    }
    if (studio_.input) {
        s.input = InputView{studio_.input->name(), studio_.input->health()};
    }
    for (const auto& k : studio_.sinks) {
        s.sinks.push_back({k->name(), k->health()});
    }
    for (const auto& o : studio_.tracking_outputs) {
        s.tracking_outputs.push_back({o->name(), o->health()});
    }
    if (preview_) {
        s.preview = preview_->stats();
        s.preview_age_ms = s.preview->made.ns > 0 ? (now - s.preview->made).ms() : -1.0;
    }
    if (live_) {
        const LiveControl::View v = live_->view();
        ControlView c;
        c.accepted = v.accepted;
        c.rejected = v.rejected;
        c.applied = v.applied;
        c.saves = v.saves;
        c.can_save = v.can_save;
        for (const auto& [key, value] : v.values) {
            ControlValueView cv;
            cv.key = key;
            if (value.is_array()) {
                for (const auto& e : value) {
                    cv.value.push_back(e.get<double>());
                }
            } else {
                cv.value.push_back(value.get<double>());
            }
            cv.saved = std::find(v.unsaved.begin(), v.unsaved.end(), key) == v.unsaved.end();
            c.values.push_back(std::move(cv));
        }
        s.control = std::move(c);
    }
    return s;
}

}  // namespace vset::daemon
