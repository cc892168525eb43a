#include "daemon/daemon.hpp"

#include <pthread.h>
#include <sched.h>

#include <algorithm>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <filesystem>
#include <vector>

#include "config/diff.hpp"
#include "config/reader.hpp"
#include "core/log.hpp"
#include "daemon/control_server.hpp"
#include "daemon/field_loop.hpp"
#include "daemon/live_control.hpp"
#include "daemon/notify.hpp"
#include "daemon/reload.hpp"
#include "daemon/source_monitor.hpp"
#include "sinks/y4m.hpp"

namespace vset::daemon {

namespace {

std::atomic<bool> g_stop{false};
std::atomic<bool> g_reload_requested{false};

extern "C" void on_stop_signal(int) {
    g_stop.store(true);
}
extern "C" void on_hup(int) {
    g_reload_requested.store(true);
}

void install_signal_handlers() {
    struct sigaction sa {};
    sa.sa_handler = on_stop_signal;
    sigemptyset(&sa.sa_mask);
    sigaction(SIGTERM, &sa, nullptr);
    sigaction(SIGINT, &sa, nullptr);
    sa.sa_handler = on_hup;
    sigaction(SIGHUP, &sa, nullptr);
    // A vanished pipe reader must be an error return from write(), not the daemon's death.
    std::signal(SIGPIPE, SIG_IGN);
}

std::string fmt_ms(Duration d) {
    char b[32];
    std::snprintf(b, sizeof b, "%.2f ms", d.ms());
    return b;
}

void print_summary(const Studio& studio, const FieldStats& st, Duration elapsed) {
    const TickClock clock(studio.format.field_rate());
    std::printf("vsetd: %s, %llu fields delivered in %.2f s (fields %lld..%lld), %llu late, %llu skipped\n",
                studio.format.name.c_str(), static_cast<unsigned long long>(st.delivered), elapsed.seconds(),
                static_cast<long long>(st.first_index), static_cast<long long>(st.last_index),
                static_cast<unsigned long long>(st.late), static_cast<unsigned long long>(st.skipped));
    std::printf("  per-field cost: median %s, p99 %s, max %s (render median %s); field period %s\n",
                fmt_ms(st.cost.percentile(50)).c_str(), fmt_ms(st.cost.percentile(99)).c_str(),
                fmt_ms(st.cost.max()).c_str(), fmt_ms(st.render_cost.percentile(50)).c_str(),
                fmt_ms(clock.nominal_period()).c_str());
    std::printf("  tracking: %llu fields held the newest sample, %llu starved, %llu before any sample\n",
                static_cast<unsigned long long>(st.tracking_held), static_cast<unsigned long long>(st.tracking_starved),
                static_cast<unsigned long long>(st.tracking_empty));
    auto join = [](const std::map<std::string, std::uint64_t>& counts) {
        std::string out;
        for (const auto& [what, n] : counts) {
            out += (out.empty() ? "" : ", ") + what + " " + std::to_string(n);
        }
        return out.empty() ? std::string("none") : out;
    };
    for (const auto& s : studio.sources) {
        const auto h = s->health();
        std::printf("  source \"%s\": %llu frames, %llu samples, %llu queue overflows; rejected: %s; events: %s\n",
                    s->name().c_str(), static_cast<unsigned long long>(h.frames_received),
                    static_cast<unsigned long long>(h.samples_accepted),
                    static_cast<unsigned long long>(h.queue_overflows), join(h.rejected).c_str(),
                    join(h.events).c_str());
    }
    if (studio.input) {
        const auto h = studio.input->health();
        std::printf(
            "  video \"%s\": %llu fields captured, %llu missing at the loop, %llu frames dropped, %llu signal "
            "losses, %llu reopens; %s\n",
            studio.input->name().c_str(), static_cast<unsigned long long>(h.fields_captured),
            static_cast<unsigned long long>(st.video_missing), static_cast<unsigned long long>(h.frames_dropped),
            static_cast<unsigned long long>(h.signal_losses), static_cast<unsigned long long>(h.reopens),
            h.state.c_str());
    }
    for (const auto& k : studio.sinks) {
        const auto h = k->health();
        std::printf("  sink \"%s\": %llu frames written, %llu dropped, %llu filled (slate or repeat)\n",
                    k->name().c_str(), static_cast<unsigned long long>(h.frames_written),
                    static_cast<unsigned long long>(h.frames_dropped),
                    static_cast<unsigned long long>(h.frames_filled));
    }
    for (const auto& o : studio.tracking_outputs) {
        const auto h = o->health();
        std::printf("  tracking output \"%s\": %llu fields sent of %llu; dropped: %s; events: %s\n", o->name().c_str(),
                    static_cast<unsigned long long>(h.sent), static_cast<unsigned long long>(h.published),
                    join(h.dropped).c_str(), join(h.events).c_str());
    }
    std::fflush(stdout);
}

void print_latency(FieldLoop& loop) {
    std::printf("  genlock: %s\n  fusion: %s\n  %s\n", describe(loop.reference().status()).c_str(),
                loop.fusion_status().c_str(), loop.budget_status().c_str());
    if (!loop.latency()) {
        std::fflush(stdout);
        return;
    }
    for (const LatencyReport& r : loop.latency()->reports()) {
        if (r.has_estimate) {
            std::printf("  latency \"%s\": %+.3f ms +- %.3f ms off its stamps (configured %.3f ms, applied %+.3f ms)\n",
                        r.source.c_str(), r.estimate.latency.ms(), r.estimate.sigma.ms(), r.configured.ms(),
                        r.applied.ms());
        } else {
            std::printf("  latency \"%s\": no estimate (%s)\n", r.source.c_str(), r.why_not);
        }
    }
    std::fflush(stdout);
}

// This thread SCHED_FIFO at `priority`, or SCHED_OTHER for 0; the pthread error number (0: done).
int set_realtime(int priority) {
    sched_param p{};
    p.sched_priority = priority;
    return pthread_setschedparam(pthread_self(), priority > 0 ? SCHED_FIFO : SCHED_OTHER, &p);
}

// This thread's and its siblings' kernel ids (/proc/self/task).
std::vector<pid_t> thread_ids() {
    std::vector<pid_t> out;
    std::error_code ec;
    for (const auto& e : std::filesystem::directory_iterator("/proc/self/task", ec)) {
        out.push_back(static_cast<pid_t>(std::strtol(e.path().filename().c_str(), nullptr, 10)));
    }
    return out;
}

}  // namespace

Studio load_config(const std::string& path, const LoadOptions& options) {
    const auto doc = path.empty() ? config::Document::parse_string(embedded_default_config(), kEmbeddedConfigName)
                                  : config::Document::parse_file(path);
    return load_studio(*doc, options);
}

std::string describe(const Studio& studio) {
    std::string s = studio.format.name + ", " + std::to_string(studio.sources.size()) + " tracking source(s), " +
                    (studio.input ? "video input \"" + studio.input->name() + "\"" : std::string("no video input")) +
                    ", " + std::to_string(studio.sinks.size()) + " sink(s)";
    if (!studio.simulated_devices.empty()) {
        s += ", " + std::to_string(studio.simulated_devices.size()) + " simulated device(s)";
    }
    if (studio.control.enabled) {
        s += ", status on " + studio.control.listen.text();
    }
    const render::Scene& scene = studio.render.scene;
    s += ", scene \"" + scene.name + "\"";
    for (std::size_t i = 0; i < scene.effects.size(); ++i) {
        s += (i == 0 ? " with " : ", ") + std::string(render::effect_name(scene.effects[i]));
    }
    return s;
}

int run_daemon(const Options& options) {
    Studio studio;
    std::string started_text;  // what a live reload compares against
    try {
        const bool built_in = options.config_file.empty();
        started_text =
            built_in ? std::string(embedded_default_config()) : config::read_config_file(options.config_file);
        studio = load_studio(
            *config::Document::parse_string(started_text, built_in ? kEmbeddedConfigName : options.config_file));
        if (options.duration_s > 0) {
            studio.run.duration_s = options.duration_s;
        }
        if (!options.field_log.empty()) {
            studio.run.field_log = options.field_log;
        }
        if (!options.extra_y4m_output.empty()) {
            studio.sinks.push_back(
                std::make_unique<sinks::Y4mSink>("output", options.extra_y4m_output, sinks::SinkContent::program, 4));
        }
    } catch (const config::ConfigError& e) {
        log::error(e.what());
        return kExitConfig;
    } catch (const std::exception& e) {  // a simulated device whose transport cannot be made
        log::error(e.what());
        return kExitDevice;
    }

    install_signal_handlers();
    Notifier notifier;
    // The loop builds the compositor (and loads a panorama image) and opens the field log: do
    // that before any device is opened, so such a failure is a config error like the others.
    StatusBoard board;  // the field loop's status, for the control server
    std::unique_ptr<FieldLoop> loop;
    // [run] realtime_priority: refused now, before anything is opened, if not permitted. The
    // loop's warm-up field starts the render's worker threads (OpenCV's pool, core/parallel.hpp):
    // the threads that appear while the loop is built are those, made SCHED_FIFO with this one
    // just before the first field (the building itself, loading and tabulating, stays normal).
    if (const int prio = studio.run.realtime_priority; prio > 0) {
        if (const int e = set_realtime(prio); e != 0) {
            const std::string m = "[run] realtime_priority = " + std::to_string(prio) +
                                  ": cannot run the field loop SCHED_FIFO: " + std::strerror(e) +
                                  " (needs CAP_SYS_NICE, or LimitRTPRIO= in the unit)";
            log::error(m);
            notifier.status("failed: " + m);
            return kExitDevice;
        }
        set_realtime(0);
    }
    const std::vector<pid_t> threads_before = thread_ids();
    try {
        loop = std::make_unique<FieldLoop>(studio, notifier);
    } catch (const std::exception& e) {
        log::error(std::string(e.what()));
        return kExitConfig;
    }
    std::vector<pid_t> render_threads;
    for (const pid_t t : thread_ids()) {
        if (std::find(threads_before.begin(), threads_before.end(), t) == threads_before.end()) {
            render_threads.push_back(t);
        }
    }
    LiveMailbox mailbox;  // live adjustments, control server -> field loop
    std::unique_ptr<LiveControl> live;
    Reloader reloader(options.config_file, started_text, studio, *loop, notifier);
    std::unique_ptr<Preview> preview;        // the operator page's, made on its own thread
    std::unique_ptr<ControlServer> control;  // after what it serves: destroyed (stopped) first
    if (studio.control.enabled) {
        loop->publish_status_to(&board, Duration::from_seconds(studio.control.publish_interval_s));
        try {
            // From the text load_studio read; save writes back only to that file.
            live = std::make_unique<LiveControl>(studio, started_text, options.config_file, mailbox);
        } catch (const std::exception& e) {
            log::error(e.what());
            return kExitConfig;
        }
        loop->take_live_settings_from(&mailbox, live->initial());
        // A reload makes the file's values the live ones (GET /control, a later save).
        reloader.on_applied(
            [&live](const ReloadedSettings& r) { live->rebase(r.render, r.config, r.scene, r.latency); });
        if (studio.control.preview_hz > 0.0) {
            preview = std::make_unique<Preview>(studio.format, studio.control.preview_hz);
            loop->preview_to(preview.get());
        }
        control =
            std::make_unique<ControlServer>(studio.control, studio, board, loop->latency(), live.get(), preview.get());
        control->serve_reload(&reloader);
    }
    log::notice("starting: " + describe(studio));
    // Open everything before the first field; any failure names the device and stops here.
    try {
        for (auto& k : studio.sinks) {
            k->open(studio.format);
        }
        for (auto& o : studio.tracking_outputs) {
            log::notice("tracking output \"" + o->name() + "\": " + o->describe());
            o->start(studio.format);
        }
        for (auto& d : studio.simulated_devices) {
            d->start();
        }
        for (auto& s : studio.sources) {
            s->start();
        }
        if (studio.input) {
            studio.input->start(studio.format);
        }
        if (preview) {
            preview->start();
        }
        if (control) {  // last: it reports on all of the above
            control->start();
        }
    } catch (const std::exception& e) {
        log::error(e.what());
        notifier.status(std::string("failed: ") + e.what());
        return kExitDevice;
    }

    int code = 0;
    const MonoInstant started = now_monotonic();
    SourceMonitor monitor(studio.sources, studio.run.health_log_s);
    monitor.start();
    if (loop->latency()) {
        loop->latency()->start();
    }
    reloader.start(g_reload_requested);
    // Real-time for good: this thread (the loop's) and the render's workers; every device thread
    // was started with the normal policy. Permitted (checked above).
    if (const int prio = studio.run.realtime_priority; prio > 0) {
        set_realtime(prio);
        sched_param p{};
        p.sched_priority = prio;
        std::size_t workers = 0;
        for (const pid_t t : render_threads) {
            workers += sched_setscheduler(t, SCHED_FIFO, &p) == 0 ? 1 : 0;
        }
        log::info("field loop: SCHED_FIFO priority " + std::to_string(prio) + ", with " + std::to_string(workers) +
                  " render worker thread(s)");
    }
    try {
        loop->run(g_stop);
        reloader.stop();  // first: a reload in progress (SIGHUP or POST /reload) gives up
        if (control) {
            control->stop();
        }
        monitor.stop();
        if (preview) {
            preview->stop();
        }
        if (loop->latency()) {
            loop->latency()->stop();
        }
        notifier.stopping();
        notifier.status("stopping: " + loop->status_line());
        const Duration elapsed = now_monotonic() - started;
        if (studio.input) {
            studio.input->stop();
        }
        for (auto& s : studio.sources) {
            s->stop();
        }
        for (auto& d : studio.simulated_devices) {
            d->stop();
        }
        for (auto& k : studio.sinks) {
            k->close();
        }
        for (auto& o : studio.tracking_outputs) {
            o->stop();
        }
        print_summary(studio, loop->stats(), elapsed);
        print_latency(*loop);
    } catch (const std::exception& e) {
        log::error(std::string("field loop stopped: ") + e.what());
        code = 1;
    }
    return code;
}

}  // namespace vset::daemon
