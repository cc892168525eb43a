// Live reload (SIGHUP, `systemctl reload vsetd`, POST /reload, `vsetctl reload`): the config
// file (and its scene file) is read again and validated completely by the same loader as at
// start (load_studio), beside the running daemon and off the field loop. Then, per key:
//   - a broken file is refused with the loader's message (file:line:col: 'key': ...); nothing
//     changes;
//   - keys that can change live are applied: [render] and the scene file (a new compositor,
//     keyer, passes, effect quality, field budget: built and warmed up here, swapped in by the
//     loop at a frame boundary), [timing] tracking_offset_ms, starve_after_ms, interpolation,
//     max_lag_fields, and each [[source]]'s latency_ms (a source whose name and type stay);
//   - every other changed key needs a restart (the video format, devices, sinks, [control], ...)
//     and is not applied: the reload says "needs a restart: <keys>" and applies the live ones,
//     so what runs is what the file says wherever that is possible without a gap in the output.
// The work happens on the reloader's own thread, niced and with its parallel loops run serially
// (core/parallel.hpp: OpenCV's pool is the loop's), so building a scene does not take the CPU or
// the pool from the field loop. Restart keys are judged against the config the daemon started
// with (they stay reported until a restart), live keys against the last applied one. The outcome
// goes to the journal, to /status ("reload") and, for POST /reload, to the caller. systemd hears
// RELOADING=1 and, when the outcome is known, READY=1.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "core/time.hpp"
#include "daemon/studio.hpp"

namespace vset::daemon {

class FieldLoop;
class Notifier;

// Whether a changed key (a config::changed_keys path; scene file keys prefixed "scene:") is
// applied live. Anything not known to be live needs a restart.
bool live_key(std::string_view path);

struct ReloadPlan {
    std::vector<std::string> live;     // applied now
    std::vector<std::string> restart;  // need a restart; not applied
    bool render = false;               // a live key of [render] or the scene: a new compositor
};

// `since_start`: the keys changed against the config the daemon started with (config and
// scene: keys), `since_applied`: against the last applied one. A [[source]] that was added,
// removed, renamed or changed type needs a restart, and so does its latency_ms.
ReloadPlan plan_reload(const std::vector<std::string>& since_start, const std::vector<std::string>& since_applied);

// The keys that differ between two versions of the config file (TOML texts) and of its scene
// file (none: no scene file), the scene's prefixed "scene:" ("scene:" alone: a scene file
// instead of the built-in set, or back).
std::vector<std::string> changed_config_keys(std::string_view config_before, std::string_view config_after,
                                             const std::optional<std::string>& scene_before,
                                             const std::optional<std::string>& scene_after);

struct ReloadOutcome {
    // "applied" (live keys applied, nothing needs a restart), "needs_restart" (keys that need a
    // restart are not applied; the live ones are), "unchanged", "refused" (broken: nothing
    // applied).
    std::string result;
    std::string message;
    std::vector<std::string> applied;
    std::vector<std::string> needs_restart;
    std::int64_t field = -1;  // the first field rendered with the change (-1: none)
    std::string time;         // UTC, ISO 8601, when it finished
};

// What /status shows: counts, the last outcome and the live values in effect.
struct ReloadStatus {
    std::uint64_t requests = 0, applied = 0, refused = 0;
    std::optional<ReloadOutcome> last;
    double tracking_offset_ms = 0.0;
    double starve_after_ms = 0.0;
    std::string interpolation;
    int max_lag_fields = 0;
    std::vector<std::pair<std::string, double>> source_latency_ms;  // per running source
};

// What a reload that was not refused leaves in force, for whoever keeps its own copy of the
// settings (the live adjustments, daemon/live_control.hpp). Valid during the call only.
struct ReloadedSettings {
    const render::RenderSettings& render;     // the file's [render] and scene: what the loop runs
    const std::string& config;                // the config file's text
    const std::optional<std::string>& scene;  // the scene file's (none: the built-in set)
    const std::vector<Duration>& latency;     // per running source: its latency_ms in force
};

class Reloader {
public:
    // `config_file`: empty for the built-in config; `started`: the text the daemon started from.
    // `running`, `loop` and `notifier` must outlive the reloader; `running` is only read (its
    // format, timing, sources' names and configured latencies, scene file).
    Reloader(std::string config_file, std::string started, const Studio& running, FieldLoop& loop, Notifier& notifier);
    ~Reloader();
    Reloader(const Reloader&) = delete;
    Reloader& operator=(const Reloader&) = delete;

    // The reloader's thread (at a lower priority than the loop's): it reloads whenever `sighup`
    // becomes true (it clears it) or reload() asks, until stop().
    void start(std::atomic<bool>& sighup);
    // Before start(): `f` is called on the reloader's thread after each reload that was not
    // refused (after the loop took the change, if there was one).
    void on_applied(std::function<void(const ReloadedSettings&)> f) { on_applied_ = std::move(f); }
    // Joins the thread; a reload waiting for the loop gives up, and later ones are refused.
    void stop();
    // Has the thread reload now and waits for the outcome (requests while one runs share the
    // next one's). Refused when the thread is not running.
    ReloadOutcome reload();
    ReloadStatus status() const;

private:
    ReloadOutcome run_once();  // on the thread: RELOADING=1, attempt, record, READY=1
    ReloadOutcome attempt();
    void record(const ReloadOutcome& o);

    std::string config_file_;
    const Studio& running_;
    FieldLoop& loop_;
    Notifier& notifier_;
    // As started, and as last applied (the config's and the scene file's text).
    std::string started_config_, applied_config_;
    std::optional<std::string> started_scene_, applied_scene_;
    std::vector<Duration> shift_;  // per running source: the latency change applied so far
    mutable std::mutex status_mutex_;
    ReloadStatus status_;
    std::thread thread_;
    std::mutex wake_mutex_;
    std::condition_variable wake_;
    std::condition_variable done_cv_;
    bool stop_ = false;
    std::uint64_t requested_ = 0;  // reload() calls; done_: how many have their outcome
    std::uint64_t done_ = 0;
    ReloadOutcome outcome_;  // the last one run
    std::atomic<bool> stopping_{false};
    std::function<void(const ReloadedSettings&)> on_applied_;
};

}  // namespace vset::daemon
